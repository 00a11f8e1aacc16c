"""The causal agent v2: propose the retry that maximises the expected return of the rest of the
episode, under an ensemble posterior over the model, updated by every failed pour.

The reward of a retry pour is ``1[no spill] - c * D - p`` (``pouring_env.task.RetryEpisode``; D
the summed normalized change against the episode's first pour). For a candidate x with
posterior-predictive spill probability P(x) and k retries left (this one included)::

    Q_k(x) = 1 - P(x) - c * D(x) - p + P(x) * V_{k-1}(belief after a spill at x),   V_0 = 0

so a candidate that may fail is worth more when failing still leaves good retries, and a failure
is evidence: the members of the ensemble that predicted the spill gain weight (Bayes' rule),
which moves the next proposal away from where the model was too optimistic.

How the pieces are computed:

* ``SpillTable``: P_m(S | do(RC, FU, RD)) of every member m on a regular grid, computed once
  (RV integrated out by Monte Carlo with common random numbers); any candidate's value comes
  from separable linear interpolation. A proposal never runs a network over the grid.
* Belief: member weights w_m proportional to the product, over the episode's pours, of
  P_m(S = observed | FU, RD, RV = observed) (the spill mechanism's likelihood; the RV
  mechanism's is left out because RV is nearly deterministic given RC and FU, so its density
  would rank members by tiny differences of their RV means that do not bear on the spill).
* Continuation: V_{k-1} after a spill at x uses the updated weights and, from there on, the best
  stationary retry under those weights (a one-step Bayesian lookahead; no further updates). It
  is computed exactly for the ``shortlist`` best candidates by the value without updates and
  the best of them is proposed.
* Actual causation (``actual_causation=True``): each parameter is tested for actual causation
  of the last spill (``CausalRetryAgent.explain`` with the ensemble's first member; the paper's
  Fenton-Glynn test along its causal path); a parameter that is an actual cause may move within
  its raising region, the others keep their value (or go back to the first pour's). With no
  actual cause the candidates are only the last and the first pour (repeat: the paper's example
  2). ``actual_causation=False`` searches every grid value of every parameter: the ablation.

Nothing here is tuned by hand on the test set; the defaults were picked on ``data/val`` (the
README says how).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from causal_agent.agents.causal import CausalRetryAgent
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.pouring import NODE, POURING_VARIABLES, paper_dag, to_model_frame
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, RV_MAX, ParamName
from pouring_env.task import (
    DEFAULT_MAX_RETRIES,
    TASK_REWARD,
    FailedTrial,
    PolicyInfo,
    Proposal,
    Reward,
)

SHIPPED_ENSEMBLE = "pouring_ensemble.pt"
SHIPPED_ENSEMBLE_PATH = Path(__file__).resolve().parents[1] / "weights" / SHIPPED_ENSEMBLE


def load_shipped_ensemble() -> ModelEnsemble:
    """The shipped ensemble (8 members fitted on ``data/train``, with its spill table)."""
    return ModelEnsemble.load(SHIPPED_ENSEMBLE_PATH, POURING_VARIABLES)


"""The shipped ensemble (8 members, all of ``data/train``: ``pouring-spill fit-ensemble``)."""


def _interp_weights(grid: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(len(x), len(grid)) weights of linear interpolation on ``grid`` at ``x`` (clipped to it)."""
    x = np.clip(np.asarray(x, dtype=float), grid[0], grid[-1])
    i = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, len(grid) - 2)
    t = (x - grid[i]) / (grid[i + 1] - grid[i])
    w = np.zeros((len(x), len(grid)))
    rows = np.arange(len(x))
    w[rows, i] = 1 - t
    w[rows, i + 1] = t
    return w


