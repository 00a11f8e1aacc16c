import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pouring_env  # noqa: F401  (registers PouringSpill-v0)
from pouring_env.envs import PouringSpillEnv
from pouring_env.sim.pour import SimConfig

CHEAP = {"rc": 1.5, "fu": 0.3, "rd": 1.2}  # few marbles: fast pours
FAST_SIM = SimConfig(max_sim_time_s=0.4)
"""A pour cut short before anything pours (about 0.25 s instead of 1 s): for the checkers, which
need pours but not their physics."""


def test_registered_and_reachable_by_module_path() -> None:
    env = gym.make("pouring_env:PouringSpill-v0")
    assert isinstance(env.unwrapped, PouringSpillEnv)
    # the env owns its episode length: no TimeLimit from the registration
    assert env.spec is not None and env.spec.max_episode_steps is None
    env.close()


# The action space is in physical units (the spec asks for it); both checkers recommend a
# normalized Box, the one warning allowed here. RL users wrap with RescaleAction (README).
NORMALIZED_BOX_ADVICE = r".*(symmetric and normalized|normalized action space).*"


def test_gymnasium_check_env_without_warnings() -> None:
    env = PouringSpillEnv(correct=("rd",), only_spill=False, sim_config=FAST_SIM)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=NORMALIZED_BOX_ADVICE)
        check_env(env, skip_render_check=True)


def test_stable_baselines3_check_env() -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = PouringSpillEnv(only_spill=False, sim_config=FAST_SIM)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=NORMALIZED_BOX_ADVICE)
        sb3_check_env(env, warn=True)


def _rollout(seed: int) -> list[tuple[np.ndarray, dict]]:
    env = PouringSpillEnv(only_spill=False)
    obs, info = env.reset(seed=seed, options={"params": CHEAP})
    out = [(obs, info)]
    for _ in range(2):
        obs, _, _, _, info = env.step(np.array([1.5, 0.35, 0.6], dtype=np.float32))
        out.append((obs, info))
    return out


def test_same_seed_identical_observations_and_infos() -> None:
    a, b = _rollout(7), _rollout(7)
    for (oa, ia), (ob, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ia == ib
    c = _rollout(8)
    assert any(ia["seed"] != ic["seed"] for (_, ia), (_, ic) in zip(a, c, strict=True))


def test_observations_do_not_share_memory() -> None:
    env = PouringSpillEnv(only_spill=False)
    o1, _ = env.reset(seed=0, options={"params": CHEAP})
    o2, *_ = env.step(np.array([1.5, 0.3, 1.2], dtype=np.float32))
    assert not np.shares_memory(o1, o2)


def test_restricted_correction_keeps_other_parameters() -> None:
    env = PouringSpillEnv(correct=("rd",), only_spill=False)
    assert env.action_space.shape == (1,)
    obs, _ = env.reset(seed=1, options={"params": CHEAP})
    obs, reward, terminated, _, info = env.step(np.array([1.5], dtype=np.float32))
    np.testing.assert_allclose(obs[3:6], [CHEAP["rc"], CHEAP["fu"], 1.5], rtol=1e-6)
    assert info["parameter_change"] == pytest.approx(0.3)
    expected = float(not info["spilled"]) - 0.5 * 0.3 - 0.1
    assert reward == pytest.approx(expected)
    assert info["is_success"] == (not info["spilled"])
    assert terminated == (not info["spilled"])


def test_truncated_after_max_retries() -> None:
    env = PouringSpillEnv(max_retries=1, correct=("rd",))
    env.reset(seed=2, options={"params": {"rc": 0.5, "fu": 0.9, "rd": 0.5}})
    _, _, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
    assert info["spilled"]  # overflow into a narrow cup always spills
    assert not terminated and truncated


def test_default_episodes_start_from_a_spill() -> None:
    env = PouringSpillEnv()
    obs, info = env.reset(seed=3)
    assert info["spilled"] and obs[6] == 1.0 and not info["is_success"]


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.array([np.nan, 0.5, 1.0]), "rc"),
        (np.array([1.0, np.inf, 1.0]), "fu"),
        (np.array([1.0, 0.5]), "shape"),
        (np.zeros((1, 3)), "shape"),
    ],
)
def test_bad_actions_raise(action: np.ndarray, match: str) -> None:
    env = PouringSpillEnv(only_spill=False)
    env.reset(seed=0, options={"params": CHEAP})
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_out_of_range_action_is_clipped_and_reported() -> None:
    env = PouringSpillEnv(only_spill=False)
    env.reset(seed=0, options={"params": CHEAP})
    obs, *_, info = env.step(np.array([5.0, 0.3, 1.2], dtype=np.float32))
    assert info["action_clipped"] and info["clipped_variables"] == ["rc"]
    assert obs[3] == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"params": {"rc": 9.0, "fu": 0.5, "rd": 1.0}}, r"rc.*\[0.5, 2.0\]"),
        ({"params": {"rc": 1.0, "fu": 0.5}}, "missing"),
        ({"params": [1, 2, 3]}, "dict"),
        ({"bogus": 1}, "unknown"),
    ],
)
def test_invalid_options_raise(options: dict, match: str) -> None:
    env = PouringSpillEnv(only_spill=False)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="correct"):
        PouringSpillEnv(correct=("xx",))
    with pytest.raises(ValueError, match="max_retries"):
        PouringSpillEnv(max_retries=0)


def test_async_vector_env() -> None:
    envs = gym.make_vec(
        "pouring_env:PouringSpill-v0", num_envs=2, vectorization_mode="async", only_spill=False
    )
    try:
        obs, _ = envs.reset(seed=[0, 1], options={"params": CHEAP})
        assert obs.shape == (2, 10)
        obs, rew, *_ = envs.step(np.tile(np.array([1.5, 0.3, 1.2], np.float32), (2, 1)))
        assert obs.shape == (2, 10) and rew.shape == (2,)
    finally:
        envs.close()


def test_rgb_array_render_is_not_blank() -> None:
    env = PouringSpillEnv(render_mode="rgb_array", width=160, height=120, only_spill=False)
    env.reset(seed=0, options={"params": CHEAP})
    frame = env.render()
    assert frame is not None and frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # not a blank image
