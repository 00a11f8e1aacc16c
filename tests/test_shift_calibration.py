"""The shift test's calibration study (benchmarks.shift_calibration): its test points, its
records (resumable, guarded, a cut line dropped) and a summary recomputed from them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from benchmarks.shift_calibration import (
    ShiftCalibration,
    agent_test_points,
    read_records,
    run_shift_calibration,
    subsample,
    summarize,
)


def test_points_follow_the_agents_schedule() -> None:
    assert agent_test_points() == (3, 5, 8, 12, 18, 27, 41)
    assert agent_test_points(min_rows=4, growth=2.0, up_to=40) == (4, 8, 16, 32)


def test_subsamples_are_reproducible_and_distinct() -> None:
    a, b = subsample("shipped", 12, 0), subsample("shipped", 12, 0)
    assert np.array_equal(a, b) and len(set(a.tolist())) == 12
    assert not np.array_equal(a, subsample("shipped", 12, 1))
    assert not np.array_equal(a, subsample("sticky", 12, 0))
    assert len(subsample("shipped", 1000, 0)) == 1000


def _rec(world: str, size: int, index: int, lr: tuple[float, float], ens: tuple[float, float]) -> dict:
    p = {"lr": dict(zip(("RV", "S"), lr, strict=True)), "ensemble": dict(zip(("RV", "S"), ens, strict=True))}
    return {"world": world, "size": size, "index": index, "p": p}


def test_summary_counts_alarms_per_test_and_the_decision() -> None:
    recs = [
        _rec("shipped", 3, 0, (0.001, 0.5), (0.5, 0.5)),  # lr alarms on RV
        _rec("shipped", 3, 1, (0.5, 0.005), (0.5, 0.002)),  # both alarm on S
        _rec("shipped", 5, 0, (0.5, 0.5), (0.5, 0.5)),
        _rec("shipped", 1000, 0, (1e-5, 0.2), (0.7, 0.5)),
    ]
    out = summarize(recs, 0.01, [3, 5])["worlds"]["shipped"]
    assert out["lr"]["per_size"]["3"]["any"]["rejected"] == 2
    assert out["ensemble"]["per_size"]["3"]["any"]["rejected"] == 1
    assert out["lr"]["pooled"]["RV"] == {**out["lr"]["pooled"]["RV"], "rejected": 1, "n": 3}
    lo, hi = out["ensemble"]["pooled"]["any"]["wilson"]
    assert 0 < lo < 1 / 3 < hi < 1
    assert out["lr"]["all_pours"]["RV"] == 1e-5
    assert out["disagree"] == {"lr_only": 1, "ensemble_only": 0, "n": 3}


def test_run_resumes_refuses_other_settings_and_drops_a_cut_line(tmp_path: Path) -> None:
    args = ShiftCalibration(
        out=tmp_path, sizes=(3,), null_subsamples=2, power_subsamples=1, worlds=("sticky",)
    )
    result = run_shift_calibration(args, progress=lambda it, n: it)
    header, recs = read_records(args.records)
    assert header is not None and header["alpha"] == 0.01
    assert len(recs) == 2 + 1 + 1 + 1  # shipped 2 + its 1,000; sticky 1 + its 1,000
    # the summary is the records' own
    again = summarize(recs, args.alpha, args.sizes)
    assert again["worlds"] == json.loads((tmp_path / "shift-calibration.json").read_text())["worlds"]
    assert result["worlds"]["shipped"]["lr"]["all_pours"]["RV"] < 1e-3  # the known false alarm
    # a kill mid-line: the cut record is dropped, the rest kept, the run redoes it alone
    text = args.records.read_text()
    args.records.write_text(text + text.splitlines()[-1][:25])
    run_shift_calibration(args, progress=lambda it, n: it)
    assert len(read_records(args.records)[1]) == 5
    # a run with another level refuses to append to these records
    with pytest.raises(ValueError, match="other settings"):
        run_shift_calibration(ShiftCalibration(out=tmp_path, sizes=(3,), alpha=0.05))


def test_bad_settings_name_the_parameter() -> None:
    with pytest.raises(ValueError, match="sizes"):
        ShiftCalibration(sizes=(0,))
    with pytest.raises(ValueError, match="alpha"):
        ShiftCalibration(alpha=1.5)
    with pytest.raises(ValueError, match="worlds"):
        ShiftCalibration(worlds=("shipped",))


def test_alarms_in_sequences_count_tests_and_sequences(tmp_path: Path) -> None:
    from benchmarks.shift_calibration.sequences import markdown, sequence_alarms

    def write(policy: str, index: int, history: list[dict[str, Any]] | None) -> None:
        path = tmp_path / "stage" / "shipped" / policy / f"sequence-{index:03d}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"seed": 0, "episodes": [], "history": history}))

    quiet = {"p_values": {"RV": 0.5, "S": 0.3}, "moved": []}
    write("adaptive", 0, [quiet, {"p_values": {"RV": 0.5, "S": 0.004}, "moved": ["S"]}, quiet])
    write("adaptive", 1, [quiet, quiet])
    write("frozen", 0, None)  # tests nothing: no row
    result = sequence_alarms(tmp_path / "stage", alpha=0.01)
    row = result["worlds"]["shipped"]["adaptive"]
    assert list(result["worlds"]["shipped"]) == ["adaptive"] and (row["sequences"], row["tests"]) == (2, 5)
    assert row["per_test"]["S"]["rejected"] == 1 and row["per_test"]["RV"]["rejected"] == 0
    assert row["per_sequence"]["rejected"] == 1 and row["per_sequence"]["wilson"][1] < 1.0
    assert "1/2 = 0.500" in markdown(result)
