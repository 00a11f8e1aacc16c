"""Baseline retry policies, all implementing ``pouring_env.task.RetryPolicy``: the model-free
ones (random retry, the safe corner, repeating unchanged and giving up: ``pouring_env.baselines``,
re-exported here), and the model-based ones without actual causation: greedy prediction,
breadth-first search after Diehl et al., and ``JointGreedy`` (the joint agent's search over every
variable's whole range, the ablation of ``causal_agent.agents.causal.JointCausal``)."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from causal_agent.agents.causal import CausalRetryAgent, JointCausal
from pouring_env.baselines import GiveUp, RandomRetry, RepeatUnchanged, SafeCorner
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, ParamName
from pouring_env.task import FailedTrial, Proposal


class PredictiveGreedy:
    """Ablation: the same learned model, without actual causation. Over a grid of each variable
    (others kept), take the value closest to the current one whose predicted P(S | do(RC, FU, RD))
    (RV sampled from its mechanism) is below the threshold; over several variables, the smallest
    normalized change."""

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self,
        agent: CausalRetryAgent,
        variables: Sequence[str] = ("rd",),
        threshold: float = 0.1,
        n_grid: int = 101,
        name: str | None = None,
    ) -> None:
        self.agent = agent
        self.variables = tuple(variables)
        self.threshold = threshold
        self.n_grid = n_grid
        self.name = name or f"greedy-{'+'.join(self.variables)}"

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        best: tuple[float, str, float, float] | None = None
        for v in self.variables:
            lo, hi = PARAM_RANGES[v]  # type: ignore[index]
            grid = np.linspace(lo, hi, self.n_grid)
            params: dict[str, np.ndarray] = {k: np.full(self.n_grid, getattr(trial, k)) for k in PARAM_NAMES}
            params[v] = grid
            p = self.agent.predict_spill(params)
            ok = np.flatnonzero((p < self.threshold) & (np.abs(grid - getattr(trial, v)) > 1e-9))
            if ok.size == 0:
                continue
            k = ok[np.argmin(np.abs(grid[ok] - getattr(trial, v)))]
            cost = abs(grid[k] - getattr(trial, v)) / (hi - lo)
            if best is None or cost < best[0]:
                best = (cost, v, float(grid[k]), float(p[k]))
        if best is None:
            return Proposal.none(f"no value of {list(self.variables)} predicted below {self.threshold}")
        _, v, value, prob = best
        return Proposal.change(trial, reason=f"greedy {v}", predicted_spill=prob, **{v: value})


class BreadthFirstSearch:
    """After Diehl and Ramirez-Amaro (2023): discretize RC, FU, RD into ``bins`` intervals each;
    breadth-first from the failed parametrization's bin, one variable +-1 bin per expansion,
    until the predicted success 1 - P(S | do(RC, FU, RD)) at a bin centre clears
    ``1 - threshold``. Their network is a discrete CBN; here the prediction comes from the same
    learned model as the other policies, so the comparison isolates the search strategy."""

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self,
        agent: CausalRetryAgent,
        variables: Sequence[str] = PARAM_NAMES,
        bins: int = 10,
        threshold: float = 0.1,
        max_nodes: int = 2000,
        name: str | None = None,
    ) -> None:
        self.agent = agent
        self.variables = tuple(v for v in PARAM_NAMES if v in variables)
        self.bins = bins
        self.threshold = threshold
        self.max_nodes = max_nodes
        self.name = name or f"bfs-{'+'.join(self.variables)}"
        self.edges: dict[str, np.ndarray] = {v: np.linspace(*PARAM_RANGES[v], bins + 1) for v in PARAM_NAMES}

    def _bin(self, v: str, x: float) -> int:
        return int(np.clip(np.searchsorted(self.edges[v], x, side="right") - 1, 0, self.bins - 1))

    def _centre(self, v: str, b: int) -> float:
        e = self.edges[v]
        return float((e[b] + e[b + 1]) / 2)

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        start = tuple(self._bin(v, getattr(trial, v)) for v in self.variables)
        seen = {start}
        frontier: deque[tuple[int, ...]] = deque([start])
        expanded = 0
        while frontier and expanded < self.max_nodes:
            layer = list(frontier)
            frontier.clear()
            params: dict[str, np.ndarray] = {k: np.full(len(layer), getattr(trial, k)) for k in PARAM_NAMES}
            for j, v in enumerate(self.variables):
                params[v] = np.array([self._centre(v, node[j]) for node in layer])
            p = self.agent.predict_spill(params)
            expanded += len(layer)
            ok = [i for i in range(len(layer)) if p[i] < self.threshold and layer[i] != start]
            if ok:
                i = min(ok, key=lambda i: p[i])
                node = layer[i]
                new = {
                    v: self._centre(v, node[j]) for j, v in enumerate(self.variables) if node[j] != start[j]
                }
                return Proposal.change(
                    trial,
                    reason=f"bfs depth {sum(abs(a - b) for a, b in zip(node, start, strict=True))}",
                    predicted_spill=float(p[i]),
                    **new,
                )
            for node in layer:
                for j in range(len(self.variables)):
                    for step in (-1, 1):
                        nxt = list(node)
                        nxt[j] += step
                        t = tuple(nxt)
                        if 0 <= nxt[j] < self.bins and t not in seen:
                            seen.add(t)
                            frontier.append(t)
        return Proposal.none(f"no bin within {expanded} expansions predicted below {self.threshold}")


class JointGreedy(JointCausal):
    """Ablation of ``JointCausal``: the same joint search and selection, over every variable's
    whole range (``per_variable`` evenly spaced values each), with no actual-causation test."""

    version = "1"
    """The behaviour's version, which the records' fingerprint holds (``pouring_env.fingerprint``):
    raise it when a change alters what the policy proposes."""

    def __init__(
        self,
        agent: CausalRetryAgent,
        name: str = "greedy-joint",
        thresholds: tuple[float, ...] = (),
        per_variable: int = 11,
    ) -> None:
        super().__init__(agent, name=name, thresholds=thresholds, per_variable=per_variable)

    def _candidates(self, trial: FailedTrial) -> dict[ParamName, np.ndarray]:
        return {v: np.linspace(*PARAM_RANGES[v], self.per_variable) for v in PARAM_NAMES}


__all__ = [
    "BreadthFirstSearch",
    "GiveUp",
    "JointGreedy",
    "PredictiveGreedy",
    "RandomRetry",
    "RepeatUnchanged",
    "SafeCorner",
]
