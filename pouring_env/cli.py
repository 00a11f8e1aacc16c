"""``pouring-spill``: the command line of the project."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from pouring_env.params import PARAM_RANGES, PourParams, sample_params
from pouring_env.sim import SimConfig, SimulationError, result_record

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)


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
        raise typer.BadParameter(str(err)) from err


@app.command()
def pour(
    rc: Annotated[
        float | None, typer.Option(help=f"target/source capacity {PARAM_RANGES['rc']}; sampled if unset")
    ] = None,
    fu: Annotated[
        float | None, typer.Option(help=f"source fullness {PARAM_RANGES['fu']}; sampled if unset")
    ] = None,
    rd: Annotated[
        float | None, typer.Option(help=f"target/source rim diameter {PARAM_RANGES['rd']}; sampled if unset")
    ] = None,
    seed: Annotated[int, typer.Option(help="seeds sampled parameters and the marble arrangement")] = 0,
    video: Annotated[
        Path | None, typer.Option(help="save the pour as .mp4 or .gif (needs headless GL)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the full record as JSON")] = False,
) -> None:
    """Run one pour with given or sampled (Table 1) parameters and print the outcome."""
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
        typer.echo(f"invalid pour: {err}", err=True)
        raise typer.Exit(code=2) from err
    if as_json:
        typer.echo(json.dumps(result_record(result), indent=2))
        return
    o, d = result.outcome, result.diagnostics
    typer.echo(
        f"RC={params.rc:.3f} FU={params.fu:.3f} RD={params.rd:.3f} seed={seed}\n"
        f"  spilled: {o.spilled} ({o.spilled_count} of {o.marble_count} marbles, "
        f"{100 * o.spilled_fraction:.1f}%)\n"
        f"  poured: {o.poured_count} marbles ({o.in_target_count} in the target), RV={o.rv:.3f}; "
        f"left in source: {o.remaining_in_source}\n"
        f"  simulated {d.sim_time_s:.2f} s in {d.wall_time_s:.2f} s wall ({d.steps} steps)"
    )
    if video is not None:
        typer.echo(f"  video: {video}")


@app.command()
def generate(
    n: Annotated[int, typer.Option(help="number of trials")],
    out: Annotated[Path, typer.Option(help="dataset directory (created; resumed if it exists)")],
    seed: Annotated[int, typer.Option(help="dataset seed: trial i depends only on (seed, i)")] = 0,
    workers: Annotated[int | None, typer.Option(help="worker processes (default: all cores)")] = None,
    backend: Annotated[str, typer.Option(help="process or ray")] = "process",
    shard_size: Annotated[int, typer.Option(help="trials per shard")] = 100,
) -> None:
    """Generate (or resume) a dataset of paper-distribution trials as checksummed Parquet shards."""
    from pouring_env.dataset import DatasetError
    from pouring_env.dataset import generate as run

    if backend not in ("process", "ray"):
        raise typer.BadParameter(f"backend must be 'process' or 'ray', got {backend!r}")
    try:
        run(n, seed, out, workers=workers, backend=backend, shard_size=shard_size)  # type: ignore[arg-type]
    except (DatasetError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from err


@app.command()
def migrate(
    path: Annotated[Path, typer.Option(help="dataset directory")],
) -> None:
    """Recompute a dataset's derived outcome columns for this version (no simulation)."""
    from pouring_env.dataset import DatasetError, migrate_dataset

    try:
        n = migrate_dataset(path)
    except DatasetError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(code=2) from err
    typer.echo(f"{path}: {n} shards migrated")


@app.command("measure-nfull")
def measure_nfull(
    seeds: Annotated[int, typer.Option(help="number of random fillings")] = 6,
) -> None:
    """Measure N_full: marbles that fill the source cup to its rim in this simulator."""
    from pouring_env.geometry import N_FULL
    from pouring_env.sim import measure_n_full

    counts = [measure_n_full(s, config=SimConfig()) for s in range(seeds)]
    typer.echo(f"counts {counts}; mean {np.mean(counts):.1f}; shipped N_FULL = {N_FULL}")


