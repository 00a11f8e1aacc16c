"""The retry task every policy shares: what a failed pour shows, what a policy proposes, the
policy interface, and the rules of one corrective episode.

A retry policy looks at a failed trial (its parameters and observed outcome) and proposes the
parameters of the retry, or declines with a reason. The causal agents, random retry, search
baselines and RL agents all implement ``RetryPolicy``, so one evaluation loop compares them.
Users plug in their own by implementing it (a Protocol: no base class needed)::

    class MyPolicy:
        name = "mine"
        def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
            return Proposal.change(trial, rd=min(1.5, trial.rd + 0.2), reason="wider target")

What a policy may declare about itself beyond ``propose`` lives in one typed place, a
``PolicyInfo`` in its ``info`` attribute (whether it samples, what its training cost); a policy
without one is deterministic with no training recorded.

``Reward`` is the task's reward, the one definition of its costs and of D: the env, the
evaluation harness and the agents that plan on it all read it.

``RetryEpisode`` holds the episode rules (which variables a retry may change, the reward,
termination and truncation, the observation): ``PouringSpill-v0`` and the evaluation harness
(``pouring_env.evaluation``) both run their episodes through it, so what an RL agent trains on
and what the benchmark judges cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, NamedTuple, Protocol, runtime_checkable

import numpy as np

from pouring_env.params import PARAM_NAMES, PARAM_RANGES, RV_MAX, ParamName, PourParams, normalized_changes

DEFAULT_MAX_RETRIES: Final = 5
DEFAULT_CHANGE_COST: Final = 0.5
"""Reward per unit of summed normalized change: changing a container or the fill costs something."""
DEFAULT_POUR_COST: Final = 0.1
"""Reward lost by every retry pour, successful or not: pours take time."""


@dataclass(frozen=True, slots=True)
class Reward:
    """The reward of every retry pour, and D, the change it charges for::

        r = 1[no spill] - change_cost * D - pour_cost,   D = sum over RC, FU, RD of |new - original| / range

    D is always taken against the episode's first pour (the original), so it lies in [0, 3].

    Args:
        change_cost: Reward lost per unit of D.
        pour_cost: Reward lost by every retry pour, successful or not.
    """

    change_cost: float = DEFAULT_CHANGE_COST
    pour_cost: float = DEFAULT_POUR_COST

    def __post_init__(self) -> None:
        for name in ("change_cost", "pour_cost"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value}")

    @staticmethod
    def change(params: Mapping[Any, Any], original: Mapping[Any, Any]) -> Any:
        """D of ``params`` against ``original`` (floats, or arrays of candidates: broadcast)."""
        d = normalized_changes(params, original).sum(0)
        return float(d) if np.ndim(d) == 0 else d

    def if_clean(self, change: Any) -> Any:
        """The reward of a pour with change D that does not spill (a spilling one earns 1 less)."""
        return 1.0 - self.change_cost * change - self.pour_cost

    def __call__(self, spilled: bool, change: float) -> float:
        """The reward of one retry pour."""
        return float(not spilled) - self.change_cost * change - self.pour_cost


TASK_REWARD: Final = Reward()
"""The task's reward with its default costs: what ``PouringSpill-v0`` and every benchmark use."""


@dataclass(frozen=True, slots=True, kw_only=True)
class PolicyInfo:
    """What a retry policy declares about itself (its ``info`` attribute; all optional).

    Args:
        stochastic: Its proposals depend on the rng: the harness runs it once per seed (else once).
        training_pours: Simulator pours its training used (None: not recorded).
        training_wall_s: Wall time of that training, in seconds.
    """

    stochastic: bool = False
    training_pours: int | None = None
    training_wall_s: float | None = None


def policy_info(policy: object) -> PolicyInfo:
    """A policy's ``PolicyInfo`` (the default one when it declares none).

    Raises:
        TypeError: its ``info`` is not a ``PolicyInfo``.
    """
    info = getattr(policy, "info", None)
    if info is None:
        return PolicyInfo()
    if not isinstance(info, PolicyInfo):
        raise TypeError(f"{type(policy).__name__}.info must be a PolicyInfo, got {type(info).__name__}")
    return info


OBSERVATION_FIELDS: Final = (
    "original_rc",
    "original_fu",
    "original_rd",
    "rc",
    "fu",
    "rd",
    "spilled",
    "spilled_fraction",
    "rv",
    "retries_left",
)
"""The layout of a ``PouringSpill-v0`` observation (float32, in this order)."""


