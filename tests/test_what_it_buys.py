"""The figure and verdict of what the causal model buys (``benchmarks.what_it_buys``): read from
the committed val-design records, nothing simulated."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from benchmarks.what_it_buys import BUDGETS, FULL, points, verdict


def _d(pours: int, mean: float, lo: float, hi: float, policy: str = "") -> dict:
    return {"pours": pours, "mean": mean, "ci": [lo, hi], "policy": policy}


def test_the_verdict_names_where_the_causal_model_buys_ties_or_costs_and_where_rl_matches() -> None:
    chosen = {"chosen_set": True}
    result: dict[str, Any] = {
        "spill_trials": 200,
        "paired": {
            "blackbox-mlp~100": _d(100, -0.08, -0.11, -0.05),
            "blackbox-mlp~300": _d(300, 0.05, 0.01, 0.09),
            "blackbox-mlp": _d(6000, 0.0, -0.02, 0.02),
            "rl-sac-relabel-s0-0p": _d(FULL, 0.3, 0.2, 0.4, "rl-sac-relabel-s0-0p") | chosen,
            "rl-sac-relabel-s1-0p": _d(FULL, 0.2, 0.1, 0.3, "rl-sac-relabel-s1-0p") | chosen,
            "rl-sac-relabel-s0-1000p": _d(FULL + 1000, 0.05, -0.01, 0.1, "rl-sac-relabel-s0-1000p") | chosen,
            "rl-sac-relabel-s1-1000p": _d(FULL + 1000, 0.05, 0.01, 0.1, "rl-sac-relabel-s1-1000p") | chosen,
            # a selection-stage run that ties earlier is not read: it was one of the candidates
            "rl-td3-relabel-s0-0p": _d(FULL, 0.0, -0.02, 0.02, "rl-td3-relabel-s0-0p"),
        },
    }
    first, second = verdict(result)
    assert "buys return over the black-box planner at 300 (+0.050" in first
    assert "ties at 6,000" in first and "black-box planner is better at 100 (-0.080" in first
    assert second.startswith("RL given the same 6,000 pours ties greedy-v2 first at 1,000 online pours")
    assert second.endswith("by online pours: 0 of 2 at 0, 1 of 2 at 1,000.")
    del result["paired"]["rl-sac-relabel-s0-1000p"]
    assert "does not tie greedy-v2 up to 1,000 online pours" in verdict(result)[1]


def test_the_points_come_from_the_committed_records(tmp_path: Path) -> None:
    result = points(rl_v3=tmp_path / "none", rl_v4=tmp_path / "none")
    assert set(result["curves"]) == {"greedy-v2", "causal-v2", f"blackbox-{result['blackbox_family']}"}
    assert [p["pours"] for p in result["curves"]["greedy-v2"]] == list(BUDGETS)
    assert {v["pours"] for v in result["paired"].values()} == set(BUDGETS)
    assert result["spill_trials"] == 200


def test_a_curve_added_to_the_records_moves_no_other_number(tmp_path: Path) -> None:
    """Each interval has its own generator: RL v3's points added leave the agent's and the
    black-box planner's numbers as they were."""
    without = points(rl_v3=tmp_path / "none", rl_v4=tmp_path / "none")
    with_rl = points(rl_v4=tmp_path / "none")
    assert len(with_rl["curves"]) > len(without["curves"])
    assert with_rl["paired"] == without["paired"]
    for label, curve in without["curves"].items():
        assert with_rl["curves"][label] == curve
