"""A bootstrap ensemble of causal models: the same DAG, each member's mechanisms fitted on a
resample of the data, as an approximate posterior over the mechanisms.

Queries return one answer per member (shape (M, B)); the posterior predictive is their weighted
mean. ``log_likelihood`` scores observations under every member, so a caller can reweight the
members by what it saw (Bayes' rule over the ensemble: members that predicted the observation
well gain weight). The bootstrap is the classical cheap stand-in for a posterior (Efron and
Tibshirani 1993; Lakshminarayanan et al. 2017 for networks): it captures the sampling error of
the fit, not a wrong model family, so its calibration is measured, not assumed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd

from causal_agent.core.mechanisms import Family, TrainConfig
from causal_agent.core.model import CausalModel, ModelFileError, load_payload, save_payload
from causal_agent.core.variables import Variable

ENSEMBLE_FORMAT = "pouring-spill-causal-ensemble/1"


class ModelEnsemble:
    """M fitted ``CausalModel`` members over the same variables and DAG.

    Args:
        members: The fitted models (at least one).
        extra: Metadata kept with the file (data, rows, seed...).
    """

    def __init__(self, members: Sequence[CausalModel], extra: Mapping[str, Any] | None = None) -> None:
        if not members:
            raise ValueError("an ensemble needs at least one member")
        first = members[0]
        for m in members[1:]:
            if m.variables != first.variables or set(m.dag.edges) != set(first.dag.edges):
                raise ValueError("ensemble members must share variables and DAG")
        self.members = list(members)
        self.extra: dict[str, Any] = dict(extra or {})

    def __len__(self) -> int:
        return len(self.members)

    @property
    def variables(self) -> dict[str, Variable]:
        return self.members[0].variables

    @property
    def dag(self) -> nx.DiGraph:
        return self.members[0].dag

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(
        cls,
        dag: nx.DiGraph,
        variables: Mapping[str, Variable],
        data: pd.DataFrame,
        members: int = 8,
        seed: int = 0,
        families: Mapping[str, Family] | None = None,
        config: TrainConfig | None = None,
        bootstrap: bool = True,
        progress: Callable[[int, int], None] | None = None,
    ) -> ModelEnsemble:
        """Fit ``members`` models, member k on a bootstrap resample of ``data`` drawn from
        ``(seed, k)`` with network seed ``seed * 1000 + k`` (``bootstrap=False``: every member
        on all rows, differing only by initialization and minibatch order)."""
        if members < 1:
            raise ValueError(f"members must be >= 1, got {members}")
        if len(data) < 2:
            raise ValueError(f"data must have at least 2 rows, got {len(data)}")
        t0 = time.perf_counter()
        fitted = []
        for k in range(members):
            rows = data
            if bootstrap:
                idx = np.random.default_rng([seed, k]).integers(0, len(data), len(data))
                rows = data.iloc[idx].reset_index(drop=True)
            model = CausalModel(dag, variables, families, config)
            fitted.append(model.fit(rows, seed=seed * 1000 + k))
            if progress is not None:
                progress(k + 1, members)
        extra = {
            "rows": len(data),
            "members": members,
            "seed": seed,
            "bootstrap": bootstrap,
            "fit_seconds": time.perf_counter() - t0,
        }
        return cls(fitted, extra)

    # ------------------------------------------------------------------ queries
    def prob(self, target: str, do: Mapping[str, Any], n_mc: int = 500, seed: int = 0) -> np.ndarray:
        """P(target = 1 | do(...)) under every member, shape (M, B)."""
        return np.stack([m.prob(target, do, n_mc, seed) for m in self.members])

    def log_likelihood(self, values: Mapping[str, Any], nodes: list[str]) -> np.ndarray:
        """Per member and row, the log-likelihood of ``nodes`` given their parents, shape (M, rows)."""
        return np.stack([m.log_prob_rows(values, nodes) for m in self.members])

    def mean_model(self) -> EnsembleMean:
        """The ensemble as one model whose probabilities are the members' mean (a
        ``QueryModel``): what the actual-causation analysis of the whole ensemble reads."""
        return EnsembleMean(self)

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path, extra: Mapping[str, Any] | None = None) -> Path:
        """One file with every member (each checksummed) and the metadata."""
        meta = {**self.extra, **(extra or {})}
        payload = {
            "format": ENSEMBLE_FORMAT,
            "members": [m.to_payload() for m in self.members],
            "extra": meta,
        }
        return save_payload(payload, path)

    @classmethod
    def load(cls, path: str | Path, expect_variables: Mapping[str, Variable] | None = None) -> ModelEnsemble:
        """Load a saved ensemble.

        Raises:
            ModelFileError: missing, corrupt, of another format, or fitted for other variables.
        """
        payload = load_payload(path)
        if not isinstance(payload, dict) or payload.get("format") != ENSEMBLE_FORMAT:
            raise ModelFileError(f"{path} is not a {ENSEMBLE_FORMAT} file")
        members = [
            CausalModel.from_payload(p, expect_variables, source=f"{path} member {k}")
            for k, p in enumerate(payload["members"])
        ]
        return cls(members, payload.get("extra", {}))


class EnsembleMean:
    """A ``ModelEnsemble`` answering queries as one model: P(target | do) averaged over the
    members (the posterior predictive under uniform weights); a value is extrapolated when it
    lies outside any member's training range."""

    def __init__(self, ensemble: ModelEnsemble) -> None:
        self.ensemble = ensemble
        first = ensemble.members[0]
        self.dag = first.dag
        self.variables = first.variables
        self.order = first.order

    def prob(self, target: str, do: Mapping[str, Any], n_mc: int = 500, seed: int = 0) -> np.ndarray:
        return self.ensemble.prob(target, do, n_mc, seed).mean(0)

    def extrapolation(self, do: Mapping[str, Any]) -> dict[str, bool]:
        flags = [m.extrapolation(do) for m in self.ensemble.members]
        return {k: any(f[k] for f in flags) for k in flags[0]}
