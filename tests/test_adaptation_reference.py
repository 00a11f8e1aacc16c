"""benchmarks.adaptation.reference: which mechanism moved in each world, on its final pool."""

from __future__ import annotations

import pandas as pd
import pytest

from benchmarks.adaptation.reference import markdown, paired_pools, references


def test_pools_of_other_trials_or_parameters_are_refused() -> None:
    pool = pd.DataFrame({"trial": [0, 1], "rc": [0.5, 0.7], "fu": [0.5, 0.6], "rd": [0.8, 0.9]})
    paired_pools(pool, pool.iloc[::-1])  # the same trials in another order pair
    with pytest.raises(ValueError, match="same trials"):
        paired_pools(pool, pool.assign(trial=[0, 2]))
    with pytest.raises(ValueError, match="same parameters"):
        paired_pools(pool, pool.assign(rd=[0.8, 1.0]))


@pytest.mark.slow
def test_the_shipped_pool_is_the_control_and_lip_back_moves_s_only() -> None:
    """On the shipped pools: the shipped world against itself moves nothing (p 1); lip-back's
    pose moves S and not RV, as its pre-registered reference on the val pool says."""
    found = {
        "adaptive-v2": {
            n: {"moved": 0, "sequences": 20, "ci": [0.0, 0.16], "share": 0.0} for n in ("RV", "S")
        }
    }
    stage = {
        "command": "python -m benchmarks.adaptation --stage final-v2",
        "changes": {"shipped": {}, "lip-back": {"lip_dx_m": -0.01}},
        "worlds": {"shipped": {"moved": found}, "lip-back": {"moved": {}}},
        "target": {"pending": ["bouncy"]},
    }
    shift = {"worlds": {"lip-back": {"mechanisms": {"two_sample": {"RV": 0.9, "S": 0.0}, "moved": ["S"]}}}}
    result = references(stage, shift)
    control, lip = result["worlds"]["shipped"], result["worlds"]["lip-back"]
    assert control["moved"] == [] and min(control["two_sample"].values()) > 0.99
    assert lip["moved"] == ["S"] and lip["two_sample"]["S"] < 1e-100 and lip["two_sample"]["RV"] > 0.01
    assert lip["pre_registered"]["moved"] == ["S"] and control["pre_registered"] is None
    assert not lip["held_out"] and lip["pool"] == "data/worlds/lip-back/final"
    table = markdown(result)
    assert "| shipped | none | 1, 1 | none | not measured | 0/20 (0.00-0.16) / 0/20 (0.00-0.16) |" in table
    assert "| lip-back | lip_dx_m -0.01 |" in table and "| bouncy | pending |" in table
