"""Causal discovery: PC (causal-learn) with a degenerate-Gaussian LRT, tiers and bootstrap.

causal-learn has no mixed-data test, so ``DegenerateGaussianLRT`` implements Tetrad's
degenerate-Gaussian likelihood-ratio test (Andrews et al. 2019) and is registered with
``causallearn.utils.cit.register_ci_test``: each discrete variable with k levels is embedded as
k-1 indicator columns, and X _||_ Y | Z is tested with

    LR = n * (log det Cov(X | Z) - log det Cov(X | Y, Z)),  df = dim(X) * dim(Y),

the Gaussian likelihood ratio of regressing X's embedding on Z with and without Y. With one
column each this is -n log(1 - rho^2) with rho the partial correlation.

causal-learn has no bootstrap for PC either: ``bootstrap_edges`` resamples rows and counts edge
types (none, ->, <-, --) over all resamples, on every core.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Literal

import networkx as nx
import numpy as np
import pandas as pd
from causallearn.graph.GraphNode import GraphNode
from causallearn.search.ConstraintBased.PC import pc
from causallearn.utils.cit import CIT_Base, register_ci_test
from causallearn.utils.PCUtils.BackgroundKnowledge import BackgroundKnowledge
from scipy.stats import chi2
from tqdm.auto import tqdm

DG_LRT = "dg_lrt"
EdgeType = Literal["none", "->", "<-", "--", "<->"]
EDGE_TYPES: tuple[EdgeType, ...] = ("none", "->", "<-", "--", "<->")


class DegenerateGaussianLRT(CIT_Base):
    """Tetrad's degenerate-Gaussian likelihood-ratio CI test for mixed data.

    Args:
        data: (n, p) array; discrete columns hold integer level codes.
        discrete: indices of the discrete columns (each embedded as k-1 indicators).
    """

    def __init__(self, data: np.ndarray, discrete: Sequence[int] = (), **kwargs: object) -> None:
        super().__init__(data, **kwargs)
        self.check_cache_method_consistent(DG_LRT, f"discrete={sorted(discrete)}")
        self.assert_input_data_is_valid()
        blocks, self.columns = [], []
        start = 0
        for j in range(data.shape[1]):
            col = data[:, j]
            if j in set(discrete):
                levels = np.unique(col)
                emb = (col[:, None] == levels[None, 1:]).astype(float)
            else:
                emb = col[:, None].astype(float)
            blocks.append(emb)
            self.columns.append(list(range(start, start + emb.shape[1])))
            start += emb.shape[1]
        embedded = np.hstack(blocks)
        self.cov = np.cov(embedded, rowvar=False, bias=True)
        self.n = data.shape[0]

    def _logdet_residual(self, x: list[int], z: list[int]) -> float:
        sxx = self.cov[np.ix_(x, x)]
        if z:
            sxz = self.cov[np.ix_(x, z)]
            szz = self.cov[np.ix_(z, z)] + 1e-10 * np.eye(len(z))  # degenerate columns stay finite
            sxx = sxx - sxz @ np.linalg.solve(szz, sxz.T)
        sign, logdet = np.linalg.slogdet(sxx + 1e-12 * np.eye(len(x)))
        return float(logdet) if sign > 0 else float("-inf")

    def __call__(self, X: int, Y: int, condition_set: Sequence[int] | None = None) -> float:
        xs, ys, cond, key = self.get_formatted_XYZ_and_cachekey(X, Y, condition_set)
        if key in self.pvalue_cache:
            return float(self.pvalue_cache[key])
        xe = [c for v in xs for c in self.columns[v]]
        ye = [c for v in ys for c in self.columns[v]]
        ze = [c for v in cond for c in self.columns[v]]
        lr = self.n * (self._logdet_residual(xe, ze) - self._logdet_residual(xe, ye + ze))
        p = float(chi2.sf(max(lr, 0.0), df=len(xe) * len(ye)))
        self.pvalue_cache[key] = p
        return p


register_ci_test(DG_LRT, DegenerateGaussianLRT)


def _background(names: Sequence[str], tiers: Sequence[Sequence[str]] | None) -> BackgroundKnowledge | None:
    if not tiers:
        return None
    bk = BackgroundKnowledge()
    for t, tier in enumerate(tiers):
        for name in tier:
            if name not in names:
                raise ValueError(f"tier variable {name!r} is not a column; columns are {list(names)}")
            bk.add_node_to_tier(GraphNode(name), t)
    return bk


def _edges_from_graph(graph: np.ndarray, names: Sequence[str]) -> dict[tuple[str, str], EdgeType]:
    """Edge type of every unordered pair (i < j) from causal-learn's endpoint matrix."""
    out: dict[tuple[str, str], EdgeType] = {}
    for i, j in itertools.combinations(range(len(names)), 2):
        a, b = graph[i, j], graph[j, i]
        # causal-learn: graph[j, i] == 1 and graph[i, j] == -1 means i -> j
        if a == 0 and b == 0:
            kind: EdgeType = "none"
        elif a == -1 and b == 1:
            kind = "->"
        elif a == 1 and b == -1:
            kind = "<-"
        elif a == -1 and b == -1:
            kind = "--"
        else:
            kind = "<->"
        out[(names[i], names[j])] = kind
    return out


