"""A run's pours as records, and a run rebuilt from them without simulating.

A long RL run (10,000 to 50,000 retry steps, hours of one core) outlives a session, and the
repository keeps no checkpoints or replay buffers. What it keeps instead is what the simulator
answered: every chunk of a run writes ``pours/c<k>.jsonl.gz``, one line per reset and per env
step (the action taken, and the observation, reward, end and the few ``info`` fields that SB3 or
the training log read). A clone that has the records but not the checkpoint rebuilds the agent by
training it again chunk by chunk against ``ReplayVecEnv``, which answers each action with its
recorded outcome: the gradient steps are redone (seconds to minutes), the pours are not (hours).

Training is a function of (seed, chunk) and the outcomes (``rl_training.start_chunk``), so on
the machine that trained it the rebuilt agent is the same, bit for bit, as the one that was
trained; the replay checks this at every step, raising ``ReplayDiverged`` where the learner would
act otherwise than it did. On another CPU the float rounding of the networks differs (other BLAS
kernels): a rebuilt PPO stays within ~1e-6 of the recorded actions (``ACTION_ATOL``), while SAC's
updates amplify the rounding until its actions part from the recorded ones (~1e-2 after ~150
gradient steps, measured). An off-policy learner is then rebuilt on the recorded transitions
themselves (``drift_ok``: the recorded action is what enters its replay buffer), the same data and
updates with other rounding, and ``rl_training.rebuild`` takes the weights from the run's
snapshots wherever it kept one; ``refill_buffer`` puts a checkpoint's replay buffer back from
the records alone.

Written by hand: SB3 has no record-and-replay VecEnv (its ``VecMonitor`` logs episodes only).
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from pouring_env.provenance import atomic_write

INFO_KEYS = ("spilled", "is_success", "TimeLimit.truncated", "terminal_observation", "episode")
"""The ``info`` fields a record keeps: those SB3's learners and ``rl_training.EpisodeLog`` read
(of Monitor's ``episode``, ``r`` and ``l``: its wall time ``t`` would make the same pours
different bytes)."""


class ReplayDiverged(RuntimeError):
    """The learner chose an action other than the recorded one: the records are not this run's."""


def records_dir(algo_dir: Path) -> Path:
    return algo_dir / "pours"


def chunk_path(algo_dir: Path, chunk: int) -> Path:
    """Records of chunk ``chunk`` (0-based, as ``rl_training.start_chunk`` counts)."""
    return records_dir(algo_dir) / f"c{chunk:04d}.jsonl.gz"


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _kept(info: dict[str, Any]) -> dict[str, Any]:
    kept = {k: _plain(info[k]) for k in INFO_KEYS if k in info}
    if "episode" in kept:
        kept["episode"] = {k: kept["episode"][k] for k in ("r", "l")}
    return kept


class PourRecorder(VecEnvWrapper):
    """Passes everything through to the envs and keeps what they answered, for ``write_chunk``."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.events: list[dict[str, Any]] = []
        self._actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self.events.append({"reset": _plain(obs)})
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).copy()
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        self.events.append(
            {
                "action": _plain(self._actions),
                "obs": _plain(obs),
                "reward": _plain(rewards),
                "done": _plain(dones),
                "infos": [_kept(i) for i in infos],
            }
        )
        return obs, rewards, dones, infos


def write_chunk(algo_dir: Path, chunk: int, events: Sequence[dict[str, Any]], n_envs: int) -> Path:
    """Write a chunk's records atomically (a kill leaves either the whole file or none)."""
    path = chunk_path(algo_dir, chunk)
    path.parent.mkdir(parents=True, exist_ok=True)
    steps = sum(1 for e in events if "action" in e) * n_envs

    def write(tmp: Path) -> None:
        # mtime=0: the same records give the same bytes (a rerun leaves git nothing to see)
        with gzip.GzipFile(tmp, "wb", mtime=0) as raw:
            raw.write((json.dumps({"chunk": chunk, "steps": steps, "n_envs": n_envs}) + "\n").encode())
            for e in events:
                raw.write((json.dumps(e) + "\n").encode())

    atomic_write(path, write)
    return path


def read_chunk(algo_dir: Path, chunk: int, steps: int, n_envs: int) -> list[dict[str, Any]]:
    """A chunk's records, checked against what ``state.json`` says the chunk was.

    Raises:
        FileNotFoundError: the chunk has no records.
        ValueError: the file is corrupt (gzip's CRC, a bad line) or is not that chunk.
    """
    path = chunk_path(algo_dir, chunk)
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: chunk {chunk} of {algo_dir} can be rebuilt neither from a checkpoint nor "
            "from its records (train into another out_dir)"
        )
    try:
        with gzip.open(path, "rt") as f:
            head, *events = (json.loads(line) for line in f)
    except (OSError, EOFError, json.JSONDecodeError, ValueError) as e:
        raise ValueError(f"{path} is corrupt ({e}); delete the run or restore the file") from e
    want = {"chunk": chunk, "steps": steps, "n_envs": n_envs}
    if head != want or sum(1 for e in events if "action" in e) * n_envs != steps:
        raise ValueError(f"{path} holds {head}, not chunk {want} of the run's state.json")
    return events


