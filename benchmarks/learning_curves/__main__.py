"""Return against training pours for every policy that learns, on the design split of data/val
(``benchmarks.learning_curves``: the model-based agents at each training budget, RL on v0 and on
v1 at each snapshot, RL's x counting the pours of the data/train bank its episodes start from).

Episodes go to the design split's records (``benchmarks/results/agent_v2/design/records.jsonl``,
shared with ``benchmarks.agent_v2``: the same scenarios and marble arrangements, nothing run
twice); v1's snapshots are read from their stages' records. Writes
``benchmarks/results/learning_curves/results.json`` and ``learning_curves.png``.

Run: ``python -m benchmarks.learning_curves`` (``--quick``: 2 trials, the shipped models only;
``--plot-only``: redraw the figure from ``results.json``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from benchmarks.learning_curves import BUDGETS, MODELS_DIR, learning_curves, plot_learning_curves
from causal_agent.policies import Context
from pouring_env.dataset import load_dataset
from pouring_env.provenance import command_line, machine, write_json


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
    plot_only: bool = False
    """redraw the figure from the committed results.json (simulates and evaluates nothing)"""


def main(args: Args) -> dict[str, Any]:
    if args.plot_only:
        result = json.loads((args.out_dir / "results.json").read_text())
        plot_learning_curves(result, args.out_dir / "learning_curves.png", len(load_dataset("data/train")))
        return result
    if args.quick:
        args = dataclasses.replace(args, budgets=(6000,), n_trials=2, out_dir=args.out_dir / "quick")
        args = dataclasses.replace(args, records=args.out_dir / "records.jsonl")
    context = Context(rl_dir=args.rl_dir, models_dir=MODELS_DIR, train_data="data/train")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    curves = learning_curves(
        context,
        args.budgets,
        args.records,
        n_trials=args.n_trials,
        workers=args.workers,
        rl_dir=args.rl_dir,
        rl_v1_dir=None if args.quick else args.rl_v1_dir,
    )
    result = {"command": command_line(), "machine": machine(), **curves}
    write_json(args.out_dir / "results.json", result)
    plot_learning_curves(result, args.out_dir / "learning_curves.png", len(load_dataset("data/train")))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
