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
the Gymnasium env directly (``evaluate_policy`` accepts it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pouring_env.params import PARAM_NAMES, PARAM_RANGES, ParamName


@dataclass(frozen=True, slots=True)
class FailedTrial:
    """A pour to correct: its parameters and what was observed."""

    rc: float
    fu: float
    rd: float
    rv: float
    spilled: bool = True

    def params(self) -> dict[str, float]:
        return {"rc": self.rc, "fu": self.fu, "rd": self.rd}

    @classmethod
    def from_observation(cls, obs: np.ndarray) -> FailedTrial:
        """From a ``PouringSpill-v0`` observation: the last attempted parameters and outcome."""
        obs = np.asarray(obs, dtype=float)
        return cls(rc=obs[3], fu=obs[4], rd=obs[5], rv=obs[8], spilled=bool(obs[6] > 0.5))

    @classmethod
    def from_record(cls, record: dict) -> FailedTrial:
        """From a dataset row or an env ``info`` dict."""
        return cls(
            rc=float(record["rc"]),
            fu=float(record["fu"]),
            rd=float(record["rd"]),
            rv=float(record["rv"]),
            spilled=bool(record["spilled"]),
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
        old = trial.params()
        return float(
            sum(abs(self.params[k] - old[k]) / (PARAM_RANGES[k][1] - PARAM_RANGES[k][0]) for k in PARAM_NAMES)
        )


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