ACTION_ATOL = 1e-4
"""How far (in v1's normalized action units, a range of 2) a rebuilt learner's action may be from
the recorded one and still count as the same action: float rounding differs between CPUs (a PPO
rebuilt on another machine's kernels was at most 7.7e-7 from its 5,000 recorded actions,
measured), and a pour's outcome does not turn on 1/20,000 of a parameter's range."""


class ReplayVecEnv(VecEnv):
    """A VecEnv that answers with a chunk's records instead of simulating.

    ``reset`` returns the recorded observation; ``step`` checks that the action is the recorded
    one (within ``ACTION_ATOL``; ``ReplayDiverged`` otherwise) and returns the recorded outcome.
    With ``drift_ok`` (an off-policy learner that stores ``recorded`` in its buffer, not its own
    choice) only the first action must agree, which catches records of another run (and not even
    that with ``strict_first=False``: a learner already drifted in an earlier chunk); later ones
    may part from the recorded ones by float rounding grown through the updates, and are counted
    (``drifted``, ``max_drift``). Seeding is accepted and ignored: the outcomes are already drawn.
    """

    def __init__(
        self,
        events: Sequence[dict[str, Any]],
        like: VecEnv,
        drift_ok: bool = False,
        strict_first: bool = True,
    ) -> None:
        super().__init__(like.num_envs, like.observation_space, like.action_space)
        self.events = list(events)
        self.position = 0
        self.drift_ok = drift_ok
        self.strict_first = strict_first
        self.checked = 0
        self.drifted = 0
        self.max_drift = 0.0
        self.recorded: np.ndarray | None = None
        """The action recorded for the last step."""
        self._actions: np.ndarray | None = None
        self._dtype = like.observation_space.dtype

    def _next(self, kind: str) -> dict[str, Any]:
        if self.position >= len(self.events) or kind not in self.events[self.position]:
            raise ReplayDiverged(
                f"the learner asked for a {kind} at record {self.position}, which is not one"
            )
        event = self.events[self.position]
        self.position += 1
        return event

    @property
    def at_reset(self) -> bool:
        """Whether the next record is a reset."""
        return self.position < len(self.events) and "reset" in self.events[self.position]

    def reset(self) -> VecEnvObs:
        return np.asarray(self._next("reset")["reset"], dtype=self._dtype)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        at = self.position
        event = self._next("action")
        chosen = np.asarray(self._actions)
        recorded = np.asarray(event["action"], dtype=chosen.dtype)
        gap = float(np.max(np.abs(recorded - chosen))) if recorded.shape == chosen.shape else np.inf
        if gap > ACTION_ATOL:
            if not self.drift_ok or (self.strict_first and self.checked == 0) or not np.isfinite(gap):
                raise ReplayDiverged(
                    f"record {at}: the learner chose {chosen.tolist()}, the run chose {recorded.tolist()}"
                )
            self.drifted += 1
        self.checked += 1
        self.max_drift = max(self.max_drift, gap)
        self.recorded = recorded
        infos = []
        for info in event["infos"]:
            info = dict(info)
            if "terminal_observation" in info:
                info["terminal_observation"] = np.asarray(info["terminal_observation"], dtype=self._dtype)
            infos.append(info)
        obs = np.asarray(event["obs"], dtype=self._dtype)
        return (
            obs,
            np.asarray(event["reward"], dtype=np.float32),
            np.asarray(event["done"], dtype=bool),
            infos,
        )

    @property
    def finished(self) -> bool:
        return self.position == len(self.events)

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":  # VecEnv asks at construction; a replay renders nothing
            return [None] * self.num_envs
        raise AttributeError(f"a replay has no env attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        pass

    def env_method(
        self, method_name: str, *args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        raise AttributeError(f"a replay cannot call {method_name!r} on an env")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * self.num_envs


def refill_buffer(model: OffPolicyAlgorithm, events: Sequence[dict[str, Any]], like: VecEnv) -> None:
    """Store a chunk's recorded transitions in ``model``'s replay buffer as its rollouts did, with
    SB3's own ``_store_transition`` (terminal observations, time-limit flags) and no policy or
    gradient step: the buffer of a checkpoint, put back from the records of the chunks before it.
    Called chunk by chunk in order, it gives the buffer the run had."""
    replay = ReplayVecEnv(events, like)
    while not replay.finished:
        if replay.at_reset:
            model._last_obs = model._last_original_obs = replay.reset()  # type: ignore[assignment]
            continue
        action = np.asarray(replay.events[replay.position]["action"], dtype=np.float32)
        replay.step_async(action)
        obs, rewards, dones, infos = replay.step_wait()
        model._store_transition(
            model.replay_buffer,  # type: ignore[arg-type]
            model.policy.scale_action(action),
            obs,  # type: ignore[arg-type]
            rewards,
            dones,
            infos,
        )