@app.command()
def explain(
    rc: Annotated[float, typer.Option(help=f"target/source capacity {PARAM_RANGES['rc']}")],
    fu: Annotated[float, typer.Option(help=f"source fullness {PARAM_RANGES['fu']}")],
    rd: Annotated[float, typer.Option(help=f"target/source rim diameter {PARAM_RANGES['rd']}")],
    rv: Annotated[float | None, typer.Option(help="observed RV; if unset the pour is simulated")] = None,
    seed: Annotated[int, typer.Option(help="seed of the simulated pour")] = 0,
    threshold: Annotated[float, typer.Option(help="spill probability an alternative must stay below")] = 0.1,
    variables: Annotated[str, typer.Option(help="comma-separated variables to analyse")] = "rd,fu,rc",
    weights: Annotated[Path | None, typer.Option(help="model file (default: shipped weights)")] = None,
    figures: Annotated[Path, typer.Option(help="directory for the figures")] = Path("figures"),
    retry: Annotated[bool, typer.Option(help="run the proposed retry in the simulator")] = True,
) -> None:
    """Explain a pour by actual causation, propose the retry, run it, and write the figures."""
    from causal_agent.agent import CausalRetryAgent
    from causal_agent.plots import actual_causation_figure, causal_probability_figure
    from causal_agent.policy import FailedTrial

    params = _params(rc, fu, rd, seed)
    spilled: bool | None = None
    if rv is None:
        from pouring_env.sim import simulate_pour

        # The analysis is of a spill: pour with seeds seed, seed+1, ... until one spills.
        for attempt in range(20):
            result = simulate_pour(params, seed + attempt)
            rv, spilled = result.outcome.rv, result.outcome.spilled
            typer.echo(
                f"simulated pour (seed {seed + attempt}): spilled={spilled} "
                f"({result.outcome.spilled_count}/{result.outcome.marble_count}), RV={rv:.3f}"
            )
            if spilled:
                break
    names = [v.strip() for v in variables.split(",") if v.strip()]
    try:
        agent = CausalRetryAgent.load(weights, variables=names, threshold=threshold)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from err
    assert rv is not None
    trial = FailedTrial(params.rc, params.fu, params.rd, rv, True if spilled is None else spilled)
    explanations = agent.explain(trial)
    for name, exp in explanations.items():
        a, alt = exp.analysis, exp.alternative
        refs = ", ".join(f"Z'={{{','.join(k)}}}: {v:.3f}" for k, v in a.references.items())
        regions = ", ".join(f"[{lo:.2f}, {hi:.2f}]" for lo, hi in a.raising_intervals()) or "none"
        typer.echo(f"{name.upper()}: path {' -> '.join(a.path)}; reference P(S) {refs}")
        typer.echo(f"    probability raising for {a.cause}' in {regions}")
        if alt.value is not None:
            typer.echo(f"    alternative {a.cause} = {alt.value:.3f} with P(S) = {alt.probability:.3f}")
        else:
            typer.echo(f"    no alternative: {alt.reason}")
        if a.extrapolated:
            typer.echo("    warning: the trial lies outside the training data's range (extrapolation)")
    proposal = agent.propose(trial)
    if proposal.params is None:
        typer.echo(f"proposal: none ({proposal.reason})")
    else:
        p = proposal.params
        typer.echo(
            f"proposal: retry with RC={p['rc']:.3f} FU={p['fu']:.3f} RD={p['rd']:.3f} ({proposal.reason})"
        )
        if retry:
            from pouring_env.sim import simulate_pour

            again = simulate_pour(PourParams.from_mapping(p), seed + 1000).outcome
            typer.echo(
                f"retry in the simulator (seed {seed + 1000}): spilled={again.spilled} "
                f"({again.spilled_count}/{again.marble_count}), RV={again.rv:.3f}"
            )
    ac = actual_causation_figure(
        explanations,
        figures / "actual_causation.png",
        title=f"RC={params.rc:.2f} FU={params.fu:.2f} RD={params.rd:.2f} RV={rv:.2f}",
    )
    cp = causal_probability_figure(agent.model, figures / "causal_probabilities.png")
    typer.echo(f"figures: {ac}, {cp}")


@app.command()
def fit(
    data: Annotated[Path, typer.Option(help="training dataset directory")] = Path("data/train"),
    out: Annotated[Path, typer.Option(help="model file to write")] = Path(
        "causal_agent/weights/pouring_nade.pt"
    ),
    dag: Annotated[
        str, typer.Option(help="'paper' (the paper's DAG) or 'discovered' (bootstrap PC)")
    ] = "paper",
    resamples: Annotated[int, typer.Option(help="PC bootstrap resamples")] = 1000,
    alpha: Annotated[float, typer.Option(help="PC significance level")] = 0.01,
    family: Annotated[str, typer.Option(help="RV's family: gaussian (paper) or mixture")] = "gaussian",
    seed: Annotated[int, typer.Option(help="training seed")] = 0,
    report: Annotated[Path, typer.Option(help="discovery report (JSON)")] = Path(
        "benchmarks/results/discovery.json"
    ),
) -> None:
    """Discover the DAG (bootstrap PC, DG-LRT, tiers) and fit the per-node estimators."""
    import json

    import networkx as nx

    from causal_agent.agent import to_model_frame
    from causal_agent.discovery import bootstrap_edges, dag_from_frequencies
    from causal_agent.model import CausalModel
    from causal_agent.variables import POURING_TIERS, POURING_VARIABLES, paper_dag
    from pouring_env.dataset import load_dataset

    if dag not in ("paper", "discovered"):
        raise typer.BadParameter(f"dag must be 'paper' or 'discovered', got {dag!r}")
    if family not in ("gaussian", "mixture"):
        raise typer.BadParameter(f"family must be 'gaussian' or 'mixture', got {family!r}")
    frame = to_model_frame(load_dataset(data))
    freqs = bootstrap_edges(
        frame, resamples=resamples, alpha=alpha, tiers=POURING_TIERS, discrete=["S"], seed=seed
    )
    try:
        discovered = dag_from_frequencies(freqs)
        found: list[list[str]] | None = [list(e) for e in discovered.edges]
    except ValueError as err:
        discovered, found = None, None
        typer.echo(f"discovered graph is not a DAG: {err}")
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
    typer.echo(freqs.round(3).to_string())
    typer.echo(f"discovered: {found}; paper's DAG {'recovered' if agrees else 'NOT recovered'}")
    graph = paper if dag == "paper" or discovered is None else discovered
    fams = {"RV": family} if family != "gaussian" else {}
    model = CausalModel(graph, POURING_VARIABLES, fams).fit(frame, seed=seed)  # type: ignore[arg-type]
    model.save(out, extra={"data": str(data), "rows": len(frame), "dag": dag, "seed": seed})
    for node, rep in model.reports.items():
        typer.echo(f"  {node}: {rep.epochs} epochs, validation NLL {rep.best_val_nll:.4f}")
    typer.echo(f"model written to {out}")


if __name__ == "__main__":  # pragma: no cover
    app()
