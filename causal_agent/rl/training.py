"""Training stable-baselines3 agents on ``PouringSpill-v1`` under a budget of retry steps,
chunked and resumable (the ``rl`` extra).

On v1 a reset draws a recorded spill (``ScenarioBank``) and costs no pour, so every env step is
one simulated pour and the budget is counted in retry steps. A run trains in chunks of
``chunk`` steps; after each one the model (and SAC's replay buffer) is saved atomically with
``state.json`` and a line of ``progress.jsonl`` (steps so far, the chunk's episodes, success
rate and mean return). A killed run continues from its last chunk with the same call; a larger
``steps`` continues a finished one. Each chunk is seeded from (seed, chunk index) and starts from
a reset (``start_chunk``), so a run gives the same agent however often it was interrupted.
The checkpoints (``model-c<k>.zip``, ``replay-c<k>.pkl``) are not committed; each chunk also
writes its pours as records (``pours/c<k>.jsonl.gz``, ``causal_agent.rl.replay``), which are, and
from which a clone without the checkpoint rebuilds the same agent (``rebuild``) and trains on:
a run of 50,000 steps goes on across sessions without a replay buffer in the repository.
Snapshots (``model-<steps>p.zip``, the pours in the name: on v1 they are the steps) are kept at
``snapshots`` and load by name: ``rl-ppo-sb3-s0@2000`` with ``Context(rl_dir=...)``.

Written by hand on SB3's ``learn``: SB3 saves models and buffers but has no resumable,
seed-per-chunk training loop, which a run that lasts hours on two cores needs.
"""

from __future__ import annotations

import copy
import fcntl
import json
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from tqdm.auto import tqdm

from causal_agent.rl import (
    CHUNK_STEPS,
    CONFIGS,
    RUN_KEYS,
    SNAPSHOTS,
    TRAIN_DIR,
    algorithms,
    model_path,
    run_dir,
    snapshot_path,
)
from causal_agent.rl.relabel import Offline, fill, offline_transitions
from causal_agent.rl.replay import (
    PourRecorder,
    ReplayDiverged,
    ReplayVecEnv,
    chunk_path,
    read_chunk,
    refill_buffer,
    write_chunk,
)
from pouring_env.dataset import MANIFEST
from pouring_env.envs import ScenarioBank
from pouring_env.paths import shipped_dir
from pouring_env.provenance import atomic_write
from pouring_env.seeding import derive_seed
from pouring_env.task import DEFAULT_MAX_RETRIES, TASK_REWARD

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3, **algorithms(contrib_only=True)}
ENV_ID = "pouring_env:PouringSpill-v1"
WORLD_ENV_ID = "pouring_env:PouringSpill-v2"
"""The env of a domain-randomized run's worlds (``Run.worlds``)."""
"""The module form of the id: it works in SubprocVecEnv's fresh worker processes too."""

BANK = "train"
"""The dataset whose spills the runs' resets draw from by default (the protocol's)."""

CHUNK_TAG = 53
"""Seed tag of a training chunk (``pouring_env.seeding``)."""


