"""RL given the causal agent's information: the training pours relabelled as v1 transitions
(``causal_agent.rl.relabel``), the offline stage of a run, and v1's history observation."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from causal_agent.policies import Context, make_policy, parse_policy_name
from causal_agent.rl import CONFIGS, load_policy
from causal_agent.rl.relabel import Offline, relabelled
from causal_agent.rl.training import Run, restore_snapshot, train
from pouring_env.dataset import load_dataset
from pouring_env.envs import ScenarioBank
from pouring_env.params import PARAM_NAMES, RV_MAX, from_unit
from pouring_env.task import (
    HISTORY_FIELDS,
    OBSERVATION_FIELDS,
    TASK_REWARD,
    PastPour,
    history_slots,
    observation_size,
)

SMALL = {"transitions": 400, "gradient_steps": 20, "dataset": "val"}
"""An offline stage of a few hundred relabelled transitions and updates: the loop, not learning."""
TINY = {"batch_size": 8, "policy_kwargs": {"net_arch": [8]}, "offline": SMALL}


@pytest.fixture(scope="module")
def pours():
    return load_dataset("val")


def test_relabelled_transitions_are_the_recorded_pours_accounted_as_v1_accounts_them(pours) -> None:
    bank = ScenarioBank.from_dataset("val")
    data = relabelled(pours, bank, 300, seed=3)
    assert len(data) == 300 and data.obs.shape == (300, len(OBSERVATION_FIELDS))
    again = relabelled(pours, bank, 300, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip(data, again, strict=True))  # a function of the seed
    assert not np.array_equal(relabelled(pours, bank, 300, seed=4).action, data.action)
    assert np.abs(data.action).max() <= 1.0
    table = pours[list(PARAM_NAMES)].to_numpy(float)
    starts = bank.rows[list(PARAM_NAMES)].to_numpy(float)
    for i in range(len(data)):
        o, n, a = data.obs[i], data.next_obs[i], data.action[i]
        poured = np.array([from_unit(p, a[k]) for k, p in enumerate(PARAM_NAMES)])
        assert np.allclose(n[3:6], poured, atol=1e-5)  # the next observation's last pour is the action
        j = int(np.argmin(np.abs(table - poured).sum(1)))  # the recorded pour behind the action
        assert np.abs(table[j] - poured).max() < 1e-5
        assert bool(n[6]) == bool(pours["spilled"].iloc[j]) and n[8] == pytest.approx(
            min(pours["rv"].iloc[j], RV_MAX)
        )
        spilled = bool(n[6])
        change = np.sum(np.abs(poured - o[:3]) / np.array([1.5, 0.7, 1.0]))
        assert data.reward[i] == pytest.approx(TASK_REWARD(spilled, change), abs=1e-4)
        assert n[9] == o[9] - 1  # one retry fewer
        assert data.done[i] == (not spilled or n[9] == 0)  # v1's ends: no spill, or the last retry
        if not data.done[i] and i + 1 < len(data):
            assert np.array_equal(data.obs[i + 1], n)  # the episode goes on from there
        elif i + 1 < len(data):
            first = data.obs[i + 1]
            assert first[9] == 5 and first[6] == 1.0 and np.array_equal(first[:3], first[3:6])
            assert np.abs(starts - first[:3]).sum(1).min() < 1e-5  # a spill of the bank
    with pytest.raises(ValueError, match="observation must be one of"):
        relabelled(pours, bank, 10, seed=0, observation="full")
    with pytest.raises(ValueError, match="n must be >= 1"):
        relabelled(pours, bank, 0, seed=0)


def test_the_history_observation_holds_every_earlier_pour_in_env_and_policy_alike(pours) -> None:
    history = relabelled(pours, ScenarioBank.from_dataset("val"), 200, seed=1, observation="history")
    assert history.obs.shape[1] == observation_size(5, "history") == 10 + 5 * len(HISTORY_FIELDS)
    for i in range(len(history)):
        o, n = history.obs[i], history.next_obs[i]
        filled = int(n[10:].reshape(5, -1)[:, -1].sum())
        assert filled == 5 - int(n[9])  # one slot per earlier pour: the first, then the failed retries
        assert np.array_equal(n[10 : 10 + 6 * (filled - 1)], o[10 : 10 + 6 * (filled - 1)])
        assert np.allclose(n[10 + 6 * (filled - 1) : 10 + 6 * filled][:3], o[3:6])  # the last pour moved in
    env = gym.make("pouring_env:PouringSpill-v1", scenarios="val", observation="history")
    obs, _ = env.reset(seed=0, options={"scenario": 3})
    assert env.observation_space.contains(obs) and not obs[10:].any()
    obs, *_ = env.step(np.array([0.9, -0.9, 0.9], dtype=np.float32))  # one pour
    episode = env.unwrapped._episode
    assert np.array_equal(obs, episode.failed_trial().to_observation(5, "history"))
    assert obs[10:16].tolist() == pytest.approx([*obs[:3], episode.history[0].rv, 1.0, 1.0])
    with pytest.raises(ValueError, match="observation must be one of"):
        gym.make("pouring_env:PouringSpill-v1", observation="all")
    with pytest.raises(ValueError, match="at most 5 earlier pours"):
        history_slots([PastPour(1.0, 0.5, 1.0, 0.5, True)] * 6, 5)


def test_an_offline_run_learns_before_its_first_pour_and_a_clone_redoes_it(tmp_path: Path) -> None:
    run = Run("td3", "relabel-history", 0, 0, out_dir=tmp_path, hyperparameters=TINY)
    state = train(run, progress=False)
    assert state["steps"] == state["pours"] == 0 and state["offline"]["transitions"] == 400
    assert state["offline"]["gradient_steps"] == 20 and state["offline"]["cpu_ms_per_update"] > 0
    assert (run.dir / "model-0p.zip").exists() and json.loads((run.dir / "model-0p.json").read_text())[
        "steps"
    ] == 0
    policy = load_policy("td3", 0, tmp_path, "relabel-history", snapshot=0)
    assert policy.name == "rl-td3-relabel-history-s0-0p" and policy.observation == "history"
    assert policy.info.training_pours == len(load_dataset("val"))  # the relabelled pours count
    state = train(replace(run, steps=4, chunk=2), progress=False)
    assert state["steps"] == state["pours"] == 4
    # a clone (no checkpoint): the offline stage redone, then the chunks replayed, bit for bit
    clone = tmp_path / "clone"
    shutil.copytree(run.dir, clone / run.dir.name, ignore=shutil.ignore_patterns("model-c*", "replay-c*"))
    state = train(replace(run, steps=6, chunk=2, out_dir=clone), progress=False)
    assert (
        state["steps"] == 6 and state["rebuilds"][0]["drifted_steps"] == 0 and state.get("repoured", 0) == 0
    )
    with pytest.raises(ValueError, match="steps must be >= 1"):
        Run("sac", "pendulum", 0, 0)


def test_a_snapshot_a_clone_lacks_is_made_again_from_the_records(tmp_path: Path) -> None:
    """A stop loses ignored model files: the offline policy (0 pours) and a later snapshot come
    back bit for bit from the run's seed and records, their state files untouched (so their
    recorded episodes still pair with them)."""
    import torch
    from stable_baselines3 import TD3

    run = Run("td3", "relabel", 0, 4, chunk=2, out_dir=tmp_path, snapshots=(2,), hyperparameters=TINY)
    train(run, progress=False)
    weights = {m: TD3.load(run.dir / f"model-{m}p.zip").policy.state_dict() for m in (0, 2)}
    meta = {m: (run.dir / f"model-{m}p.json").read_text() for m in (0, 2)}
    for m in (0, 2):
        (run.dir / f"model-{m}p.zip").unlink()
    for f in [*run.dir.glob("model-c*.zip"), *run.dir.glob("replay-c*.pkl")]:
        f.unlink()
    for m in (0, 2):
        path = restore_snapshot(run, m, progress=False)
        again = TD3.load(path).policy.state_dict()
        assert all(torch.equal(weights[m][k], again[k]) for k in again), m
        assert (run.dir / f"model-{m}p.json").read_text() == meta[m]
    with pytest.raises(FileNotFoundError, match="no snapshot at 3 pours"):
        restore_snapshot(run, 3)


def test_relabelled_sets_and_their_names() -> None:
    for algo in ("sac", "td3", "tqc"):
        for config in ("relabel", "relabel-history", "relabel-utd5", "relabel-history-utd20"):
            run = Run(algo, config)
            assert run.offline == Offline(**CONFIGS[algo][config]["offline"])
            assert run.observation == ("history" if "history" in config else "last")
            assert "offline" not in run.sb3_kwargs() and "observation" not in run.sb3_kwargs()
    assert Run("sac", "relabel-utd20").sb3_kwargs()["gradient_steps"] == 20
    spec = parse_policy_name("rl-tqc-relabel-history-utd5-s2@3000").rl
    assert spec is not None and (spec.algo, spec.config, spec.seed, spec.snapshot) == (
        "tqc",
        "relabel-history-utd5",
        2,
        3000,
    )
    assert parse_policy_name("rl-sac-pendulum-s0@2000").rl.config == "pendulum"  # type: ignore[union-attr]
    with pytest.raises(FileNotFoundError, match="train it: pouring-spill train-rl --algo td3"):
        make_policy("rl-td3-relabel-s0@0", Context(rl_dir=Path("/nonexistent")))


def test_a_buffer_of_several_envs_stores_each_relabelled_transition_once() -> None:
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from causal_agent.rl.relabel import Transitions, fill

    k = np.arange(6, dtype=np.float32)[:, None]
    data = Transitions(k, k + 10, np.zeros((6, 1), np.float32), k[:, 0], np.zeros(6, np.float32))
    box = spaces.Box(-100, 100, (1,), np.float32)
    buffer = ReplayBuffer(30, box, box, n_envs=3)
    fill(buffer, data)
    assert buffer.pos == 2  # two adds of three, not six adds broadcast to every env
    assert sorted(buffer.observations[:2].ravel()) == list(range(6))  # each transition once
    np.testing.assert_array_equal(buffer.rewards[:2].ravel(), buffer.observations[:2].ravel())
    with pytest.raises(ValueError, match="do not divide among the buffer's 4 envs"):
        fill(ReplayBuffer(40, box, box, n_envs=4), data)


def test_runs_and_named_policies_read_the_packages_pours_from_a_cwd_holding_train(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run records its bank and offline dataset by name ("train"), and a budget policy's name
    (greedy-v2~300) means a model of the shipped pours: from a cwd holding a dataset called
    train/, the resets, the bank's record, the relabelled pours and the budget pours are still
    the package's."""
    from causal_agent.policies import training_pours
    from causal_agent.rl import training as rl_training
    from causal_agent.rl.relabel import offline_transitions
    from pouring_env.dataset import generate
    from pouring_env.paths import data_root

    generate(2, seed=5, out=tmp_path / "train", workers=1, progress=False)
    monkeypatch.chdir(tmp_path)
    assert len(load_dataset("train")) == 2  # by name elsewhere, the cwd's dataset is the user's
    run = Run("sac", "relabel", hyperparameters={"offline": {**SMALL, "dataset": "train"}})
    assert rl_training._bank(run) == {"dataset": "train", "spills": 2574, "pours": 6000}
    env = rl_training.make_env(run.scenarios, 5)
    env.reset(seed=0)
    assert len(env.unwrapped.bank) == 2574
    env.close()
    by_name = offline_transitions(Offline(transitions=50, gradient_steps=1, dataset="train"), 0)
    by_path = offline_transitions(
        Offline(transitions=50, gradient_steps=1, dataset=str(data_root() / "train")), 0
    )
    assert len(by_name.reward) == 50
    shipped = load_dataset(data_root() / "train").sort_values("trial").head(100)
    assert training_pours(100)["trial"].tolist() == shipped["trial"].tolist()  # the cwd's has 2
    for a, b in zip(by_name, by_path, strict=True):
        np.testing.assert_array_equal(a, b)
