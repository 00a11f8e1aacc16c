"""Golden test: rows of the shipped datasets re-simulated from (params, seed) give the stored
outcome exactly. Outcomes are bitwise reproducible only within one MuJoCo version (and CPU
architecture): on another version this test says which one produced the data."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import pytest

from pouring_env.dataset import load_dataset
from pouring_env.params import PourParams
from pouring_env.sim.config import SimConfig
from pouring_env.sim.pour import simulate_pour

DATA = Path(__file__).resolve().parents[1] / "pouring_env" / "data"
EXACT = ("spilled", "spilled_count", "poured_count", "in_target_count", "remaining_in_source", "steps")


@pytest.mark.parametrize(("name", "trials"), [("test", (0, 1, 7)), ("train", (0, 5)), ("val", (0, 2))])
def test_stored_rows_resimulate_bit_for_bit(name: str, trials: tuple[int, ...]) -> None:
    manifest = json.loads((DATA / name / "manifest.json").read_text())
    if manifest["mujoco_version"] != mujoco.__version__:
        pytest.fail(
            f"data/{name} was made with MuJoCo {manifest['mujoco_version']}, this is "
            f"{mujoco.__version__}: outcomes are not expected to match bit for bit"
        )
    assert manifest["config_hash"] == SimConfig().config_hash()
    df = load_dataset(DATA / name).set_index("trial")
    for trial in trials:
        row = df.loc[trial]
        result = simulate_pour(PourParams(row.rc, row.fu, row.rd), int(row.seed))
        got = {**vars_of(result.outcome), "steps": result.diagnostics.steps}
        assert {k: got[k] for k in EXACT} == {k: row[k].item() for k in EXACT}, f"trial {trial}"
        # data/train's rv was recomputed by `pouring-spill migrate` in another float order
        assert got["rv"] == pytest.approx(row["rv"], rel=1e-12)


def vars_of(outcome: object) -> dict:
    return {f: getattr(outcome, f) for f in outcome.__slots__}  # type: ignore[attr-defined]
