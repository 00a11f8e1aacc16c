"""RL given the causal agent's information (``benchmarks/PROTOCOL.md``, amendment of 2026-12-22,
"RL with the agent's information"): the 6,000 training pours relabelled into an off-policy
learner's replay buffer (``causal_agent.rl.relabel``), offline training on them, then online
fine-tuning on ``PouringSpill-v1``.

Stages (each resumable; a run's val-design episodes go to ``<run>/val-design.jsonl``):

* ``offline``: the six relabelled sets (SAC, TD3, TQC; last-pour or history observation), seed
  0, offline only (0 pours); their snapshots at 0 on val-design; ``choose_config`` in
  ``OFFLINE_ORDER`` picks one (``offline.json``).
* ``utd``: the chosen algorithm and observation at 1, 5 and 20 updates per pour, seed 0, to
  ``UTD_STEPS`` online steps; ``choose_config`` in that order (``utd.json``).
* ``seeds``: the chosen set, seeds 0, 1, 2, to ``SEEDS_STEPS`` online steps; snapshots at
  ``MARKS`` on val-design (``seeds.json``).
* ``sealed``: the chosen set's seeds at 0 and ``SEEDS_STEPS`` on sealed-v2, read against the
  published causal-v2 and greedy-v2 rows (``sealed.json``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

from benchmarks import RL_V4, write_stage
from benchmarks.rl_search import Job, choose_config, cost, evaluate_snapshot, named_sealed_rows, run_jobs
from causal_agent.rl import UTDS, policy_name
from causal_agent.rl.training import Run, restore_snapshot
from pouring_env.analysis import estimate_text

Stage = Literal["offline", "utd", "seeds", "sealed"]
OFFLINE_ORDER: Final = (
    ("sac", "relabel"),
    ("sac", "relabel-history"),
    ("td3", "relabel"),
    ("td3", "relabel-history"),
    ("tqc", "relabel"),
    ("tqc", "relabel-history"),
)
"""The offline stage's candidates, in the order the choice rule reads them (a later one must
beat the best earlier one by more than ``rl_search.TIE``, 0.01)."""
UTD_STEPS: Final = 1000
SEEDS: Final = (0, 1, 2)
SEEDS_STEPS: Final = 10_000
MARKS: Final = (0, 1000, 3000, 10_000)
SEALED_MARKS: Final = (0, SEEDS_STEPS)


def key(algo: str, config: str) -> str:
    return f"{algo}:{config}"


def utd_config(config: str, utd: int) -> str:
    """The set of ``config``'s observation at ``utd`` updates per pour (``causal_agent.rl``)."""
    return config if utd == 1 else f"{config}-utd{utd}"


@dataclass
class RelabelStudy:
    """The study's settings (its command line's flags)."""

    stage: Stage = "offline"
    out: Path = RL_V4
    parallel: int = 1
    """jobs side by side, one core each"""
    workers: int = 1
    """processes of the sealed stage's episodes"""


def _read(out: Path, stage: str) -> dict[str, Any]:
    path = out / f"{stage}.json"
    if not path.exists():
        raise FileNotFoundError(
            f"run the stage {stage!r} first: python -m benchmarks.rl_relabel --stage {stage}"
        )
    return dict(json.loads(path.read_text()))


def _jobs_returns(jobs: list[Job], args: RelabelStudy) -> dict[str, list[float]]:
    results = run_jobs(jobs, args.parallel)
    return {r["run"]: r["returns"] for r in results}


def offline_stage(args: RelabelStudy) -> dict[str, Any]:
    runs = {key(a, c): Run(a, c, 0, 0, out_dir=args.out) for a, c in OFFLINE_ORDER}
    _jobs_returns([Job(r, (0,)) for r in runs.values()], args)
    returns = {k: evaluate_snapshot(r, 0) for k, r in runs.items()}  # recorded: no pour twice
    chosen = choose_config(returns, list(runs))
    return {
        "stage": "offline",
        "rule": "the highest val-design mean return at 0 online pours; a candidate later in the order "
        "must beat the best earlier one by more than 0.01",
        "order": list(runs),
        "returns": returns,
        "costs": {k: cost(r, 0) for k, r in runs.items()},
        "chosen": chosen,
    }


def _chosen(out: Path) -> tuple[str, str]:
    algo, config = _read(out, "offline")["chosen"].split(":")
    return algo, config


