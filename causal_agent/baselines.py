"""Baseline retry policies, all implementing ``causal_agent.policy.RetryPolicy``."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import ClassVar, cast

import numpy as np

from causal_agent.agent import CausalRetryAgent
from causal_agent.policy import FailedTrial, Proposal
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, ParamName, normalized_changes


class RandomRetry:
    """Uniform in range on the same variable(s): the 'extreme opposite' of the paper's intro."""

    def __init__(self, variables: Sequence[str] = ("rd",), name: str | None = None) -> None:
        bad = [v for v in variables if v not in PARAM_NAMES]
        if bad or not variables:
            raise ValueError(
                f"variables must be a non-empty subset of {list(PARAM_NAMES)}, got {list(variables)}"
            )
        self.variables = tuple(variables)
        self.name = name or f"random-{'+'.join(self.variables)}"

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        new = {v: float(rng.uniform(*PARAM_RANGES[v])) for v in self.variables}  # type: ignore[index]
        return Proposal.change(trial, reason="uniform random", **new)


class SafeCorner:
    """No model, no search: every corrected variable goes to the end of its range that physics
    says is safest (largest target RC, emptiest source FU, widest rim RD). It shows what success
    costs when the size of the change does not matter."""

    SAFEST: ClassVar[dict[str, float]] = {
        "rc": PARAM_RANGES["rc"][1],
        "fu": PARAM_RANGES["fu"][0],
        "rd": PARAM_RANGES["rd"][1],
    }

    def __init__(self, variables: Sequence[str] = PARAM_NAMES, name: str | None = None) -> None:
        bad = [v for v in variables if v not in PARAM_NAMES]
        if bad or not variables:
            raise ValueError(
                f"variables must be a non-empty subset of {list(PARAM_NAMES)}, got {list(variables)}"
            )
        self.variables = tuple(variables)
        self.name = name or f"corner-{'+'.join(self.variables)}"
        self.training_pours = 0  # a fixed rule: it learns nothing from simulated pours

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.change(trial, reason="safest corner", **{v: self.SAFEST[v] for v in self.variables})


class PredictiveGreedy:
    """Ablation: the same learned model, without actual causation. Over a grid of each variable
    (others kept), take the value closest to the current one whose predicted P(S | do(RC, FU, RD))
    (RV sampled from its mechanism) is below the threshold; over several variables, the smallest
    normalized change."""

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
        moved = FailedTrial(trial.rc, fu_new, trial.rd, float(np.clip(rv_new, 0, 2)), True)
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

    ``causes_only=False`` is the predictive ablation: every variable over its whole range, no
    actual-causation test. ``per_variable`` caps the values kept per variable (evenly spaced
    over the candidates), so one proposal scores at most ``per_variable ** 3`` combinations.
    """

    def __init__(
        self,
        agent: CausalRetryAgent,
        name: str = "causal-joint",
        thresholds: tuple[float, ...] = (),
        causes_only: bool = True,
        per_variable: int = 11,
    ) -> None:
        if per_variable < 2:
            raise ValueError(f"per_variable must be >= 2, got {per_variable}")
        self.agent = agent
        self.name = name
        self.thresholds = tuple(thresholds) or (agent.threshold,)
        self.causes_only = causes_only
        self.per_variable = per_variable
        self.fallback = AutoCausal(agent, name=name, thresholds=self.thresholds)

    def _candidates(self, trial: FailedTrial) -> dict[ParamName, np.ndarray]:
        if not self.causes_only:
            return {v: np.linspace(*PARAM_RANGES[v], self.per_variable) for v in PARAM_NAMES}
        out: dict[ParamName, np.ndarray] = {}
        for v, e in self.agent.explain(trial, variables=PARAM_NAMES).items():
            values = e.analysis.grid[e.analysis.raising]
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
                        reason=f"{'+'.join(new)} changed together (P(S) {p[i]:.3f} < {threshold})",
                        predicted_spill=float(p[i]),
                        **new,
                    )
        return self.fallback.propose(trial, rng)


__all__ = ["AutoCausal", "BreadthFirstSearch", "JointCausal", "PredictiveGreedy", "RandomRetry", "SafeCorner"]
