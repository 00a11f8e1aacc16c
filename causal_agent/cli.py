"""``pouring-spill``: the command line of the project (one CLI library, tyro, as the benchmarks).

It sits on top of both packages and imports down only; the heavy parts (torch, the agent,
rendering) are imported inside the commands that need them, so ``pouring-spill pour`` stays light.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal, NoReturn

import numpy as np
import tyro

from pouring_env.params import PourParams, sample_params
from pouring_env.sim import SimConfig, SimulationError, result_record

Variable = Literal["rd", "fu", "rc"]


def _fail(message: str, code: int = 2) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(code)


def _params(rc: float | None, fu: float | None, rd: float | None, seed: int) -> PourParams:
    sampled = sample_params(np.random.default_rng(seed))
    values = {
        "rc": sampled.rc if rc is None else rc,
        "fu": sampled.fu if fu is None else fu,
        "rd": sampled.rd if rd is None else rd,
    }
    try:
        return PourParams.from_mapping(values)
    except ValueError as err:
        _fail(str(err))


def pour(
    rc: float | None = None,
    fu: float | None = None,
    rd: float | None = None,
    seed: int = 0,
    video: Path | None = None,
    as_json: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Run one pour with given or sampled (Table 1) parameters and print the outcome.

    Args:
        rc: Target/source capacity, in [0.5, 2.0]; sampled if unset.
        fu: Source fullness, in [0.3, 1.0]; sampled if unset.
        rd: Target/source rim diameter, in [0.5, 1.5]; sampled if unset.
        seed: Seeds the sampled parameters and the marble arrangement.
        video: Save the pour as .mp4 or .gif (needs headless GL).
        as_json: Print the full record as JSON.
    """
    params = _params(rc, fu, rd, seed)
    try:
        if video is not None:
            from pouring_env.render import record_pour, save_video

            result, frames = record_pour(params, seed)
            save_video(frames, video)
        else:
            from pouring_env.sim import simulate_pour

            result = simulate_pour(params, seed)
    except SimulationError as err:
        _fail(f"invalid pour: {err}")
    if as_json:
        print(json.dumps(result_record(result), indent=2))
        return
    o, d = result.outcome, result.diagnostics
    print(
        f"RC={params.rc:.3f} FU={params.fu:.3f} RD={params.rd:.3f} seed={seed}\n"
        f"  spilled: {o.spilled} ({o.spilled_count} of {o.marble_count} marbles, "
        f"{100 * o.spilled_fraction:.1f}%)\n"
        f"  poured: {o.poured_count} marbles ({o.in_target_count} in the target), RV={o.rv:.3f}; "
        f"left in source: {o.remaining_in_source}\n"
        f"  simulated {d.sim_time_s:.2f} s in {d.wall_time_s:.2f} s wall ({d.steps} steps)"
    )
    if video is not None:
        print(f"  video: {video}")


def generate(
    n: int,
    out: Path,
    seed: int = 0,
    workers: int | None = None,
    backend: Literal["process", "ray"] = "process",
    shard_size: int = 100,
) -> None:
    """Generate (or resume) a dataset of paper-distribution trials as checksummed Parquet shards.

    Args:
        n: Number of trials.
        out: Dataset directory (created; resumed if it exists).
        seed: Dataset seed: trial i depends only on (seed, i).
        workers: Worker processes (default: all cores).
        backend: Where the pours run: local processes, or a Ray cluster (``RAY_ADDRESS``).
        shard_size: Trials per shard.
    """
    from pouring_env.dataset import DatasetError
    from pouring_env.dataset import generate as run

    try:
        run(n, seed, out, workers=workers, backend=backend, shard_size=shard_size)
    except (DatasetError, ValueError) as err:
        _fail(str(err))


def migrate(path: Path) -> None:
    """Recompute a dataset's derived outcome columns for this version (no simulation).

    Args:
        path: Dataset directory.
    """
    from pouring_env.dataset import DatasetError, migrate_dataset

    try:
        n = migrate_dataset(path)
    except DatasetError as err:
        _fail(str(err))
    print(f"{path}: {n} shards migrated")


