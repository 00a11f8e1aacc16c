"""``pouring-spill``: the command line of the project (one CLI library, tyro, as the studies).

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
from pouring_env.sim.pour import SimConfig, SimulationError, result_record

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
            from pouring_env.sim.render import record_pour, save_video

            result, frames = record_pour(params, seed)
            save_video(frames, video)
        else:
            from pouring_env.sim.pour import simulate_pour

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
    world: str = "shipped",
) -> None:
    """Generate (or resume) a dataset of paper-distribution trials as checksummed Parquet shards.

    Args:
        n: Number of trials.
        out: Dataset directory (created; resumed if it exists).
        seed: Dataset seed: trial i depends only on (seed, i).
        workers: Worker processes (default: all cores).
        backend: Where the pours run: local processes, or a Ray cluster (RAY_ADDRESS).
        shard_size: Trials per shard.
        world: The physics (pouring_env.worlds.WORLDS: shipped, lip-back, fast-tilt, sticky,
            big-marbles, and the held-out lip-back-2cm, sticky-lip-back, lip-high, bouncy), recorded in the
            manifest.
    """
    from pouring_env.dataset import DatasetError
    from pouring_env.dataset import generate as run
    from pouring_env.worlds import get_world

    try:
        config = get_world(world).config()
        run(n, seed, out, workers=workers, backend=backend, shard_size=shard_size, config=config)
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
    from pouring_env.sim.geometry import N_FULL
    from pouring_env.sim.pour import measure_n_full

    counts = [measure_n_full(s, config=SimConfig()) for s in range(seeds)]
    print(f"counts {counts}; mean {np.mean(counts):.1f}; shipped N_FULL = {N_FULL}")


EXPLAIN_TAG = 41
"""Seed tag of the replications ``explain`` runs (``pouring_env.seeding``)."""


def _replicate(
    params: PourParams, n: int, seed: int, which: int, workers: int | None, desc: str, records: Path
) -> tuple[list[bool], list[int]]:
    """Spilled or not in ``n`` pours of ``params`` (marble arrangements seeded by
    ``derive_seed(seed, which, k, EXPLAIN_TAG)``), and those seeds; unstable pours are dropped.
    Every pour is appended to ``records`` as it finishes and reused from there when the same
    command runs again (a killed run resumes)."""
    from tqdm import tqdm

    from pouring_env.dataset import TrialTask, map_trials
    from pouring_env.records import RecordStore
    from pouring_env.seeding import derive_seed

    seeds = [derive_seed(seed, which, k, EXPLAIN_TAG) for k in range(n)]
    store = RecordStore(records)
    key = params.as_dict()
    done = {
        r["sim_seed"]: r
        for r in store.read()
        if r.get("which") == which and all(r.get(v) == key[v] for v in key) and r.get("sim_seed") in seeds
    }
    tasks = [TrialTask(k, params, s, SimConfig()) for k, s in enumerate(seeds) if s not in done]
    with store:
        for rec in tqdm(map_trials(tasks, workers), total=len(tasks), desc=desc, unit="pour"):
            row = {"which": which, **key, "sim_seed": seeds[rec["trial"]]}
            row["spilled"] = None if "invalid_reason" in rec else bool(rec["spilled"])
            store.append(row)
            done[row["sim_seed"]] = row
    kept = [s for s in seeds if done[s]["spilled"] is not None]
    return [bool(done[s]["spilled"]) for s in kept], kept


def _rate(spilled: list[bool]) -> str:
    from pouring_env.evaluation import wilson_interval

    k, n = sum(spilled), len(spilled)
    if n == 0:
        return "no valid pour"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} spilled = {k / n:.2f} (95% Wilson {lo:.2f}-{hi:.2f})"


def _animation(
    original: PourParams,
    retry: PourParams,
    orig_runs: tuple[list[bool], list[int]],
    retry_runs: tuple[list[bool], list[int]],
    path: Path,
) -> Path:
    """The side-by-side GIF: a replication of the original that spilled next to one of the
    retry that did not (the first of each, when there is one), each panel labelled with its
    parameters, outcome and replication rate."""
    from pouring_env.sim.render import PourRenderer, label_frame, record_pour, save_video, side_by_side

    def pick(runs: tuple[list[bool], list[int]], want_spill: bool) -> int:
        spilled, seeds = runs
        for s, sd in zip(spilled, seeds, strict=True):
            if s == want_spill:
                return sd
        return seeds[0]

    panels = []
    with PourRenderer(400, 300) as renderer:
        for title, params, runs, want in (
            ("spilling pour", original, orig_runs, True),
            ("corrected retry", retry, retry_runs, False),
        ):
            sd = pick(runs, want)
            result, frames = record_pour(params, sd, fps=12, renderer=renderer)
            o = result.outcome
            k, n = sum(runs[0]), len(runs[0])
            outcome = f"spilled {o.spilled_count} of {o.marble_count}" if o.spilled else "no spill"
            lines = [
                f"{title}: {outcome}",
                f"RC={params.rc:.2f} FU={params.fu:.2f} RD={params.rd:.2f}",
                f"spilled in {k} of {n} replications",
            ]
            colour = (190, 20, 20) if o.spilled else (20, 120, 40)
            panels.append([label_frame(f, lines, colour) for f in frames])
    frames = side_by_side(panels)
    frames += [frames[-1]] * 18  # hold the outcome for 1.5 s before looping
    save_video(frames, path, fps=12)
    from PIL import Image

    Image.fromarray(frames[-1]).save(path.with_suffix(".png"))
    return path


def explain(
    rc: float,
    fu: float,
    rd: float,
    rv: float | None = None,
    seed: int = 0,
    agent: str = "greedy-v2",
    threshold: float = 0.1,
    variables: tuple[Variable, ...] = ("rd", "fu", "rc"),
    weights: Path | None = None,
    single_model: bool = False,
    figures: Path = Path("runs/explain"),
    replications: int = 50,
    workers: int | None = None,
    animation: bool = True,
) -> None:
    """Explain a spill by actual causation, propose the retry, check it in the simulator.

    Prints the paper's per-variable analysis (actual cause or not, the alternative) on the
    shipped ensemble (its members' mean), the proposal of the chosen agent, and the original's
    and the retry's spill rates over replications fresh pours each (95% Wilson intervals)
    next to the model's predictions; writes the figures and a side-by-side animation of the
    spilling pour and the retry.

    Args:
        rc: Target/source capacity, in [0.5, 2.0].
        fu: Source fullness, in [0.3, 1.0].
        rd: Target/source rim diameter, in [0.5, 1.5].
        rv: Observed RV; if unset the pour is simulated (seeds seed, seed+1, ... until one spills).
        seed: Seed of the simulated pour and of the replications.
        agent: Who proposes the retry: any policy name of the registry (causal_agent.policies):
            greedy-v2 (the default: the retry with the highest expected return of the rest of
            the episode under the shipped ensemble; the sealed benchmark's best row), causal-v2
            (the same within the actual causes' raising regions), causal-joint@0.05,0.1,
            causal-auto@0.05,0.1, causal-rd+fu+rc (the paper's per-variable rule: the first
            variable with an alternative under 0.1), bfs-rc+fu+rd, ...
        threshold: Spill probability a per-variable alternative must stay below.
        variables: Variables of the per-variable analysis, in order of preference.
        weights: A single model file for the analysis and the v1 agents (default: the shipped
            ensemble's mean).
        single_model: Analyse with the shipped single model (pouring_nade.pt, the paper's one
            NADE model) instead of the shipped ensemble's mean.
        figures: Output directory: the figures, the animation and the replications' records
            (replications.jsonl: the same command resumes from them).
        replications: Pours of the original and of the retry each (0: none, no animation).
        workers: Processes for the replications (default: all cores).
        animation: Write <figures>/pour_retry.gif (and its last frame, .png).
    """
    from causal_agent.agents.causal import CausalRetryAgent
    from causal_agent.plots import actual_causation_figure, causal_probability_figure
    from causal_agent.policies import make_policy
    from pouring_env.task import FailedTrial

    if replications < 0:
        _fail(f"replications must be >= 0, got {replications}")
    try:
        policy = make_policy(agent)
    except (ValueError, FileNotFoundError) as err:
        _fail(f"agent: {err}")
    params = _params(rc, fu, rd, seed)
    spilled: bool | None = None
    if rv is None:
        from pouring_env.sim.pour import simulate_pour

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
    from causal_agent.agents.expected_return import load_shipped_ensemble

    ensemble = load_shipped_ensemble()
    try:
        if weights is not None or single_model:
            per_variable = CausalRetryAgent.load(weights, variables=variables, threshold=threshold)
        else:  # the analysis of the whole ensemble, not of one member
            per_variable = CausalRetryAgent(ensemble.mean_model(), variables=variables, threshold=threshold)
    except ValueError as err:
        _fail(str(err))
    assert rv is not None
    trial = FailedTrial(
        rc=params.rc, fu=params.fu, rd=params.rd, rv=rv, spilled=True if spilled is None else spilled
    )
    source = weights or (
        "the shipped single model" if single_model else "the shipped ensemble (mean of its members)"
    )
    print(f"\nthe paper's per-variable analysis (probabilistic actual causation) on {source}:")
    explanations = per_variable.explain(trial)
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
    rng = np.random.default_rng(seed)
    proposal = policy.propose(trial, rng)
    predicted = float(per_variable.predict_spill({k: np.array([v]) for k, v in params.as_dict().items()})[0])
    print(f"\nproposal ({agent} agent):", end=" ")
    if proposal.params is None:
        print(f"none ({proposal.reason})")
    else:
        p = proposal.params
        print(f"retry with RC={p['rc']:.3f} FU={p['fu']:.3f} RD={p['rd']:.3f} ({proposal.reason})")
    if replications:
        records = figures / "replications.jsonl"
        orig_runs = _replicate(params, replications, seed, 0, workers, "original", records)
        print(f"\nchecked in the simulator, {replications} fresh marble arrangements each:")
        print(f"original: {_rate(orig_runs[0])}; model P(S | do) = {predicted:.3f}")
        if proposal.params is not None:
            retry = PourParams.from_mapping(proposal.params)
            retry_runs = _replicate(retry, replications, seed, 1, workers, "retry", records)
            pred = proposal.predicted_spill
            pred_s = f"{pred:.3f}" if pred is not None else "n/a"
            print(f"retry:    {_rate(retry_runs[0])}; model P(S | do) = {pred_s}")
            from pouring_env.task import TASK_REWARD as R

            change = R.change(retry.as_dict(), params.as_dict())
            spill_rate = float(np.mean(retry_runs[0])) if retry_runs[0] else float("nan")
            print(
                f"reward of the retry pour (1[no spill] - {R.change_cost} D - {R.pour_cost}, "
                f"D = {change:.2f}): {R.if_clean(change) - spill_rate:+.3f} on average over the replications"
            )
            if animation and orig_runs[0] and retry_runs[0]:
                from pouring_env.sim.render import RenderError

                try:
                    gif = _animation(params, retry, orig_runs, retry_runs, figures / "pour_retry.gif")
                    print(f"animation: {gif} (last frame {gif.with_suffix('.png')})")
                except RenderError as err:  # no OpenGL here: the analysis and figures still stand
                    print(f"animation skipped: {err}", file=sys.stderr)
    ac = actual_causation_figure(
        explanations,
        figures / "actual_causation.png",
        title=f"RC={params.rc:.2f} FU={params.fu:.2f} RD={params.rd:.2f} RV={rv:.2f}",
    )
    cp = causal_probability_figure(per_variable.model, figures / "causal_probabilities.png")
    print(f"figures: {ac}, {cp}")


def fit(
    data: Path = Path("data/train"),
    out: Path = Path("runs/models/pouring_nade.pt"),
    dag: Literal["paper", "discovered"] = "paper",
    resamples: int = 1000,
    alpha: float = 0.01,
    family: Literal["gaussian", "mixture"] = "gaussian",
    seed: int = 0,
    report: Path = Path("runs/discovery.json"),
) -> None:
    """Discover the DAG (bootstrap PC, DG-LRT, tiers) and fit the per-node estimators.

    Args:
        data: Training dataset (a directory; data/train is the shipped one, from any directory).
        out: Model file to write (the shipped weights are in the package: causal_agent/weights).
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


def fit_ensemble(
    data: Path = Path("data/train"),
    out: Path = Path("runs/models/pouring_ensemble.pt"),
    members: int = 8,
    rows: int | None = None,
    seed: int = 0,
    points: int = 25,
) -> None:
    """Fit the agent v2's bootstrap ensemble (paper DAG) and its spill table, in one file.

    Args:
        data: Training dataset (a directory; data/train is the shipped one, from any directory).
        out: Ensemble file to write.
        members: Bootstrap members.
        rows: Fit on the first rows pours by trial index (default: all).
        seed: Resampling and training seed.
        points: Grid points per parameter of the stored spill table.
    """
    from tqdm.auto import tqdm

    from causal_agent.agents.expected_return import SpillTable
    from causal_agent.core.ensemble import ModelEnsemble
    from causal_agent.pouring import POURING_VARIABLES, paper_dag, to_model_frame
    from pouring_env.dataset import load_dataset

    frame = load_dataset(data).sort_values("trial")
    if rows is not None:
        if not 2 <= rows <= len(frame):
            _fail(f"--rows must be in [2, {len(frame)}] (the pours of {data}), got {rows}")
        frame = frame.head(rows)
    bar = tqdm(total=members, desc="fitting members", unit="model")
    ensemble = ModelEnsemble.fit(
        paper_dag(),
        POURING_VARIABLES,
        to_model_frame(frame),
        members=members,
        seed=seed,
        progress=lambda k, n: bar.update(1),
    )
    bar.close()
    SpillTable.compute(ensemble, points).store(ensemble)
    ensemble.save(out, extra={"data": str(data), "dag": "paper"})
    seconds = ensemble.extra["fit_seconds"]
    print(f"{members} members fitted on {len(frame)} pours in {seconds:.1f} s; wrote {out}")


SuiteName = Literal["val-design", "val-confirm", "sealed-v2"]


def load_user_policy(spec: str, rl_dir: Path | None = None) -> Any:
    """A policy from ``module:attribute`` or ``path/to/file.py:attribute`` (an instance, or a
    class or factory called with no arguments), an SB3 model file (``model.zip``, or
    ``model.zip:sac`` to name its algorithm), else from a registered name
    (``causal_agent.policies``, the agent extra). The current directory is importable, as with
    ``python -m``. ``rl_dir``: where RL runs named ``rl-...`` are (default: the published ones)."""
    import importlib
    import importlib.util

    module_name, sep, attr = spec.partition(":")
    if module_name.endswith(".zip"):
        from causal_agent.rl import load_zip

        try:
            return load_zip(Path(module_name), algo=attr or None)
        except (ValueError, FileNotFoundError, ImportError) as err:
            _fail(str(err))
    if not sep:
        try:
            from causal_agent.policies import Context, make_policy
        except ImportError as err:
            _fail(f"{spec!r} is not module:attribute, and policies by name need the agent extra ({err})")
        try:
            return make_policy(spec, Context(rl_dir=rl_dir))
        except (ValueError, FileNotFoundError, ImportError) as err:
            _fail(str(err))
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.exists():
            _fail(f"no file {path}")
        loader = importlib.util.spec_from_file_location(path.stem, path)
        assert loader is not None and loader.loader is not None
        module = importlib.util.module_from_spec(loader)
        sys.modules[path.stem] = module
        loader.loader.exec_module(module)
    else:
        if "" not in sys.path and str(Path.cwd()) not in sys.path:
            sys.path.insert(0, str(Path.cwd()))
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            _fail(f"cannot import {module_name!r}: {err}")
    try:
        obj = getattr(module, attr)
    except AttributeError:
        _fail(f"{module_name} has no attribute {attr!r}")
    if isinstance(obj, type) or (callable(obj) and not hasattr(obj, "propose")):
        obj = obj()  # a class or a factory
    policy = obj
    if not callable(getattr(policy, "propose", None)):
        _fail(f"{spec} is not a retry policy: it has no propose(trial, rng) method")
    return policy


def evaluate(
    policies: tyro.conf.Positional[tuple[str, ...]],
    suite: SuiteName = "val-design",
    world: str | None = None,
    n_trials: int | None = None,
    out: Path = Path("runs"),
    workers: int | None = None,
    against: str | None = None,
    rows: tuple[str, ...] = (),
    fresh: bool = False,
    rl_dir: Path | None = None,
) -> None:
    """Evaluate retry policies on a suite, in the simulator, beside the suite's published rows.

    Prints each policy's row among the best published row of each family (mean return,
    first-retry success, success within 5 retries, D) with its paired difference to each: the
    same marble arrangements as the published runs, so nothing of theirs is simulated again.
    Resumable: the attempts go to OUT/SUITE/records.jsonl as pours finish and the same command
    continues a killed run; a policy changed under the same name is refused (see --fresh).

    Args:
        policies: module:attribute (a RetryPolicy instance, class or factory; the current
            directory is importable), file.py:attribute, an SB3 model file trained on
            PouringSpill-v1 (model.zip, or model.zip:sac), or a registered name (greedy-v2,
            random-rc+fu+rd, rl-sac-pendulum-s0@2000: the agent extra).
        suite: val-design (val spills 1-200), val-confirm (the rest of val), sealed-v2 (test
            spills after the first 200: the published benchmark); 5 retries each.
        world: Run the suite in a shifted world that ships val pours (lip-back, sticky,
            big-marbles, fast-tilt): that world's pours, simulated there; there are no published
            rows to compare with.
        n_trials: Only the suite's first N scenarios (a quick check; the published rows are
            recomputed on those; under 30 there is no wins/loses verdict).
        out: Output folder (records, results.json and results.md under OUT/SUITE).
        workers: Simulation processes, at least 1 (default: all cores).
        against: The policy whose differences the table shows (default: the first).
        rows: Published rows to show: names, or "all" (default: the best of each family).
        fresh: Drop the evaluated policies' earlier records in OUT/SUITE first (after a change
            to a policy that keeps its name).
        rl_dir: Where RL runs named rl-... live (default: the published runs shipped with the
            package).
    """
    from pouring_env.dataset import is_dataset
    from pouring_env.evaluation import evaluate as run
    from pouring_env.fingerprint import PolicyChanged, forget_policies
    from pouring_env.records import RecordsCorrupt
    from pouring_env.suites import get_suite
    from pouring_env.worlds import SHIPPED, WORLDS, world_dataset

    if workers is not None and workers < 1:
        _fail(f"workers must be >= 1 (or unset: all cores), got {workers}")
    if n_trials is not None and n_trials < 1:
        _fail(f"n_trials must be >= 1 (or unset: the whole suite), got {n_trials}")
    try:
        chosen = get_suite(suite, world)
    except ValueError as err:
        _fail(str(err))
    if not is_dataset(chosen.dataset):  # a world that ships no such pours
        split = chosen.dataset.rsplit("/", 1)[-1]
        ships = [w for w in WORLDS if w != SHIPPED and is_dataset(world_dataset(w, split))]
        _fail(
            f"world {chosen.world!r} ships no {split} pours for suite {suite!r}; worlds that do: "
            f"{', '.join(ships) or 'none'} (or generate them: pouring-spill generate --world {chosen.world})"
        )
    loaded = {}
    for spec in policies:
        policy = load_user_policy(spec, rl_dir)
        name = str(getattr(policy, "name", spec))
        if name in loaded:
            _fail(f"two policies are named {name!r}: names key the records, so they must differ")
        loaded[name] = policy
    if against is not None and against not in loaded:
        _fail(f"--against must be one of the evaluated policies {list(loaded)}, got {against!r}")
    folder = out / chosen.name
    folder.mkdir(parents=True, exist_ok=True)
    records = folder / "records.jsonl"
    if fresh:
        dropped = forget_policies(records, loaded)
        print(f"--fresh: dropped {dropped} earlier records of {', '.join(loaded)} from {records}")
    try:
        result = run(loaded, chosen, n_trials=n_trials, records=records, workers=workers)
        shown: tuple[str, ...] | str | None = "all" if rows == ("all",) else (rows or None)
        table = result.markdown(against, rows=shown)
    except PolicyChanged as err:
        _fail(str(err))
    except (ValueError, RecordsCorrupt) as err:
        _fail(str(err))
    (folder / "results.json").write_text(json.dumps(result.to_json(), indent=2, default=float) + "\n")
    (folder / "results.md").write_text(table)
    print(table)
    print(f"records, results.json and results.md in {folder}")


def train_rl(
    algo: Literal["ppo", "sac", "td3", "tqc"] = "sac",
    config: str = "pendulum",
    seed: int = 0,
    steps: int = 2000,
    out_dir: Path = Path("runs/rl"),
) -> None:
    """Train stable-baselines3 PPO, SAC or TD3, or sb3-contrib's TQC, on PouringSpill-v1 (the rl
    extra).

    Resets draw recorded spills and cost no pour, so a step is one pour. Resumable: the same
    command continues a killed run from its last chunk of 500 steps, and a larger --steps
    continues a finished one. Evaluate the result by name, e.g.
    pouring-spill evaluate rl-sac-pendulum-s0@2000 --rl-dir runs/rl.

    Args:
        algo: ppo, sac, td3 or tqc.
        config: A named hyperparameter set (causal_agent.rl.CONFIGS): for ppo prev, pendulum,
            sb3, undiscounted, fast, careful; for sac prev, sb3, pendulum, undiscounted, explore,
            utd4, relabel-history-dr and the relabel sets; for td3 and tqc the relabel sets:
            relabel, relabel-utd5, relabel-utd20, relabel-history, relabel-history-utd5,
            relabel-history-utd20, which fill the replay buffer with the 6,000 data/train pours
            relabelled as transitions and train on them offline before the first pour (--steps 0:
            that offline policy alone); -history sees the episode's earlier pours, -utdN makes N
            updates per pour (sac relabel-history-utd5: the RL study's chosen set).
        seed: The run's seed.
        steps: Retry steps (pours) to train to.
        out_dir: Runs live in OUT_DIR/ALGO-CONFIG-sSEED.
    """
    from causal_agent.rl.training import Run, train

    try:
        run = Run(algo, config, seed, steps, out_dir=out_dir)
    except ValueError as err:
        _fail(str(err))
    state = train(run)
    print(f"{run.dir}: {state['steps']} retry steps, {state['pours']} pours, {state['wall_s']:.0f} s")


def worlds() -> None:
    """List the worlds (gym.make("PouringSpill-v2", world=...), evaluate --world, generate
    --world): what each changes, and which of its pours ship with the package: train (the v2
    env's reset bank), val (the suites of evaluate --world), final (the adaptation study's pool).
    A bank still being generated is shown as such.
    """
    from pouring_env.dataset import shard_progress
    from pouring_env.paths import WORLD_SPLITS, shipped_dir
    from pouring_env.worlds import HELD_OUT, WORLDS, world_dataset

    def shipped(world: str, split: str) -> str:
        progress = shard_progress(shipped_dir(world_dataset(world, split)))  # never the cwd's
        if progress is None:
            return "-"
        written, planned, n = progress
        return f"{n:,}" if written == planned else f"{written} of {planned} shards (being generated)"

    print("| world | mechanism | changes | train | val | final |")
    print("|---|---|---|---|---|---|")
    for name, w in WORLDS.items():
        changes = ", ".join(f"{k} {v}" for k, v in w.changes.items()) or "-"
        label = f"{name} (held out)" if name in HELD_OUT else name
        cells = [label, w.mechanism, changes, *(shipped(name, s) for s in WORLD_SPLITS)]
        print("| " + " | ".join(cells) + " |")
    print(
        "\nHeld-out worlds are kept for the adaptation study's final: no design choice may use them. "
        "'-': none ship (pouring-spill generate --world <world> makes them)."
    )


DESCRIPTION = (
    "PouringSpill: why did the robot spill, and what should it change on the retry? Explain a "
    "spill, evaluate retry policies in the simulator beside the published ones, fit models, "
    "generate datasets, train RL agents. Each command's --help says more."
)

COMMANDS: dict[str, Callable[..., Any]] = {
    "evaluate": evaluate,
    "fit-ensemble": fit_ensemble,
    "pour": pour,
    "generate": generate,
    "migrate": migrate,
    "measure-nfull": measure_nfull,
    "explain": explain,
    "fit": fit,
    "train-rl": train_rl,
    "worlds": worlds,
}


def main(args: list[str] | None = None) -> None:
    """The ``pouring-spill`` entry point."""
    try:
        tyro.extras.subcommand_cli_from_dict(
            COMMANDS, prog="pouring-spill", description=DESCRIPTION, args=args
        )
    except ImportError as err:  # the light install: a command that needs an extra says which
        extra = {"stable_baselines3": "rl", "imageio": "video"}.get((err.name or "").split(".")[0], "agent")
        _fail(f"this command needs the {extra} extra ({err}): pip install 'pouring-spill[{extra}]'")


if __name__ == "__main__":  # pragma: no cover
    main()
