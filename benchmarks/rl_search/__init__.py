"""Issue 27's pre-registered RL tuning on ``PouringSpill-v1`` (``benchmarks/PROTOCOL.md``): the
runs of each stage, their val-design evaluations, and the selection rules (the ``rl`` extra).

Stages:

* ``search``: every set of ``CONFIGS``, seed 0, to ``SEARCH_STEPS`` (2,000) retry steps; its
  snapshot there run on val-design (deterministic actions). Per algorithm the set chosen by
  ``choose_config``.
* ``seeds``: each algorithm's chosen set, seeds 0, 1, 2, to 10,000 retry steps; snapshots at
  1,000 / 3,000 / 10,000 run on val-design. The better algorithm: the higher mean over seeds
  of the 10,000-step return.
* ``long``: the better algorithm's seed 0 trained on, run on val-design every 5,000 steps from
  10,000, until three consecutive evaluations lie within ``PLATEAU`` (0.01) or 30,000 steps
  (capped on 2026-12-22; 50,000 before).

Every job trains (resumable, ``causal_agent.rl.training``) and then evaluates into its run's own
records file (``<run>/val-design.jsonl``, resumable), so jobs run side by side, one core each,
and a killed stage continues with the same command.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any, Final, Literal

from benchmarks import RL_V3
from benchmarks.sealed import PROTOCOL_AGENT
from causal_agent.policies import DEFAULT_AGENT, Context, make_policy, parse_policy_name
from causal_agent.rl import CONFIGS, SEARCH_SETS, SNAPSHOTS, policy_name, snapshot_path
from causal_agent.rl.training import BANK, Run, bank_pours, restore_snapshot, train
from pouring_env.analysis import analyse, estimate_text
from pouring_env.evaluation import episodes_from_records, outcomes, run_episodes
from pouring_env.records import AttemptRecord, RecordStore, read_attempts
from pouring_env.suites import SUITES, Suite

SEARCH_STEPS: Final = 2000
"""Retry steps of a search run (``PouringSpill-v1``: one pour each, resets free)."""

TIE: Final = 0.01
"""Search rule: a set beats an earlier-listed one only by more than this mean return."""


def choose_config(returns: dict[str, float], order: list[str], tie: float = TIE) -> str:
    """The pre-registered search rule for one algorithm: the highest mean return on val-design;
    a set listed later must beat the best earlier-listed one by more than ``tie``.

    Raises:
        ValueError: a set of ``order`` has no return.
    """
    missing = [c for c in order if c not in returns]
    if missing:
        raise ValueError(f"no val-design return for {missing}")
    best = order[0]
    for c in order[1:]:
        if returns[c] > returns[best] + tie:
            best = c
    return best


Stage = Literal["search", "seeds", "long", "sealed"]
SUITE: Final = SUITES["val-design"]
SEEDS: Final = (0, 1, 2)
SEEDS_STEPS: Final = 10_000
SEEDS_MARKS: Final = (1000, 3000, 10_000)
LONG_MARKS: Final = tuple(range(10_000, 30_001, 5000))  # capped at 30,000 (2026-12-22)
PLATEAU: Final = 0.01
RECORDS: Final = "val-design.jsonl"


@dataclass(frozen=True)
class Job:
    """Train ``run`` and run its snapshots at ``marks`` on val-design; with ``plateau``, stop at
    the first mark where the last three evaluations lie within ``plateau`` of each other."""

    run: Run
    marks: tuple[int, ...]
    plateau: float | None = None


def snapshot_policy_name(run: Run, mark: int) -> str:
    return f"{policy_name(run.algo, run.seed, run.config)}@{mark}"


def evaluate_snapshot(
    run: Run, mark: int, workers: int = 1, progress: bool = False, suite: Suite = SUITE
) -> float:
    """The mean return on ``suite`` (val-design) of ``run``'s snapshot at ``mark``, its episodes
    recorded in the run's records file (nothing runs twice); a snapshot this machine lacks is
    rebuilt from the run's records first (``restore_snapshot``)."""
    restore_snapshot(run, mark, progress=progress)
    policy = make_policy(snapshot_policy_name(run, mark), Context(rl_dir=run.out_dir))
    episodes = run_episodes(
        {policy.name: policy},
        suite.scenarios(),
        max_retries=suite.max_retries,
        seeds=1,
        records=run.dir / RECORDS,
        workers=workers,
        progress=progress,
    )
    return sum(ep.episode_return for ep in episodes) / len(episodes)