def observation_bounds(max_retries: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of each observation field (float32)."""
    p_low = np.array([PARAM_RANGES[n][0] for n in PARAM_NAMES], dtype=np.float32)
    p_high = np.array([PARAM_RANGES[n][1] for n in PARAM_NAMES], dtype=np.float32)
    low = np.concatenate([p_low, p_low, [0.0, 0.0, 0.0, 0.0]]).astype(np.float32)
    high = np.concatenate([p_high, p_high, [1.0, 1.0, RV_MAX, float(max_retries)]]).astype(np.float32)
    return low, high


OBSERVATIONS: Final = ("last", "history")
"""The observations an env can show: ``"last"`` (``OBSERVATION_FIELDS``: the original and the
last pour, v1's default) or ``"history"`` (those fields, then ``HISTORY_FIELDS`` for each of the
episode's earlier pours: every pour the episode has made so far)."""
HISTORY_FIELDS: Final = ("rc", "fu", "rd", "rv", "spilled", "present")
"""One earlier pour in a ``"history"`` observation (``max_retries`` slots, oldest first; a slot
that holds no pour yet is all zeros, ``present`` 0)."""


def check_observation(kind: str) -> str:
    """``kind`` if it is one of ``OBSERVATIONS``.

    Raises:
        ValueError: it is not.
    """
    if kind not in OBSERVATIONS:
        raise ValueError(f"observation must be one of {list(OBSERVATIONS)}, got {kind!r}")
    return kind


def observation_size(max_retries: int, kind: str = "last") -> int:
    """The length of an observation of ``kind``."""
    return len(OBSERVATION_FIELDS) + (
        len(HISTORY_FIELDS) * max_retries if check_observation(kind) == "history" else 0
    )


def history_bounds(max_retries: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of a ``"history"`` observation (``observation_bounds``, then the slots')."""
    low, high = observation_bounds(max_retries)
    p_high = [PARAM_RANGES[n][1] for n in PARAM_NAMES]
    slot_high = np.array([*p_high, RV_MAX, 1.0, 1.0], dtype=np.float32)
    return (
        np.concatenate([low, np.zeros(len(HISTORY_FIELDS) * max_retries, np.float32)]),
        np.concatenate([high, np.tile(slot_high, max_retries)]).astype(np.float32),
    )


def history_slots(history: Sequence[PastPour], max_retries: int) -> np.ndarray:
    """The ``"history"`` observation's slots for an episode's earlier pours (oldest first)."""
    if len(history) > max_retries:
        raise ValueError(
            f"an episode of {max_retries} retries has at most {max_retries} earlier pours, got {len(history)}"
        )
    slots = np.zeros((max_retries, len(HISTORY_FIELDS)), dtype=np.float32)
    for i, p in enumerate(history):
        slots[i] = (p.rc, p.fu, p.rd, min(p.rv, RV_MAX), float(p.spilled), 1.0)
    return slots.reshape(-1)


class PastPour(NamedTuple):
    """An earlier pour of the episode and what it showed."""

    rc: float
    fu: float
    rd: float
    rv: float
    spilled: bool


@dataclass(frozen=True, slots=True, kw_only=True)
class FailedTrial:
    """A pour to correct: its parameters and what was observed (build it by keyword)."""

    rc: float
    fu: float
    rd: float
    rv: float
    spilled: bool = True
    spilled_fraction: float = float("nan")
    """share of the poured marbles outside the target (NaN: not recorded)"""
    original: tuple[float, float, float] | None = None
    """(rc, fu, rd) of the episode's first pour, when this is a retry (None: this is the first)"""
    retries_left: int | None = None
    """retries still allowed after this one failed (None: unknown)"""
    history: tuple[PastPour, ...] = ()
    """the episode's earlier pours, oldest first (the first pour, then failed retries; this one
    excluded): evidence a policy may learn from. Empty when unknown (e.g. built from an env
    observation, which shows only the original and the last pour)"""

    def params(self) -> dict[str, float]:
        return {"rc": self.rc, "fu": self.fu, "rd": self.rd}

    def pours(self) -> tuple[PastPour, ...]:
        """Every pour of the episode so far, this one last."""
        return (*self.history, PastPour(self.rc, self.fu, self.rd, self.rv, self.spilled))

    @classmethod
    def from_observation(cls, obs: np.ndarray) -> FailedTrial:
        """From a ``PouringSpill-v0`` observation: the last attempted parameters and outcome."""
        obs = np.asarray(obs, dtype=float)
        return cls(
            rc=obs[3],
            fu=obs[4],
            rd=obs[5],
            rv=obs[8],
            spilled=bool(obs[6] > 0.5),
            spilled_fraction=float(obs[7]),
            original=(float(obs[0]), float(obs[1]), float(obs[2])),
            retries_left=round(float(obs[9])),
        )

    def to_observation(self, max_retries: int = DEFAULT_MAX_RETRIES, kind: str = "last") -> np.ndarray:
        """The ``PouringSpill-v0`` observation an env would show after this pour (the inverse of
        ``from_observation``): an unknown spilled fraction is 0 when nothing spilled, else 0.5;
        unknown retries left are ``max_retries``. ``kind="history"`` appends the earlier pours
        (``OBSERVATIONS``; ``history`` as the env's ``observation="history"`` shows it)."""
        if check_observation(kind) == "history":
            return np.concatenate(
                [self.to_observation(max_retries), history_slots(self.history, max_retries)]
            ).astype(np.float32)
        frac = self.spilled_fraction
        if not np.isfinite(frac):
            frac = 0.5 if self.spilled else 0.0
        original = self.original or (self.rc, self.fu, self.rd)
        left = max_retries if self.retries_left is None else self.retries_left
        obs = [*original, self.rc, self.fu, self.rd, float(self.spilled), frac, min(self.rv, RV_MAX), left]
        return np.asarray(obs, dtype=np.float32)

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> FailedTrial:
        """From a dataset row or an env ``info`` dict."""
        return cls(
            rc=float(record["rc"]),
            fu=float(record["fu"]),
            rd=float(record["rd"]),
            rv=float(record["rv"]),
            spilled=bool(record["spilled"]),
            spilled_fraction=float(record.get("spilled_fraction", float("nan"))),
        )


@dataclass(frozen=True, slots=True)
class Proposal:
    """Retry parameters (all of rc, fu, rd) or None with the reason."""

    params: dict[str, float] | None
    changed: tuple[str, ...] = ()
    reason: str = ""
    predicted_spill: float | None = None
    details: dict = field(default_factory=dict, compare=False)

    @classmethod
    def change(
        cls, trial: FailedTrial, reason: str = "", predicted_spill: float | None = None, **new: float
    ) -> Proposal:
        """The trial's parameters with ``new`` values (clipped to their ranges)."""
        unknown = set(new) - set(PARAM_NAMES)
        if unknown:
            raise ValueError(f"unknown parameters {sorted(unknown)}; valid {list(PARAM_NAMES)}")
        params = trial.params()
        for k, v in new.items():
            lo, hi = PARAM_RANGES[k]  # type: ignore[index]
            params[k] = float(np.clip(v, lo, hi))
        return cls(params, tuple(sorted(new, key=PARAM_NAMES.index)), reason, predicted_spill)

    @classmethod
    def none(cls, reason: str) -> Proposal:
        return cls(None, (), reason)

    def normalized_change(self, trial: FailedTrial) -> float:
        """D of the proposal: against the episode's original pour (``trial.original``; the trial's
        own parameters when it is the first pour), as the reward measures it; 0 without a proposal."""
        if self.params is None:
            return 0.0
        original = dict(zip(PARAM_NAMES, trial.original or (trial.rc, trial.fu, trial.rd), strict=True))
        return float(Reward.change(self.params, original))

    def step_change(self, trial: FailedTrial) -> float:
        """The size of the step from ``trial``'s own parameters (the last pour), summed over
        RC, FU, RD: what the paper's per-variable agent minimises. Not the reward's D, which is
        against the original (``normalized_change``); the two agree at the first retry."""
        if self.params is None:
            return 0.0
        return float(Reward.change(self.params, trial.params()))


@runtime_checkable
class RetryPolicy(Protocol):
    """What every retry policy implements."""

    name: str

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal: ...


def is_stochastic(policy: object) -> bool:
    """Whether a policy declares itself stochastic (``PolicyInfo.stochastic``); default False."""
    return policy_info(policy).stochastic


class Transition(NamedTuple):
    """What one retry pour did to the episode."""

    reward: float
    terminated: bool
    truncated: bool
    change: float
    """D: summed normalized change of RC, FU, RD against the original pour (the reward's)"""


@dataclass
class RetryEpisode:
    """The rules of one corrective episode, after its first pour.

       Args:
           original: The first pour's parameters.
           rv, spilled, spilled_fraction: Its observed outcome.
           max_retries: Retries allowed; truncated after that many.
           correct: The variables a retry may change; the others keep their original values.
           reward: The reward of every retry pour (``Reward``: the least change that prevents the
               spill, in few pours); D against the episode's first pour, so variables outside
               ``correct`` keep their original values and add nothing.
    Terminated when a retry does not
       spill; truncated when ``max_retries`` retries have failed. The episode return is the
       retry benchmark's primary metric.
    """

    original: PourParams
    rv: float
    spilled: bool
    spilled_fraction: float
    max_retries: int = DEFAULT_MAX_RETRIES
    correct: tuple[ParamName, ...] = PARAM_NAMES
    reward: Reward = TASK_REWARD
    last: PourParams = field(init=False)
    history: list[PastPour] = field(init=False, default_factory=list)
    """pours before ``last``, oldest first"""
    retries_left: int = field(init=False)
    terminated: bool = field(init=False, default=False)
    truncated: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        if self.max_retries < 1:
            raise ValueError(f"max_retries must be >= 1, got {self.max_retries}")
        if isinstance(self.correct, str):
            raise ValueError(
                f"correct must be a sequence of variable names from {list(PARAM_NAMES)}, such as "
                f"('rd',) or ('rc', 'fu', 'rd'); got the string {self.correct!r}"
            )
        unknown = [c for c in self.correct if c not in PARAM_NAMES]
        if unknown or not self.correct or len(set(self.correct)) != len(self.correct):
            raise ValueError(
                f"correct must be a non-empty subset of {list(PARAM_NAMES)}, got {list(self.correct)}"
            )
        if not isinstance(self.reward, Reward):
            raise TypeError(f"reward must be a Reward, got {type(self.reward).__name__}")
        self.correct = tuple(n for n in PARAM_NAMES if n in self.correct)
        self.last = self.original
        self.retries_left = self.max_retries

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated

    def retry_params(self, values: Mapping[str, float] | Sequence[float]) -> PourParams:
        """The retry's parameters: ``values`` of the corrected variables (a mapping by name, or a
        sequence in rc, fu, rd order of ``correct``), the original values of the others."""
        if not isinstance(values, Mapping):
            values = dict(zip(self.correct, values, strict=True))
        new = self.original.as_dict()
        for name in self.correct:
            new[name] = float(values[name])
        return PourParams.from_mapping(new)

    def change(self, params: PourParams) -> float:
        """D: the sum over RC, FU, RD of |new - original| / range (``Reward.change``)."""
        return float(self.reward.change(params.as_dict(), self.original.as_dict()))

    def record(self, params: PourParams, *, spilled: bool, spilled_fraction: float, rv: float) -> Transition:
        """Account one retry pour with ``params`` and its outcome."""
        if self.done:
            raise RuntimeError("the episode is over: start a new one")
        self.history.append(PastPour(self.last.rc, self.last.fu, self.last.rd, self.rv, self.spilled))
        self.last, self.rv = params, rv
        self.spilled, self.spilled_fraction = spilled, spilled_fraction
        self.retries_left -= 1
        change = self.change(params)
        reward = self.reward(spilled, change)
        self.terminated = not spilled
        self.truncated = not self.terminated and self.retries_left <= 0
        return Transition(reward, self.terminated, self.truncated, change)

    def abort(self, params: PourParams) -> Transition:
        """End the episode after a retry pour with ``params`` that could not be simulated
        (``SimulationError``): truncated, reward 0 (no outcome to reward or blame), the last
        observed outcome kept. The env and the evaluation harness both end an episode this way."""
        if self.done:
            raise RuntimeError("the episode is over: start a new one")
        self.retries_left -= 1
        self.truncated = True
        return Transition(0.0, False, True, self.change(params))

    def failed_trial(self) -> FailedTrial:
        """The last pour as a policy sees it."""
        return FailedTrial(
            rc=self.last.rc,
            fu=self.last.fu,
            rd=self.last.rd,
            rv=self.rv,
            spilled=self.spilled,
            spilled_fraction=self.spilled_fraction,
            original=(self.original.rc, self.original.fu, self.original.rd),
            retries_left=self.retries_left,
            history=tuple(self.history),
        )

    def observation(self, kind: str = "last") -> np.ndarray:
        """The ``PouringSpill-v0`` observation (fields ``OBSERVATION_FIELDS``, clipped to bounds);
        ``kind="history"`` appends the episode's earlier pours (``OBSERVATIONS``)."""
        if check_observation(kind) == "history":
            return np.concatenate([self.observation(), history_slots(self.history, self.max_retries)]).astype(
                np.float32
            )
        low, high = observation_bounds(self.max_retries)
        obs = np.concatenate(
            [
                self.original.as_array(),
                self.last.as_array(),
                [float(self.spilled), self.spilled_fraction, min(self.rv, RV_MAX), float(self.retries_left)],
            ]
        )
        return np.clip(obs, low, high).astype(np.float32)
