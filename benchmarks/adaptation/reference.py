"""Which mechanism moved in each world of the final, read post hoc on its final pool: the
held-out worlds have no pre-registered reference (the world-shift study measured the design
worlds only, on their val pools), so the final's moved-table says "not measured" for them.

Each world's 1,000 final-pool pours share their trials (parameters and marble seeds: seed 4)
with the shipped world's final pool, so the world-shift study's two-sample test
(``benchmarks.world_shift.mechanism_reference``) applies unchanged. Beside it, the share of
sequences in which each adaptive policy found a mechanism moved (the stage's last test of each
sequence) and, for the design worlds, the pre-registered reference on their val pools. A reading
of pools already simulated; no pour, no design choice:

    python -m benchmarks.adaptation.reference
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd
import tyro

from benchmarks import RESULTS, write_stage
from pouring_env.dataset import is_dataset, load_dataset
from pouring_env.params import PARAM_NAMES
from pouring_env.paths import shipped_dir
from pouring_env.worlds import HELD_OUT, SHIPPED, world_dataset

POOL: Final = "final"
"""The pool the reference is read on: the final's own, shared by every world's trials."""


@dataclass
class Reference:
    """The settings (the command line's flags)."""

    stage: Path = RESULTS / "adaptation" / "final-v2.json"
    """the final's summaries: which mechanisms its adaptive policies found moved"""
    shift: Path = RESULTS / "worlds" / "shift.json"
    """the pre-registered reference of the design worlds (``benchmarks.world_shift``)"""
    out: Path = RESULTS / "adaptation"
    name: str = "final-v2-reference"


def paired_pools(world: pd.DataFrame, shipped: pd.DataFrame) -> None:
    """Check that two pools hold the same trials with the same parameters, as the two-sample
    test's pairing assumes.

    Raises:
        ValueError: the trials or their parameters differ (pools of other seeds or sizes).
    """
    a, b = world.sort_values("trial"), shipped.sort_values("trial")
    if a["trial"].tolist() != b["trial"].tolist():
        raise ValueError(f"the pools must hold the same trials ({len(a)} and {len(b)} pours differ)")
    cols = list(PARAM_NAMES)
    if not np.array_equal(a[cols].to_numpy(float), b[cols].to_numpy(float)):
        raise ValueError("the pools' trials must have the same parameters (pools of other seeds)")


def references(stage: dict[str, Any], shift: dict[str, Any]) -> dict[str, Any]:
    """The post hoc reference of every world of ``stage`` whose final pool ships, beside what
    its adaptive policies found and the pre-registered reference (``shift``) where there is one."""
    from benchmarks.world_shift import mechanism_reference

    shipped = load_dataset(shipped_dir(world_dataset(SHIPPED, POOL)))
    worlds: dict[str, Any] = {}
    for w, summary in stage["worlds"].items():
        name = world_dataset(w, POOL)
        if not is_dataset(shipped_dir(name)):
            continue
        pool = load_dataset(shipped_dir(name))
        paired_pools(pool, shipped)
        ref = mechanism_reference(pool, shipped)
        found = {
            p: {node: {k: v[k] for k in ("moved", "sequences", "ci")} for node, v in nodes.items()}
            for p, nodes in (summary.get("moved") or {}).items()
        }
        pre = shift.get("worlds", {}).get(w, {}).get("mechanisms")
        worlds[w] = {
            "changes": stage["changes"].get(w, {}),
            "held_out": w in HELD_OUT,
            "pool": f"data/{name}",
            "two_sample": ref["two_sample"],
            "moved": ref["moved"],
            "rv_paired_change": ref["rv_paired_change"],
            "alpha": ref["alpha"],
            "found": found,
            "pre_registered": None
            if pre is None
            else {"two_sample": pre["two_sample"], "moved": pre["moved"]},
        }
    pending = list(stage.get("target", {}).get("pending", []))
    return {
        "stage_command": str(stage.get("command", "")),
        "pool": POOL,
        "worlds": worlds,
        "pending": pending,
    }


def _moved(nodes: list[str]) -> str:
    return ", ".join(nodes) if nodes else "none"


def _found(node: dict[str, Any]) -> str:
    lo, hi = node["ci"]
    return f"{node['moved']}/{node['sequences']} ({lo:.2f}-{hi:.2f})"


def _p(value: float) -> str:
    return "< 1e-300" if value == 0 else f"{value:.2g}"  # a p-value below float's range reads as 0


def markdown(result: dict[str, Any]) -> str:
    policies = sorted({p for r in result["worlds"].values() for p in r["found"]})
    lines = [
        "# Which mechanism moved in each world of the final, read post hoc on its final pool",
        "",
        f"`python -m benchmarks.adaptation.reference`, on the pools of `{result['stage_command']}`. "
        "Post hoc: no world's reference was fixed before the final for the held-out worlds. The "
        "two-sample shift test of each mechanism (RV, S), the world's 1,000 final-pool pours against "
        "the shipped world's (the same trials); moved where p < alpha. The adaptive policies' columns: "
        "sequences whose last test found the mechanism moved, of all (95% Wilson). The shipped row is "
        "the control (the same pours on both sides). Design worlds: the pre-registered reference on "
        "their val pools (`benchmarks/results/worlds/shift.json`) beside it.",
        "",
        "| world | changes | p of RV, S | moved (final pool) | pre-registered (val pool) | "
        + " | ".join(f"{p}: RV / S moved" for p in policies)
        + " |",
        "|---|---|---|---|---|" + "---|" * len(policies),
    ]
    for w, r in result["worlds"].items():
        changes = ", ".join(f"{k} {v:g}" for k, v in r["changes"].items()) or "none"
        p = r["two_sample"]
        pre = r["pre_registered"]
        cells = [
            w + (" (held out)" if r["held_out"] else ""),
            changes,
            f"{_p(p['RV'])}, {_p(p['S'])}",
            _moved(r["moved"]),
            "not measured" if pre is None else _moved(pre["moved"]),
        ]
        for pol in policies:
            nodes = r["found"].get(pol)
            cells.append(" / ".join(_found(nodes[n]) for n in ("RV", "S")) if nodes else "-")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [f"| {w} | pending |" + " |" * (3 + len(policies)) for w in result.get("pending", [])]
    return "\n".join(lines) + "\n"


def main(args: Reference) -> dict[str, Any]:
    stage = json.loads(args.stage.read_text())
    shift = json.loads(args.shift.read_text()) if args.shift.exists() else {}
    return write_stage(args.out, args.name, references(stage, shift), markdown)


if __name__ == "__main__":
    main(tyro.cli(Reference))