def plateaued(returns: Sequence[float], width: float = PLATEAU) -> bool:
    """Three consecutive evaluations within ``width`` of each other (the last three)."""
    return len(returns) >= 3 and max(returns[-3:]) - min(returns[-3:]) <= width + 1e-12  # float slack


def run_job(job: Job, workers: int = 1) -> dict[str, Any]:
    """Train and evaluate one job (resumable at every chunk and every pour)."""
    returns: list[float] = []
    for mark in job.marks:
        train(replace(job.run, steps=mark), progress=False)
        returns.append(evaluate_snapshot(job.run, mark, workers))
        if job.plateau is not None and plateaued(returns, job.plateau):
            break
    return {"run": job.run.dir.name, "marks": list(job.marks[: len(returns)]), "returns": returns}


def cost(run: Run, at: int | None = None) -> dict[str, Any]:
    """What a run had cost at its snapshot of ``at`` pours (the state saved beside it), or so far
    (None, or no such snapshot: its ``state.json``). A stage reads its own mark: a later stage
    may train the same run on (RL v4's 1-update set is the offline stage's run continued)."""
    snap = snapshot_path(run.dir, at).with_suffix(".json") if at is not None else None
    state = json.loads((snap if snap is not None and snap.exists() else run.dir / "state.json").read_text())
    off = state.get("offline", {})
    return {
        "online_pours": state["pours"],
        "wall_s": state["wall_s"],
        "cpu_s": state.get("cpu_s"),
        "offline_cpu_ms_per_update": off.get("cpu_ms_per_update"),
        "offline_train_wall_s": off.get("train_wall_s"),
    }


def run_jobs(jobs: Iterable[Job], parallel: int = 2) -> list[dict[str, Any]]:
    """Run jobs side by side, one process each (one core: one env, one torch thread).

    A job that fails is reported at once, its run named, and the others go on (a lane is never
    left idle behind it); the failures are raised together at the end.

    Raises:
        RuntimeError: some jobs failed (each run's name and error in the message).
    """
    jobs = list(jobs)
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    failed: list[str] = []

    def done(i: int, get: Callable[[], dict[str, Any]]) -> None:
        try:
            results[i] = get()
        except Exception as e:
            failed.append(f"{jobs[i].run.dir.name}: {e!r}")
            print(f"rl_search: {failed[-1]} (the other jobs go on)", file=sys.stderr, flush=True)

    if parallel <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            done(i, partial(run_job, job))
    else:
        with ProcessPoolExecutor(max_workers=parallel) as pool:
            futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
            for future in as_completed(futures):
                done(futures[future], future.result)
    if failed:
        raise RuntimeError(f"{len(failed)} of {len(jobs)} jobs failed: " + "; ".join(failed))
    return [r for r in results if r is not None]


def search_jobs(out_dir: Path = RL_V3) -> list[Job]:
    """Every set's search run, PPO's and SAC's taken in turn (both algorithms advance together)."""
    ppo, sac = (
        [Job(Run(a, c, 0, SEARCH_STEPS, out_dir=out_dir), (SEARCH_STEPS,)) for c in SEARCH_SETS[a]]
        for a in ("ppo", "sac")
    )
    return [job for pair in zip(ppo, sac, strict=True) for job in pair]


def seeds_jobs(chosen: dict[str, str], out_dir: Path = RL_V3) -> list[Job]:
    return [
        Job(Run(algo, config, seed, SEEDS_STEPS, out_dir=out_dir), SEEDS_MARKS)
        for algo, config in chosen.items()
        for seed in SEEDS
    ]


