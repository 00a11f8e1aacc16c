"""One retry-policy interface for every policy, and the adapter that acts in ``PouringSpill-v0``.

A retry policy looks at a failed trial (its parameters and observed outcome) and proposes the
parameters of the retry, or declines with a reason. The causal agent, random retry, search
baselines and RL agents all implement it, so one evaluation loop compares them. Users plug in
their own by implementing ``RetryPolicy`` (a Protocol: no base class needed)::

    class MyPolicy:
        name = "mine"
        def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
            return Proposal.change(trial, rd=min(1.5, trial.rd + 0.2), reason="wider target")

``PolicyPredictor`` wraps any policy as a stable-baselines3-style ``predict(obs)`` so it acts in
the Gymnasium env directly (``evaluate_policy`` accepts it). ``PredictorPolicy`` goes the other
way: a trained RL agent (anything with SB3's ``predict``) becomes a ``RetryPolicy`` for the
retry benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pouring_env.params import PARAM_NAMES, PARAM_RANGES, ParamName, normalized_changes


@dataclass(frozen=True, slots=True)
class FailedTrial:
    """A pour to correct: its parameters and what was observed."""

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

    def params(self) -> dict[str, float]:
        return {"rc": self.rc, "fu": self.fu, "rd": self.rd}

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

    def to_observation(self, max_retries: int = 5) -> np.ndarray:
        """The ``PouringSpill-v0`` observation an env would show after this pour (the inverse of
        ``from_observation``): an unknown spilled fraction is 0 when nothing spilled, else 0.5;
        unknown retries left are ``max_retries``."""
        frac = self.spilled_fraction
        if not np.isfinite(frac):
            frac = 0.5 if self.spilled else 0.0
        original = self.original or (self.rc, self.fu, self.rd)
        left = max_retries if self.retries_left is None else self.retries_left
        obs = [*original, self.rc, self.fu, self.rd, float(self.spilled), frac, min(self.rv, 2.0), left]
        return np.asarray(obs, dtype=np.float32)

    @classmethod
    def from_record(cls, record: dict) -> FailedTrial:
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
        """Sum over parameters of |new - old| / range (0 when there is no proposal)."""
        if self.params is None:
            return 0.0
        return float(normalized_changes(self.params, trial.params()).sum())


@runtime_checkable
class RetryPolicy(Protocol):
    """What every retry policy implements."""

    name: str

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal: ...


class PolicyPredictor:
    """Act in ``PouringSpill-v0`` with a retry policy (SB3 ``PolicyPredictor``-compatible).

    Args:
        policy: Any ``RetryPolicy``.
        correct: The env's ``correct`` variables (its action covers these, in rc, fu, rd order).
        seed: Seeds the policy's generator.

    With no proposal the action repeats the last attempted parameters.
    """

    def __init__(self, policy: RetryPolicy, correct: tuple[ParamName, ...] = PARAM_NAMES, seed: int = 0):
        self.policy = policy
        self.correct = tuple(n for n in PARAM_NAMES if n in correct)
        self.rng = np.random.default_rng(seed)
        self.last_proposal: Proposal | None = None

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        obs = np.asarray(observation, dtype=float)
        batched = obs.ndim == 2
        rows = obs if batched else obs[None]
        actions = []
        for row in rows:
            trial = FailedTrial.from_observation(row)
            proposal = self.policy.propose(trial, self.rng)
            self.last_proposal = proposal
            params = proposal.params or trial.params()
            actions.append([params[n] for n in self.correct])
        act = np.asarray(actions, dtype=np.float32)
        return (act if batched else act[0]), state


class PredictorPolicy:
    """A trained RL agent as a ``RetryPolicy`` (e.g. a stable-baselines3 PPO or SAC model).

    Args:
        predictor: Anything with ``predict(obs, deterministic=...) -> (action, state)``.
        correct: The variables its action sets (the training env's ``correct``), in rc, fu, rd order.
        action_scaled: True if it was trained behind ``RescaleAction(env, -1, 1)``: actions in
            [-1, 1] are mapped back to each variable's range.
        max_retries: The training env's ``max_retries`` (fills unknown retries left).
        name: Policy name in benchmarks.
        training_pours: Simulator calls spent on training (reported by the retry benchmark).
        training_wall_s: Wall time of that training, in seconds (reported too).
        deterministic: Use the policy's mean action.
    """

    def __init__(
        self,
        predictor: object,
        correct: tuple[ParamName, ...] = PARAM_NAMES,
        action_scaled: bool = True,
        max_retries: int = 5,
        name: str = "rl",
        training_pours: int | None = None,
        training_wall_s: float | None = None,
        deterministic: bool = True,
    ) -> None:
        if not callable(getattr(predictor, "predict", None)):
            raise TypeError("predictor must have a predict(obs, deterministic=...) method")
        self.predictor = predictor
        self.correct = tuple(n for n in PARAM_NAMES if n in correct)
        self.action_scaled = action_scaled
        self.max_retries = max_retries
        self.name = name
        self.training_pours = training_pours
        self.training_wall_s = training_wall_s
        self.deterministic = deterministic

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        action, _ = self.predictor.predict(  # type: ignore[attr-defined]
            trial.to_observation(self.max_retries), deterministic=self.deterministic
        )
        action = np.asarray(action, dtype=float).reshape(-1)
        new = {}
        for name, a in zip(self.correct, action, strict=True):
            lo, hi = PARAM_RANGES[name]
            new[name] = lo + (np.clip(a, -1.0, 1.0) + 1.0) / 2.0 * (hi - lo) if self.action_scaled else a
        # the env keeps uncorrected variables at their original values
        if trial.original is not None:
            for name, value in zip(PARAM_NAMES, trial.original, strict=True):
                if name not in self.correct:
                    new[name] = value
        return Proposal.change(trial, reason=f"{self.name} action", **new)
