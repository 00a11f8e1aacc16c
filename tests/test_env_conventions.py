"""PouringSpill-v0 as RL researchers use it: episode length, is_success, failing simulations,
rendering with and without a display, vector envs in fresh worker processes.

Most tests here replace the simulator with a scripted one (``FakeSim``): they test the env's
rules, not the physics, and run in milliseconds. The rendering and vector-env tests pour for real.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import pouring_env  # noqa: F401  (registers PouringSpill-v0)
from pouring_env.envs import PouringSpillEnv
from pouring_env.envs import pouring_spill_v0 as env_module
from pouring_env.params import PourParams
from pouring_env.sim.geometry import target_cup
from pouring_env.sim.outcome import PourOutcome
from pouring_env.sim.pour import PourDiagnostics, PourResult, SimulationError

ROOT = Path(__file__).resolve().parents[1]
CHEAP = {"rc": 1.5, "fu": 0.3, "rd": 1.2}


class FakeSim:
    """A scripted ``run_pour``: ``spills(params, call)`` decides each pour, calls in ``fail``
    raise ``SimulationError``."""

    def __init__(self, spills: Callable[[PourParams, int], bool], fail: set[int] | None = None) -> None:
        self.spills, self.fail, self.calls = spills, fail or set(), 0

    def __call__(
        self, params: PourParams, seed: int, config: Any, n_full: int | None = None, on_check: Any = None
    ):
        call = self.calls
        self.calls += 1
        if call in self.fail:
            raise SimulationError(f"scripted failure of call {call}")
        spilled = self.spills(params, call)
        outcome = PourOutcome(spilled, int(spilled), 0.01 * spilled, 50, 50 - spilled, 0.8, 50, 0)
        diag = PourDiagnostics(3.0, 0.01, 750, 0.004, 0.3, True, int(spilled), 0.5, 0, 0)
        cup = target_cup(params)
        return PourResult(params, seed, outcome, diag, cup.height_m, cup.inner_diameter_m, "fake"), None


@pytest.fixture
def fake_sim(monkeypatch: pytest.MonkeyPatch) -> Callable[..., FakeSim]:
    def install(spills: Callable[[PourParams, int], bool], fail: set[int] | None = None) -> FakeSim:
        sim = FakeSim(spills, fail)
        monkeypatch.setattr(env_module, "run_pour", sim)
        return sim

    return install


def always_spills(params: PourParams, call: int) -> bool:
    return True


@pytest.mark.parametrize("max_retries", [1, 5, 8])
def test_any_max_retries_gives_episodes_of_exactly_that_length(fake_sim, max_retries: int) -> None:
    fake_sim(always_spills)
    env = gym.make("PouringSpill-v0", max_retries=max_retries)
    obs, _ = env.reset(seed=0)
    assert obs[9] == max_retries
    for k in range(1, max_retries + 1):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated and truncated == (k == max_retries)
        assert obs[9] == max_retries - k == info["retries_left"]
    with pytest.raises(RuntimeError, match="over"):
        env.step(env.action_space.sample())


def test_is_success_at_reset_and_every_step(fake_sim) -> None:
    fake_sim(lambda p, call: call < 3)  # the first pour and two retries spill, the third not
    env = gym.make("PouringSpill-v0")
    _, info = env.reset(seed=0)
    assert info["is_success"] is False
    flags = []
    for _ in range(3):
        *_, terminated, _, info = env.step(env.action_space.sample())
        flags.append(info["is_success"])
    assert flags == [False, False, True] and terminated


def test_default_start_is_a_spill_and_the_other_is_an_option(fake_sim) -> None:
    sim = fake_sim(lambda p, call: call >= 2)  # the first two draws pour cleanly
    env = PouringSpillEnv()
    _, info = env.reset(seed=0)
    assert info["spilled"] and sim.calls == 3 and env.pour_count == 3  # redraws are counted
    sim = fake_sim(lambda p, call: False)
    _, info = env.reset(seed=0, options={"only_spill": False})
    assert info["is_success"] and sim.calls == 1


def test_a_failing_first_pour_is_redrawn(fake_sim) -> None:
    sim = fake_sim(always_spills, fail={0, 1})
    env = PouringSpillEnv()
    obs, info = env.reset(seed=0)
    assert info["sim_errors"] == 2 and sim.calls == 3 and env.pour_count == 3
    assert env.observation_space.contains(obs)


def test_a_failing_retry_truncates_and_training_goes_on(fake_sim) -> None:
    fake_sim(always_spills, fail={2})  # reset, one retry, then the second retry fails
    env = gym.make("PouringSpill-v0")
    env.reset(seed=0)
    obs1, *_ = env.step(env.action_space.sample())
    obs2, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert (reward, terminated, truncated) == (0.0, False, True)
    assert "scripted failure" in info["sim_error"] and info["is_success"] is False
    np.testing.assert_array_equal(obs2[6:9], obs1[6:9])  # the last observed outcome is kept
    assert obs2[9] == obs1[9] - 1
    obs, _ = env.reset(seed=1)  # the run continues
    assert env.observation_space.contains(obs)


def test_a_sim_error_does_not_stop_sb3_learning(fake_sim) -> None:
    from stable_baselines3 import PPO

    fake_sim(lambda p, call: call % 2 == 0, fail={3, 10, 17})
    env = gym.wrappers.RescaleAction(gym.make("PouringSpill-v0"), np.float32(-1), np.float32(1))
    PPO("MlpPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu").learn(64)


def _run_python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize(
    "env_vars",
    [{"MUJOCO_GL": "glfw"}, {"MUJOCO_GL": "osmesa", "DISPLAY": ":0"}],
    ids=["no-display", "offscreen-gl"],
)
def test_human_render_without_a_display_raises_a_catchable_error(env_vars: dict[str, str]) -> None:
    """In a subprocess: were the check missing, GLFW would abort the process from C."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(env_vars)
    code = """
        import gymnasium as gym
        from gymnasium.error import DependencyNotInstalled
        from gymnasium.utils.env_checker import check_env
        import pouring_env
        try:
            gym.make("PouringSpill-v0", render_mode="human")
        except DependencyNotInstalled as err:
            print("make:", err)
        from pouring_env.sim.pour import SimConfig
        env = gym.make("PouringSpill-v0", only_spill=False, sim_config=SimConfig(max_sim_time_s=0.4))
        try:
            check_env(env.unwrapped)  # the default render check makes a human env too
        except DependencyNotInstalled:
            print("check_env: caught")
        print("alive")
    """
    result = _run_python(code, env)
    assert result.returncode == 0, result.stderr
    assert "make:" in result.stdout and "rgb_array" in result.stdout and "MUJOCO_GL=osmesa" in result.stdout
    assert "check_env: caught" in result.stdout and "alive" in result.stdout