def long_job(algo: str, config: str, out_dir: Path = RL_V3) -> Job:
    marks = tuple(sorted({*SNAPSHOTS, *LONG_MARKS}))  # every evaluated mark needs its snapshot
    return Job(
        Run(algo, config, 0, LONG_MARKS[-1], snapshots=marks, out_dir=out_dir), LONG_MARKS, plateau=PLATEAU
    )


def long_stage(out_dir: Path = RL_V3, ahead: str | None = None) -> dict[str, Any] | None:
    """Train and evaluate the long run (``long_job``) of the seeds stage's better algorithm.

    Args:
        ahead: Start the long run of this algorithm before the seeds stage has picked (the long
            run is the critical path: up to 40,000 serial steps on one core, while the seeds
            need only the other core). Its training and evaluations are the ones the pick would
            run; nothing reads them unless the pick agrees.

    Returns:
        ``long.json``'s content: the run, its evaluated marks and their returns; None when
        ``ahead`` ran before ``seeds.json`` existed (the plain stage then writes the result,
        without training or pouring again).

    Raises:
        FileNotFoundError: no ``search.json``, or no ``seeds.json`` and no ``ahead``.
        ValueError: ``ahead`` names an algorithm the search did not choose, or not the one
            ``seeds.json`` picked.
    """
    chosen = json.loads((out_dir / "search.json").read_text())["chosen"]
    picked = seeds_pick(out_dir)
    if ahead is None:
        if picked is None:
            raise FileNotFoundError(
                "run the stage 'seeds' first: python -m benchmarks.rl_search --stage seeds"
            )
        algo = picked
    elif ahead not in chosen:
        raise ValueError(f"ahead must be one of the searched algorithms {sorted(chosen)}, got {ahead!r}")
    elif picked is not None and picked != ahead:
        raise ValueError(f"ahead={ahead!r}, but the seeds stage picked {picked!r} (seeds.json)")
    else:
        algo = ahead
    done = run_job(long_job(algo, chosen[algo], out_dir))
    # asked again: the seeds stage may have finished meanwhile; a pick of another algorithm (or
    # none yet) leaves long.json to the plain stage
    return done if seeds_pick(out_dir) == algo else None


def seeds_pick(out_dir: Path = RL_V3) -> str | None:
    """The seeds stage's better algorithm (``seeds.json``), or None before that stage has
    finished."""
    seeds = out_dir / "seeds.json"
    return str(json.loads(seeds.read_text())["better"]) if seeds.exists() else None


def _episodes(runs_marks: Sequence[tuple[Run, int]]) -> tuple[list[str], Any]:
    """The recorded val-design episodes of these snapshots, as one outcomes table."""
    names: list[str] = []
    files: dict[Path, list[AttemptRecord]] = {}  # each run's records read once, for all its marks
    for run, mark in runs_marks:
        path = run.dir / RECORDS
        if not path.exists():
            raise FileNotFoundError(f"no val-design records for {run.dir}: run its stage first")
        if path not in files:
            files[path] = list(read_attempts(RecordStore(path)))
        state = json.loads(snapshot_path(run.dir, mark).with_suffix(".json").read_text())
        names.append(f"{policy_name(run.algo, run.seed, run.config)}-{state['pours']}p")
    wanted = set(names)
    recs = [r for rs in files.values() for r in rs if r.policy in wanted]
    episodes = episodes_from_records(recs, SUITE.scenarios(), SUITE.max_retries, names)
    return names, outcomes(episodes)


