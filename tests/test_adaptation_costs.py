"""benchmarks.adaptation.costs: what a v2 stage's worlds cost, read from its files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from benchmarks.adaptation.costs import Costs, markdown, stage_costs


def _attempt(declined: bool = False, invalid: bool = False) -> dict[str, object]:
    return {"declined": declined, "invalid": invalid}


def test_costs_count_poured_retries_and_the_cache_simulated_pours(tmp_path: Path) -> None:
    stage = tmp_path / "final-v2"
    for policy, attempts in {
        "a": [_attempt(), _attempt(declined=True)],
        "b": [_attempt(), _attempt(invalid=True), _attempt()],
    }.items():
        folder = stage / "lip-back" / policy
        folder.mkdir(parents=True)
        episodes = [{"trial": 0, "return": 0.0, "attempts": attempts}] * 2
        for i in range(3):
            (folder / f"sequence-{i:03d}.json").write_text(json.dumps({"seed": 0, "episodes": episodes}))
    (stage / "lip-back" / "pours.jsonl").write_text(
        "".join(json.dumps({"wall_time_s": w}) + "\n" for w in (1.5, 2.5)) + '{"wall_ti'
    )  # the last line is one the running stage is writing
    (stage / "sticky" / "a").mkdir(parents=True)  # a world whose cache is elsewhere
    files = sorted(f for f in (stage / "lip-back").rglob("*") if f.is_file())
    for k, f in enumerate(files):  # written from 10:00 to 12:30 on 2026-12-25 (UTC)
        t = 1798192800 + 9000 * k / (len(files) - 1)
        os.utime(f, (t, t))

    result = stage_costs(Costs(stage_dir=stage, worlds_root=tmp_path / "worlds"))

    lip = result["worlds"]["lip-back"]
    assert lip["sequences"] == 6
    assert lip["retries"] == {"a": 3 * 2 * 1, "b": 3 * 2 * 2}  # declined and unstable ones not poured
    assert lip["simulated"] == {"pours": 2, "sim_wall_s": 4.0, "cache_found": True, "unreadable_lines": 1}
    assert lip["pools"] == {}
    assert lip["written"] == {
        "records": {"first": "2026-12-25T10:00", "last": "2026-12-25T12:30", "span_h": 2.5},
        "pools": None,
    }
    assert result["worlds"]["sticky"]["written"]["records"] is None
    assert result["worlds"]["sticky"]["simulated"]["cache_found"] is False
    table = markdown(result)
    assert "| lip-back | 6 | 18 | 2 (4) | - | 2026-12-25T10:00 to 2026-12-25T12:30 (2.5 h) | - |" in table
    assert "| sticky | 0 | 0 | no cache here | - | - | - |" in table


def test_costs_keep_only_the_worlds_asked_for_and_name_a_missing_one(tmp_path: Path) -> None:
    stage = tmp_path / "final-v2"
    for world in ("lip-back", "sticky"):
        (stage / world / "a").mkdir(parents=True)
    kept = stage_costs(Costs(stage_dir=stage, worlds_root=tmp_path, worlds=("sticky",)))
    assert list(kept["worlds"]) == ["sticky"]
    with pytest.raises(ValueError, match="bouncy"):
        stage_costs(Costs(stage_dir=stage, worlds_root=tmp_path, worlds=("bouncy",)))
