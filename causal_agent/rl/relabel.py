"""The training pours as ``PouringSpill-v1`` transitions: what the causal agent learns from, given
to an off-policy RL learner (the ``rl`` extra).

A retry's outcome depends only on its parameters and its marble seed, never on the episode it
is poured in, so every recorded pour of a training dataset is a valid answer to the action that
sets its parameters, from any state of any episode. ``relabelled`` builds episodes from that:
each starts from a spill of the bank (``ScenarioBank``, as a v1 reset does), and its retries are
recorded pours drawn without replacement from the dataset, accounted by ``RetryEpisode`` with the
task's reward (``TASK_REWARD``) and ending as v1 ends (no spill, or the last retry: both
terminal). The observations are v1's (``"last"`` or ``"history"``), the actions the pours'
parameters in v1's [-1, 1] units. The retries' parameters are the dataset's design (uniform over
the ranges for ``data/train``), so the data cover the action space as a uniformly exploring
behaviour policy would; no pour is simulated.

Written by hand: neither SB3 nor a dataset library (Minari, D4RL) builds transitions of one task
from measurements that are valid in every state of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final, NamedTuple

import numpy as np
import pandas as pd

from pouring_env.dataset import load_dataset
from pouring_env.envs import ScenarioBank
from pouring_env.params import PARAM_NAMES, PourParams, to_unit
from pouring_env.paths import shipped_dir
from pouring_env.seeding import stream
from pouring_env.task import DEFAULT_MAX_RETRIES, RetryEpisode, check_observation

RELABEL_TAG: Final = 59
"""Seed tag of the relabelled episodes' draws (``pouring_env.seeding.stream``)."""


@dataclass(frozen=True)
class Offline:
    """What an RL run learns before its first pour: ``transitions`` relabelled from the pours of
    ``dataset`` (its spills the episodes' starts), then ``gradient_steps`` updates on them alone.
    A shipped name (the default ``"train"``) means the package's pours wherever the run starts.

    Raises:
        ValueError: a count below 1.
    """

    transitions: int = 100_000
    gradient_steps: int = 10_000
    dataset: str = "train"

    def __post_init__(self) -> None:
        for name in ("transitions", "gradient_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"offline {name} must be >= 1, got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, spec: dict[str, Any] | None) -> Offline | None:
        """From a run's hyperparameters' ``"offline"`` entry (None: no offline stage)."""
        return None if spec is None else cls(**spec)


class Transitions(NamedTuple):
    """Transitions as arrays, one row each (the fields of an SB3 replay buffer's ``add``)."""

    obs: np.ndarray
    next_obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    done: np.ndarray

    def __len__(self) -> int:
        return len(self.reward)


def relabelled(
    pours: pd.DataFrame,
    bank: ScenarioBank,
    n: int,
    seed: int,
    max_retries: int = DEFAULT_MAX_RETRIES,
    observation: str = "last",
) -> Transitions:
    """``n`` transitions of whole relabelled episodes (the last episode cut at ``n``), drawn from
    ``stream(seed, RELABEL_TAG)``: a function of the data and the seed alone.

    Args:
        pours: Recorded pours (dataset rows: rc, fu, rd, rv, spilled, spilled_fraction, trial).
        bank: The spills episodes start from; a start's own pour is never one of its retries.
        observation: ``"last"`` or ``"history"`` (``pouring_env.task.OBSERVATIONS``).

    Raises:
        ValueError: ``n`` below 1, fewer pours than ``max_retries + 1``, or an unknown observation.
    """
    check_observation(observation)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if len(pours) <= max_retries:
        raise ValueError(f"relabelling needs more than max_retries = {max_retries} pours, got {len(pours)}")
    rng = stream(seed, RELABEL_TAG)
    params = pours[list(PARAM_NAMES)].to_numpy(float)
    actions = np.stack([to_unit(p, params[:, i]) for i, p in enumerate(PARAM_NAMES)], axis=1).astype(
        np.float32
    )
    rv, spilled = pours["rv"].to_numpy(float), pours["spilled"].to_numpy(bool)
    frac = pours["spilled_fraction"].to_numpy(float)
    trials = pours["trial"].to_numpy()
    b = bank.rows
    s_params, s_trial = b[list(PARAM_NAMES)].to_numpy(float), b["trial"].to_numpy()
    s_rv, s_frac = b["rv"].to_numpy(float), b["spilled_fraction"].to_numpy(float)
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]] = []
    while len(rows) < n:
        i = int(rng.integers(len(b)))
        episode = RetryEpisode(
            PourParams(*s_params[i]),
            rv=s_rv[i],
            spilled=True,
            spilled_fraction=s_frac[i],
            max_retries=max_retries,
        )
        picks = rng.choice(len(pours), size=max_retries + 1, replace=False)
        picks = picks[trials[picks] != s_trial[i]][:max_retries]
        for j in picks:
            obs = episode.observation(observation)
            t = episode.record(
                PourParams(*params[j]),
                spilled=bool(spilled[j]),
                spilled_fraction=float(frac[j]),
                rv=float(rv[j]),
            )
            rows.append(
                (obs, episode.observation(observation), actions[j], t.reward, t.terminated or t.truncated)
            )
            if episode.done or len(rows) == n:
                break
    obs, next_obs, act, reward, done = zip(*rows, strict=True)
    return Transitions(
        np.stack(obs),
        np.stack(next_obs),
        np.stack(act),
        np.asarray(reward, np.float32),
        np.asarray(done, bool),
    )


def offline_transitions(
    offline: Offline, seed: int, max_retries: int = DEFAULT_MAX_RETRIES, observation: str = "last"
) -> Transitions:
    """The relabelled transitions of an ``Offline`` stage: its dataset's pours from its spills (a
    shipped name means the package's pours whatever the cwd holds: the name the run records)."""
    dataset = shipped_dir(offline.dataset)
    return relabelled(
        load_dataset(dataset),
        ScenarioBank.from_dataset(dataset),
        offline.transitions,
        seed,
        max_retries,
        observation,
    )


def fill(buffer: Any, data: Transitions) -> None:
    """Add transitions to an SB3 replay buffer, in order (the reward is the task's:
    ``TASK_REWARD`` when the data came from ``relabelled``): one per add with one env; with
    ``n`` envs (a domain-randomized run), ``n`` consecutive transitions per add, one in each env's
    slot, so each is stored once (an add of one row would be broadcast to every env's slot).

    Raises:
        ValueError: the transitions do not divide among the buffer's envs.
    """
    n = int(getattr(buffer, "n_envs", 1))
    if len(data) % n:
        raise ValueError(f"{len(data)} transitions do not divide among the buffer's {n} envs")
    for i in range(0, len(data), n):
        buffer.add(
            data.obs[i : i + n],
            data.next_obs[i : i + n],
            data.action[i : i + n],
            data.reward[i : i + n],
            data.done[i : i + n],
            [{}] * n,
        )