def search_report(out_dir: Path = RL_V3) -> dict[str, Any]:
    """The search's rows on val-design (paired against each algorithm's first set) and the
    chosen set per algorithm, by the pre-registered rule.

    Raises:
        FileNotFoundError: a search run has not been evaluated yet.
    """
    jobs = search_jobs(out_dir)
    names, table = _episodes([(j.run, SEARCH_STEPS) for j in jobs])
    trials = [sc.trial for sc in SUITE.scenarios()]
    stats = analyse(table, names, trials, SUITE.max_retries)
    result: dict[str, Any] = {
        "suite": SUITE.name,
        "steps": SEARCH_STEPS,
        "tie": TIE,
        "candidates": {},
        "chosen": {},
    }
    for algo, configs in CONFIGS.items():
        rows = {}
        for job, name in zip(jobs, names, strict=True):
            if job.run.algo == algo:
                s = stats[name]
                state = json.loads((job.run.dir / "state.json").read_text())
                rows[job.run.config] = {
                    "policy": name,
                    "mean_return": s["mean_return"],
                    "return_ci": s["return_ci"],
                    "first_retry_success": s["first_retry_success"],
                    f"success_within_{SUITE.max_retries}": s[f"success_within_{SUITE.max_retries}"],
                    "mean_pours": s["mean_pours"],
                    "hyperparameters": CONFIGS[algo][job.run.config],
                    "training_wall_s": state["wall_s"],
                }
        result["candidates"][algo] = rows
        result["chosen"][algo] = choose_config({c: r["mean_return"] for c, r in rows.items()}, list(configs))
    return result


def seeds_report(chosen: dict[str, str], out_dir: Path = RL_V3) -> dict[str, Any]:
    """Each chosen set's seeds at their marks, and the better algorithm (the higher mean over
    seeds of the 10,000-step return)."""
    out: dict[str, Any] = {"chosen": chosen, "runs": {}, "mean_at_10000": {}}
    trials = [sc.trial for sc in SUITE.scenarios()]
    for job in seeds_jobs(chosen, out_dir):
        names, table = _episodes([(job.run, m) for m in SEEDS_MARKS])
        stats = analyse(table, names, trials, SUITE.max_retries)
        out["runs"][job.run.dir.name] = {
            str(m): {"policy": n, "mean_return": stats[n]["mean_return"], "return_ci": stats[n]["return_ci"]}
            for m, n in zip(SEEDS_MARKS, names, strict=True)
        }
    for algo, config in chosen.items():
        finals = [out["runs"][Run(algo, config, s).dir.name][str(SEEDS_STEPS)]["mean_return"] for s in SEEDS]
        out["mean_at_10000"][algo] = sum(finals) / len(finals)
    out["better"] = max(out["mean_at_10000"], key=lambda a: out["mean_at_10000"][a])
    return out


def evaluated_snapshots(out_dir: Path = RL_V3) -> tuple[dict[str, tuple[str, int]], list[AttemptRecord]]:
    """Every snapshot of the runs under ``out_dir`` whose val-design episodes are all recorded:
    policy name (``rl-sac-sb3-s0-2000p``) -> (run, retry steps), and their records (for
    ``episodes_from_records``; nothing is simulated)."""
    names: dict[str, tuple[str, int]] = {}
    records: list[AttemptRecord] = []
    scenarios = SUITE.scenarios()
    for path in sorted(out_dir.glob(f"*/{RECORDS}")):
        recs = list(read_attempts(RecordStore(path)))
        for name in dict.fromkeys(r.policy for r in recs):
            mine = [r for r in recs if r.policy == name]
            try:
                episodes_from_records(mine, scenarios, SUITE.max_retries, [name])
            except ValueError:
                continue  # its evaluation has not finished
            steps = int(name.rsplit("-", 1)[1].removesuffix("p"))
            names[name] = (path.parent.name, steps)
            records += mine
    return names, records


def adaptation_rl_rows(out_dir: Path = RL_V3) -> tuple[str, str]:
    """Issue 28's pre-registered RL rows (``benchmarks/PROTOCOL.md``, amendment of 2026-12-18):
    the frozen one, the best snapshot available by issue 27's rules (the seeds stage's better
    algorithm, seed 0 at 10,000 steps, once that stage has finished; else the search's best set,
    the higher mean return of the two chosen, at 2,000), and the online one, the same choice
    among SAC runs (online fine-tuning needs a replay buffer).

    Raises:
        FileNotFoundError: the search stage has not finished (``search.json``).
    """
    if not (out_dir / "search.json").exists():
        raise FileNotFoundError(
            "the RL rows wait for issue 27's search: python -m benchmarks.rl_search --stage search"
        )
    search = json.loads((out_dir / "search.json").read_text())
    chosen: dict[str, str] = search["chosen"]
    if (picked := seeds_pick(out_dir)) is not None:
        best, steps = picked, SEEDS_STEPS
    else:
        score = {a: search["candidates"][a][c]["mean_return"] for a, c in chosen.items()}
        best, steps = max(score, key=lambda a: score[a]), SEARCH_STEPS
    frozen = f"{policy_name(best, 0, chosen[best])}@{steps}"
    online = f"{policy_name('sac', 0, chosen['sac'])}-online@{steps}"
    return frozen, online


