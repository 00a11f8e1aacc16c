"""Probabilistic actual causation (Fenton-Glynn's PC1) and alternative selection.

For a candidate cause X of outcome Y along a directed path P (X -> ... -> Y), W are the nodes
off P and Z the mediators on P. Given the actual values (x, w*, z*), X = x rather than x' is an
actual cause of Y = 1 when, for every subset Z' of Z,

    P(Y | do(W = w*, X = x, Z' = z*))  >  P(Y | do(W = w*, X = x')).

The left sides are the reference probabilities (one per Z'); the right side, as a function of
x', is the contrastive curve. Where it lies below every reference, probability raising holds:
those x' are the candidate alternatives. The paper's inequalities for RD (path RD -> S, Z empty)
and FU (path FU -> RV -> S, Z = {RV}) are special cases.

Alternative selection (paper, section 2.1): within the raising region keep the values whose
contrastive probability is below a threshold (default 0.1), then take the closest to the
current value. The criterion is pluggable (``Selector``): cost, or a set of available values.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from causal_agent.core.model import QueryModel

Selector = Callable[[np.ndarray, np.ndarray, float], int | None]
"""(candidate values, their contrastive probabilities, current value) -> index or None."""


def closest_selector(values: np.ndarray, probs: np.ndarray, current: float) -> int | None:
    """The paper's rule: the candidate closest to the current value."""
    if values.size == 0:
        return None
    return int(np.argmin(np.abs(values - current)))


def lowest_probability_selector(values: np.ndarray, probs: np.ndarray, current: float) -> int | None:
    """The candidate with the lowest predicted probability (ties: closest)."""
    if values.size == 0:
        return None
    return int(np.lexsort((np.abs(values - current), probs))[0])


def available_values_selector(available: Sequence[float]) -> Selector:
    """Restrict to a discrete set of available alternatives (e.g. the cups on the shelf)."""
    avail = np.asarray(available, dtype=float)

    def select(values: np.ndarray, probs: np.ndarray, current: float) -> int | None:
        if values.size == 0 or avail.size == 0:
            return None
        dist = np.abs(values[:, None] - avail[None, :]).min(axis=1)
        step = np.median(np.diff(values)) if values.size > 1 else np.inf
        ok = np.flatnonzero(dist <= step / 2 + 1e-12)
        return None if ok.size == 0 else int(ok[np.argmin(np.abs(values[ok] - current))])

    return select


@dataclass(frozen=True)
class PathAnalysis:
    """The actual-causation test of one cause along one path."""

    cause: str
    outcome: str
    path: tuple[str, ...]
    w: tuple[str, ...]
    z: tuple[str, ...]
    actual: float
    references: dict[tuple[str, ...], float]  # Z' -> P(Y | do(W=w*, X=x, Z'=z*))
    grid: np.ndarray  # contrastive values x'
    contrast: np.ndarray  # P(Y | do(W=w*, X=x'))
    raising: np.ndarray  # bool mask over grid: probability raising holds at x'
    extrapolated: bool

    @property
    def reference(self) -> float:
        """The binding reference: the smallest over the subsets Z'."""
        return min(self.references.values())

    @property
    def distinct(self) -> np.ndarray:
        """Grid values x' that are an alternative to x at all: at least one grid step away (x'
        = x, or a point closer than one step, is the actual value, not a contrast)."""
        step = float(np.min(np.diff(self.grid))) if self.grid.size > 1 else 0.0
        return np.abs(self.grid - self.actual) >= step - 1e-12

    @property
    def actual_cause_mask(self) -> np.ndarray:
        """The contrastive values x' for which X = x rather than x' is an actual cause of Y:
        probability raising holds and x' is distinct from x. The one definition that
        ``is_actual_cause``, the explanation's printout, ``select_alternative`` and the joint
        agent all use."""
        return self.raising & self.distinct

    @property
    def is_actual_cause(self) -> bool:
        """Whether X = x rather than some x' on the grid is an actual cause of Y."""
        return bool(self.actual_cause_mask.any())

    def raising_intervals(self) -> list[tuple[float, float]]:
        """The actual-cause region (``actual_cause_mask``) as intervals of grid values."""
        mask = self.actual_cause_mask
        out, start = [], None
        for k, flag in enumerate(mask):
            if flag and start is None:
                start = k
            if start is not None and (not flag or k == len(mask) - 1):
                end = k if flag else k - 1
                out.append((float(self.grid[start]), float(self.grid[end])))
                start = None
        return out


@dataclass(frozen=True)
class Alternative:
    """The selected alternative value for a cause, or the reason there is none."""

    cause: str
    value: float | None
    probability: float | None
    reason: str
    analysis: PathAnalysis | None = field(default=None, repr=False)


