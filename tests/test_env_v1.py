"""``PouringSpill-v1``: normalized actions, resets from a scenario bank at no pour, the checkers
with their default arguments, and the guards v0 lacked."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pouring_env  # noqa: F401  (registers the envs)
from pouring_env.analysis import wilson_interval
from pouring_env.dataset import load_dataset
from pouring_env.envs import PouringSpillV1Env, ScenarioBank
from pouring_env.envs import pouring_spill_v1 as v1
from pouring_env.params import PourParams
from pouring_env.sim.pour import SimConfig, simulate_pour

SAFE = np.array([1.0, -1.0, 1.0], dtype=np.float32)  # the safe corner: RC 2, FU 0.3, RD 1.5


def test_checkers_pass_with_default_arguments_and_no_warning() -> None:
    """Gymnasium's check_env with its default arguments (render check included, headless) and
    SB3's; on pours cut short (a bank declared for that configuration): the API, not physics."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    fast = SimConfig(max_sim_time_s=0.4)
    bank = ScenarioBank(ScenarioBank.from_dataset("train").rows, fast.config_hash())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Gymnasium's note that v2 exists (it differs from v1 in shifted worlds only) is the one
        # warning allowed
        warnings.filterwarnings(
            "ignore", message=".*PouringSpill-v1 is out of date", category=DeprecationWarning
        )
        check_env(gym.make("PouringSpill-v1", sim_config=fast, scenarios=bank).unwrapped)
        sb3_check_env(gym.make("PouringSpill-v1", sim_config=fast, scenarios=bank).unwrapped, warn=True)


def test_resets_draw_recorded_spills_at_no_pour() -> None:
    env = gym.make("PouringSpill-v1")
    bank = env.unwrapped.bank  # type: ignore[attr-defined]
    assert len(bank) == 2574  # the spills of data/train
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        assert info["reset_pours"] == 0 and not info["is_success"] and obs[6] == 1.0  # S = 1
    assert env.unwrapped.pour_count == 0  # type: ignore[attr-defined]
    first = [env.reset(seed=3)[1]["scenario"] for _ in range(2)]
    assert first[0] == first[1]  # the same seed draws the same scenario
    _, info = env.reset(options={"scenario": 7})
    row = bank.record(7)
    assert info["scenario"] == {"index": 7, "trial": row["trial"], "seed": row["seed"]}
    assert info["original_params"] == {"rc": row["rc"], "fu": row["fu"], "rd": row["rd"]}


@pytest.mark.parametrize("index", [0, 1234])
def test_a_scenario_resimulates_bit_for_bit_from_its_record(index: int) -> None:
    row = ScenarioBank.from_dataset("train").record(index)
    result = simulate_pour(PourParams(row["rc"], row["fu"], row["rd"]), int(row["seed"]))
    for key in ("spilled", "spilled_count", "poured_count", "in_target_count", "marble_count"):
        assert getattr(result.outcome, key) == row[key], key
    assert result.outcome.rv == pytest.approx(row["rv"], rel=1e-12)  # migrate's float order


def test_the_start_distribution_is_v0s() -> None:
    """v0 starts from sampled parameters whose first pour spilled; the bank holds such pours of
    data/train. Against data/val's spills (the same sampler and rule, other pours): the mean of
    each parameter and the spill rate of the sampler agree within their 99% intervals."""
    bank = ScenarioBank.from_dataset("train").rows
    val = load_dataset("val")
    other = val[val["spilled"]]
    for v in ("rc", "fu", "rd", "rv", "spilled_fraction"):
        a, b = bank[v].to_numpy(), other[v].to_numpy()
        se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
        assert abs(a.mean() - b.mean()) < 2.58 * se, v
    train = load_dataset("train")
    lo, hi = wilson_interval(int(val["spilled"].sum()), len(val), z=2.58)
    assert lo < train["spilled"].mean() < hi