def run_pc(
    data: pd.DataFrame,
    alpha: float = 0.01,
    tiers: Sequence[Sequence[str]] | None = None,
    discrete: Sequence[str] = (),
) -> dict[tuple[str, str], EdgeType]:
    """One PC run with the DG-LRT; returns the edge type of each pair of columns."""
    names = list(data.columns)
    unknown = set(discrete) - set(names)
    if unknown:
        raise ValueError(f"discrete columns {sorted(unknown)} are not in the data {names}")
    arr = data.to_numpy(dtype=float)
    cg = pc(
        arr,
        alpha=alpha,
        indep_test=DG_LRT,
        background_knowledge=_background(names, tiers),
        node_names=names,
        show_progress=False,
        discrete=[names.index(d) for d in discrete],
    )
    return _edges_from_graph(cg.G.graph, names)


@dataclass(frozen=True, slots=True)
class _BootstrapJob:
    data: pd.DataFrame
    seeds: tuple[int, ...]
    alpha: float
    tiers: tuple[tuple[str, ...], ...] | None
    discrete: tuple[str, ...]


def _bootstrap_chunk(job: _BootstrapJob) -> list[dict[tuple[str, str], EdgeType]]:
    out = []
    for seed in job.seeds:
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, len(job.data), len(job.data))
        out.append(run_pc(job.data.iloc[idx].reset_index(drop=True), job.alpha, job.tiers, job.discrete))
    return out


def bootstrap_edges(
    data: pd.DataFrame,
    resamples: int = 1000,
    alpha: float = 0.01,
    tiers: Sequence[Sequence[str]] | None = None,
    discrete: Sequence[str] = (),
    seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Edge-type frequencies over ``resamples`` bootstrap PC runs.

    Returns:
        DataFrame indexed by (a, b) pairs with one column per edge type ("none", "->", "<-",
        "--", "<->"), each the fraction of resamples with that type.
    """
    if resamples < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples}")
    workers = workers or len(os.sched_getaffinity(0))
    seeds = np.random.SeedSequence(seed).generate_state(resamples).tolist()
    chunk = max(1, min(50, resamples // (workers * 4) or 1))
    frozen_tiers = tuple(tuple(t) for t in tiers) if tiers else None
    jobs = [
        _BootstrapJob(data, tuple(seeds[k : k + chunk]), alpha, frozen_tiers, tuple(discrete))
        for k in range(0, resamples, chunk)
    ]
    results: list[dict[tuple[str, str], EdgeType]] = []
    bar = tqdm(total=resamples, disable=not progress, desc="PC bootstrap", unit="resample")
    if workers == 1:
        for job in jobs:
            results += _bootstrap_chunk(job)
            bar.update(len(job.seeds))
    else:
        with ProcessPoolExecutor(workers) as pool:
            for job, chunk_results in zip(jobs, pool.map(_bootstrap_chunk, jobs), strict=True):
                results += chunk_results
                bar.update(len(job.seeds))
    bar.close()
    pairs = list(results[0])
    counts = pd.DataFrame(0.0, index=pd.MultiIndex.from_tuples(pairs, names=["a", "b"]), columns=EDGE_TYPES)
    for edges in results:
        for pair, kind in edges.items():
            counts.loc[pair, kind] += 1
    return counts / resamples


def dag_from_frequencies(freqs: pd.DataFrame, threshold: float = 0.5) -> nx.DiGraph:
    """The DAG of stable edges: directed edge types with frequency above ``threshold``.

    Raises:
        ValueError: a pair's most frequent stable type is undirected or bidirected (no DAG),
            or the stable edges form a cycle.
    """
    g = nx.DiGraph()
    g.add_nodes_from({n for pair in freqs.index for n in pair})
    for (a, b), row in freqs.iterrows():
        kind = row.idxmax()
        if row[kind] <= threshold or kind == "none":
            continue
        if kind == "->":
            g.add_edge(a, b)
        elif kind == "<-":
            g.add_edge(b, a)
        else:
            raise ValueError(f"edge {a} {kind} {b} is stable ({row[kind]:.2f}) but not oriented")
    if not nx.is_directed_acyclic_graph(g):
        raise ValueError(f"stable edges form a cycle: {nx.find_cycle(g)}")
    return g