@dataclass(frozen=True)
class Run:
    """One training run: an algorithm, a hyperparameter set of ``CONFIGS`` and a seed.

    Attributes:
        algo: ``ppo``, ``sac``, ``td3`` or ``tqc`` (``ALGOS``).
        config: A set of ``CONFIGS[algo]``.
        seed: The run's seed (model, envs, every chunk).
        steps: Retry steps to train for in all (continues a run that has fewer).
        chunk: Retry steps between checkpoints (a multiple of PPO's ``n_steps``).
        n_envs: Parallel envs (one process each when > 1); fixed for the life of a run. A
            domain-randomized run (its set's ``worlds``) has one per world: the default 1 is
            taken to mean that number.
        snapshots: Keep a copy of the model at these retry steps.
        out_dir: Runs live in ``out_dir/<algo>-<config>-s<seed>``.
        scenarios: The dataset whose spills the episodes start from (its pours are the bank's cost):
            a shipped name means the package's pours whatever the cwd holds (``shipped_dir``), so
            the name a run records means one dataset; a dataset of one's own goes by another path.
        max_retries: Retries per episode.
    """

    algo: str
    config: str
    seed: int = 0
    steps: int = 2000
    chunk: int = CHUNK_STEPS
    n_envs: int = 1
    snapshots: tuple[int, ...] = SNAPSHOTS
    out_dir: Path = TRAIN_DIR
    scenarios: str = BANK
    max_retries: int = DEFAULT_MAX_RETRIES
    hyperparameters: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {self.algo!r}")
        if self.config not in CONFIGS[self.algo]:
            raise ValueError(
                f"config must be one of {sorted(CONFIGS[self.algo])} for {self.algo}, got {self.config!r}"
            )
        for name in ("steps", "chunk", "n_envs", "max_retries"):
            # steps 0: the offline stage alone, for a run that has one
            least = 0 if name == "steps" and self.offline is not None else 1
            if getattr(self, name) < least:
                raise ValueError(f"{name} must be >= {least}, got {getattr(self, name)}")
        if self.worlds is not None:
            from pouring_env.worlds import get_world

            for w in self.worlds:
                get_world(w)  # a clear error for a name that is no world
            if self.n_envs == 1:  # the default: one env per world
                object.__setattr__(self, "n_envs", len(self.worlds))  # frozen: set once, here
            if self.n_envs != len(self.worlds):
                raise ValueError(
                    f"n_envs must be the number of worlds ({len(self.worlds)}: one env per world), "
                    f"got {self.n_envs}"
                )
        n_steps = self.kwargs().get("n_steps")
        if self.algo == "ppo" and n_steps is not None and self.chunk % (n_steps * self.n_envs):
            raise ValueError(
                f"chunk must be a multiple of n_steps * n_envs = {n_steps * self.n_envs} for this PPO set "
                f"(a chunk ends on a rollout boundary), got {self.chunk}"
            )

    def kwargs(self) -> dict[str, Any]:
        """The run's set (``hyperparameters`` override it): SB3 keyword arguments and the run's own
        keys (``RUN_KEYS``); a deep copy, since SB3 writes into the ``policy_kwargs`` it is given
        (``use_sde``)."""
        return copy.deepcopy({**CONFIGS[self.algo][self.config], **self.hyperparameters})

    def sb3_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of the SB3 class: ``kwargs`` less ``RUN_KEYS``, a Gaussian action
        noise of the given scale where the set names one (``action_noise``: TD3's exploration)."""
        kw = {k: v for k, v in self.kwargs().items() if k not in RUN_KEYS}
        noise = self.kwargs().get("action_noise")
        if noise is not None:
            kw["action_noise"] = NormalActionNoise(np.zeros(3), float(noise) * np.ones(3))
        return kw

    @property
    def observation(self) -> str:
        """The env's observation (``pouring_env.task.OBSERVATIONS``; the set's, default ``"last"``)."""
        return str(self.kwargs().get("observation", "last"))

    @property
    def worlds(self) -> tuple[str, ...] | None:
        """The worlds of domain randomization, one env each (the set's ``worlds``; None: v1 in
        the shipped world)."""
        worlds = self.kwargs().get("worlds")
        return tuple(worlds) if worlds else None

    @property
    def offline(self) -> Offline | None:
        """What the run learns before its first pour (the set's ``offline``; None: nothing)."""
        return Offline.from_dict(self.kwargs().get("offline"))

    @property
    def dir(self) -> Path:
        return run_dir(self.out_dir, self.algo, self.seed, self.config)


def make_env(
    scenarios: str, max_retries: int, observation: str = "last", world: str | None = None
) -> gym.Env:
    """A v1 env with the task's reward, its episodes recorded by SB3's ``Monitor``; with a
    ``world``, ``PouringSpill-v2`` in it, resetting from that world's shipped pours."""
    if world is not None:
        return Monitor(gym.make(WORLD_ENV_ID, world=world, max_retries=max_retries, observation=observation))
    bank = str(shipped_dir(scenarios))  # the name the run records: never a cwd folder of that name
    return Monitor(gym.make(ENV_ID, max_retries=max_retries, scenarios=bank, observation=observation))


def _env_factory(
    scenarios: str, max_retries: int, observation: str = "last", world: str | None = None
) -> Callable[[], gym.Env]:
    return lambda: make_env(scenarios, max_retries, observation, world)


def new_model(run: Run, env: VecEnv) -> BaseAlgorithm:
    """A fresh agent with the run's hyperparameters; with an offline stage (``Run.offline``),
    its replay buffer filled with the relabelled training pours and trained on them
    (``pretrain``), a function of the run's seed."""
    model = ALGOS[run.algo]("MlpPolicy", env, seed=run.seed, device="cpu", **run.sb3_kwargs())
    if run.offline is not None:
        pretrain(model, run)
    return model


OFFLINE_TAG = 61
"""Seed tag of a run's offline updates (``pouring_env.seeding``)."""


def fill_offline(model: BaseAlgorithm, run: Run) -> int:
    """Put the run's relabelled transitions into ``model``'s replay buffer (first, in order: a
    rebuild puts them back before the chunks' records); returns how many."""
    offline = run.offline
    if offline is None:
        return 0
    if not isinstance(model, OffPolicyAlgorithm):
        raise ValueError(f"an offline stage needs an off-policy learner with a replay buffer, not {run.algo}")
    data = offline_transitions(offline, run.seed, run.max_retries, run.observation)
    fill(model.replay_buffer, data)
    return len(data)


def pretrain(model: BaseAlgorithm, run: Run) -> dict[str, Any]:
    """The offline stage: the relabelled transitions into the buffer, then ``gradient_steps``
    updates on them (SB3's ``train``; no pour, ``num_timesteps`` stays 0). Returns its cost."""
    offline = run.offline
    assert offline is not None and isinstance(model, OffPolicyAlgorithm)
    t0 = time.perf_counter()
    n = fill_offline(model, run)
    filled = time.perf_counter() - t0
    model.set_logger(configure(None, []))  # train() logs; learn() sets its own logger later
    model.set_random_seed(derive_seed(run.seed, OFFLINE_TAG))
    t1, c1 = time.perf_counter(), time.process_time()
    model.train(gradient_steps=offline.gradient_steps, batch_size=model.batch_size)
    wall, cpu = time.perf_counter() - t1, time.process_time() - c1
    return {
        "transitions": n, "gradient_steps": offline.gradient_steps, "dataset": offline.dataset,
        "pours": bank_pours(offline.dataset),
        "fill_wall_s": filled, "train_wall_s": wall, "train_cpu_s": cpu,
        "cpu_ms_per_update": 1000 * cpu / offline.gradient_steps,
    }  # fmt: skip


class EpisodeLog(BaseCallback):
    """Collects finished episodes (success: the last pour did not spill) and shows progress."""

    def __init__(self, bar: tqdm) -> None:
        super().__init__()
        self.bar = bar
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
        self.bar.update(self.training_env.num_envs)
        return True


def start_chunk(model: BaseAlgorithm, seed: int, chunk: int) -> None:
    """Make chunk ``chunk`` of a run a function of the checkpoint and (seed, chunk) alone: torch,
    numpy, the action space and the envs are seeded from ``derive_seed(seed, chunk, CHUNK_TAG)``
    and the chunk starts from a fresh reset (an episode running at a chunk boundary is cut
    there, as it is by a restart)."""
    model.set_random_seed(derive_seed(seed, chunk, CHUNK_TAG))  # also seeds model.env (venv.seed)
    model._last_obs = None  # SB3's _setup_learn then resets the envs


def _write_state(algo_dir: Path, state: dict[str, Any]) -> None:
    text = json.dumps(state, indent=2) + "\n"
    atomic_write(algo_dir / "state.json", lambda tmp: tmp.write_text(text))


def _save(model: BaseAlgorithm, algo_dir: Path, state: dict[str, Any]) -> None:
    """Checkpoint a chunk so that a kill at any moment leaves a consistent one: the model (and
    SAC's replay buffer) go to files named for the chunk, then ``state.json``, which names them,
    is replaced atomically; only then are the previous chunk's files removed."""
    c = state["chunks"]
    files = {"model_file": f"model-c{c}.zip"}
    if isinstance(model, OffPolicyAlgorithm):
        files["buffer_file"] = f"replay-c{c}.pkl"
    atomic_write(algo_dir / files["model_file"], model.save)
    if isinstance(model, OffPolicyAlgorithm):
        atomic_write(algo_dir / files["buffer_file"], model.save_replay_buffer)
    state.update(files)
    _write_state(algo_dir, state)
    for old in [*algo_dir.glob("model-c*.zip"), *algo_dir.glob("replay-c*.pkl")]:
        if old.name not in files.values():
            old.unlink()


def _keep_snapshots(algo_dir: Path, state: dict[str, Any], marks: Sequence[int]) -> None:
    text = json.dumps(state, indent=2) + "\n"
    for mark in marks:
        snap = snapshot_path(algo_dir, mark)
        if state["steps"] >= mark and not snap.exists():
            # its state first, the model last: the model's presence marks a complete snapshot
            atomic_write(snap.with_suffix(".json"), lambda tmp: tmp.write_text(text))
            atomic_write(snap, lambda tmp: shutil.copyfile(model_path(algo_dir, state), tmp))


def _without_sb3_additions(hyperparameters: dict[str, Any]) -> dict[str, Any]:
    """A run's recorded hyperparameters less what SB3 itself wrote into them: runs started before
    ``Run.kwargs`` copied its dict recorded SAC's ``policy_kwargs`` with SB3's ``use_sde`` added."""
    h = copy.deepcopy(hyperparameters)
    pk = h.get("policy_kwargs")
    if isinstance(pk, dict) and pk.get("use_sde") == h.get("use_sde", False):
        pk.pop("use_sde")
    return h


def trained_with(state: dict[str, Any]) -> dict[str, Any]:
    """The settings a run trained with, from its state (or a snapshot's): as ``Run``'s
    ``hyperparameters``, they make the run as it was, whatever its set says now."""
    return _without_sb3_additions(state.get("hyperparameters", {}))


def _bank(run: Run) -> dict[str, Any]:
    """The spills the run's episodes start from and the pours they cost: its bank, or with
    ``worlds`` each world's (``PouringSpill-v2``'s ``world_bank``)."""
    from pouring_env.envs.pouring_spill_v2 import world_bank

    def one(dataset: str) -> dict[str, Any]:
        return {
            "dataset": dataset,
            "spills": len(ScenarioBank.from_dataset(shipped_dir(dataset))),
            "pours": bank_pours(dataset),
        }

    if run.worlds is None:
        return one(run.scenarios)
    banks = {w: world_bank(w) for w in run.worlds}
    missing = [w for w, b in banks.items() if b is None]
    if missing:
        raise ValueError(f"worlds {missing} ship no pours to reset from (pouring_env/data/worlds/<w>/train)")
    return {"worlds": {w: one(str(b)) for w, b in banks.items()}}


def bank_pours(scenarios: str) -> int:
    """The pours simulated to find the bank's spills: every pour of its dataset (a shipped name:
    the package's, as the run's resets read it)."""
    return int(json.loads((shipped_dir(scenarios) / MANIFEST).read_text())["n"])


def chunk_steps(algo_dir: Path) -> list[int]:
    """Retry steps of each chunk a run has finished (its ``progress.jsonl``, one line a chunk)."""
    path = algo_dir / "progress.jsonl"
    totals = [json.loads(line)["steps"] for line in path.read_text().splitlines()] if path.exists() else []
    return [b - a for a, b in zip([0, *totals], totals, strict=False)]


class RebuildMismatch(RuntimeError):
    """A rebuilt agent differs from the snapshot the run kept at the same step."""


WEIGHT_ATOL = 1e-5
"""How far a rebuilt agent's weights may be from the snapshot at the same step and still be that
agent, by float rounding (a PPO rebuilt on another CPU was 1.2e-6 from its snapshots, measured);
one update moves them ~1e-4 and more."""


def _policy_gap(model: BaseAlgorithm, snapshot: Path) -> float:
    """The largest difference between ``model``'s weights and the snapshot's (inf: other shapes)."""
    kept = ALGOS[type(model).__name__.lower()].load(snapshot, device="cpu").policy.state_dict()
    now = model.policy.state_dict()
    if kept.keys() != now.keys() or any(kept[k].shape != now[k].shape for k in kept):
        return float("inf")
    return max((float((kept[k].double() - now[k].double()).abs().max()) for k in kept), default=0.0)


def _snapshots_at_chunks(algo_dir: Path, ends: Sequence[int]) -> dict[int, Path]:
    """The run's snapshots by the number of chunks finished when each was copied (its ``.json``);
    a snapshot whose state disagrees with the chunks' end steps ``ends`` (``progress.jsonl``) is
    not used."""
    found: dict[int, Path] = {}
    for snap in algo_dir.glob("model-*p.zip"):
        meta = snap.with_suffix(".json")
        if not meta.exists():
            continue
        kept = json.loads(meta.read_text())
        chunks = kept.get("chunks", 0)
        if 0 < chunks <= len(ends) and ends[chunks - 1] == kept.get("steps"):
            found[chunks] = snap
    return found


def kept_buffer(model: BaseAlgorithm, run: Run, steps: int | None = None) -> int:
    """Fill ``model``'s replay buffer with what ``run``'s buffer held after ``steps`` retry steps
    (None: all it trained): its offline transitions, then the recorded transitions of every chunk
    that ended by then (``refill_buffer``, no gradient step). For fine-tuning a snapshot online
    with its buffer kept (``OnlineRL(kept=...)``), as a run's own rebuild does. Returns the
    buffer's size.

    Raises:
        ValueError: an on-policy model, or a chunk without records.
    """
    if not isinstance(model, OffPolicyAlgorithm):
        raise ValueError(f"a kept buffer needs an off-policy learner, not {type(model).__name__}")
    ends = np.cumsum(chunk_steps(run.dir))
    chunks = len(ends) if steps is None else int(np.searchsorted(ends, steps, side="right"))
    missing = [k for k in range(chunks) if not chunk_path(run.dir, k).exists()]
    if missing:
        raise ValueError(f"{run.dir}: chunk {missing[0]} has no pour records: its buffer cannot be kept")
    # the envs only lend their spaces (nothing is poured): in-process, whatever the run's n_envs,
    # so a sequence worker that fine-tunes starts no processes of its own
    venv = DummyVecEnv(_env_fns(run))
    try:
        _refill(model, run, chunks, venv)
    finally:
        venv.close()
    if model.replay_buffer.n_envs > 1:  # type: ignore[union-attr]
        model.replay_buffer = one_env_buffer(model.replay_buffer)  # type: ignore[arg-type]
    return int(model.replay_buffer.size())  # type: ignore[union-attr]


def one_env_buffer(buffer: ReplayBuffer) -> ReplayBuffer:
    """A replay buffer of several envs as one env's: the same transitions in the order they were
    stored (each step's envs in turn), with room for the same number in all. Fine-tuning online
    adds one transition at a time; into a buffer of ``n`` envs SB3 would broadcast it to every
    env's slot, sampling it ``n`` times as often as any stored one.

    Raises:
        ValueError: a buffer that has wrapped around (its oldest transitions overwritten).
    """
    if buffer.full or buffer.optimize_memory_usage:
        raise ValueError(
            "a replay buffer that has wrapped around, or shares its next observations, cannot be flattened"
        )
    n, envs = buffer.pos, buffer.n_envs
    one = ReplayBuffer(
        buffer.buffer_size * envs,
        buffer.observation_space,
        buffer.action_space,
        device=buffer.device,
        n_envs=1,
        handle_timeout_termination=buffer.handle_timeout_termination,
    )
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        stored = getattr(buffer, name)[:n]
        getattr(one, name)[: n * envs] = stored.reshape(n * envs, 1, *stored.shape[2:])
    one.pos = n * envs
    return one


def _refill(model: OffPolicyAlgorithm, run: Run, chunks: int, venv: VecEnv) -> None:
    """``model``'s buffer as ``run``'s held it after ``chunks`` chunks: the relabelled pours
    first, then each chunk's recorded transitions (no gradient step)."""
    fill_offline(model, run)
    sizes = chunk_steps(run.dir)
    for chunk in range(chunks):
        refill_buffer(model, read_chunk(run.dir, chunk, sizes[chunk], run.n_envs), venv)


def _load_snapshot(run: Run, snap: Path, venv: VecEnv, steps: int) -> BaseAlgorithm:
    """A snapshot as the run's agent (weights, optimizers, counters: a checkpoint but the buffer)."""
    model = ALGOS[run.algo].load(snap, env=venv, device="cpu")
    if model.num_timesteps != steps:
        raise RebuildMismatch(
            f"{run.dir}: snapshot {snap.name} holds an agent of {model.num_timesteps} steps, its state "
            f"says {steps}; train into another out_dir"
        )
    return model


def _replay_chunk(
    model: BaseAlgorithm, run: Run, chunk: int, steps: int, venv: VecEnv, drifted: bool
) -> ReplayVecEnv:
    """Chunk ``chunk`` learned again from its records. An off-policy learner stores the recorded
    action, not its own (``ReplayVecEnv.drift_ok``), so its buffer is the run's whatever rounding;
    its first action must be the recorded one unless it ``drifted`` already."""
    off_policy = isinstance(model, OffPolicyAlgorithm)
    events = read_chunk(run.dir, chunk, steps, run.n_envs)
    replay = ReplayVecEnv(events, venv, drift_ok=off_policy, strict_first=not drifted)
    model.set_env(replay)
    start_chunk(model, run.seed, chunk)
    if isinstance(model, OffPolicyAlgorithm):
        store = model._store_transition

        def store_recorded(buffer: Any, _chosen: np.ndarray, *rest: Any) -> None:
            assert replay.recorded is not None
            store(buffer, model.policy.scale_action(replay.recorded), *rest)

        model._store_transition = store_recorded  # type: ignore[method-assign,assignment]
    try:
        model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
    finally:
        if isinstance(model, OffPolicyAlgorithm):
            del model._store_transition  # the class's own again
    if not replay.finished:
        raise ReplayDiverged(f"chunk {chunk} of {run.dir} ended with records left over")
    return replay


def _pour_chunk(
    model: BaseAlgorithm,
    venv: PourRecorder,
    run: Run,
    chunk: int,
    steps: int,
    callback: BaseCallback | None = None,
) -> int:
    """Chunk ``chunk`` of ``run`` learned on real pours (``steps`` retry steps, seeded by
    ``start_chunk``), its records written; returns the pours it simulated."""
    start_chunk(model, run.seed, chunk)
    venv.events.clear()
    before = sum(venv.get_attr("pour_count"))
    model.learn(total_timesteps=steps, reset_num_timesteps=False, callback=callback, progress_bar=False)
    write_chunk(run.dir, chunk, venv.events, run.n_envs)
    return int(sum(venv.get_attr("pour_count")) - before)


class Rebuilt(NamedTuple):
    """What ``rebuild`` gives: the agent and what it took."""

    model: BaseAlgorithm
    repoured: int
    """Pours simulated again (chunks that had no records)."""
    from_chunk: int
    """Chunks taken whole from a snapshot (0: rebuilt from a fresh agent)."""
    drifted: int
    """Replayed steps whose action parted from the recorded one beyond ``ACTION_ATOL``."""
    max_drift: float


def rebuild(run: Run, venv: PourRecorder, progress: bool = True, chunks: int | None = None) -> Rebuilt:
    """The agent of ``run`` as its last finished chunk left it, redone from the run's records
    (``causal_agent.rl.replay``) without pouring.

    It starts from the latest snapshot the run kept (a checkpoint in all but SAC's replay buffer,
    which ``refill_buffer`` puts back from the records of the chunks before it), else from a fresh
    agent; each later chunk is learned again, seeded as it was, from its recorded outcomes. A chunk
    without records (a run trained before they were kept) is poured again, the same pours since
    the chunk is a function of its seed, and its records are written; a SAC whose earlier chunks
    lack records starts from a fresh agent. Wherever a later chunk ends on a snapshot, the rebuilt
    agent must be it (to ``WEIGHT_ATOL``, or drifted by rounding: ``ReplayVecEnv.drift_ok``) and
    goes on as the snapshot's exact weights.

    Raises:
        ValueError: a record file is corrupt or does not match ``progress.jsonl``.
        ReplayDiverged: the learner acted otherwise than the run did (other records or code).
        RebuildMismatch: the rebuilt agent is not the snapshot kept at that step.

    ``chunks``: stop after that many chunks (the agent of an earlier snapshot) instead of all.
    """
    sizes = chunk_steps(run.dir)[:chunks]
    ends = [int(e) for e in np.cumsum(sizes)]
    snaps = _snapshots_at_chunks(run.dir, ends)
    refills = issubclass(ALGOS[run.algo], OffPolicyAlgorithm)  # its buffer comes from the records
    usable = [
        c for c in snaps
        if not refills or all(chunk_path(run.dir, k).exists() for k in range(c))
    ]  # fmt: skip
    first = max(usable, default=0)
    if first:
        model = _load_snapshot(run, snaps[first], venv, ends[first - 1])
        if isinstance(model, OffPolicyAlgorithm):
            _refill(model, run, first, venv)
    else:
        model = new_model(run, venv)
    repoured, drifted, max_drift, drifted_since = 0, 0, 0.0, False
    for chunk in tqdm(
        range(first, len(sizes)), desc=f"{run.dir.name} rebuilt", unit="chunk", disable=not progress
    ):
        if chunk_path(run.dir, chunk).exists():
            replay = _replay_chunk(model, run, chunk, sizes[chunk], venv, drifted_since)
            drifted += replay.drifted
            drifted_since = drifted_since or replay.drifted > 0
            max_drift = max(max_drift, replay.max_drift)
        else:
            model.set_env(venv)
            repoured += _pour_chunk(model, venv, run, chunk, sizes[chunk])
        snap = snaps.get(chunk + 1)
        if snap is None:
            continue
        gap = _policy_gap(model, snap)
        if gap > WEIGHT_ATOL and not drifted_since:
            raise RebuildMismatch(
                f"{run.dir}: the agent rebuilt to {ends[chunk]} steps is not its snapshot {snap.name} "
                f"(weights {gap:.2g} apart: the records or the code differ from the run's); train into "
                "another out_dir"
            )
        if gap > 0:  # rounding: go on as the snapshot's bits, with the rebuilt buffer (the same data)
            kept = _load_snapshot(run, snap, venv, ends[chunk])
            if isinstance(model, OffPolicyAlgorithm) and isinstance(kept, OffPolicyAlgorithm):
                kept.replay_buffer = model.replay_buffer
            model = kept
        drifted_since = False
    model.set_env(venv)
    return Rebuilt(model, repoured, first, drifted, max_drift)


def _rebuilt(run: Run, venv: PourRecorder, state: dict[str, Any], progress: bool) -> BaseAlgorithm:
    """``rebuild``, counting the pours it simulated again in ``state["repoured"]`` (not training
    data: the same pours as the run's, but compute spent) and noting the rebuild in
    ``state["rebuilds"]``: where it started and how far rounding moved the replayed actions."""
    done = rebuild(run, venv, progress)
    state["repoured"] = state.get("repoured", 0) + done.repoured
    state.setdefault("rebuilds", []).append(
        {"chunks": len(chunk_steps(run.dir)), "from_snapshot_chunk": done.from_chunk,
         "drifted_steps": done.drifted, "max_drift": done.max_drift}
    )  # fmt: skip
    return done.model


def _env_fns(run: Run) -> list[Callable[[], gym.Env]]:
    """The makers of the run's envs, one per env (per world for a domain-randomized run)."""
    worlds = run.worlds or (None,) * run.n_envs
    return [_env_factory(run.scenarios, run.max_retries, run.observation, w) for w in worlds]


def _recorded_envs(run: Run) -> PourRecorder:
    """The run's envs (one process each when more than one), their pours recorded."""
    fns = _env_fns(run)
    return PourRecorder(SubprocVecEnv(fns) if run.n_envs > 1 else DummyVecEnv(fns))


def restore_snapshot(run: Run, mark: int, progress: bool = True) -> Path:
    """``run``'s snapshot at ``mark`` pours, made again where this machine lacks its model file
    but keeps its state (``model-<mark>p.json``, committed; the model file is not, for runs whose
    snapshots are ignored): the agent rebuilt from the run's records to that snapshot's chunk
    (``rebuild``; for an offline run at 0, its offline stage redone, a function of its seed).
    The state file is kept as it was, so the policy loads as the one the run made (its training
    time included) and its recorded episodes still pair with it. Returns the snapshot's path.

    Raises:
        FileNotFoundError: the run never kept a snapshot at ``mark``.
        ReplayDiverged, RebuildMismatch: the records do not rebuild this run (``rebuild``).
    """
    snap = snapshot_path(run.dir, mark)
    meta = snap.with_suffix(".json")
    if snap.exists():
        return snap
    if not meta.exists():
        raise FileNotFoundError(f"{run.dir} kept no snapshot at {mark} pours (no {meta.name})")
    kept = json.loads(meta.read_text())
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    venv = _recorded_envs(run)
    try:
        model = rebuild(run, venv, progress, chunks=int(kept.get("chunks", 0))).model
        if int(model.num_timesteps) != int(kept["steps"]):
            raise RebuildMismatch(f"{run.dir}: rebuilt {model.num_timesteps} steps for {snap.name}")
        atomic_write(snap, model.save)
    finally:
        venv.close()
        torch.set_num_threads(threads)
    return snap


def restore(run: Run, progress: bool = True) -> dict[str, Any]:
    """Rebuild a run that has no checkpoint on this machine (``rebuild``: from its records, pouring
    again the chunks that have none) and checkpoint it; returns its ``state.json``. What the next
    ``train`` of the run would do first, done ahead, e.g. on a core that would otherwise idle.

    Raises:
        FileNotFoundError: the run has no ``state.json``.
        ReplayDiverged, RebuildMismatch: the records do not rebuild this run (``rebuild``).
    """
    state = json.loads((run.dir / "state.json").read_text())
    if model_path(run.dir, state).exists():
        return state
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    venv = _recorded_envs(run)
    try:
        model = _rebuilt(run, venv, state, progress)
        _save(model, run.dir, state)
    finally:
        venv.close()
        torch.set_num_threads(threads)
    return state


class RunBusy(RuntimeError):
    """Another process is training this run (its ``.train.lock`` is held)."""


LOCK_FILE = ".train.lock"


@contextmanager
def _exclusive(run_dir: Path) -> Iterator[None]:
    """Hold ``run_dir``'s training lock: two processes continuing one run would both append
    chunk ``k`` and overwrite each other's checkpoint. An OS lock (``flock``) is released when
    its process dies, so a killed run never leaves a stale lock behind.

    Raises:
        RunBusy: another process holds it.
    """
    with (run_dir / LOCK_FILE).open("a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RunBusy(f"another process is training {run_dir}; wait for it or stop it first") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def train(run: Run, progress: bool = True) -> dict[str, Any]:
    """Train (or continue) ``run`` to ``run.steps`` retry steps; returns its ``state.json``.

    Raises:
        ValueError: ``n_envs`` differs from the run's, or a bad setting (``Run``).
        ReplayDiverged, RebuildMismatch: the records do not rebuild this run (``rebuild``).
        RunBusy: another process is training the same run.
    """
    run.dir.mkdir(parents=True, exist_ok=True)
    if (run.dir / "state.json").exists():
        state = _start_state(run)
        if state["steps"] >= run.steps:  # done: a read, which needs no lock
            return state
    with _exclusive(run.dir):
        return _train(run, _start_state(run), progress)  # read again under the lock


def _start_state(run: Run) -> dict[str, Any]:
    """``run``'s ``state.json`` (a new one for a fresh run), checked against ``run``."""
    algo_dir = run.dir
    state_path = algo_dir / "state.json"
    fresh = not state_path.exists()
    state: dict[str, Any] = (
        {"algo": run.algo, "config": run.config, "env": ENV_ID if run.worlds is None else WORLD_ENV_ID,
         "steps": 0, "pours": 0, "episodes": 0,
         "wall_s": 0.0, "cpu_s": 0.0, "chunks": 0, "n_envs": run.n_envs, "hyperparameters": run.kwargs(),
         "reward": {"change_cost": TASK_REWARD.change_cost, "pour_cost": TASK_REWARD.pour_cost},
         "bank": _bank(run)}
        if fresh
        else json.loads(state_path.read_text())
    )  # fmt: skip
    if state["n_envs"] != run.n_envs:
        raise ValueError(
            f"n_envs must stay {state['n_envs']} to continue {algo_dir} (rollouts and the replay buffer "
            f"are per env), got {run.n_envs}; use another out_dir for a new run"
        )
    if not fresh and _without_sb3_additions(state.get("hyperparameters", {})) != run.kwargs():
        raise ValueError(f"{algo_dir} was trained with other hyperparameters: {state.get('hyperparameters')}")
    return state


def _train(run: Run, state: dict[str, Any], progress: bool) -> dict[str, Any]:
    algo_dir = run.dir
    fresh = not (algo_dir / "state.json").exists()
    if state["steps"] >= run.steps and not (fresh and run.offline is not None):
        return state
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the pours are the work; torch's own threads would only contend
    venv = _recorded_envs(run)
    if fresh:
        model = ALGOS[run.algo]("MlpPolicy", venv, seed=run.seed, device="cpu", **run.sb3_kwargs())
        if run.offline is not None:  # the offline policy is the run's snapshot at 0 pours
            state["offline"] = pretrain(model, run)
            state["wall_s"] += state["offline"]["fill_wall_s"] + state["offline"]["train_wall_s"]
            state["cpu_s"] += state["offline"]["train_cpu_s"]
            state["run"] = {k: str(v) for k, v in asdict(run).items() if k != "hyperparameters"}
            _save(model, algo_dir, state)
            _keep_snapshots(algo_dir, state, [0])
    elif model_path(algo_dir, state).exists():  # this machine's checkpoint: the quick way on
        model = ALGOS[run.algo].load(model_path(algo_dir, state), env=venv, device="cpu")
        if isinstance(model, OffPolicyAlgorithm) and "buffer_file" in state:
            model.load_replay_buffer(algo_dir / state["buffer_file"])
    else:  # a clone keeps no checkpoints: redo the learning on the recorded pours
        model = _rebuilt(run, venv, state, progress)
    name = run.dir.name
    bar = tqdm(
        total=run.steps, initial=state["steps"], desc=f"{name} retry steps", unit="step", disable=not progress
    )
    try:
        while state["steps"] < run.steps:
            log = EpisodeLog(bar)
            t0, c0 = time.perf_counter(), time.process_time()
            steps = min(run.chunk, run.steps - state["steps"])
            # the records first: state.json naming this chunk done is what commits it
            state["pours"] += _pour_chunk(model, venv, run, state["chunks"], steps, callback=log)
            eps = log.episodes
            state["steps"] = int(model.num_timesteps)
            state["episodes"] += len(eps)
            state["wall_s"] += time.perf_counter() - t0
            if "cpu_s" in state:  # this process's CPU time (with one env, the pours too), which a
                # paused or shared machine does not inflate; absent in runs started without it
                state["cpu_s"] += time.process_time() - c0
            state["chunks"] += 1
            state["run"] = {k: str(v) for k, v in asdict(run).items() if k != "hyperparameters"}
            line = {
                "chunk": state["chunks"],
                "steps": state["steps"],
                "pours": state["pours"],
                "episodes": len(eps),
                "success_rate": float(np.mean([e["success"] for e in eps])) if eps else None,
                "mean_return": float(np.mean([e["return"] for e in eps])) if eps else None,
                "mean_length": float(np.mean([e["length"] for e in eps])) if eps else None,
                "wall_s": state["wall_s"],
                "cpu_s": state.get("cpu_s"),
            }
            _save(model, algo_dir, state)
            _keep_snapshots(algo_dir, state, run.snapshots)
            with (algo_dir / "progress.jsonl").open(
                "a"
            ) as f:  # after the checkpoint: a line is a saved chunk
                f.write(json.dumps(line) + "\n")
            bar.set_postfix(success=line["success_rate"], ret=line["mean_return"])
    finally:
        bar.close()
        venv.close()
        torch.set_num_threads(threads)
    return state
