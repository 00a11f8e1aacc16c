"""Choose each RL algorithm's hyperparameter set on data/val, by the rule of benchmarks/PROTOCOL.md.

Seed 0 of every candidate in ``benchmarks.rl_train.HYPERPARAMETERS`` is trained to at least
``--pours`` (3,000); its snapshot kept at that many pours is run with deterministic actions on
the design split of ``data/val`` (spills 1-200, the marble arrangement of seed 0, up to 5
retries). Per algorithm the candidate with the higher mean return is chosen; a candidate beats
``default`` only by more than ``--tie`` (0.01). The choice goes to
``<rl-dir>/selection.md`` and ``selection.json``, before any sealed run.

Episodes go to the design split's records (``benchmarks/results/agent_v2/design/records.jsonl``),
shared with ``benchmarks.learning_curves``, which plots the same snapshots: nothing runs twice.

Run: ``python -m benchmarks.rl_select`` (``RLSelection``'s fields as flags; after the candidates'
training commands, which it prints when a snapshot is missing).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks import v0_train_command
from causal_agent.policies import Context, make_policy
from causal_agent.rl import HYPERPARAMETERS, policy_name, run_dir, snapshot_path
from pouring_env.analysis import estimate_text
from pouring_env.evaluation import evaluate
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.suites import SUITES

SUITE = SUITES["val-design"]


@dataclass
class RLSelection:
    """The selection's settings (the script's flags)."""

    rl_dir: Path = Path("benchmarks/results/rl-v2")
    pours: int = 3000
    """the snapshot compared: the one kept at this many training pours"""
    tie: float = 0.01
    """a candidate replaces ``default`` only if its mean return is higher by more than this"""
    n_trials: int = 200
    """the first n scenarios of the suite val-design (all 200)"""
    workers: int = 2
    records: Path = Path("benchmarks/results/agent_v2/design/records.jsonl")


def choose(returns: dict[str, float], tie: float) -> str:
    """The protocol's rule for one algorithm: the highest mean return, ``default`` unless beaten
    by more than ``tie``."""
    if "default" not in returns:
        raise ValueError(f"the default candidate must be among {sorted(returns)}")
    best = max(returns, key=lambda c: returns[c])
    return best if returns[best] > returns["default"] + tie else "default"


def run_rl_selection(args: RLSelection) -> dict[str, Any]:
    """Run every candidate's snapshot on val-design and choose per algorithm (``choose``).

    Raises:
        FileNotFoundError: a candidate's snapshot is missing (its training command named).
    """
    candidates = [(algo, config) for algo, configs in HYPERPARAMETERS.items() for config in configs]
    missing = [
        v0_train_command(algo, 0, config, args.pours, args.rl_dir)
        for algo, config in candidates
        if not snapshot_path(run_dir(args.rl_dir, algo, 0, config), args.pours).exists()
    ]
    if missing:
        raise FileNotFoundError("missing snapshots; train them first:\n  " + "\n  ".join(missing))
    context = Context(rl_dir=args.rl_dir)
    loaded = {
        key: make_policy(f"{policy_name(key[0], 0, key[1])}@{args.pours}", context) for key in candidates
    }
    # keyed by the policy's own name (run, seed and training pours, e.g. rl-ppo-s0-3102p), as
    # benchmarks.learning_curves does, so the shared records are found and nothing runs twice
    policies = {p.name: p for p in loaded.values()}
    # deterministic actions: one episode per scenario; 2,000 resamples, as when the choice was published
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
    result: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "rule": f"per algorithm the higher mean return; ties within {args.tie}: default",
        "spill_trials": {"dataset": "data/val", "suite": SUITE.name, "n": len(evaluation.trials), "seeds": 1},
        "rl_dir": str(args.rl_dir),
        "candidates": {},
        "chosen": {},
    }
    for algo, configs in HYPERPARAMETERS.items():
        default = loaded[(algo, "default")].name
        result["candidates"][algo] = {}
        for c in configs:
            name = loaded[(algo, c)].name
            s = stats[name]
            result["candidates"][algo][c] = {
                "policy": name,
                "mean_return": s["mean_return"],
                "ci": s["return_ci"],
                "hyperparameters": HYPERPARAMETERS[algo][c],
                "first_retry_success": s["first_retry_success"],
                "paired_vs_default": s["paired"].get(default),
            }
        returns = {c: v["mean_return"] for c, v in result["candidates"][algo].items()}
        result["chosen"][algo] = choose(returns, args.tie)
    write_json(args.rl_dir / "selection.json", result)
    text = render(result)
    (args.rl_dir / "selection.md").write_text(text)
    print(text)
    return result


def render(result: dict[str, Any]) -> str:
    n = result["spill_trials"]["n"]
    lines = [
        "# RL hyperparameters, chosen on data/val before the sealed run",
        "",
        f"Rule (benchmarks/PROTOCOL.md): {result['rule']}. Snapshots of seed 0 at the same training",
        f"pours, deterministic actions, the first {n} spill trials of data/val, up to 5 retries.",
        "",
        f"Command: `{result['command']}` ({result['machine']['cores']} cores, "
        f"MuJoCo {result['machine']['mujoco']}, torch {result['machine']['torch']})",
        "",
        "| algorithm | candidate | policy | mean return (95% CI) | paired vs default (95% CI) | chosen |",
        "|---|---|---|---|---|---|",
    ]
    for algo, cands in result["candidates"].items():
        for c, v in cands.items():
            mark = "yes" if result["chosen"][algo] == c else ""
            d = v["paired_vs_default"]
            paired = estimate_text(d["mean"], d["ci"]) if d else "0"
            lines.append(
                f"| {algo} | {c} | {v['policy']} | {estimate_text(v['mean_return'], v['ci'])} "
                f"| {paired} | {mark} |"
            )
    lines += ["", "The chosen sets are trained with seeds 0, 1, 2 to 10,000 pours each:", ""]
    for algo, c in result["chosen"].items():
        for seed in (0, 1, 2):
            lines.append(
                "    " + v0_train_command(algo, seed, c, 10_000, Path(result["rl_dir"]), checkout=False)
            )
    return "\n".join(lines) + "\n"
