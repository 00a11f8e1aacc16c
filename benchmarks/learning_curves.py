"""Return against training pours for every policy that learns, on the design split of data/val:
the data-efficiency picture an RL researcher looks for first (issue 13's first figure).

- RL on ``PouringSpill-v0`` (the sealed v2's runs, ``--rl-dir``): every snapshot kept, deterministic
  actions, at the pours its training had spent (resets included).
- RL on ``PouringSpill-v1`` (issue 27's runs, ``--rl-v1-dir``): every snapshot whose val-design
  episodes its stage has recorded (``causal_agent.rl_search``; read from those records, nothing
  run here).

The x axis is the simulator pours of data each used: for the agents, their training pours; for
RL, its training pours plus the 6,000 pours of ``data/train`` its episodes start from (the
scenarios are that dataset's spills).
- Model-based: the agent v2 with and without the actual-causation restriction and BFS, each with
  its model fitted on the first n training pours (``~n``; all 6,000 is the shipped model).

Episodes go to the design split's records (``benchmarks/results/agent_v2/design/records.jsonl``,
shared with ``benchmarks.agent_v2``: the same scenarios and marble arrangements, nothing run
twice). Writes ``benchmarks/results/learning_curves/results.json`` and ``learning_curves.png``.

Run: ``python -m benchmarks.learning_curves`` (``--quick``: 2 trials, the shipped models only).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import tyro

from benchmarks.common import BUDGETS, MODELS_DIR, command_line, machine, write_json
from causal_agent.policies import Context, make_policy
from causal_agent.rl import snapshot_pours
from causal_agent.rl_search import evaluated_snapshots
from pouring_env.analysis import analyse
from pouring_env.dataset import load_dataset
from pouring_env.evaluation import episodes_from_records, evaluate, outcomes
from pouring_env.suites import SUITES
from pouring_env.task import RetryPolicy, policy_info

SUITE = SUITES["val-design"]

MODEL_BASED = ("causal-v2", "greedy-v2", "bfs-rc+fu+rd")


@dataclass
class Args:
    rl_dir: Path = Path("benchmarks/results/rl-v2")
    rl_v1_dir: Path = Path("benchmarks/results/rl-v3")
    budgets: tuple[int, ...] = BUDGETS
    n_trials: int = 200
    """the first n scenarios of the suite val-design (all 200)"""
    workers: int = 2
    records: Path = Path("benchmarks/results/agent_v2/design/records.jsonl")
    out_dir: Path = Path("benchmarks/results/learning_curves")
    quick: bool = False


def rl_snapshots(rl_dir: Path) -> dict[str, tuple[str, int]]:
    """Policy name (``rl-ppo-s0@3000``) -> (run, snapshot pours) for every kept snapshot."""
    out = {}
    for snap in sorted(rl_dir.glob("*/model-*p.zip")):
        pours = snapshot_pours(snap)
        if pours is not None:
            out[f"rl-{snap.parent.name}@{pours}"] = (snap.parent.name, pours)
    return out


def run(args: Args) -> dict[str, Any]:
    if args.quick:
        args = dataclasses.replace(args, budgets=(6000,), n_trials=2, out_dir=args.out_dir / "quick")
        args = dataclasses.replace(args, records=args.out_dir / "records.jsonl")
    all_rows = len(load_dataset("data/train"))
    context = Context(rl_dir=args.rl_dir, models_dir=MODELS_DIR, train_data="data/train")
    curves: dict[str, list[tuple[int, str]]] = {}
    policies: dict[str, RetryPolicy] = {}
    for kind in MODEL_BASED:
        for b in args.budgets:
            name = kind if b == all_rows else f"{kind}~{b}"
            policies[name] = make_policy(name, context)
            curves.setdefault(kind, []).append((b, name))
    for name, (run_name, _) in rl_snapshots(args.rl_dir).items():
        policy = make_policy(name, context)
        policies[policy.name] = policy
        curves.setdefault(f"rl-{run_name}", []).append((policy_info(policy).training_pours or 0, policy.name))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    # every policy here is deterministic (one episode per scenario); 2,000 resamples, as when
    # these curves were published
    evaluation = evaluate(
        policies,
        SUITE,
        n_trials=args.n_trials,
        records=args.records,
        workers=args.workers,
        compare=False,
        resamples=2000,
    )
    stats = dict(evaluation.stats)
    bank = len(load_dataset("data/train"))
    for label, points in curves.items():  # RL's x: its training pours plus the bank's
        if label.startswith("rl-"):
            curves[label] = [(pours + bank, name) for pours, name in points]
    v1_names, v1_records = evaluated_snapshots(args.rl_v1_dir) if not args.quick else ({}, [])
    if v1_names:
        scenarios = SUITE.scenarios(args.n_trials)
        episodes = episodes_from_records(v1_records, scenarios, SUITE.max_retries, list(v1_names))
        trials = [sc.trial for sc in scenarios]
        stats.update(analyse(outcomes(episodes), list(v1_names), trials, SUITE.max_retries, resamples=2000))
        for name, (run_name, steps) in v1_names.items():
            curves.setdefault(f"rl-v1-{run_name}", []).append((steps + bank, name))
    result = {
        "command": command_line(),
        "machine": machine(),
        "spill_trials": {"dataset": "data/val", "suite": SUITE.name, "n": len(evaluation.trials)},
        "curves": {
            label: [
                {
                    "pours_of_data": pours,
                    "policy": name,
                    "mean_return": stats[name]["mean_return"],
                    "ci": stats[name]["return_ci"],
                }
                for pours, name in sorted(points)
            ]
            for label, points in curves.items()
        },
    }
    write_json(args.out_dir / "results.json", result)
    plot(result, args.out_dir / "learning_curves.png")
    return result


FAMILY_COLOURS = {
    "causal-v2": "tab:blue",
    "greedy-v2": "tab:cyan",
    "bfs-rc+fu+rd": "tab:green",
    "rl-ppo": "tab:brown",  # PouringSpill-v0 runs
    "rl-sac": "tab:gray",
    "rl-v1-ppo": "tab:orange",  # PouringSpill-v1 runs
    "rl-v1-sac": "tab:red",
}
"""One colour per family (an algorithm's runs share it, told apart by their markers)."""


def family(label: str) -> str:
    for key in sorted(FAMILY_COLOURS, key=len, reverse=True):
        if label.startswith(key):
            return key
    return label


def plot(result: dict[str, Any], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 5.2))
    labels = {
        "causal-v2": "agent v2",
        "greedy-v2": "agent v2 without actual causation",
        "bfs-rc+fu+rd": "BFS (same model)",
    }
    markers: dict[str, int] = {}
    for label, points in result["curves"].items():
        fam = family(label)
        k = markers[fam] = markers.get(fam, -1) + 1
        x = np.array([p["pours_of_data"] for p in points], dtype=float)
        m = np.array([p["mean_return"] for p in points])
        lo, hi = np.array([p["ci"][0] for p in points]), np.array([p["ci"][1] for p in points])
        ax.errorbar(
            x,
            m,
            yerr=[m - lo, hi - m],
            marker="osD^vPX*"[k % 8],
            ls="--" if label.startswith("rl-") else "-",
            color=FAMILY_COLOURS.get(fam),
            capsize=3,
            label=labels.get(label, label),
        )
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("simulator pours of data used (RL: its training pours + the 6,000 of data/train)")
    ax.set_ylabel(f"mean episode return on {result['spill_trials']['n']} val spills (95% CI)")
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    run(tyro.cli(Args))