def test_the_viewer_follows_the_current_pour(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every pour compiles a new model: the viewer is reopened on it and synced while it pours."""
    import mujoco.viewer

    opened: list[FakeViewer] = []

    class FakeViewer:
        def __init__(self, model: Any, data: Any) -> None:
            self.model, self.syncs, self.closed = model, 0, False
            opened.append(self)

        def is_running(self) -> bool:
            return not self.closed

        def sync(self) -> None:
            self.syncs += 1

        def close(self) -> None:
            self.closed = True

    monkeypatch.setattr(env_module, "human_render_problem", lambda: None)
    monkeypatch.setattr(mujoco.viewer, "launch_passive", FakeViewer)
    env = PouringSpillEnv(render_mode="human", only_spill=False)
    env.reset(seed=0, options={"params": CHEAP})
    env.step(np.array([1.5, 0.3, 1.3], dtype=np.float32))
    assert len(opened) == 2 and opened[0].model is not opened[1].model
    assert opened[0].closed and not opened[1].closed
    assert opened[1].model is env._last_pour.model and opened[1].syncs > 10  # played live
    env.close()
    assert opened[1].closed


def test_rgb_array_keeps_one_gl_context(monkeypatch: pytest.MonkeyPatch) -> None:
    import mujoco

    made: list[Any] = []
    real = mujoco.GLContext

    def counting(*args: Any) -> Any:
        made.append(args)
        return real(*args)

    monkeypatch.setattr(mujoco, "GLContext", counting)
    env = PouringSpillEnv(render_mode="rgb_array", width=160, height=120, only_spill=False)
    env.reset(seed=0, options={"params": CHEAP})
    a = env.render()
    env.step(np.array([1.5, 0.3, 1.3], dtype=np.float32))
    b, c = env.render(), env.render()
    assert a is not None and b is not None and c is not None and a.shape == (120, 160, 3)
    assert len(made) == 1 and not np.array_equal(a, b)  # one context; frames of each pour
    np.testing.assert_array_equal(b, c)
    env.close()


def test_sb3_subproc_vec_env_with_the_module_id() -> None:
    """SB3's SubprocVecEnv starts workers with forkserver: they import only what the id names."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(
        "pouring_env:PouringSpill-v0",
        n_envs=2,
        vec_env_cls=SubprocVecEnv,
        env_kwargs={"only_spill": False, "max_retries": 1},
        seed=0,
    )
    try:
        obs = venv.reset()
        assert obs.shape == (2, 10)
        obs, _, dones, infos = venv.step(np.tile(venv.action_space.sample(), (2, 1)))
        assert dones.all()  # max_retries=1: every episode ends; SB3 resets in the same step
        assert all("terminal_observation" in i and "is_success" in i for i in infos)
        assert venv.get_attr("pour_count") == [3, 3]  # reset, retry, autoreset: all real pours
    finally:
        venv.close()


def test_gymnasium_async_vector_env_in_spawned_workers() -> None:
    envs = gym.make_vec(
        "pouring_env:PouringSpill-v0",
        num_envs=2,
        vectorization_mode="async",
        vector_kwargs={"context": "spawn"},
        only_spill=False,
        max_retries=1,
    )
    try:
        obs, _ = envs.reset(seed=[0, 1], options={"params": CHEAP})
        assert obs.shape == (2, 10)
        action = np.tile(np.array([1.5, 0.3, 1.2], np.float32), (2, 1))
        _, rew, term, trunc, infos = envs.step(action)
        assert (term | trunc).all() and "is_success" in infos
        # next-step autoreset (Gymnasium's default): this step pours the new first pours, reward 0
        _, rew, *_ = envs.step(action)
        assert (rew == 0).all()
        assert list(envs.get_attr("pour_count")) == [3, 3]
    finally:
        envs.close()
