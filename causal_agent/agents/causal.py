"""The causal retry agents: explain a spill by probabilistic actual causation and propose a retry.

- ``CausalRetryAgent``: the paper's agent, one variable at a time (closest value with predicted
  P(S) under the threshold, within the actual-causation region).
- ``AutoCausal``: the agent choosing the variable itself, with a two-variable fallback.
- ``JointCausal``: the actual causes changed together.

The baselines (random, safe corner, greedy prediction, BFS, and ``JointGreedy``, the joint
search without the actual-causation test) are in ``causal_agent.agents.baselines``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import cast

import networkx as nx
import numpy as np
import pandas as pd

from causal_agent.core.actual_causation import (
    Alternative,
    PathAnalysis,
    Selector,
    analyse_path,
    closest_selector,
    default_path,
    select_alternative,
)
from causal_agent.core.mechanisms import Family, TrainConfig
from causal_agent.core.model import CausalModel, QueryModel
from causal_agent.pouring import NODE, POURING_VARIABLES, paper_dag, to_model_frame
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, RV_MAX, ParamName, normalized_changes
from pouring_env.task import FailedTrial, Proposal

SHIPPED_WEIGHTS = "pouring_nade.pt"


@dataclass(frozen=True)
class VariableExplanation:
    variable: str
    analysis: PathAnalysis
    alternative: Alternative


class CausalRetryAgent:
    """Wraps a causal model of the pour; decides actual causes and proposes retry parameters.

    Args:
        model: A fitted ``CausalModel`` over RC, FU, RD, RV, S, or any ``QueryModel`` (e.g. an
            ensemble's mean, ``ModelEnsemble.mean_model``).
        variables: Variables it may change, in order of preference for ``propose``.
        threshold: Spill probability an alternative must stay below (paper: 0.1).
        selector: Picks among candidates (default: closest to the current value).
        n_grid: Contrastive values per variable.
        n_mc: Monte Carlo samples per interventional probability.
        name: The policy's name (it keys the records).

    ``propose`` with several variables analyses each and returns the alternative with the
    smallest normalized change (|x' - x| / range). With none, if the predicted spill probability
    at the actual values is already below the threshold (``repeat_when_low``, the paper's example
    2) it proposes repeating the action unchanged; otherwise it returns a ``Proposal`` whose
    ``params`` is None and whose ``reason`` says why.
    """

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self,
        model: QueryModel,
        variables: Sequence[str] = ("rd", "fu", "rc"),
        threshold: float = 0.1,
        selector: Selector = closest_selector,
        n_grid: int = 101,
        n_mc: int = 500,
        name: str | None = None,
        outcome: str = "S",
        repeat_when_low: bool = True,
    ) -> None:
        self._check_variables(variables)
        if not 0.0 < threshold <= 1.0:
            raise ValueError(f"threshold must be in (0, 1], got {threshold}")
        self.model = model
        self.variables = tuple(variables)
        self.threshold = threshold
        self.selector = selector
        self.n_grid, self.n_mc = n_grid, n_mc
        self.outcome = outcome
        self.repeat_when_low = repeat_when_low
        self.name = name or f"causal-{'+'.join(self.variables)}"

    @staticmethod
    def _check_variables(variables: Sequence[str]) -> None:
        bad = [v for v in variables if v not in NODE]
        if bad or not variables:
            raise ValueError(f"variables must be a non-empty subset of {list(NODE)}, got {list(variables)}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def fit(
        cls,
        data: pd.DataFrame,
        dag: nx.DiGraph | None = None,
        families: Mapping[str, Family] | None = None,
        config: TrainConfig | None = None,
        seed: int = 0,
        **kwargs: object,
    ) -> CausalRetryAgent:
        """Fit the per-node estimators on a dataset (dataset column names) and wrap them."""
        model = CausalModel(dag or paper_dag(), POURING_VARIABLES, families, config)
        model.fit(to_model_frame(data), seed=seed)
        return cls(model, **kwargs)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path | None = None, **kwargs: object) -> CausalRetryAgent:
        """Load weights (default: the shipped ones, fitted on ``data/train``)."""
        if path is None:
            with resources.as_file(resources.files("causal_agent") / "weights" / SHIPPED_WEIGHTS) as p:
                model = CausalModel.load(p, expect_variables=POURING_VARIABLES)
        else:
            model = CausalModel.load(path, expect_variables=POURING_VARIABLES)
        return cls(model, **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ analysis
    def _actual(self, trial: FailedTrial) -> dict[str, float]:
        return {"RC": trial.rc, "FU": trial.fu, "RD": trial.rd, "RV": float(np.clip(trial.rv, 0.0, RV_MAX))}

    def explain(
        self,
        trial: FailedTrial,
        variables: Sequence[str] | None = None,
        threshold: float | None = None,
        paths: Mapping[str, Sequence[str]] | None = None,
        seed: int = 0,
    ) -> dict[str, VariableExplanation]:
        """Actual-causation analysis and selected alternative for each variable."""
        variables = tuple(variables or self.variables)
        self._check_variables(variables)
        threshold = self.threshold if threshold is None else threshold
        actual = self._actual(trial)
        out = {}
        cache: dict[tuple, float] = {}
        for v in variables:
            node = NODE[v]  # type: ignore[index]
            path = (
                tuple(paths[v]) if paths and v in paths else default_path(self.model.dag, node, self.outcome)
            )
            analysis = analyse_path(
                self.model,
                actual,
                node,
                self.outcome,
                path,
                n_grid=self.n_grid,
                n_mc=self.n_mc,
                seed=seed,
                cache=cache,
            )
            out[v] = VariableExplanation(v, analysis, select_alternative(analysis, threshold, self.selector))
        return out

    def propose(
        self,
        trial: FailedTrial,
        rng: np.random.Generator | None = None,
        variables: Sequence[str] | None = None,
        threshold: float | None = None,
    ) -> Proposal:
        """Retry parameters changing one variable, or None with the reason (RetryPolicy API)."""
        explanations = self.explain(trial, variables, threshold)
        found = [e for e in explanations.values() if e.alternative.value is not None]
        if not found:
            threshold = self.threshold if threshold is None else threshold
            reference = min(e.analysis.reference for e in explanations.values())
            if self.repeat_when_low and reference < threshold:
                # the paper's example 2: no change is needed, repeating is likely to succeed
                return Proposal(
                    trial.params(),
                    (),
                    f"repeat unchanged: P(S) at the actual values is {reference:.3f}",
                    reference,
                    {"explanations": explanations},
                )
            reasons = "; ".join(f"{v}: {e.alternative.reason}" for v, e in explanations.items())
            return Proposal(None, (), reasons, None, {"explanations": explanations})

        candidates = [
            Proposal.change(
                trial,
                reason=f"{e.variable}: {e.alternative.reason} (P(S) {e.alternative.probability:.3f})",
                predicted_spill=e.alternative.probability,
                **{e.variable: float(e.alternative.value)},  # type: ignore[arg-type]
            )
            for e in found
        ]
        best = min(candidates, key=lambda p: p.step_change(trial))  # the paper's smallest step
        return dataclasses.replace(best, details={"explanations": explanations})

    def predict_spill(
        self,
        params: pd.DataFrame | Mapping[str, np.ndarray],
        rv: np.ndarray | None = None,
        n_mc: int | None = None,
    ) -> np.ndarray:
        """P(S | do(RC, FU, RD)) (RV sampled) or, with ``rv``, P(S | do(RC, FU, RD, RV))."""
        do: dict[str, np.ndarray] = {NODE[k]: np.asarray(params[k], dtype=float) for k in PARAM_NAMES}
        if rv is not None:
            do["RV"] = np.clip(np.asarray(rv, dtype=float), 0.0, RV_MAX)
        return self.model.prob(self.outcome, do, n_mc or self.n_mc)


class AutoCausal:
    """The causal agent choosing the variable itself: it analyses RD, FU and RC and takes the
    alternative with the smallest normalized change; when no single variable has one (and the
    spill was not already unlikely, when it repeats the action: the paper's example 2), it falls
    back to changing two: the best RD alternative after setting FU to the agent's FU proposal at a
    relaxed threshold (or, failing that, RD after lowering FU to its minimum).

    ``thresholds`` (default: the agent's threshold alone) are tried in order, each through the
    whole rule (one variable, then two), e.g. ``(0.03, 0.1)``: a retry predicted to spill with
    probability under 0.03 if one or two changed variables reach it, else one under 0.1. A
    margin under the agent's threshold absorbs model error at the selected value, which the
    closest-value selection otherwise meets head on.
    """

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self, agent: CausalRetryAgent, name: str = "causal-auto", thresholds: tuple[float, ...] = ()
    ) -> None:
        self.agent = agent
        self.name = name
        self.thresholds = tuple(thresholds) or (agent.threshold,)
        if any(not 0.0 < t <= 1.0 for t in self.thresholds):
            raise ValueError(f"thresholds must be in (0, 1], got {self.thresholds}")

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        reasons = []
        for threshold in self.thresholds:
            single = self.agent.propose(trial, variables=("rd", "fu", "rc"), threshold=threshold)
            if single.params is not None:  # an alternative, or repeat unchanged when already likely
                return single
            pair = self._fu_then_rd(trial, threshold)
            if pair is not None:
                return pair
            reasons.append(f"at {threshold}: {single.reason}")
        return Proposal.none(
            "no single variable works and two-variable fallback failed; " + "; ".join(reasons)
        )

    def _fu_then_rd(self, trial: FailedTrial, threshold: float) -> Proposal | None:
        """Two variables: FU (its alternative at chance level, else its minimum), then the RD
        alternative in that context."""
        fu_exp = self.agent.explain(trial, variables=("fu",), threshold=0.5)["fu"].alternative
        fu_new = fu_exp.value if fu_exp.value is not None else PARAM_RANGES["fu"][0]
        # RV scales with the load: the retry's expected RV in the new context
        rv_new = trial.rv * fu_new / trial.fu if trial.fu > 0 else trial.rv
        moved = FailedTrial(
            rc=trial.rc, fu=fu_new, rd=trial.rd, rv=float(np.clip(rv_new, 0, RV_MAX)), spilled=True
        )
        rd_alt = self.agent.explain(moved, variables=("rd",), threshold=threshold)["rd"].alternative
        if rd_alt.value is None:
            return None
        return Proposal.change(
            trial,
            reason=f"two variables: fu then rd (P(S) {rd_alt.probability:.3f})",
            predicted_spill=rd_alt.probability,
            fu=fu_new,
            rd=rd_alt.value,
        )


class JointCausal:
    """The causal agent changing its actual causes together. RD, FU and RC are each tested for
    actual causation of the spill (``CausalRetryAgent.explain``); each variable that is an actual
    cause contributes the values of its raising region (the x' for which x rather than x' raised
    the spill probability) and its actual value, and every combination of those is scored by the
    model's P(S | do(RC, FU, RD)). The retry is the combination with the smallest normalized
    change predicted below the threshold (``thresholds`` tried in order, as in ``AutoCausal``);
    ties go to the lower probability. With no actual cause or no combination under the last
    threshold it defers to ``AutoCausal`` with the same thresholds.

    ``per_variable`` caps the values kept per variable (evenly spaced over the candidates), so
    one proposal scores at most ``per_variable ** 3`` combinations. Its ablation without the
    actual-causation test is ``causal_agent.agents.baselines.JointGreedy``.
    """

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self,
        agent: CausalRetryAgent,
        name: str = "causal-joint",
        thresholds: tuple[float, ...] = (),
        per_variable: int = 11,
    ) -> None:
        if per_variable < 2:
            raise ValueError(f"per_variable must be >= 2, got {per_variable}")
        self.agent = agent
        self.name = name
        self.thresholds = tuple(thresholds) or (agent.threshold,)
        self.per_variable = per_variable
        self.fallback = AutoCausal(agent, name=name, thresholds=self.thresholds)

    def _candidates(self, trial: FailedTrial) -> dict[ParamName, np.ndarray]:
        """Per actual cause: up to ``per_variable`` values of its actual-cause region."""
        out: dict[ParamName, np.ndarray] = {}
        for v, e in self.agent.explain(trial, variables=PARAM_NAMES).items():
            values = e.analysis.grid[e.analysis.actual_cause_mask]
            if values.size:
                keep = np.unique(np.linspace(0, values.size - 1, min(values.size, self.per_variable)).round())
                out[cast(ParamName, v)] = values[keep.astype(int)]
        return out

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        candidates = self._candidates(trial)
        if candidates:
            names = list(candidates)
            axes = [np.append(candidates[v], getattr(trial, v)) for v in names]  # or keep it
            mesh = [m.ravel() for m in np.meshgrid(*axes, indexing="ij")]
            params: dict[str, np.ndarray] = {k: np.full(mesh[0].size, getattr(trial, k)) for k in PARAM_NAMES}
            params.update(zip(names, mesh, strict=True))
            change = normalized_changes(params, trial.params()).sum(0)
            p = self.agent.predict_spill(params)
            for threshold in self.thresholds:
                ok = np.flatnonzero((p < threshold) & (change > 0))
                if ok.size:
                    i = ok[np.lexsort((p[ok], change[ok]))[0]]
                    new = {v: float(params[v][i]) for v in names if params[v][i] != getattr(trial, v)}
                    return Proposal.change(
                        trial,
                        reason=f"{'+'.join(new)} changed{' together' if len(new) > 1 else ''} "
                        f"(P(S) {p[i]:.3f} < {threshold})",
                        predicted_spill=float(p[i]),
                        **new,
                    )
        return self.fallback.propose(trial, rng)
