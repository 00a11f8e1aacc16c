"""Retry policies without a model (they need neither torch nor a fitted model, so they run with
the light install): random retry, the safe corner, repeating unchanged and giving up. The
model-based baselines are in ``causal_agent.agents.baselines``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from pouring_env.params import PARAM_NAMES, PARAM_RANGES
from pouring_env.task import FailedTrial, PolicyInfo, Proposal


def _variables(variables: Sequence[str]) -> tuple[str, ...]:
    bad = [v for v in variables if v not in PARAM_NAMES]
    if bad or not variables:
        raise ValueError(
            f"variables must be a non-empty subset of {list(PARAM_NAMES)}, got {list(variables)}"
        )
    return tuple(variables)


class RandomRetry:
    """Uniform in range on the same variable(s): the 'extreme opposite' of the paper's intro."""

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(self, variables: Sequence[str] = ("rd",), name: str | None = None) -> None:
        self.variables = _variables(variables)
        self.name = name or f"random-{'+'.join(self.variables)}"
        # stochastic: the evaluation harness runs it once per seed; no model, no training pours
        self.info = PolicyInfo(stochastic=True, training_pours=0)

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        new = {v: float(rng.uniform(*PARAM_RANGES[v])) for v in self.variables}  # type: ignore[index]
        return Proposal.change(trial, reason="uniform random", **new)


class SafeCorner:
    """No model, no search: every corrected variable goes to the end of its range that physics
    says is safest (largest target RC, emptiest source FU, widest rim RD). It shows what success
    costs when the size of the change does not matter."""

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    SAFEST: ClassVar[dict[str, float]] = {
        "rc": PARAM_RANGES["rc"][1],
        "fu": PARAM_RANGES["fu"][0],
        "rd": PARAM_RANGES["rd"][1],
    }

    def __init__(self, variables: Sequence[str] = PARAM_NAMES, name: str | None = None) -> None:
        self.variables = _variables(variables)
        self.name = name or f"corner-{'+'.join(self.variables)}"
        self.info = PolicyInfo(training_pours=0)  # a fixed rule: it learns nothing from pours

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.change(trial, reason="safest corner", **{v: self.SAFEST[v] for v in self.variables})


class RepeatUnchanged:
    """No change at all: pour again with the same parameters. Marbles are chaotic, so a repeat
    of a pour that spilled often succeeds; it is the zero-change end of the reward's trade-off."""

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(self, name: str = "repeat") -> None:
        self.name = name
        self.info = PolicyInfo(training_pours=0)

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal(trial.params(), (), "repeat unchanged")


class GiveUp:
    """Declines every retry: the episode ends after the first pour with return 0. A constant
    policy any headline metric must rank below a policy that fixes spills."""

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(self, name: str = "give-up") -> None:
        self.name = name
        self.info = PolicyInfo(training_pours=0)

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.none("gives up")
