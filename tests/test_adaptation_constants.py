"""benchmarks.adaptation.constants: the final's targets read on the constant policies too."""

from __future__ import annotations

from typing import Any

from benchmarks.adaptation.constants import CONSTANTS, constant_targets, markdown

PHASE = "episodes 11-30"


def _row(ret: float, upper: float, frozen: float) -> dict[str, Any]:
    def est(m: float) -> dict[str, Any]:
        return {"mean": m, "ci": [m - 0.01, m + 0.01]}

    return {PHASE: {"return": est(ret), "regret": est(upper - ret), "minus_frozen": est(ret - frozen)}}


def _world(returns: dict[str, float]) -> dict[str, Any]:
    upper, frozen, agent = returns["greedy-v2~2000"], returns["greedy-v2"], "adaptive-v2"
    return {
        "upper": "greedy-v2~2000",
        "frozen": "greedy-v2",
        "policies": {p: _row(r, upper, frozen) for p, r in returns.items()},
        "pairs": {
            f"{agent} - {c}": {PHASE: {"mean": returns[agent] - returns[c], "ci": [0.0, 0.0]}}
            for c in CONSTANTS
        },
    }


def test_a_world_where_every_retry_spills_shows_give_up_meeting_the_target() -> None:
    """Where every retry spills, the upper bound pours at a loss and give-up's 0 beats it: the
    constant policy meets the held-out target (regret <= 0.05), and the table says so."""
    spills = {
        "greedy-v2~2000": -0.5,
        "greedy-v2": -0.5,
        "adaptive-v2": -0.52,
        "give-up": 0.0,
        "corner-rc+fu+rd": -0.9,
    }
    clean = {
        "greedy-v2~2000": 0.6,
        "greedy-v2": -0.4,
        "adaptive-v2": 0.5,
        "give-up": 0.0,
        "corner-rc+fu+rd": 0.0,
    }
    stage = {
        "command": "python -m benchmarks.adaptation --stage final-v2",
        "worlds": {"lip-back-2cm": _world(spills), "lip-back": _world(clean)},
        "target": {
            "policy": "adaptive-v2",
            "pending": ["bouncy"],
            "worlds": {"lip-back-2cm": {}, "lip-back": {}},
        },
    }
    result = constant_targets(stage)
    held, designed = result["worlds"]["lip-back-2cm"], result["worlds"]["lip-back"]
    assert held["met"] == {"adaptive-v2": True, "give-up": True, "corner-rc+fu+rd": False}
    assert held["regret"]["give-up"]["mean"] == -0.5  # the upper bound minus give-up's 0
    assert held["best"]["policy"] == "give-up"
    assert held["agent_minus"]["give-up"]["mean"] == -0.52
    assert designed["met"] == {"adaptive-v2": False, "give-up": False, "corner-rc+fu+rd": False}
    assert designed["best"]["policy"] == "greedy-v2~2000"
    table = markdown(result)
    assert "| lip-back-2cm (held-out) | regret <= 0.05 | met | met / -0.500 (-0.510 to -0.490) |" in table
    assert "| bouncy | pending |" in table
