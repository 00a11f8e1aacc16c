"""The decision replay check (``benchmarks.adaptation.same_decisions``): a run that repeats its
record passes, a changed choice is named, a predicted spill that differs alone is rounding."""

from __future__ import annotations

import copy
from typing import Any

from benchmarks.adaptation.same_decisions import compare


def record(predicted: float = 0.12, rd: float = 0.9) -> list[dict[str, Any]]:
    attempt = {
        "attempt": 1, "declined": False, "invalid": False, "spilled": False, "rc": 0.8, "fu": 0.6,
        "rd": rd, "rv": 0.7, "predicted_spill": predicted, "reason": "rd: expected return +0.700",
        "wall_s": 1.0,
    }  # fmt: skip
    return [{"trial": 3, "attempts": [attempt, {**attempt, "attempt": 2}]}]


def test_the_same_run_passes_and_its_wall_time_is_not_compared() -> None:
    now = record()
    now[0]["attempts"][0]["wall_s"] = 9.0
    c = compare(record(), now)
    assert (c.decision, c.rounded, c.max_rounding) == (None, 0, 0.0)


def test_a_changed_choice_is_named_and_rounding_is_counted_apart() -> None:
    c = compare(record(), record(rd=0.95))
    assert c.decision is not None and "attempt 1: rd 0.9 recorded, 0.95 now" in c.decision
    c = compare(record(0.10451460217967092), record(0.1045146021796709))
    assert c.decision is None and c.rounded == 2 and 0 < c.max_rounding < 1e-15
    fewer = copy.deepcopy(record())
    fewer[0]["attempts"].pop()
    c = compare(record(), fewer)
    assert c.decision == "episode 1 (trial 3): 2 attempts recorded, 1 now"