def directed_paths(dag: nx.DiGraph, cause: str, outcome: str) -> list[tuple[str, ...]]:
    return [tuple(p) for p in nx.all_simple_paths(dag, cause, outcome)]


def default_path(dag: nx.DiGraph, cause: str, outcome: str) -> tuple[str, ...]:
    """The path the paper analyses: the one through the most mediators (RD->S, FU->RV->S,
    RC->RV->S). Ties go to the lexicographically first."""
    paths = directed_paths(dag, cause, outcome)
    if not paths:
        raise ValueError(f"no directed path from {cause} to {outcome}")
    return sorted(paths, key=lambda p: (-len(p), p))[0]


def analyse_path(
    model: QueryModel,
    actual: Mapping[str, float],
    cause: str,
    outcome: str,
    path: Sequence[str],
    grid: np.ndarray | None = None,
    n_grid: int = 201,
    n_mc: int = 2000,
    seed: int = 0,
    cache: dict[tuple, float] | None = None,
) -> PathAnalysis:
    """Reference probabilities and the contrastive curve of ``cause`` along ``path``.

    Args:
        model: The fitted causal model.
        actual: Observed values of every node except the outcome.
        cause, outcome: X and Y.
        path: A directed path from X to Y in the model's DAG.
        grid: Contrastive values x'; default ``n_grid`` evenly spaced over X's range.
        n_mc: Monte Carlo samples per probability.
        cache: Reference probabilities already computed for this trial (analyses of several
            causes share them: RC's and FU's references are the same queries).
    """
    dag = model.dag
    path = tuple(path)
    if path[0] != cause or path[-1] != outcome or not nx.is_path(dag, list(path)):
        raise ValueError(f"{path} is not a directed path from {cause} to {outcome} in the DAG")
    for name, value in actual.items():
        if name not in model.variables:
            raise ValueError(f"unknown variable {name!r}; variables are {list(model.variables)}")
        model.variables[name].check(float(value))
    w = tuple(n for n in model.order if n not in path)
    z = tuple(path[1:-1])
    missing = [n for n in (*w, *z, cause) if n not in actual]
    if missing:
        raise ValueError(f"actual values missing for {missing}")
    var = model.variables[cause]
    grid = np.linspace(var.low, var.high, n_grid) if grid is None else np.asarray(grid, dtype=float)
    w_do = {n: float(actual[n]) for n in w}
    cache = {} if cache is None else cache
    references = {}
    for k in range(len(z) + 1):
        for subset in itertools.combinations(z, k):
            do = {**w_do, cause: float(actual[cause]), **{m: float(actual[m]) for m in subset}}
            key = (outcome, n_mc, seed, *sorted(do.items()))
            if key not in cache:
                cache[key] = float(model.prob(outcome, do, n_mc, seed)[0])
            references[subset] = cache[key]
    contrast = model.prob(outcome, {**w_do, cause: grid}, n_mc, seed)
    raising = contrast < min(references.values())
    extrapolated = any(
        model.extrapolation({**{n: actual[n] for n in (*w, *z)}, cause: actual[cause]}).values()
    )
    return PathAnalysis(
        cause=cause,
        outcome=outcome,
        path=path,
        w=w,
        z=z,
        actual=float(actual[cause]),
        references=references,
        grid=grid,
        contrast=contrast,
        raising=raising,
        extrapolated=extrapolated,
    )


def select_alternative(
    analysis: PathAnalysis, threshold: float = 0.1, selector: Selector = closest_selector
) -> Alternative:
    """Apply the paper's three steps: raising region, below ``threshold``, then ``selector``."""
    if analysis.reference < threshold:
        return Alternative(
            analysis.cause,
            None,
            None,
            f"P at the actual values ({analysis.reference:.3f}) is already below {threshold}: "
            "repeating the action is likely to succeed",
            analysis,
        )
    causes = analysis.actual_cause_mask
    if not causes.any():
        return Alternative(analysis.cause, None, None, "no raising region: not an actual cause", analysis)
    ok = causes & (analysis.contrast < threshold)
    if not ok.any():
        best = float(analysis.contrast[causes].min())
        return Alternative(
            analysis.cause,
            None,
            None,
            f"raising holds but no value has P < {threshold} (lowest {best:.3f})",
            analysis,
        )
    idx = selector(analysis.grid[ok], analysis.contrast[ok], analysis.actual)
    if idx is None:
        return Alternative(analysis.cause, None, None, "the selector accepted no candidate", analysis)
    return Alternative(
        analysis.cause,
        float(analysis.grid[ok][idx]),
        float(analysis.contrast[ok][idx]),
        "selected",
        analysis,
    )