def utd_stage(args: RelabelStudy) -> dict[str, Any]:
    algo, config = _chosen(args.out)
    runs = {
        utd_config(config, u): Run(algo, utd_config(config, u), 0, UTD_STEPS, out_dir=args.out) for u in UTDS
    }
    _jobs_returns([Job(r, (0, UTD_STEPS)) for r in runs.values()], args)
    returns = {c: evaluate_snapshot(r, UTD_STEPS) for c, r in runs.items()}
    return {
        "stage": "utd",
        "algo": algo,
        "rule": f"the highest val-design mean return at {UTD_STEPS:,} online pours; a higher update-to-data "
        "ratio must beat the best lower one by more than 0.01",
        "order": list(runs),
        "returns": returns,
        "costs": {c: cost(r, UTD_STEPS) for c, r in runs.items()},
        "chosen": choose_config(returns, list(runs)),
    }


def chosen_set(out: Path) -> tuple[str, str]:
    """The algorithm and set the ``utd`` stage chose."""
    utd = _read(out, "utd")
    return str(utd["algo"]), str(utd["chosen"])


def seeds_stage(args: RelabelStudy) -> dict[str, Any]:
    algo, config = chosen_set(args.out)
    runs = {s: Run(algo, config, s, SEEDS_STEPS, out_dir=args.out) for s in SEEDS}
    returns = _jobs_returns([Job(r, MARKS) for r in runs.values()], args)
    return {
        "stage": "seeds",
        "algo": algo,
        "config": config,
        "marks": list(MARKS),
        "returns": {str(s): returns[r.dir.name] for s, r in runs.items()},
        "costs": {str(s): cost(r, SEEDS_STEPS) for s, r in runs.items()},
    }


def sealed_stage(args: RelabelStudy) -> dict[str, Any]:
    algo, config = chosen_set(args.out)
    _read(args.out, "seeds")  # the runs must have reached their last mark
    for m in SEALED_MARKS:  # snapshots this machine lacks, rebuilt from the records
        for s in SEEDS:
            restore_snapshot(Run(algo, config, s, SEEDS_STEPS, out_dir=args.out), m)
    names = [f"{policy_name(algo, s, config)}@{m}" for m in SEALED_MARKS for s in SEEDS]
    result = named_sealed_rows(names, args.out, args.out / "sealed-records.jsonl", args.workers)
    return {"stage": "sealed", "algo": algo, "config": config, **result}


STAGES: Final = {"offline": offline_stage, "utd": utd_stage, "seeds": seeds_stage, "sealed": sealed_stage}


def markdown(result: dict[str, Any]) -> str:
    """A stage's table."""
    if result["stage"] in ("offline", "utd"):
        lines = [f"Rule: {result['rule']}; chosen: **{result['chosen']}**.", "",
                 "| set | val-design mean return | online pours | wall (min) | CPU ms per offline update |",
                 "|---|---|---|---|---|"]  # fmt: skip
        for k, r in result["returns"].items():
            c = result["costs"][k]
            ms = c["offline_cpu_ms_per_update"]
            lines.append(f"| {k} | {r:+.3f} | {c['online_pours']:,} | {c['wall_s'] / 60:.1f} | "
                         f"{'-' if ms is None else f'{ms:.1f}'} |")  # fmt: skip
        return "\n".join(lines) + "\n"
    if result["stage"] == "seeds":
        marks = result["marks"]
        lines = [f"{result['algo']} {result['config']}, val-design mean return by online pours:", "",
                 "| seed | " + " | ".join(f"{m:,}" for m in marks) + " | wall (h) |",
                 "|---|" + "---|" * (len(marks) + 1)]  # fmt: skip
        for s, rs in result["returns"].items():
            cells = [f"{r:+.3f}" for r in rs] + ["-"] * (len(marks) - len(rs))
            lines.append(f"| {s} | " + " | ".join(cells) + f" | {result['costs'][s]['wall_s'] / 3600:.2f} |")
        return "\n".join(lines) + "\n"
    lines = ["| row | online pours | mean return (95% CI) | causal-v2 minus it | greedy-v2 minus it |",
             "|---|---|---|---|---|"]  # fmt: skip
    for name, row in result["rows"].items():
        d1, d2 = row["causal-v2_minus_it"], row["greedy-v2_minus_it"]
        diffs = " | ".join(f"{estimate_text(d['mean'], d['ci'])} ({d['verdict']})" for d in (d1, d2))
        lines.append(
            f"| {name} | {row['steps']:,} | {estimate_text(row['mean_return'], row['return_ci'])} | {diffs} |"
        )
    return "\n".join(lines) + "\n"


def run_stage(args: RelabelStudy) -> dict[str, Any]:
    """Run one stage, write ``<out>/<stage>.json`` and ``.md``."""
    return write_stage(args.out, args.stage, STAGES[args.stage](args), markdown)
