"""The final's targets read on the constant policies too (PROTOCOL.md, clarification of
2026-12-25): a target that ``give-up`` or ``corner-rc+fu+rd`` meets says nothing about adapting.
Per world: the target of the agent (as the stage wrote it) and of each constant policy (the same
``v2_target``, on the stage's summaries), the agent minus each constant policy (the stage's
paired differences), and the row with the best return. Read from a stage's JSON; no pour:

    python -m benchmarks.adaptation.constants
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import tyro

from benchmarks import RESULTS, write_stage
from benchmarks.adaptation.summary import v2_target
from pouring_env.analysis import estimate_text

CONSTANTS: Final = ("give-up", "corner-rc+fu+rd")
"""The constant policies of the final: decline every retry; every retry at the safe corner."""


@dataclass
class Constants:
    """The settings (the command line's flags)."""

    stage: Path = RESULTS / "adaptation" / "final-v2.json"
    """the stage's summaries (``benchmarks.adaptation --stage final-v2``)"""
    out: Path = RESULTS / "adaptation"
    name: str = "final-v2-constants"


def constant_targets(stage: dict[str, Any]) -> dict[str, Any]:
    """The stage's target, read on its agent and on each constant policy, world by world."""
    agent = stage["target"]["policy"]
    summaries = stage["worlds"]
    done = list(stage["target"]["worlds"])  # the worlds whose target the stage read
    readings = {p: v2_target(summaries, p, worlds=done)["worlds"] for p in (agent, *CONSTANTS)}
    worlds: dict[str, Any] = {}
    for w in done:
        policies = summaries[w]["policies"]
        phase = readings[agent][w]["phase"]
        best = max(policies, key=lambda p: policies[p][phase]["return"]["mean"])
        worlds[w] = {
            "kind": readings[agent][w]["kind"],
            "rule": readings[agent][w]["rule"],
            "phase": phase,
            "met": {p: readings[p][w]["met"] for p in readings},
            "regret": {
                p: {"mean": readings[p][w]["regret"], "ci": readings[p][w]["regret_ci"]} for p in readings
            },
            "agent_minus": {c: summaries[w]["pairs"][f"{agent} - {c}"][phase] for c in CONSTANTS},
            "best": {"policy": best, "return": policies[best][phase]["return"]},
        }
    return {
        "stage_command": str(stage.get("command", "")),
        "agent": agent,
        "constants": list(CONSTANTS),
        "pending": stage["target"]["pending"],
        "worlds": worlds,
    }


def markdown(result: dict[str, Any]) -> str:
    agent, constants = result["agent"], result["constants"]
    yes = {True: "met", False: "not met"}
    lines = [
        f"# The final's targets read on the constant policies too ({result['stage_command']})",
        "",
        f"Episodes 11-30; regret against the world's upper bound; {agent} minus each constant "
        "policy, paired 95% intervals over sequences. A target a constant policy meets says nothing "
        "about adapting (PROTOCOL.md, clarification of 2026-12-25).",
        "",
        f"| world | target | {agent} | "
        + " | ".join(f"{c}: target / regret | {agent} minus {c}" for c in constants)
        + " | best return |",
        "|---|---|---|" + "---|---|" * len(constants) + "---|",
    ]
    for w, r in result["worlds"].items():
        cells = [f"{w} ({r['kind']})", r["rule"], yes[r["met"][agent]]]
        for c in constants:
            reg, diff = r["regret"][c], r["agent_minus"][c]
            cells.append(f"{yes[r['met'][c]]} / {estimate_text(reg['mean'], reg['ci'])}")
            cells.append(estimate_text(diff["mean"], diff["ci"]))
        best = r["best"]
        cells.append(f"{best['policy']} {estimate_text(best['return']['mean'], best['return']['ci'])}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [f"| {w} | pending |" + " |" * (2 * len(constants) + 2) for w in result["pending"]]
    return "\n".join(lines) + "\n"


def main(args: Constants) -> dict[str, Any]:
    return write_stage(args.out, args.name, constant_targets(json.loads(args.stage.read_text())), markdown)


if __name__ == "__main__":
    main(tyro.cli(Constants))