def measure_nfull(seeds: int = 6) -> None:
    """Measure N_full: marbles that fill the source cup to its rim in this simulator.

    Args:
        seeds: Number of random fillings.
    """
    from pouring_env.geometry import N_FULL
    from pouring_env.sim import measure_n_full

    counts = [measure_n_full(s, config=SimConfig()) for s in range(seeds)]
    print(f"counts {counts}; mean {np.mean(counts):.1f}; shipped N_FULL = {N_FULL}")


def explain(
    rc: float,
    fu: float,
    rd: float,
    rv: float | None = None,
    seed: int = 0,
    threshold: float = 0.1,
    variables: tuple[Variable, ...] = ("rd", "fu", "rc"),
    weights: Path | None = None,
    figures: Path = Path("figures"),
    retry: bool = True,
) -> None:
    """Explain a pour by actual causation, propose the retry, run it, and write the figures.

    Args:
        rc: Target/source capacity, in [0.5, 2.0].
        fu: Source fullness, in [0.3, 1.0].
        rd: Target/source rim diameter, in [0.5, 1.5].
        rv: Observed RV; if unset the pour is simulated (seeds seed, seed+1, ... until one spills).
        seed: Seed of the simulated pour.
        threshold: Spill probability an alternative must stay below.
        variables: Variables to analyse, in order of preference.
        weights: Model file (default: the shipped weights).
        figures: Directory for the figures.
        retry: Run the proposed retry in the simulator.
    """
    from causal_agent.agents import CausalRetryAgent
    from causal_agent.plots import actual_causation_figure, causal_probability_figure
    from pouring_env.task import FailedTrial

    params = _params(rc, fu, rd, seed)
    spilled: bool | None = None
    if rv is None:
        from pouring_env.sim import simulate_pour

        # The analysis is of a spill: pour with seeds seed, seed+1, ... until one spills.
        for attempt in range(20):
            result = simulate_pour(params, seed + attempt)
            rv, spilled = result.outcome.rv, result.outcome.spilled
            print(
                f"simulated pour (seed {seed + attempt}): spilled={spilled} "
                f"({result.outcome.spilled_count}/{result.outcome.marble_count}), RV={rv:.3f}"
            )
            if spilled:
                break
    try:
        agent = CausalRetryAgent.load(weights, variables=variables, threshold=threshold)
    except ValueError as err:
        _fail(str(err))
    assert rv is not None
    trial = FailedTrial(
        rc=params.rc, fu=params.fu, rd=params.rd, rv=rv, spilled=True if spilled is None else spilled
    )
    explanations = agent.explain(trial)
    for name, exp in explanations.items():
        a, alt = exp.analysis, exp.alternative
        refs = ", ".join(f"Z'={{{','.join(k)}}}: {v:.3f}" for k, v in a.references.items())
        regions = ", ".join(f"[{lo:.2f}, {hi:.2f}]" for lo, hi in a.raising_intervals())
        print(f"{name.upper()}: path {' -> '.join(a.path)}; reference P(S) {refs}")
        if a.is_actual_cause:
            print(f"    actual cause (probability raising) for {a.cause}' in {regions}")
        else:
            print(f"    not an actual cause: no {a.cause}' other than {a.actual:.2f} raises the probability")
        if alt.value is not None:
            print(f"    alternative {a.cause} = {alt.value:.3f} with P(S) = {alt.probability:.3f}")
        else:
            print(f"    no alternative: {alt.reason}")
        if a.extrapolated:
            print("    warning: the trial lies outside the training data's range (extrapolation)")
    proposal = agent.propose(trial)
    if proposal.params is None:
        print(f"proposal: none ({proposal.reason})")
    else:
        p = proposal.params
        print(f"proposal: retry with RC={p['rc']:.3f} FU={p['fu']:.3f} RD={p['rd']:.3f} ({proposal.reason})")
        if retry:
            from pouring_env.sim import simulate_pour

            again = simulate_pour(PourParams.from_mapping(p), seed + 1000).outcome
            print(
                f"retry in the simulator (seed {seed + 1000}): spilled={again.spilled} "
                f"({again.spilled_count}/{again.marble_count}), RV={again.rv:.3f}"
            )
    ac = actual_causation_figure(
        explanations,
        figures / "actual_causation.png",
        title=f"RC={params.rc:.2f} FU={params.fu:.2f} RD={params.rd:.2f} RV={rv:.2f}",
    )
    cp = causal_probability_figure(agent.model, figures / "causal_probabilities.png")
    print(f"figures: {ac}, {cp}")


