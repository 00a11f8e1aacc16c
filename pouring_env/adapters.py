"""Adapters between retry policies and RL agents.

``RetryPolicyPredictor`` gives any ``RetryPolicy`` stable-baselines3's ``predict(obs)``, so it
acts in the Gymnasium env directly. ``RLRetryPolicy`` goes the other way: a trained RL agent
(anything with SB3's ``predict``) becomes a ``RetryPolicy`` for the evaluation harness.
Neither imports stable-baselines3: they only rely on its calling convention.
"""

from __future__ import annotations

import numpy as np

from pouring_env.params import PARAM_NAMES, ParamName, from_unit, to_unit
from pouring_env.task import (
    DEFAULT_MAX_RETRIES,
    FailedTrial,
    PolicyInfo,
    Proposal,
    RetryPolicy,
    check_observation,
)


class RetryPolicyPredictor:
    """A retry policy with stable-baselines3's ``predict(obs)``, so it acts in ``PouringSpill-v0``
    (SB3's ``evaluate_policy`` accepts it).

    Args:
        policy: Any ``RetryPolicy``.
        correct: The env's ``correct`` variables (its action covers these, in rc, fu, rd order).
        seed: Seeds the policy's generator.
        normalized: Act in [-1, 1] (``PouringSpill-v1``'s action space) instead of physical units
            (``PouringSpill-v0``'s).

    With no proposal the action repeats the last attempted parameters.
    """

    def __init__(
        self,
        policy: RetryPolicy,
        correct: tuple[ParamName, ...] = PARAM_NAMES,
        seed: int = 0,
        normalized: bool = False,
    ):
        self.policy = policy
        self.normalized = normalized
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
            values = [params[n] for n in self.correct]
            if self.normalized:  # the inverse of PouringSpill-v1's affine map
                values = [float(to_unit(n, v)) for n, v in zip(self.correct, values, strict=True)]
            actions.append(values)
        act = np.asarray(actions, dtype=np.float32)
        return (act if batched else act[0]), state


class RLRetryPolicy:
    """A trained RL agent as a ``RetryPolicy`` (e.g. a stable-baselines3 PPO or SAC model).

    Args:
        predictor: Anything with ``predict(obs, deterministic=...) -> (action, state)``.
        correct: The variables its action sets (the training env's ``correct``), in rc, fu, rd order.
        action_scaled: True if it was trained behind ``RescaleAction(env, -1, 1)``: actions in
            [-1, 1] are mapped back to each variable's range.
        max_retries: The training env's ``max_retries`` (fills unknown retries left).
        name: The policy's name (it keys the records).
        training_pours: Simulator calls spent on training (reported by the retry benchmark).
        training_wall_s: Wall time of that training, in seconds (reported too).
        deterministic: Use the policy's mean action (False: sample, and the policy declares
            itself ``stochastic``, so the harness runs it once per seed).
        observation: The training env's observation (``"last"`` or ``"history"``,
            ``pouring_env.task.OBSERVATIONS``).
    """

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""
    observation: str = "last"
    """The observation it acts on (``__init__``'s ``observation``)."""

    def __init__(
        self,
        predictor: object,
        correct: tuple[ParamName, ...] = PARAM_NAMES,
        action_scaled: bool = True,
        max_retries: int = DEFAULT_MAX_RETRIES,
        name: str = "rl",
        training_pours: int | None = None,
        training_wall_s: float | None = None,
        deterministic: bool = True,
        observation: str = "last",
    ) -> None:
        if not callable(getattr(predictor, "predict", None)):
            raise TypeError("predictor must have a predict(obs, deterministic=...) method")
        self.predictor = predictor
        self.correct = tuple(n for n in PARAM_NAMES if n in correct)
        self.action_scaled = action_scaled
        self.max_retries = max_retries
        self.name = name
        self.deterministic = deterministic
        if check_observation(observation) != type(self).observation:
            # set only where it differs from the class's default, so the state fingerprint of a
            # last-pour agent (``pouring_env.fingerprint``: its __dict__) is what it was before
            # the option existed and its published records still pair with it
            self.observation = observation
        self.info = PolicyInfo(
            stochastic=not deterministic, training_pours=training_pours, training_wall_s=training_wall_s
        )

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        if not self.deterministic:
            # a sampled action from the harness's generator alone (one per seed, trial and
            # attempt), so a stochastic evaluation is reproducible; SB3 models seed their own
            # (global) torch and numpy generators through set_random_seed
            reseed = getattr(self.predictor, "set_random_seed", None)
            if callable(reseed):
                reseed(int(rng.integers(2**31 - 1)))
        action, _ = self.predictor.predict(  # type: ignore[attr-defined]
            trial.to_observation(self.max_retries, self.observation), deterministic=self.deterministic
        )
        action = np.asarray(action, dtype=float).reshape(-1)
        new = {}
        for name, a in zip(self.correct, action, strict=True):
            new[name] = float(from_unit(name, a)) if self.action_scaled else a
        # the env keeps uncorrected variables at their original values
        if trial.original is not None:
            for name, value in zip(PARAM_NAMES, trial.original, strict=True):
                if name not in self.correct:
                    new[name] = value
        return Proposal.change(trial, reason=f"{self.name} action", **new)
