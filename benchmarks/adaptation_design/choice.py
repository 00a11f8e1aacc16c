"""The design-v2 agent chosen by the pre-registered rule (``benchmarks/PROTOCOL.md``, addendum
of 2026-12-22 "the design tries and how one is chosen"), read from ``design-v2.json`` alone.

The rule: among the tries (d3, the frozen ``adaptive-v2``, and d5-d8, each d3 with one change)
whose paired 95% interval against ``greedy-v2`` has its lower end at -0.01 or above in the
shipped world, big-marbles and fast-tilt, the one with the highest mean return averaged over
lip-back and sticky; ties within 0.005 of the highest go to the simpler (fewer changes from d3).
d5 (the ensemble test) may be chosen only if the shift calibration's rule adopted that test.
Both reads are on episodes 11-30, the phase the final's targets are read on (the addendum names
the phase for the score; the harm check is read on the same phase, as the final's do-no-harm
target is). A combination of changes that each won alone would need its own design sequences
before it could be frozen: the result lists the single changes that beat d3 by more than the
tie margin, and the amendment that freezes the design decides.

Run: ``python -m benchmarks.adaptation_design.choice`` (writes
``benchmarks/results/adaptation/design-v2-choice.{json,md}``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import tyro

from benchmarks import RESULTS, write_stage
from benchmarks.adaptation_design import ADAPTIVE_DESIGNS, FROZEN_DESIGN
from pouring_env.worlds import SHIPPED

TRIES: Final = ("d3", "d5", "d6", "d7", "d8")
SCORE_WORLDS: Final = ("lip-back", "sticky")
HARM_WORLDS: Final = (SHIPPED, "big-marbles", "fast-tilt")
HARM_FLOOR: Final = -0.01
TIE: Final = 0.005
PHASE: Final = "episodes 11-30"


def policy_of(design: str) -> str:
    """A try's policy name: d3 is ``adaptive-v2`` itself."""
    return "adaptive-v2" if design == FROZEN_DESIGN else f"adaptive-v2-{design}"


def changes(design: str) -> list[str]:
    """The settings a try changes from d3."""
    base, mine = ADAPTIVE_DESIGNS[FROZEN_DESIGN], ADAPTIVE_DESIGNS[design]
    return sorted(k for k in set(base) | set(mine) if base.get(k) != mine.get(k))


def choose_design(result: dict[str, Any], adopt_ensemble: bool) -> dict[str, Any]:
    """The rule applied to a design-v2 result (its ``worlds``' summaries).

    Raises:
        KeyError: a world or try the rule reads is missing (the stage has not finished).
    """
    worlds = result["worlds"]
    rows: dict[str, Any] = {}
    for d in TRIES:
        name = policy_of(d)
        score = sum(worlds[w]["policies"][name][PHASE]["return"]["mean"] for w in SCORE_WORLDS) / len(
            SCORE_WORLDS
        )
        harm = {w: worlds[w]["policies"][name][PHASE]["minus_frozen"] for w in HARM_WORLDS}
        barred = [
            f"{w}: lower end {h['ci'][0]:+.3f} < {HARM_FLOOR}"
            for w, h in harm.items()
            if h["ci"][0] < HARM_FLOOR
        ]
        if d == "d5" and not adopt_ensemble:
            barred.append("the calibration rule did not adopt the ensemble test")
        rows[d] = {"policy": name, "changes": changes(d), "score": score, "harm": harm, "barred": barred}
    eligible = [d for d in TRIES if not rows[d]["barred"]]
    if not eligible:
        return {"rows": rows, "eligible": [], "chosen": None, "won_alone": []}
    best = max(rows[d]["score"] for d in eligible)
    close = [d for d in eligible if rows[d]["score"] >= best - TIE]
    chosen = min(close, key=lambda d: (len(rows[d]["changes"]), -rows[d]["score"]))
    base = rows[FROZEN_DESIGN]["score"]
    won = [d for d in eligible if d != FROZEN_DESIGN and rows[d]["score"] > base + TIE]
    return {"rows": rows, "eligible": eligible, "best_score": best, "chosen": chosen, "won_alone": won}


def markdown(result: dict[str, Any]) -> str:
    lines = [
        f"Rule (PROTOCOL addendum of 2026-12-22), {PHASE}: eligible if try minus greedy-v2 has a paired 95% "
        f"lower end >= {HARM_FLOOR} in {', '.join(HARM_WORLDS)}; then the highest mean return over "
        f"{' and '.join(SCORE_WORLDS)}; within {TIE} of it, the fewest changes.",
        "",
        "| try | policy | changes from d3 | score | "
        + " | ".join(f"{w} minus greedy-v2" for w in HARM_WORLDS)
        + " | barred |",
        "|---|---|---|---|" + "---|" * len(HARM_WORLDS) + "---|",
    ]
    for d, r in result["rows"].items():
        harm = " | ".join(
            f"{h['mean']:+.3f} ({h['ci'][0]:+.3f} to {h['ci'][1]:+.3f})" for h in r["harm"].values()
        )
        lines.append(
            f"| {d} | {r['policy']} | {', '.join(r['changes']) or '-'} | {r['score']:+.3f} | {harm} | "
            f"{'; '.join(r['barred']) or 'no'} |"
        )
    lines += ["", f"**Chosen: {result['chosen']}**; single changes that beat d3 by more than {TIE}: "
              f"{', '.join(result['won_alone']) or 'none'}."]  # fmt: skip
    return "\n".join(lines) + "\n"


@dataclass
class Args:
    """The design stage's result, the shift calibration's decision, and where the choice goes."""

    design: Path = RESULTS / "adaptation" / "design-v2.json"
    """stage design-v2's summaries (``python -m benchmarks.adaptation --stage design-v2``)"""
    calibration: Path = RESULTS / "adaptation" / "shift-calibration.json"
    """whether the ensemble test was adopted (``python -m benchmarks.shift_calibration``)"""
    out: Path = RESULTS / "adaptation"


def main(args: Args) -> dict[str, Any]:
    design = json.loads(args.design.read_text())
    adopt = bool(json.loads(args.calibration.read_text())["decision"]["adopt_ensemble_test"])
    result = {"stage": "design-v2-choice", "adopt_ensemble_test": adopt, **choose_design(design, adopt)}
    payload = write_stage(args.out, "design-v2-choice", result, markdown)
    print(markdown(result))
    return payload


if __name__ == "__main__":
    main(tyro.cli(Args))
