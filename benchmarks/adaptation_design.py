"""Issue 28's design diagnostics, no pour simulated (``causal_agent.adaptation_design``): the
Brier of corrections fitted on the design sequences' retries, and the planner on them scored by
the world's fitted ensemble. Design data only.

Run: ``python -m benchmarks.adaptation_design`` (about 10 min on one core); writes
``benchmarks/results/adaptation/design-diagnostics.json`` / ``.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import tyro

from causal_agent.adaptation_design import (
    brier_after_correction,
    corrected,
    planning_surrogate,
    sequence_retries,
)
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.expected_return import load_shipped_ensemble
from pouring_env.provenance import command_line, machine, write_json

CORRECTIONS = {
    "offset l2=1": {"correction": "offset", "l2": 1.0},
    "offset l2=0.1": {"correction": "offset", "l2": 0.1},
    "offset l2=0.01": {"correction": "offset", "l2": 0.01},
    "finetune l2sp=3": {"correction": "finetune", "l2sp": 3.0},
    "finetune l2sp=10": {"correction": "finetune", "l2sp": 10.0},
}


@dataclass
class Args:
    worlds: tuple[str, ...] = ("lip-back", "sticky")
    moved: tuple[str, ...] = ("S", "RV+S")
    """the nodes corrected per world (the reference's verdict: benchmarks/results/worlds/shift.json)"""
    design: Path = Path("benchmarks/results/adaptation/design")
    policy: str = "adaptive-v2-d0"
    """whose retries (the pre-registered agent's, run before any design change)"""
    sequences: int = 5
    counts: tuple[int, ...] = (12, 27, 1000)
    root: Path = Path("data/worlds")
    out: Path = Path("benchmarks/results/adaptation/design-diagnostics")


def markdown(result: dict[str, Any]) -> str:
    lines = [
        "# Adaptation design diagnostics (issue 28, design data only, no pour simulated)",
        "",
        f"Command: `{result['command']}`. Corrections fitted on the first n retries of "
        f"{result['policy']}'s design sequences; Brier of P(S | do) on the world's 1,000 val-like pours.",
        "",
    ]
    names = list(CORRECTIONS)
    for world, w in result["worlds"].items():
        b = w["brier"]
        lines += [
            f"## {world} (corrected: {w['nodes']}; uncorrected Brier {b['uncorrected']:.3f})",
            "",
            "| sequence | retries | " + " | ".join(names) + " |",
            "|---|---|" + "---|" * len(names),
        ]
        for seq, per in b["sequences"].items():
            for n, row in per.items():
                lines.append(f"| {seq} | {n} | " + " | ".join(f"{row[c]:.3f}" for c in names) + " |")
        lines += [
            "",
            "The planner's first retry on the world's first 100 val-like spills, scored by the world's "
            f"fitted "
            f"ensemble (corrections fitted on all retries of {w['surrogate_sequence']}):",
            "",
            "| model | P(S) of the first retry | expected reward of the first retry |",
            "|---|---|---|",
        ]
        for name, row in w["surrogate"].items():
            lines.append(f"| {name} | {row['p_spill']:.3f} | {row['expected_reward']:+.3f} |")
        lines.append("")
    return "\n".join(lines)


def main(args: Args) -> dict[str, Any]:
    torch.set_num_threads(1)
    ship = load_shipped_ensemble()
    result: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "policy": args.policy,
        "worlds": {},
    }
    for world, moved in zip(args.worlds, args.moved, strict=True):
        nodes = moved.split("+")
        wdir = args.root / world
        paths = sorted((args.design / world / args.policy).glob("sequence-*.json"))[: args.sequences]
        brier = brier_after_correction(ship, wdir, nodes, paths, args.counts, CORRECTIONS)
        upper = ModelEnsemble.load(wdir / "models" / "pouring_ensemble_2000rows.pt")
        rows = sequence_retries(paths[0])
        candidates = {
            "shipped": ship,
            **{name: corrected(ship, nodes, rows, c) for name, c in CORRECTIONS.items()},
            "fitted on 2,000 world pours (upper bound)": upper,
        }
        result["worlds"][world] = {
            "nodes": moved,
            "brier": brier,
            "surrogate_sequence": paths[0].name,
            "surrogate": planning_surrogate(candidates, wdir, upper),
        }
        write_json(args.out.with_suffix(".json"), result)
        args.out.with_suffix(".md").write_text(markdown(result))
    print(args.out.with_suffix(".md").read_text())
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
