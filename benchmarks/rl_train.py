"""Train stable-baselines3 PPO or SAC on ``PouringSpill-v0`` under a recorded simulator budget.

Every env step is a simulated pour (about 1 s on one core here), so the budget is counted in
pours, resets included (``env.unwrapped.pour_count``), and stops training once spent. Episodes
start from the spill scenarios of ``data/train``, the pours the causal agent learned from (the
first pour is simulated again on a new arrangement; when it does not spill, another scenario is
drawn: ``TrainingScenarios``).
Actions are rescaled to [-1, 1] (``RescaleAction``); the agent sets all of RC, FU, RD.

Training runs in chunks of ``chunk`` env steps; after each one the model (and SAC's replay
buffer) is saved atomically with ``state.json`` and a line of ``progress.jsonl`` (pours so far,
episodes, success rate of the chunk's episodes). A killed run continues from the last chunk with
the same command; a larger ``--budget`` continues a finished one. Every chunk is seeded from
(seed, chunk index) and starts from a reset (``start_chunk``), so the agent a command produces
does not depend on how many times it was interrupted. The trained agent is evaluated
by name: ``pouring-spill evaluate rl-ppo-s0@3000 --rl-dir <out-dir> --suite val-design``.

Run: ``python -m benchmarks.rl_train --algo ppo --budget 3000`` (see Args).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
import tyro
from gymnasium.wrappers import RescaleAction
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from tqdm.auto import tqdm

import pouring_env  # noqa: F401  (registers PouringSpill-v0)
from causal_agent.rl import (
    HYPERPARAMETERS,
    model_path,
    run_dir,
    snapshot_path,
)
from pouring_env.dataset import load_dataset
from pouring_env.params import PARAM_NAMES
from pouring_env.seeding import derive_seed
from pouring_env.task import DEFAULT_CHANGE_COST, DEFAULT_MAX_RETRIES, DEFAULT_POUR_COST

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
DEFAULT_DIR = Path("benchmarks/results/rl-v2")


@dataclass
class Args:
    algo: Literal["ppo", "sac"] = "ppo"
    budget: int = 3000
    """simulator calls (pours, resets included) training may spend in all"""
    chunk: int = 256
    """env steps between checkpoints"""
    n_envs: int = 1
    """parallel envs (one process each). Two envs in one run gave 1.2 pours/s on 2 cores (the
    envs wait for each other's pours); two runs side by side with one env each give ~1 each"""
    seed: int = 0
    config: str = "default"
    """hyperparameter set (``HYPERPARAMETERS``); runs of another set live in ``{algo}-{config}-s{seed}``"""
    snapshots: tuple[int, ...] = (1000, 3000, 10000)
    """keep a copy of the model at the first checkpoint at or past each of these pours
    (``model-1000p.zip``...): the points of the learning curve evaluated on data/val"""
    max_retries: int = DEFAULT_MAX_RETRIES
    change_cost: float = DEFAULT_CHANGE_COST
    pour_cost: float = DEFAULT_POUR_COST
    scenarios: Path = Path("data/train")
    out_dir: Path = DEFAULT_DIR
    """checkpoints go to out_dir/{algo}-s{seed}"""


class TrainingScenarios(gym.Wrapper):
    """Start each episode from a scenario drawn from ``scenarios`` (rows of rc, fu, rd, pours
    that spilled in the dataset). The first pour is simulated again on a new arrangement and
    may not spill; then another scenario is drawn (each draw is a pour, counted by the budget),
    so training episodes start from a spill as evaluation episodes do. After ``max_draws``
    clean pours in a row the episode starts from the last one."""

    def __init__(self, env: gym.Env, scenarios: np.ndarray, seed: int, max_draws: int = 20) -> None:
        super().__init__(env)
        self.scenarios = np.asarray(scenarios, dtype=float)
        if self.scenarios.ndim != 2 or self.scenarios.shape[1] != 3 or len(self.scenarios) == 0:
            raise ValueError("scenarios must be a non-empty (n, 3) array of rc, fu, rd")
        self._rng = np.random.default_rng(seed)
        self.max_draws = max_draws

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([seed, 1])
        for _ in range(self.max_draws):
            row = self.scenarios[self._rng.integers(len(self.scenarios))]
            params = dict(zip(PARAM_NAMES, map(float, row), strict=True))
            # the scenario's own pour, once: only_spill would redraw these same parameters
            obs, info = self.env.reset(
                seed=seed, options={**(options or {}), "params": params, "only_spill": False}
            )
            seed = None  # seed the first pour only; the env's generator continues from it
            if info["spilled"]:
                break
        return obs, info


def make_env(
    scenarios: np.ndarray, seed: int, max_retries: int, change_cost: float, pour_cost: float
) -> gym.Env:
    # the module form of the id: it works in SubprocVecEnv's fresh worker processes too
    env = gym.make(
        "pouring_env:PouringSpill-v0", max_retries=max_retries, change_cost=change_cost, pour_cost=pour_cost
    )
    env = TrainingScenarios(env, scenarios, seed)
    env = RescaleAction(env, np.float32(-1.0), np.float32(1.0))
    return Monitor(env)


def _env_factory(scenarios: np.ndarray, seed: int, max_retries: int, change_cost: float, pour_cost: float):
    return lambda: make_env(scenarios, seed, max_retries, change_cost, pour_cost)


def new_model(algo: str, env: VecEnv, seed: int, config: str = "default") -> BaseAlgorithm:
    """A fresh agent with the hyperparameter set ``config`` of ``HYPERPARAMETERS``."""
    if config not in HYPERPARAMETERS[algo]:
        raise ValueError(f"config must be one of {sorted(HYPERPARAMETERS[algo])} for {algo}, got {config!r}")
    hp = HYPERPARAMETERS[algo][config]
    common: dict[str, Any] = {
        "gamma": 0.9,
        "policy_kwargs": {"net_arch": [64, 64]},
        "seed": seed,
        "device": "cpu",
    }
    if algo == "ppo":
        return PPO("MlpPolicy", env, **hp, **common)
    # train_freq 1: one env step between updates (gradient_steps -1: one update per transition)
    return SAC("MlpPolicy", env, buffer_size=20_000, train_freq=1, **hp, **common)


class EpisodeLog(BaseCallback):
    """Collects finished episodes (success = the last pour did not spill) and shows progress."""

    def __init__(self, bar: tqdm, offset: int) -> None:
        """``offset``: the run's pours in earlier chunks minus the envs' own count at this start."""
        super().__init__()
        self.bar, self.offset = bar, offset
        self.episodes: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                self.episodes.append(
                    {
                        "return": float(info["episode"]["r"]),
                        "length": int(info["episode"]["l"]),
                        "success": float(not info["spilled"]),
                    }
                )
        # the bar counts pours, resets included, as the budget does
        pours = self.offset + sum(self.training_env.get_attr("pour_count"))
        if pours > self.bar.n:
            self.bar.update(pours - self.bar.n)
        return True


CHUNK_TAG = 53
"""Seed tag of a training chunk (``pouring_env.seeding``)."""


def start_chunk(model: BaseAlgorithm, seed: int, chunk: int) -> None:
    """Make chunk ``chunk`` of a run a function of the checkpoint and (seed, chunk) alone, so a
    run gives the same agent whether it ran in one go or was killed and resumed: torch, numpy
    and the action space are seeded from ``derive_seed(seed, chunk, CHUNK_TAG)``, the envs too
    (env i with that seed + i), and the chunk starts from a fresh reset (an episode running
    at a chunk boundary is cut there, as it is by a restart)."""
    chunk_seed = derive_seed(seed, chunk, CHUNK_TAG)
    model.set_random_seed(chunk_seed)  # also seeds model.env (venv.seed)
    model._last_obs = None  # SB3's _setup_learn then resets the envs


def _save(model: BaseAlgorithm, algo_dir: Path, state: dict[str, Any]) -> None:
    """Checkpoint a chunk so that a kill at any moment leaves a consistent one: the model (and
    SAC's replay buffer) go to files named for the chunk, then ``state.json``, which names them,
    is replaced atomically; only then are the previous chunk's files removed. Until the state
    is replaced it still names the previous, complete checkpoint."""
    c = state["chunks"]
    files = {"model_file": f"model-c{c}.zip"}
    if isinstance(model, SAC):
        files["buffer_file"] = f"replay-c{c}.pkl"
    tmp = algo_dir / "model.tmp.zip"
    model.save(tmp)
    os.replace(tmp, algo_dir / files["model_file"])
    if isinstance(model, SAC):
        tmpb = algo_dir / "replay.tmp.pkl"
        model.save_replay_buffer(tmpb)
        os.replace(tmpb, algo_dir / files["buffer_file"])
    state.update(files)
    _write_state(algo_dir, state)
    for old in [*algo_dir.glob("model-c*.zip"), *algo_dir.glob("replay-c*.pkl"), algo_dir / "model.zip"]:
        if old.name not in files.values() and old.exists():
            old.unlink()
    legacy_buffer = algo_dir / "replay_buffer.pkl"
    if legacy_buffer.exists() and "buffer_file" in files:
        legacy_buffer.unlink()


def _write_state(algo_dir: Path, state: dict[str, Any]) -> None:
    tmps = algo_dir / "state.tmp.json"
    tmps.write_text(json.dumps(state, indent=2) + "\n")
    os.replace(tmps, algo_dir / "state.json")


def train(args: Args) -> dict[str, Any]:
    if args.budget < 1 or args.chunk < 1 or args.n_envs < 1:
        raise ValueError("budget, chunk and n_envs must be >= 1")
    algo_dir = run_dir(args.out_dir, args.algo, args.seed, args.config)
    algo_dir.mkdir(parents=True, exist_ok=True)
    state_path = algo_dir / "state.json"
    state: dict[str, Any] = (
        json.loads(state_path.read_text())
        if state_path.exists()
        else {"algo": args.algo, "pours": 0, "steps": 0, "episodes": 0, "wall_s": 0.0, "chunks": 0}
    )
    if state.get("n_envs", args.n_envs) != args.n_envs:
        raise ValueError(
            f"n_envs must stay {state['n_envs']} to resume {algo_dir} (the replay buffer and "
            f"rollouts are per env), got {args.n_envs}; use another --out-dir for a new run"
        )
    state["n_envs"] = args.n_envs
    if state["pours"] >= args.budget:
        print(f"{args.algo}: budget {args.budget} already spent ({state['pours']} pours)")
        return state
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the pours are the work; torch's own threads would only contend
    df = load_dataset(args.scenarios)
    scenarios = df.loc[df["spilled"], list(PARAM_NAMES)].to_numpy()
    # the wrappers' own seeds only matter until the first chunk reseeds everything
    fns = [
        _env_factory(scenarios, args.seed * 1000 + i, args.max_retries, args.change_cost, args.pour_cost)
        for i in range(args.n_envs)
    ]
    if state_path.exists() and state["pours"] < args.budget and not model_path(algo_dir, state).exists():
        raise SystemExit(
            f"{algo_dir} has no checkpoint {state.get('model_file')} to continue from (the repository keeps "
            "only the final snapshots of published runs, not their checkpoints or replay buffers): "
            "train into another --out-dir"
        )
    venv: VecEnv = SubprocVecEnv(fns) if args.n_envs > 1 else DummyVecEnv(fns)
    cls = ALGOS[args.algo]
    if state_path.exists() and model_path(algo_dir, state).exists():
        model = cls.load(model_path(algo_dir, state), env=venv, device="cpu")
        buffer = algo_dir / state.get("buffer_file", "replay_buffer.pkl")
        if isinstance(model, SAC) and buffer.exists():
            model.load_replay_buffer(buffer)
    else:
        model = new_model(args.algo, venv, args.seed, args.config)
    bar = tqdm(total=args.budget, initial=state["pours"], desc=f"{args.algo} pours", unit="pour")
    progress = algo_dir / "progress.jsonl"
    try:
        while state["pours"] < args.budget:
            start_chunk(model, args.seed, state["chunks"])
            pours_before = sum(venv.get_attr("pour_count"))
            log = EpisodeLog(bar, state["pours"] - pours_before)
            t0 = time.perf_counter()
            model.learn(
                total_timesteps=args.chunk, reset_num_timesteps=False, callback=log, progress_bar=False
            )
            pours = sum(venv.get_attr("pour_count")) - pours_before
            eps = log.episodes
            state["pours"] += pours
            state["steps"] = int(model.num_timesteps)
            state["episodes"] += len(eps)
            state["wall_s"] += time.perf_counter() - t0
            state["chunks"] += 1
            state["args"] = {k: str(v) for k, v in asdict(args).items()}
            line = {
                "chunk": state["chunks"],
                "pours": state["pours"],
                "steps": state["steps"],
                "episodes": len(eps),
                "success_rate": float(np.mean([e["success"] for e in eps])) if eps else None,
                "mean_return": float(np.mean([e["return"] for e in eps])) if eps else None,
                "mean_length": float(np.mean([e["length"] for e in eps])) if eps else None,
                "wall_s": state["wall_s"],
            }
            _save(model, algo_dir, state)
            for mark in args.snapshots:
                snap = snapshot_path(algo_dir, mark)
                if state["pours"] >= mark and not snap.exists():
                    # its state first, the model last: the model's presence marks a complete
                    # snapshot, so a kill in between leaves one that the next chunk writes again
                    tmp_state = algo_dir / "snapshot.tmp.json"
                    tmp_state.write_text(json.dumps(state, indent=2) + "\n")
                    os.replace(tmp_state, snap.with_suffix(".json"))
                    shutil.copyfile(model_path(algo_dir, state), algo_dir / "snapshot.tmp.zip")
                    os.replace(algo_dir / "snapshot.tmp.zip", snap)
            with progress.open("a") as f:  # after the checkpoint: a line means a saved chunk
                f.write(json.dumps(line) + "\n")
            bar.set_postfix(success=line["success_rate"])
    finally:
        bar.close()
        venv.close()
        torch.set_num_threads(threads)
    plot_progress(args.out_dir)
    return state


def plot_progress(out_dir: Path = DEFAULT_DIR) -> Path:
    """Training curves of every run under ``out_dir``: the success rate of each chunk's episodes
    (within ``max_retries`` retries, on training scenarios) against the pours spent so far."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    for progress in sorted(out_dir.glob("*/progress.jsonl")):
        lines = [json.loads(x) for x in progress.read_text().splitlines() if x.strip()]
        done = [x for x in lines if x["success_rate"] is not None]
        if done:
            pours = [x["pours"] for x in done]
            ax.plot(pours, [x["success_rate"] for x in done], "o-", label=progress.parent.name)
            bx.plot(pours, [x["mean_return"] for x in done], "o-", label=progress.parent.name)
    for axis in (ax, bx):
        axis.set_xlabel("simulator calls spent on training (pours, resets included)")
        axis.grid(alpha=0.3)
        axis.legend()
    ax.set_ylabel("episode success rate in the chunk")
    ax.set_ylim(0, 1.02)
    bx.set_ylabel("mean episode return")
    fig.tight_layout()
    path = out_dir / "progress.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    train(tyro.cli(Args))