SEALED_SUITE: Final = "sealed-v2"


def sealed_names(out_dir: Path = RL_V3, long: bool = True) -> list[str]:
    """The pre-registered sealed rows: each algorithm's chosen set, seeds 0-2 at 10,000 retry
    steps, and the long run's last evaluated snapshot (``seeds.json``, ``long.json``).

    Args:
        long: Include the long run's row (False: the seeds' rows alone, which need no
            ``long.json``: they can run on the core the long run leaves idle, into the same
            records, so the later full stage pours only the long row).

    Raises:
        FileNotFoundError: a stage before this one has not finished.
    """
    for stage in ("search", "seeds", *(("long",) if long else ())):
        if not (out_dir / f"{stage}.json").exists():
            raise FileNotFoundError(
                f"run the stage {stage!r} first: python -m benchmarks.rl_search --stage {stage}"
            )
    chosen = json.loads((out_dir / "search.json").read_text())["chosen"]
    names = [f"{policy_name(a, s, c)}@{SEEDS_STEPS}" for a, c in chosen.items() for s in SEEDS]
    if not long:
        return names
    better = seeds_pick(out_dir)
    assert better is not None  # seeds.json exists: checked above
    last = json.loads((out_dir / "long.json").read_text())["marks"][-1]
    return [*names, f"{policy_name(better, 0, chosen[better])}@{last}"]


def sealed_rows(out_dir: Path, records: Path, workers: int = 2, long: bool = True) -> dict[str, Any]:
    """The sealed rows run (resumable, into the sealed records file) and read by the protocol's
    decision rule against ``causal-v2`` (pre-registered) and ``greedy-v2`` (post hoc), with the
    budget at which RL matches each (``budget_verdict``); ``long=False``: the seeds' rows alone
    (``sealed_names``; ``"complete": False`` in the result)."""
    return {**named_sealed_rows(sealed_names(out_dir, long), out_dir, records, workers), "complete": long}


def named_sealed_rows(names: Sequence[str], out_dir: Path, records: Path, workers: int = 2) -> dict[str, Any]:
    """RL snapshots ``names`` (of runs in ``out_dir``) on the sealed set, resumable into
    ``records``, each read by the protocol's decision rule against the published ``causal-v2``
    and ``greedy-v2`` rows (``budget_verdict``: the budget at which RL matches each)."""
    from pouring_env.analysis import verdict
    from pouring_env.evaluation import evaluate

    context = Context(rl_dir=out_dir)
    policies, steps = {}, {}
    for name in names:
        p = make_policy(name, context)
        policies[p.name] = p
        spec = parse_policy_name(name).rl
        assert spec is not None and spec.snapshot is not None  # sealed_names names RL snapshots
        steps[p.name] = spec.snapshot
    ev = evaluate(policies, SEALED_SUITE, records=records, workers=workers)
    rows: dict[str, Any] = {}
    for name in policies:
        row = {
            k: ev.stats[name][k] for k in ("mean_return", "return_ci", "first_retry_success", "mean_pours")
        }
        row["steps"] = steps[name]
        for agent in AGENTS:
            d = ev.versus_published[name][agent]  # the RL row minus the agent
            delta = {"mean": -d["mean"], "ci": [-d["ci"][1], -d["ci"][0]]}  # the agent minus it
            row[f"{agent}_minus_it"] = {**delta, "verdict": verdict(delta["ci"])}
        rows[name] = row
    bank = bank_pours(BANK)
    return {
        "suite": SEALED_SUITE,
        "rows": rows,
        "bank_pours": bank,
        "budget": {agent: budget_verdict(rows, agent, bank) for agent in AGENTS},
    }