def test_actions_map_affinely_onto_the_ranges() -> None:
    env = PouringSpillV1Env()
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert env.physical(np.array([-1, -1, -1])) == {"rc": 0.5, "fu": 0.3, "rd": 0.5}
    assert env.physical(np.zeros(3)) == pytest.approx({"rc": 1.25, "fu": 0.65, "rd": 1.0})
    assert env.physical(np.array([3.0, 1.0, 1.0])) == {"rc": 2.0, "fu": 1.0, "rd": 1.5}  # clipped
    with pytest.raises(ValueError, match=r"in \[-1, 1\]"):
        env.physical(np.array([np.nan, 0.0, 0.0]))
    rd_only = PouringSpillV1Env(correct=("rd",))
    assert rd_only.physical(np.array([0.5])) == {"rd": 1.25}


def test_a_step_after_the_end_raises_before_pouring() -> None:
    env = PouringSpillV1Env()
    env.reset(seed=0, options={"scenario": 0})
    _, reward, terminated, truncated, info = env.step(np.array([1.5, -1.0, 1.0]))  # the safe corner
    assert terminated and not truncated and info["action_clipped"] and info["clipped_variables"] == ["rc"]
    assert info["retry_params"] == {"rc": 2.0, "fu": 0.3, "rd": 1.5} and env.pour_count == 1
    assert reward == pytest.approx(1 - 0.5 * info["parameter_change"] - 0.1)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(SAFE)
    assert env.pour_count == 1  # nothing was simulated


def test_running_out_of_retries_terminates() -> None:
    """The retries left are observed, so the last failed retry ends the MDP: a termination (v0's
    truncation would have SB3 bootstrap from a state where no action is ever taken)."""
    env = PouringSpillV1Env(max_retries=1)
    obs, _ = env.reset(seed=0, options={"scenario": 0})
    assert obs[-1] == 1.0  # one retry left, in the observation
    obs, reward, terminated, truncated, info = env.step(np.array([-1.0, 1.0, -1.0]))  # overfull, small
    assert info["spilled"] and obs[-1] == 0.0  # this corner spills
    assert terminated and not truncated and info["retries_exhausted"]
    assert reward == pytest.approx(-0.5 * info["parameter_change"] - 0.1)


def test_options_are_type_checked() -> None:
    env = PouringSpillV1Env()
    with pytest.raises(TypeError, match="only_spill must be a bool"):
        PouringSpillV1Env(only_spill="False")  # type: ignore[arg-type]
    for bad, error in (
        ({"only_spill": "False"}, TypeError),
        ({"scenario": "3"}, TypeError),
        ({"scenario": True}, TypeError),
        ({"scenario": 2574}, ValueError),
        ({"params": {"rc": 1.0, "fu": 0.5}}, TypeError),
        ({"params": {"rc": 9.0, "fu": 0.5, "rd": 1.0}}, ValueError),
        ({"scenario": 1, "params": {"rc": 1.0, "fu": 0.5, "rd": 1.0}}, ValueError),
        ({"seed": 1}, ValueError),
    ):
        with pytest.raises(error):
            env.reset(options=bad)
    assert env.pour_count == 0  # every refusal came before any pour


def test_given_params_that_rarely_spill_fail_fast(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(v1, "GIVEN_PARAMS_DRAWS", 2)
    env = PouringSpillV1Env()
    with pytest.raises(RuntimeError, match="did not spill in 2 pours"):
        env.reset(seed=0, options={"params": {"rc": 2.0, "fu": 0.3, "rd": 1.5}})
    assert env.pour_count == 2
    _, info = env.reset(seed=0, options={"params": {"rc": 2.0, "fu": 0.3, "rd": 1.5}, "only_spill": False})
    assert info["reset_pours"] == 1 and info["is_success"]


def test_a_bank_of_another_configuration_is_refused() -> None:
    with pytest.raises(ValueError, match="recorded under configuration"):
        PouringSpillV1Env(sim_config=SimConfig(max_sim_time_s=0.4))
    env = PouringSpillV1Env(sim_config=SimConfig(max_sim_time_s=0.4), simulated_resets=True)
    _, info = env.reset(seed=0, options={"only_spill": False})
    assert info["reset_pours"] == 1  # v0's simulated resets, counted


def test_vector_envs_reset_without_pours() -> None:
    envs = gym.make_vec("pouring_env:PouringSpill-v1", num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 10) and (obs[:, 6] == 1.0).all()
    assert envs.get_attr("pour_count") == (0, 0)
    envs.close()
