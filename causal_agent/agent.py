"""``CausalRetryAgent``: explain a spill by probabilistic actual causation and propose a retry."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd

from causal_agent.actual_causation import (
    Alternative,
    PathAnalysis,
    Selector,
    analyse_path,
    closest_selector,
    directed_paths,
    select_alternative,
)
from causal_agent.mechanisms import Family, TrainConfig
from causal_agent.model import CausalModel
from causal_agent.policy import FailedTrial, Proposal
from causal_agent.variables import POURING_COLUMNS, POURING_VARIABLES, paper_dag
from pouring_env.params import PARAM_NAMES

SHIPPED_WEIGHTS = "pouring_nade.pt"
NODE = {"rc": "RC", "fu": "FU", "rd": "RD"}


def to_model_frame(df: pd.DataFrame) -> pd.DataFrame:
    """Dataset columns (rc, fu, rd, rv, spilled) as model nodes (RC, FU, RD, RV, S)."""
    missing = [c for c in POURING_COLUMNS.values() if c not in df.columns]
    if missing:
        raise ValueError(f"dataset lacks columns {missing}")
    return pd.DataFrame({node: df[col].astype(float) for node, col in POURING_COLUMNS.items()})


def default_path(dag: nx.DiGraph, cause: str, outcome: str) -> tuple[str, ...]:
    """The path the paper analyses: the one through the most mediators (RD->S, FU->RV->S,
    RC->RV->S). Ties go to the lexicographically first."""
    paths = directed_paths(dag, cause, outcome)
    if not paths:
        raise ValueError(f"no directed path from {cause} to {outcome}")
    return sorted(paths, key=lambda p: (-len(p), p))[0]


@dataclass(frozen=True)
class VariableExplanation:
    variable: str
    analysis: PathAnalysis
    alternative: Alternative


class CausalRetryAgent:
    """Wraps a causal model of the pour; decides actual causes and proposes retry parameters.

    Args:
        model: A fitted ``CausalModel`` over RC, FU, RD, RV, S.
        variables: Variables it may change, in order of preference for ``propose``.
        threshold: Spill probability an alternative must stay below (paper: 0.1).
        selector: Picks among candidates (default: closest to the current value).
        n_grid: Contrastive values per variable.
        n_mc: Monte Carlo samples per interventional probability.
        name: Policy name in benchmarks.

    ``propose`` with several variables analyses each and returns the alternative with the
    smallest normalized change (|x' - x| / range). With none, if the predicted spill probability
    at the actual values is already below the threshold (``repeat_when_low``, the paper's example
    2) it proposes repeating the action unchanged; otherwise it returns a ``Proposal`` whose
    ``params`` is None and whose ``reason`` says why.
    """

    def __init__(
        self,
        model: CausalModel,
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
        return {"RC": trial.rc, "FU": trial.fu, "RD": trial.rd, "RV": float(np.clip(trial.rv, 0.0, 2.0))}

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
            node = NODE[v]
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
        best = min(candidates, key=lambda p: p.normalized_change(trial))
        return dataclasses.replace(best, details={"explanations": explanations})

    def predict_spill(
        self,
        params: pd.DataFrame | Mapping[str, np.ndarray],
        rv: np.ndarray | None = None,
        n_mc: int | None = None,
    ) -> np.ndarray:
        """P(S | do(RC, FU, RD)) (RV sampled) or, with ``rv``, P(S | do(RC, FU, RD, RV))."""
        do = {NODE[k]: np.asarray(params[k], dtype=float) for k in PARAM_NAMES}
        if rv is not None:
            do["RV"] = np.clip(np.asarray(rv, dtype=float), 0.0, 2.0)
        return self.model.prob(self.outcome, do, n_mc or self.n_mc)
