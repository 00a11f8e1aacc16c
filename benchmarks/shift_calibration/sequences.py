"""The shift test's alarms in the adaptive agents' own sequences (``benchmarks/PROTOCOL.md``,
adaptation v2: the false alarms "then on the shipped world's design-v2 sequences"), read from
the tests each sequence file's history holds: no simulation, no model.

Per stage, world and testing policy: the share of tests that reject RV, S or either at the
agent's alpha, and the share of sequences with at least one such test, with Wilson intervals.
In the shipped world every rejection is a false alarm. The tests of one sequence share its
growing data, so the per-test interval is too narrow; the sequence is the independent unit.
A dense policy records its tests but corrects whatever they say.

Run: ``python -m benchmarks.shift_calibration.sequences --stage design-v2`` (results
``benchmarks/results/adaptation/shift-alarms-<stage>.{json,md}``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from benchmarks.shift_calibration import OUT, cell, rate
from causal_agent.agents.adaptive import ALPHA, NODES
from pouring_env.adaptation import read_history
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.worlds import SHIPPED


def _rejects(test: dict[str, Any], alpha: float) -> bool:
    return any(test["p_values"][n] < alpha for n in NODES)


def sequence_alarms(stage_dir: Path, alpha: float = ALPHA) -> dict[str, Any]:
    """Every testing policy's rejections in every world of a stage's folder
    (``<stage_dir>/<world>/<policy>/sequence-<i>.json``; finished sequences only)."""
    worlds: dict[str, Any] = {}
    for world_dir in sorted(p for p in stage_dir.iterdir() if p.is_dir()):
        policies: dict[str, Any] = {}
        for policy_dir in sorted(p for p in world_dir.iterdir() if p.is_dir()):
            histories = [read_history(f) for f in sorted(policy_dir.glob("sequence-*.json"))]
            if not any(h is not None for h in histories):
                continue  # a policy that tests nothing
            tests = [t for h in histories for t in h or []]
            per_test = {n: sum(t["p_values"][n] < alpha for t in tests) for n in NODES}
            per_test["any"] = sum(_rejects(t, alpha) for t in tests)
            alarmed = sum(any(_rejects(t, alpha) for t in h or []) for h in histories)
            policies[policy_dir.name] = {
                "sequences": len(histories),
                "tests": len(tests),
                "per_test": {k: rate(v, len(tests)) for k, v in per_test.items()},
                "per_sequence": rate(alarmed, len(histories)),
            }
        if policies:
            worlds[world_dir.name] = policies
    return {"stage": stage_dir.name, "alpha": alpha, "worlds": worlds}


def markdown(result: dict[str, Any]) -> str:
    lines = [
        f"# The shift test's alarms in the {result['stage']} sequences (alpha {result['alpha']})",
        "",
        f"In the {SHIPPED} world every rejection is a false alarm. Tests of one sequence share its data: "
        "the sequence is the independent unit.",
        "",
        "| world | policy | sequences | tests | RV rejected | S rejected | either | sequences alarmed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for world, policies in result["worlds"].items():
        for name, r in policies.items():
            t = r["per_test"]
            lines.append(
                f"| {world} | {name} | {r['sequences']} | {r['tests']} | {cell(t['RV'])} | {cell(t['S'])} | "
                f"{cell(t['any'])} | {cell(r['per_sequence'])} |"
            )
    return "\n".join(lines) + "\n"


@dataclass
class Args:
    """The stage whose sequences are read, and where its folder and the results live."""

    stage: str = "design-v2"
    out: Path = OUT
    alpha: float = ALPHA


def main(args: Args) -> dict[str, Any]:
    stage_dir = args.out / args.stage
    if not stage_dir.is_dir():
        raise FileNotFoundError(f"no sequences of stage {args.stage!r} in {args.out} (run it first)")
    result = sequence_alarms(stage_dir, args.alpha)
    write_json(
        args.out / f"shift-alarms-{args.stage}.json",
        {"command": command_line(), "machine": machine(), **result},
    )
    (args.out / f"shift-alarms-{args.stage}.md").write_text(markdown(result))
    print(markdown(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
