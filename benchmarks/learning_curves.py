"""Return against training pours for every policy that learns, on the design split of data/val:
the data-efficiency picture an RL researcher looks for first (issue 13's first figure).

- RL: every snapshot an ``benchmarks.rl_train`` run kept (``model-{n}p.zip`` under ``--rl-dir``),
  deterministic actions, at the pours its training had spent.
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
from pouring_env.dataset import load_dataset
from pouring_env.evaluation import evaluate
from pouring_env.suites import SUITES
from pouring_env.task import RetryPolicy, policy_info

SUITE = SUITES["val-design"]

MODEL_BASED = ("causal-v2", "greedy-v2", "bfs-rc+fu+rd")


@dataclass
class Args:
    rl_dir: Path = Path("benchmarks/results/rl-v2")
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
    stats = evaluation.stats
    result = {
        "command": command_line(),
        "machine": machine(),
        "spill_trials": {"dataset": "data/val", "suite": SUITE.name, "n": len(evaluation.trials)},
        "curves": {
            label: [
                {
                    "training_pours": pours,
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


def plot(result: dict[str, Any], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.8))
    labels = {
        "causal-v2": "agent v2",
        "greedy-v2": "agent v2 without actual causation",
        "bfs-rc+fu+rd": "BFS (same model)",
    }
    for i, (label, points) in enumerate(result["curves"].items()):
        x = np.array([p["training_pours"] for p in points], dtype=float)
        m = np.array([p["mean_return"] for p in points])
        lo, hi = np.array([p["ci"][0] for p in points]), np.array([p["ci"][1] for p in points])
        style = "--" if label.startswith("rl-") else "-"
        ax.errorbar(
            x,
            m,
            yerr=[m - lo, hi - m],
            marker="osD^v"[i % 5],
            ls=style,
            capsize=3,
            label=labels.get(label, label),
        )
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("training pours (simulator calls)")
    ax.set_ylabel(f"mean episode return on {result['spill_trials']['n']} val spills (95% CI)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    run(tyro.cli(Args))