AGENTS: Final = (PROTOCOL_AGENT, DEFAULT_AGENT)
"""The agents the sealed rows are read against: the protocol's (pre-registered) and the
package's default (post hoc, labelled so)."""


def budget_verdict(rows: dict[str, Any], agent: str, bank_pours: int) -> dict[str, Any]:
    """At which budget, if any, RL matches ``agent`` on the sealed set, by the protocol's
    definition: at B retry steps, some row's interval of Delta (``agent`` minus the row)
    includes 0 or lies below it; RL overtakes it where the interval lies below 0.

    Args:
        rows: ``sealed_rows``' rows (each with ``steps`` and ``<agent>_minus_it``).
        agent: ``causal-v2`` or ``greedy-v2``.
        bank_pours: The pours of the dataset the runs' resets draw from (their data beside the
            retry steps: the learning-curve figure's x axis).

    Returns:
        ``{"budgets": {B: {"rows", "matching", "overtaking"}}, "first_match", "first_overtake",
        "sentence"}``; the sentence answers the issue's question with numbers.
    """
    key = f"{agent}_minus_it"
    budgets: dict[int, dict[str, Any]] = {}
    for name, row in sorted(rows.items(), key=lambda kv: (kv[1]["steps"], kv[0])):
        b = budgets.setdefault(row["steps"], {"rows": [], "matching": [], "overtaking": []})
        b["rows"].append(name)
        if row[key]["ci"][0] <= 0:
            b["matching"].append(name)
        if row[key]["ci"][1] < 0:
            b["overtaking"].append(name)
    first_match = next((s for s, b in budgets.items() if b["matching"]), None)
    first_over = next((s for s, b in budgets.items() if b["overtaking"]), None)

    def at(name: str) -> str:
        s, d = rows[name]["steps"], rows[name][key]
        return (
            f"{name} at {s:,} retry steps ({s + bank_pours:,} pours of data), {agent} minus it "
            f"{estimate_text(d['mean'], d['ci'])}"
        )

    if first_over is not None:
        sentence = f"RL overtakes {agent}: " + "; ".join(at(n) for n in budgets[first_over]["overtaking"])
    elif first_match is not None:
        sentence = f"RL matches {agent} first at {first_match:,} retry steps: " + "; ".join(
            at(n) for n in budgets[first_match]["matching"]
        )
    elif rows:
        closest = min(rows, key=lambda n: rows[n][key]["mean"])
        top = max(budgets)
        sentence = (
            f"No RL row matches {agent} at any budget run (up to {top:,} retry steps, "
            f"{top + bank_pours:,} pours of data); the closest: {at(closest)}"
        )
    else:
        sentence = "no RL rows"
    return {
        "budgets": {str(s): b for s, b in budgets.items()},
        "first_match": first_match,
        "first_overtake": first_over,
        "sentence": sentence + ".",
    }


def sealed_markdown(result: dict[str, Any]) -> str:
    """The sealed rows as a table, and the budget verdict against each agent."""
    lines = [
        f"# RL on PouringSpill-v1, the pre-registered sealed rows ({result['suite']}; issue 27)",
        "",
        *(
            []
            if result.get("complete", True)
            else ["**Partial: the seeds' rows, without the long run's** (it had not finished).", ""]
        ),
        f"Command: `{result['command']}`",
        "",
        *[
            f"- **{agent}**{' (post hoc: the package default)' if agent != AGENTS[0] else ''}: "
            f"{result['budget'][agent]['sentence']}"
            for agent in AGENTS
        ],
        "",
        "| RL row | retry steps | mean return (95% CI) | first-retry success | pours per episode | "
        + " | ".join(f"{a} minus it (95% CI)" for a in AGENTS)
        + " |",
        "|---|---|---|---|---|" + "---|" * len(AGENTS),
    ]
    for name, r in result["rows"].items():
        deltas = " | ".join(
            f"{estimate_text(d['mean'], d['ci'])}, {d['verdict']}"
            for d in (r[f"{a}_minus_it"] for a in AGENTS)
        )
        lines.append(
            f"| {name} | {r['steps']:,} | {estimate_text(r['mean_return'], r['return_ci'])} | "
            f"{r['first_retry_success']['rate']:.2f} | {r['mean_pours']:.2f} | {deltas} |"
        )
    return "\n".join(lines) + "\n"


