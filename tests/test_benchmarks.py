"""Quick modes of the benchmarks: the same code as the committed runs, on a few trials."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import calibration, retry_policies, sim_speed


@pytest.mark.slow
def test_retry_benchmark_quick(tmp_path: Path) -> None:
    out = retry_policies.run(
        retry_policies.Args(quick=True, out_dir=tmp_path, policies=("causal-rd", "random-rd"))
    )
    assert set(out["policies"]) == {"causal-rd", "random-rd"}
    for r in out["policies"].values():
        assert r["episodes"] == 4 and 0 <= r["first_retry_success"]["rate"] <= 1
    assert (tmp_path / "results-quick.md").exists() and (tmp_path / "results-quick.png").exists()
    # resuming finds every record and runs no pour
    lines = (tmp_path / "records-quick.jsonl").read_text().splitlines()
    again = retry_policies.run(
        retry_policies.Args(quick=True, out_dir=tmp_path, policies=("causal-rd", "random-rd"))
    )
    assert (tmp_path / "records-quick.jsonl").read_text().splitlines() == lines
    assert again["policies"]["causal-rd"] == out["policies"]["causal-rd"] | {"proposal_time_s": None}


@pytest.mark.slow
def test_calibration_on_fresh_trials(tmp_path: Path) -> None:
    res = calibration.main(calibration.Args(simulate=6, out=tmp_path / "cal.json"))
    assert res["trials"] == 6 and 0 <= res["spill_rate"]["p"] <= 1
    assert json.loads((tmp_path / "cal.json").read_text())["trials"] == 6
    assert (tmp_path / "cal.png").exists()


@pytest.mark.slow
def test_sim_speed_quick(tmp_path: Path) -> None:
    res = sim_speed.main(sim_speed.Args(quick=True, out=tmp_path / "speed.json"))
    assert res["speed_one_core"]["trials"] == 3 and res["speed_one_core"]["pours_per_s"] > 0
    assert res["naive_vs_shipped"]["median_wall_ratio"] > 0
    assert res["convergence"]["trials"] == 4


@pytest.mark.slow
def test_ppo_trains_on_the_env_a_few_steps() -> None:
    import gymnasium as gym
    from stable_baselines3 import PPO

    import pouring_env  # noqa: F401

    env = gym.make("PouringSpill-v0", correct=("rd",), max_retries=2, max_episode_steps=2)
    env = gym.wrappers.RescaleAction(env, np.float32(-1), np.float32(1))
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=4, n_epochs=1, seed=0)
    model.learn(total_timesteps=8)
    action, _ = model.predict(env.observation_space.sample(), deterministic=True)
    assert env.action_space.contains(action)
