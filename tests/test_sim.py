import dataclasses

import numpy as np
import pytest

from pouring_env.params import PourParams
from pouring_env.sim import geometry as geo
from pouring_env.sim.outcome import classify, marble_positions
from pouring_env.sim.pour import Pour, SimConfig, SimulationError, simulate_pour
from pouring_env.sim.scene import TARGET_RIM_Z_M


def test_classification_of_hand_placed_marbles() -> None:
    params = PourParams(rc=1.0, fu=0.3, rd=1.0)
    pour = Pour(params, seed=0, config=SimConfig())
    n = pour.n_marbles
    target_bottom = TARGET_RIM_Z_M - pour.layout.target.height_m
    pos = marble_positions(pour.data, pour.index).copy()  # all start in the source
    pos[0] = (0.0, 0.0, target_bottom + geo.MARBLE_RADIUS_M)  # in the target, on its bottom
    pos[1] = (0.01, -0.01, TARGET_RIM_Z_M - 0.01)  # in the target, near the rim
    pos[2] = (0.5, 0.3, geo.MARBLE_RADIUS_M)  # on the floor
    pos[3] = (pour.layout.target.apothem_m + 0.02, 0.0, TARGET_RIM_Z_M - 0.02)  # beside the target
    outcome = classify(pos, pour.data, pour.index, pour.layout)
    assert outcome.in_target_count == 2
    assert outcome.poured_count == 4  # out of the source: in the target or spilled
    assert outcome.spilled_count == 2
    assert outcome.spilled
    assert outcome.remaining_in_source == n - 4
    assert outcome.spilled_fraction == pytest.approx(2 / n)
    expected_rv = geo.poured_volume_m3(4) / pour.layout.target.capacity_m3
    assert outcome.rv == pytest.approx(expected_rv)


def test_sure_overflow_spills() -> None:
    result = simulate_pour(PourParams(rc=0.5, fu=1.0, rd=1.0), seed=3)
    assert result.outcome.spilled
    assert result.outcome.spilled_count > 10


def test_generous_target_does_not_spill() -> None:
    result = simulate_pour(PourParams(rc=2.0, fu=0.3, rd=1.5), seed=3)
    out = result.outcome
    assert not out.spilled
    assert out.poured_count == out.in_target_count == out.marble_count
    assert result.diagnostics.early_exit
    assert out.rv == pytest.approx(out.poured_count / (geo.N_FULL * 2.0))


def test_same_seed_same_outcome_and_seed_changes_arrangement() -> None:
    params = PourParams(rc=1.0, fu=0.4, rd=0.9)
    a = Pour(params, seed=5, config=SimConfig())
    b = Pour(params, seed=5, config=SimConfig())
    c = Pour(params, seed=6, config=SimConfig())
    pa, pb, pc = (marble_positions(p.data, p.index) for p in (a, b, c))
    np.testing.assert_array_equal(pa, pb)
    assert not np.allclose(pa, pc)
    r1, r2 = simulate_pour(params, 5), simulate_pour(params, 5)
    assert r1.outcome == r2.outcome
    assert dataclasses.replace(r1.diagnostics, wall_time_s=0) == dataclasses.replace(
        r2.diagnostics, wall_time_s=0
    )


def test_instability_is_raised_never_returned(monkeypatch: pytest.MonkeyPatch) -> None:
    real_step = Pour.step

    def explode(self: Pour, n: int) -> None:
        real_step(self, n)
        if self.data.time > 0.5:  # blow up during the pour, after settling
            self.data.qvel[:] = np.nan

    monkeypatch.setattr(Pour, "step", explode)
    with pytest.raises(SimulationError, match="non-finite"):
        simulate_pour(PourParams(rc=1.0, fu=0.3, rd=1.0), seed=0)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="timestep_s"):
        SimConfig(timestep_s=0.02)
    with pytest.raises(ValueError, match="iterations"):
        SimConfig(iterations=0)
    assert SimConfig().config_hash() != SimConfig(timestep_s=0.002).config_hash()


@pytest.mark.parametrize(("field", "value"), [("rc", 0.4), ("fu", 1.2), ("rd", float("nan")), ("rd", 1.6)])
def test_bad_params_name_the_parameter_and_range(field: str, value: float) -> None:
    values = {"rc": 1.0, "fu": 0.5, "rd": 1.0, field: value}
    with pytest.raises(ValueError, match=rf"{field}.*\["):
        PourParams(**values)


def test_settings_added_later_keep_the_shipped_hash_until_set() -> None:
    from pouring_env.sim.config import ADDED_FIELDS

    shipped = SimConfig()
    assert shipped.config_hash() == "4fa8789008b4d727"  # the shipped datasets' (MuJoCo 4.0.1)
    for name, default in ADDED_FIELDS.items():
        if isinstance(default, bool):
            value: object = not default
        else:  # a valid other value (the marble radius has an upper bound)
            value = default * 2 if isinstance(default, int) else default * 1.2
        changed = dataclasses.replace(shipped, **{name: value})
        assert changed.config_hash() != shipped.config_hash(), name


def test_sleep_flag_reaches_the_model() -> None:
    import mujoco

    params = PourParams(rc=1.5, fu=0.3, rd=1.2)
    on = Pour(params, 0, SimConfig(sleep=True)).model.opt.enableflags
    off = Pour(params, 0, SimConfig()).model.opt.enableflags
    assert on & mujoco.mjtEnableBit.mjENBL_SLEEP and not off & mujoco.mjtEnableBit.mjENBL_SLEEP


@pytest.mark.parametrize("params", [PourParams(1.2, 0.6, 1.0), PourParams(0.6, 0.9, 0.7)])
def test_trapped_exit_only_ends_the_pour_earlier(params: PourParams) -> None:
    """Same trajectory until it stops: marbles trapped in the target stay there."""
    full = simulate_pour(params, 3)
    early = simulate_pour(params, 3, SimConfig(trapped_exit=True))
    assert early.diagnostics.sim_time_s <= full.diagnostics.sim_time_s
    assert (early.outcome.spilled_count, early.outcome.in_target_count) == (
        full.outcome.spilled_count,
        full.outcome.in_target_count,
    )