def fit(
    data: Path = Path("data/train"),
    out: Path = Path("causal_agent/weights/pouring_nade.pt"),
    dag: Literal["paper", "discovered"] = "paper",
    resamples: int = 1000,
    alpha: float = 0.01,
    family: Literal["gaussian", "mixture"] = "gaussian",
    seed: int = 0,
    report: Path = Path("benchmarks/results/discovery.json"),
) -> None:
    """Discover the DAG (bootstrap PC, DG-LRT, tiers) and fit the per-node estimators.

    Args:
        data: Training dataset directory.
        out: Model file to write.
        dag: Fit the paper's DAG, or the one bootstrap PC discovers.
        resamples: PC bootstrap resamples.
        alpha: PC significance level.
        family: RV's distribution family: gaussian (the paper's) or a mixture.
        seed: Training seed.
        report: Discovery report (JSON).
    """
    import networkx as nx

    from causal_agent.core.discovery import bootstrap_edges, dag_from_frequencies
    from causal_agent.core.model import CausalModel
    from causal_agent.pouring import POURING_TIERS, POURING_VARIABLES, paper_dag, to_model_frame
    from pouring_env.dataset import load_dataset

    frame = to_model_frame(load_dataset(data))
    freqs = bootstrap_edges(
        frame, resamples=resamples, alpha=alpha, tiers=POURING_TIERS, discrete=["S"], seed=seed
    )
    try:
        discovered = dag_from_frequencies(freqs)
        found: list[list[str]] | None = [list(e) for e in discovered.edges]
    except ValueError as err:
        discovered, found = None, None
        print(f"discovered graph is not a DAG: {err}")
    paper = paper_dag()
    agrees = discovered is not None and nx.utils.graphs_equal(discovered, paper)
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text(
        json.dumps(
            {
                "data": str(data),
                "rows": len(frame),
                "resamples": resamples,
                "alpha": alpha,
                "tiers": POURING_TIERS,
                "frequencies": {f"{a}-{b}": row.to_dict() for (a, b), row in freqs.iterrows()},
                "discovered_edges": found,
                "paper_edges": [list(e) for e in paper.edges],
                "agrees_with_paper": agrees,
            },
            indent=2,
        )
        + "\n"
    )
    print(freqs.round(3).to_string())
    print(f"discovered: {found}; paper's DAG {'recovered' if agrees else 'NOT recovered'}")
    graph = paper if dag == "paper" or discovered is None else discovered
    fams = {"RV": family} if family != "gaussian" else {}
    model = CausalModel(graph, POURING_VARIABLES, fams).fit(frame, seed=seed)
    model.save(out, extra={"data": str(data), "rows": len(frame), "dag": dag, "seed": seed})
    for node, rep in model.reports.items():
        print(f"  {node}: {rep.epochs} epochs, validation NLL {rep.best_val_nll:.4f}")
    print(f"model written to {out}")


COMMANDS: dict[str, Callable[..., Any]] = {
    "pour": pour,
    "generate": generate,
    "migrate": migrate,
    "measure-nfull": measure_nfull,
    "explain": explain,
    "fit": fit,
}


def main(args: list[str] | None = None) -> None:
    """The ``pouring-spill`` entry point."""
    tyro.extras.subcommand_cli_from_dict(COMMANDS, prog="pouring-spill", description=__doc__, args=args)


if __name__ == "__main__":  # pragma: no cover
    main()