@dataclass(frozen=True)
class SpillTable:
    """P_m(S | do(RC, FU, RD)) for every ensemble member on a regular grid of the parameters.

    ``probs`` has shape (M, len(rc), len(fu), len(rd)); ``axes`` holds the grid of each
    parameter (task names rc, fu, rd)."""

    axes: dict[ParamName, np.ndarray]
    probs: np.ndarray

    @classmethod
    def compute(cls, ensemble: ModelEnsemble, points: int = 25, n_mc: int = 400, seed: int = 0) -> SpillTable:
        if points < 2:
            raise ValueError(f"points must be >= 2, got {points}")
        axes = {v: np.linspace(*PARAM_RANGES[v], points) for v in PARAM_NAMES}
        mesh = np.meshgrid(*(axes[v] for v in PARAM_NAMES), indexing="ij")
        do = {NODE[v]: m.ravel() for v, m in zip(PARAM_NAMES, mesh, strict=True)}
        probs = ensemble.prob("S", do, n_mc=n_mc, seed=seed).reshape(len(ensemble), points, points, points)
        return cls(axes, probs)

    @classmethod
    def cached(cls, ensemble: ModelEnsemble, points: int = 25) -> SpillTable:
        """The table stored with the ensemble (``store``) when it has ``points`` per axis, else
        computed (about 10 s for 8 members on one core)."""
        stored = ensemble.extra.get("spill_table")
        if isinstance(stored, dict) and stored.get("points") == points:
            axes = {v: np.linspace(*PARAM_RANGES[v], points) for v in PARAM_NAMES}
            probs = np.asarray(stored["probs"], dtype=float)
            if probs.shape == (len(ensemble), points, points, points):
                return cls(axes, probs)
        return cls.compute(ensemble, points)

    def store(self, ensemble: ModelEnsemble) -> None:
        """Keep this table in the ensemble's metadata, saved with it."""
        points = len(self.axes["rc"])
        ensemble.extra["spill_table"] = {
            "points": points,
            "probs": torch.tensor(self.probs, dtype=torch.float32),
        }

    def at(self, values: Mapping[ParamName, np.ndarray]) -> np.ndarray:
        """Every member's P(S) on the product of ``values`` (one array per parameter), shape
        (M, len(rc values), len(fu values), len(rd values)), by separable linear interpolation."""
        w = [_interp_weights(self.axes[v], values[v]) for v in PARAM_NAMES]
        out = np.tensordot(self.probs, w[2], axes=([3], [1]))  # (M, i, j, c)
        out = np.tensordot(out, w[1], axes=([2], [1]))  # (M, i, c, b)
        out = np.tensordot(out, w[0], axes=([1], [1]))  # (M, c, b, a)
        return np.clip(out.transpose(0, 3, 2, 1), 0.0, 1.0)


def stationary_values(p: np.ndarray, reward_if_ok: np.ndarray, k: int, stop: bool = False) -> np.ndarray:
    """Values V_1..V_k of the best stationary retry when the spill probabilities ``p`` (..., N)
    do not change: V_i = max_x [reward_if_ok(x) - p(x) + p(x) V_{i-1}], V_0 = 0, where
    ``reward_if_ok = 1 - c D - p_cost`` (so a failed pour earns reward_if_ok - 1); with ``stop``,
    declining (which ends the episode and earns 0 from then on) is one more choice:
    V_i = max(0, ...). Shape (k + 1, ...)."""
    values = [np.zeros(p.shape[:-1])]
    for _ in range(k):
        v = (reward_if_ok - p * (1.0 - values[-1][..., None])).max(-1)
        values.append(np.maximum(v, 0.0) if stop else v)
    return np.stack(values)