def search_markdown(result: dict[str, Any]) -> str:
    """``search_report`` (with the stage's command and machine) as the published table."""
    lines = [
        "# RL search on PouringSpill-v1 (issue 27, pre-registered in benchmarks/PROTOCOL.md)",
        "",
        f"Seed 0 of every set, {result['steps']:,} retry steps, deterministic actions on {result['suite']}"
        f" (200 spills, up to 5 retries). Rule: the highest mean return; a later-listed set must beat the"
        f" best earlier one by more than {result['tie']}.",
        "",
        f"Command: `{result['command']}` ({result['machine']['cores']} cores, "
        f"MuJoCo {result['machine']['mujoco']})",
        "",
        "| algorithm | set | mean return (95% CI) | first-retry success | success within 5 "
        "| pours per episode | training wall (min) | chosen |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for algo, rows in result["candidates"].items():
        for config, r in rows.items():
            lines.append(
                f"| {algo} | {config} | {estimate_text(r['mean_return'], r['return_ci'])} | "
                f"{r['first_retry_success']['rate']:.2f} | {r['success_within_5']['rate']:.2f} | "
                f"{r['mean_pours']:.2f} | {r['training_wall_s'] / 60:.0f} | "
                f"{'yes' if result['chosen'][algo] == config else ''} |"
            )
    return "\n".join(lines) + "\n"


def progress_table(out_dir: Path = RL_V3) -> str:
    """Every run under ``out_dir``: retry steps, pours, wall and CPU time of its training, and the
    val-design returns of its evaluated snapshots (what has finished, at any moment). Wall time
    counts any time the machine paused or shared the run; CPU time (runs started since it was
    recorded, "-" before) does not. Pours simulated again to rebuild a run that had no records
    (``rl_training.rebuild``) are counted apart: they are not training data."""
    names, records = evaluated_snapshots(out_dir)
    returns: dict[str, list[str]] = {}
    if names:
        scenarios = SUITE.scenarios()
        episodes = episodes_from_records(records, scenarios, SUITE.max_retries, list(names))
        by_name: dict[str, list[float]] = {}
        for ep in episodes:
            by_name.setdefault(ep.policy, []).append(ep.episode_return)
        for name, (run, steps) in sorted(names.items(), key=lambda kv: kv[1][1]):  # by steps
            returns.setdefault(run, []).append(f"{steps}: {sum(by_name[name]) / len(by_name[name]):+.3f}")
    lines = [
        "| run | retry steps | pours | poured again to rebuild | training wall (h) | training CPU (h) "
        "| val-design return at |",
        "|---|---|---|---|---|---|---|",
    ]
    for state_path in sorted(out_dir.glob("*/state.json")):
        s = json.loads(state_path.read_text())
        run = state_path.parent.name
        evaluated = ", ".join(returns.get(run, [])) or "-"
        cpu = f"{s['cpu_s'] / 3600:.2f}" if "cpu_s" in s else "-"
        lines.append(
            f"| {run} | {s['steps']} | {s['pours']} | {s.get('repoured', 0)} "
            f"| {s['wall_s'] / 3600:.2f} | {cpu} | {evaluated} |"
        )
    drifted = [
        f"{p.parent.name} (rebuilt at chunk {r['chunks']}: {r['drifted_steps']} replayed steps parted from "
        f"the recorded actions, at most {r['max_drift']:.3f})"
        for p in sorted(out_dir.glob("*/state.json"))
        for r in json.loads(p.read_text()).get("rebuilds", [])
        if r.get("drifted_steps", 0) > 0
    ]
    if drifted:
        lines += [
            "",
            "Not bit for bit: a run rebuilt from its records on a CPU that rounds otherwise goes on from "
            "weights that differ by rounding, so its later snapshots do not re-simulate bit for bit "
            "(the committed snapshots load bit for bit): " + "; ".join(drifted) + ".",
        ]
    return "\n".join(lines) + "\n"