class ExpectedReturnAgent:
    """The causal agent v2 (module docstring). Implements ``RetryPolicy``.

    Args:
        ensemble: The fitted model ensemble (``ModelEnsemble``).
        actual_causation: Restrict each parameter to its actual-causation raising region.
        learn: Update the member weights from the episode's pours and look one update ahead;
            False: uniform weights always, value without updates (the ablation).
        reward: The task's reward it plans on (``pouring_env.task.Reward``; the task's costs).
        max_retries: Retries assumed left when a trial does not say.
        points: Grid points per parameter of the spill table.
        shortlist: Candidates whose continuation is computed with the updated belief.
        continuation_top: The continuation searches the best this many candidates of the prior
            and of each member (None: every candidate).
        pessimism: Spill probability used is mean + pessimism * member standard deviation.
        table: A precomputed ``SpillTable`` of this ensemble (default: computed here).
        name: Policy name.
        stop: Stopping is an action: the planner compares each retry with declining (the
            episode ends, earning 0 from then on, as ``give-up`` does) now and at every later
            retry, and declines (``Proposal.none``) where no retry's expected return is above 0.
            False (the default, greedy-v2's): it always retries.
        thompson: Thompson sampling over the members: each retry draws one member from the
            belief (the weights, ``rng``) and plans as if it were the world (no look-ahead
            update: one member is certain), so the members that disagree get tried and the pours
            tell them apart. False (the default): the belief's mean, with the look-ahead.
    """

    thompson: bool = False
    """Whether retries are planned on one member drawn from the belief (``__init__``'s ``thompson``)."""

    stop: bool = False
    """Whether declining is an action (``__init__``'s ``stop``)."""
    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self,
        ensemble: ModelEnsemble,
        *,
        actual_causation: bool = True,
        learn: bool = True,
        reward: Reward = TASK_REWARD,
        max_retries: int = DEFAULT_MAX_RETRIES,
        points: int = 25,
        shortlist: int = 32,
        continuation_top: int | None = 64,
        pessimism: float = 0.0,
        table: SpillTable | None = None,
        name: str | None = None,
        stop: bool = False,
        thompson: bool = False,
    ) -> None:
        if not isinstance(reward, Reward):
            raise TypeError(f"reward must be a pouring_env.task.Reward, got {type(reward).__name__}")
        if not np.isfinite(pessimism) or pessimism < 0:
            raise ValueError(f"pessimism must be finite and >= 0, got {pessimism}")
        if max_retries < 1 or shortlist < 1:
            raise ValueError(f"max_retries and shortlist must be >= 1, got {max_retries} and {shortlist}")
        self.ensemble = ensemble
        self.actual_causation = actual_causation
        self.learn = learn
        self.reward = reward
        self.max_retries = max_retries
        self.shortlist = shortlist
        self.continuation_top = continuation_top
        self.pessimism = pessimism
        if stop:
            # set only where it differs from the class's default, so the state fingerprint of an
            # agent that always retries (``pouring_env.fingerprint``: its __dict__) is what it
            # was before the option existed and its records still pair with it
            self.stop = True
        if thompson:
            self.thompson = True  # likewise
        self.table = table if table is not None else SpillTable.cached(ensemble, points)
        # the actual-causation analysis, for the restriction only
        self.explainer = CausalRetryAgent(ensemble.members[0]) if actual_causation else None
        self.name = name or ("causal-v2" if actual_causation else "greedy-v2") + ("" if learn else "-static")
        self.info = PolicyInfo(training_pours=int(ensemble.extra.get("rows", 0)) or None)

    # ------------------------------------------------------------------ construction
    @classmethod
    def fit(cls, data: pd.DataFrame, members: int = 8, seed: int = 0, **kwargs: Any) -> ExpectedReturnAgent:
        """Fit the ensemble (paper DAG) on a dataset (dataset column names) and wrap it."""
        ensemble = ModelEnsemble.fit(paper_dag(), POURING_VARIABLES, to_model_frame(data), members, seed)
        return cls(ensemble, **kwargs)

    @classmethod
    def load(cls, path: str | Path | None = None, **kwargs: Any) -> ExpectedReturnAgent:
        """Load an ensemble (default: the shipped one, fitted on ``data/train``)."""
        return cls(ModelEnsemble.load(path or SHIPPED_ENSEMBLE_PATH, POURING_VARIABLES), **kwargs)

    # ------------------------------------------------------------------ belief
    def weights(self, trial: FailedTrial) -> np.ndarray:
        """Posterior weights of the members given the episode's pours (uniform without ``learn``)."""
        m = len(self.ensemble)
        if not self.learn:
            return np.full(m, 1.0 / m)
        pours = trial.pours()
        values = {
            "FU": [q.fu for q in pours],
            "RD": [q.rd for q in pours],
            "RV": [float(np.clip(q.rv, 0.0, RV_MAX)) for q in pours],
            "S": [float(q.spilled) for q in pours],
        }
        log_w = self.ensemble.log_likelihood(values, ["S"]).sum(1)
        w = np.exp(log_w - log_w.max())
        return w / w.sum()

    # ------------------------------------------------------------------ candidates
    def candidate_axes(self, trial: FailedTrial) -> tuple[dict[ParamName, np.ndarray], list[str]]:
        """Values each parameter may take, and the parameters found to be actual causes."""
        original = dict(zip(PARAM_NAMES, trial.original or (trial.rc, trial.fu, trial.rd), strict=True))
        last = trial.params()
        keep = {v: np.unique([last[v], original[v]]) for v in PARAM_NAMES}
        if not self.actual_causation:
            return {v: np.union1d(self.table.axes[v], keep[v]) for v in PARAM_NAMES}, []
        causes: list[str] = []
        axes = {}
        assert self.explainer is not None
        explanations = self.explainer.explain(trial, variables=PARAM_NAMES)
        for v in PARAM_NAMES:
            analysis = explanations[v].analysis
            mask = analysis.actual_cause_mask
            grid = self.table.axes[v]
            if mask.any():
                causes.append(v)
                nearest = np.abs(grid[:, None] - analysis.grid[None, :]).argmin(1)
                axes[v] = np.union1d(grid[mask[nearest]], keep[v])
            else:
                axes[v] = keep[v]
        return axes, causes

    # ------------------------------------------------------------------ decision
    def propose(self, trial: FailedTrial, rng: np.random.Generator | None = None) -> Proposal:
        axes, causes = self.candidate_axes(trial)
        probs = self.table.at(axes)  # (M, a, b, c)
        shape = probs.shape[1:]
        probs = probs.reshape(len(self.ensemble), -1)
        mesh = np.meshgrid(*(axes[v] for v in PARAM_NAMES), indexing="ij")
        cand: dict[str, np.ndarray] = {v: m.ravel() for v, m in zip(PARAM_NAMES, mesh, strict=True)}
        original = trial.original or (trial.rc, trial.fu, trial.rd)
        change = self.reward.change(cand, dict(zip(PARAM_NAMES, original, strict=True)))
        ok_reward = self.reward.if_clean(change)
        k = trial.retries_left if trial.retries_left is not None else self.max_retries
        k = max(1, k)
        w = self.weights(trial)
        belief = w
        if self.thompson:  # one member, drawn from the belief, planned on as if it were certain
            drawn = int((rng if rng is not None else np.random.default_rng(0)).choice(len(w), p=w))
            w = np.eye(len(w))[drawn]
        p = self._risk(w, probs)
        v_static = stationary_values(p, ok_reward, k - 1, self.stop)[-1]
        q = ok_reward - p * (1.0 - v_static)
        if self.learn and k > 1 and not self.thompson:
            top = np.argsort(-q)[: self.shortlist]
            # belief after a spill at each shortlisted candidate: w'_m proportional to w_m P_m(x)
            post = w[None, :] * probs[:, top].T
            post /= post.sum(1, keepdims=True).clip(1e-300)
            # The best retry under a reweighted belief is, in practice, among the best retries of
            # the prior and of single members, so the continuation searches only those (a
            # speed-up: tests/test_agent_v2.py checks it against the full search).
            keep = self._continuation_candidates(q, probs, ok_reward, k - 1)
            p_next = self._risk_rows(post, probs[:, keep])  # (K, len(keep))
            v_next = stationary_values(p_next, ok_reward[None, keep], k - 1, self.stop)[-1]  # (K,)
            q_top = ok_reward[top] - p[top] * (1.0 - v_next)
            best = int(top[np.argmax(q_top)])
            q_best = float(q_top.max())
        else:
            best = int(np.argmax(q))
            q_best = float(q[best])
        if self.stop and q_best <= 0.0:
            return Proposal.none(
                f"stop: no retry is worth its cost (best expected return {q_best:+.3f}, "
                f"P(S) {float(probs[:, best] @ belief):.3f}, D {float(change[best]):.2f}; declining earns 0)"
            )
        new = {v: float(cand[v][best]) for v in PARAM_NAMES}
        moved = {v: x for v, x in new.items() if x != getattr(trial, v)}
        index = np.unravel_index(best, shape)
        restricted = (
            f"actual causes {'+'.join(causes) or 'none'}" if self.actual_causation else "no restriction"
        )
        reason = (
            f"{'+'.join(moved) or 'repeat'}: expected return {q_best:+.3f}, "
            f"P(S) {float(probs[:, best] @ belief):.3f}, D {float(change[best]):.2f} ({restricted})"
        )
        details = {
            "expected_return": q_best,
            "weights": belief,
            **({"drawn_member": int(np.argmax(w))} if self.thompson else {}),
            "actual_causes": causes,
            "candidates": int(probs.shape[1]),
            "index": tuple(int(i) for i in index),
            "member_spill": probs[:, best],
        }
        prop = Proposal.change(trial, reason=reason, predicted_spill=float(probs[:, best] @ belief), **moved)
        return Proposal(prop.params, prop.changed, prop.reason, prop.predicted_spill, details)

    def _continuation_candidates(
        self, q: np.ndarray, probs: np.ndarray, ok_reward: np.ndarray, k: int
    ) -> np.ndarray:
        """Indices of the candidates the continuation searches: the ``continuation_top`` best by
        the prior's value ``q`` and by each member's own stationary value (all of them when
        ``continuation_top`` is None)."""
        n = q.size
        top = self.continuation_top
        if top is None or (len(probs) + 1) * top >= n:
            return np.arange(n)
        v_members = stationary_values(probs, ok_reward[None, :], k, self.stop)[-2]  # (M,): k - 1 pours after
        own = ok_reward[None, :] - probs * (1.0 - v_members[:, None])
        picks = [np.argpartition(-q, top)[:top], *np.argpartition(-own, top, axis=1)[:, :top]]
        return np.unique(np.concatenate(picks))

    def _risk_rows(self, w: np.ndarray, probs: np.ndarray) -> np.ndarray:
        """The spill probability the decision uses, for every row of weights ``w`` (K, M) over
        the members' ``probs`` (M, N): posterior mean (+ pessimism * sd), shape (K, N)."""
        mean = w @ probs
        if self.pessimism == 0.0:
            return mean
        sd = np.sqrt(np.clip(w @ probs**2 - mean**2, 0.0, None))
        return np.clip(mean + self.pessimism * sd, 0.0, 1.0)

    def _risk(self, w: np.ndarray, probs: np.ndarray) -> np.ndarray:
        """``_risk_rows`` for one belief ``w`` (M,): shape (N,)."""
        return self._risk_rows(w[None, :], probs)[0]
