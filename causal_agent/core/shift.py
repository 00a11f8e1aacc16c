"""Sparse mechanism shift: which mechanisms of a fitted model moved in new data, and a small
correction of only those, so every other mechanism keeps what it learned from its own data.

A shifted mechanism is the fitted one plus an affine offset of its location (Gaussian) or logit
(Bernoulli) in the mechanism's normalized parent inputs: 1 + k parameters for k parents, fitted
by penalized maximum likelihood on the new rows while the network stays frozen. The test of a
node is the likelihood ratio of that offset against none, 2 (l1 - l0), referred to chi-squared
with 1 + k degrees of freedom (conservative: the penalty shrinks l1).

Written by hand: the libraries that test for distribution shift (e.g. alibi-detect) test the
joint or marginal distributions; a per-mechanism test and correction of a fitted causal model is
what invariance under sparse mechanism shift asks for and none of them does.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import torch
from scipy.stats import chi2, norm
from torch import nn

from causal_agent.core.mechanisms import Mechanism
from causal_agent.core.model import CausalModel


class ShiftedMechanism(Mechanism):
    """``base`` with an affine offset on its first output (location or logit); the base network
    is shared and frozen."""

    def __init__(self, base: Mechanism) -> None:
        if base.family == "mixture":
            raise ValueError(f"{base.variable.name}: a mixture mechanism has no single location to shift")
        nn.Module.__init__(self)
        self.variable, self.parents, self.family = base.variable, base.parents, base.family
        self.components = base.components
        self.y_mid, self.y_half = base.y_mid, base.y_half
        self.net = base.net
        for p in self.net.parameters():
            p.requires_grad_(False)
        self.register_buffer("p_mid", base.p_mid.clone())  # type: ignore[operator]
        self.register_buffer("p_half", base.p_half.clone())  # type: ignore[operator]
        self.offset = nn.Linear(max(1, len(self.parents)), 1)
        nn.init.zeros_(self.offset.weight)
        nn.init.zeros_(self.offset.bias)

    def forward(self, parents: torch.Tensor) -> torch.Tensor:
        x = self._inputs(parents)
        out = self.net(x)
        return torch.cat([out[..., :1] + self.offset(x), out[..., 1:]], -1)


@dataclass(frozen=True)
class ShiftTest:
    """One node's test: the likelihood-ratio statistic, its degrees of freedom and p-value, and
    the rows it was computed on."""

    node: str
    statistic: float
    df: int
    p_value: float
    rows: int


def fit_shift(
    mechanism: Mechanism, y: np.ndarray, parents: np.ndarray, l2: float = 1.0, steps: int = 200
) -> tuple[ShiftedMechanism, float]:
    """The offset that best explains ``y`` given ``parents`` (rows, k) on top of ``mechanism``
    (L2 penalty ``l2`` on the offset), and the log-likelihood it gains over no offset."""
    shifted = ShiftedMechanism(mechanism)
    yt = torch.as_tensor(np.asarray(y, dtype=np.float32))
    xt = torch.as_tensor(np.asarray(parents, dtype=np.float32).reshape(len(yt), -1))
    with torch.no_grad():
        l0 = float(mechanism.log_prob(yt, xt).sum())
    params = list(shifted.offset.parameters())
    opt = torch.optim.LBFGS(params, lr=0.5, max_iter=steps, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        penalty = sum((p**2).sum() for p in params)
        loss = -shifted.log_prob(yt, xt).sum() + l2 * penalty
        loss.backward()
        return loss

    opt.step(closure)
    shifted.eval()
    with torch.no_grad():
        l1 = float(shifted.log_prob(yt, xt).sum())
    return shifted, max(0.0, l1 - l0)


def _columns(model: CausalModel, node: str, rows: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(rows[node], dtype=np.float32)
    cols = [np.asarray(rows[p], dtype=np.float32) for p in model.parents[node]]
    x = np.stack(cols, 1) if cols else np.zeros((len(y), 0), dtype=np.float32)
    return y, x


def shift_test(model: CausalModel, node: str, rows: Mapping[str, np.ndarray], l2: float = 1.0) -> ShiftTest:
    """Whether ``node``'s mechanism moved in ``rows`` (the node's and its parents' values)."""
    y, x = _columns(model, node, rows)
    _, gain = fit_shift(model.mechanisms[node], y, x, l2)
    df = 1 + len(model.parents[node])
    stat = 2.0 * gain
    return ShiftTest(node, stat, df, float(chi2.sf(stat, df)), len(y))


def two_sample_shift_test(
    model: CausalModel,
    node: str,
    rows: Mapping[str, np.ndarray],
    reference: Mapping[str, np.ndarray],
    l2: float = 1.0,
) -> ShiftTest:
    """Whether ``node``'s mechanism differs between ``rows`` and ``reference``, whatever the
    fitted mechanism's own misfit: each sample's offset against one offset shared by both (the
    likelihood ratio of the two fits against the pooled one, chi-squared with 1 + k degrees of
    freedom). Where ``shift_test`` on a large sample of the fitting world itself rejects (a
    misfit that a few dozen pours cannot show), this asks only what changed."""
    pooled = {k: np.concatenate([np.asarray(rows[k]), np.asarray(reference[k])]) for k in rows}
    gains = [shift_test(model, node, r, l2).statistic for r in (rows, reference, pooled)]
    df = 1 + len(model.parents[node])
    stat = max(0.0, gains[0] + gains[1] - gains[2])
    return ShiftTest(node, stat, df, float(chi2.sf(stat, df)), len(next(iter(rows.values()))))


@torch.no_grad()
def score_statistics(
    mechanism: Mechanism, ys: torch.Tensor, parents: torch.Tensor, l2: float = 1.0
) -> torch.Tensor:
    """The penalized score statistic of ``ShiftedMechanism``'s offset at zero, for each row of
    ``ys`` (draws, n) at the same ``parents`` (n, k): g' (I + 2 l2)^-1 g, with g the offset's
    score and I its Fisher information (for a Gaussian location and a Bernoulli logit the observed
    and expected information agree and do not depend on y). The first-order form of
    ``shift_test``'s likelihood ratio, in closed form: no fit, so thousands of draws cost
    milliseconds."""
    if mechanism.family == "mixture":
        raise ValueError(f"{mechanism.variable.name}: a mixture mechanism has no single location to shift")
    x = mechanism._inputs(parents)
    ones = torch.ones((len(x), 1), dtype=x.dtype)
    design = torch.cat([ones, x], 1) if mechanism.parents else ones
    out = mechanism(parents)
    if mechanism.family == "bernoulli":
        p = torch.sigmoid(out[:, 0])
        resid, weight = ys - p, p * (1 - p)
    else:
        mu, sd = out[:, 0], out[:, 1].clamp(-7, 3).exp()
        z = (ys - mechanism.y_mid) / mechanism.y_half
        resid, weight = (z - mu) / sd**2, 1 / sd**2
    g = resid @ design
    info = design.T @ (weight[:, None] * design) + 2 * l2 * torch.eye(design.shape[1])
    return (g @ torch.linalg.inv(info) * g).sum(-1)


@torch.no_grad()
def _draw(
    mechanism: Mechanism, parents: torch.Tensor, draws: int, generator: torch.Generator
) -> torch.Tensor:
    """``draws`` independent samples (draws, n) of the node at each row of ``parents`` (unlike
    ``Mechanism.sample``, whose noise is shared across a batch), clipped to its range."""
    out = mechanism(parents)
    n = len(out)
    if mechanism.family == "bernoulli":
        return (torch.rand((draws, n), generator=generator) < torch.sigmoid(out[:, 0])).float()
    mu, sd = out[:, 0], out[:, 1].clamp(-7, 3).exp()
    y = mechanism.y_mid + mechanism.y_half * (mu + sd * torch.randn((draws, n), generator=generator))
    return y.clamp(mechanism.variable.low, mechanism.variable.high)


def ensemble_shift_test(
    members: Sequence[CausalModel],
    node: str,
    rows: Mapping[str, np.ndarray],
    l2: float = 1.0,
    draws: int = 400,
    seed: int = 0,
) -> ShiftTest:
    """Whether ``node``'s mechanism moved in ``rows``, judged against the ensemble's own spread:
    each member's score statistic (``score_statistics``) is referred to its distribution when the
    rows' values are drawn, at the same parents, from the other members (the mechanisms the data
    that fitted the ensemble leave plausible; a one-member ensemble: from itself), ``draws``
    draws; the member's p-value is (1 + #null >= observed) / (1 + draws), and the test's is the
    median over members. Where ``shift_test`` refers one member's statistic to chi-squared, so
    that on many rows any misfit of that member rejects (the shipped world's own 1,000 pours
    reject RV), this asks whether the rows are further from the ensemble than its members are
    from each other. Reproducible: the draws come from ``seed`` and the number of rows."""
    if draws < 1:
        raise ValueError(f"draws must be >= 1, got {draws}")
    if not members:
        raise ValueError("members must hold at least one model")
    y, x = _columns(members[0], node, rows)
    yt, xt = torch.as_tensor(y), torch.as_tensor(x)
    generator = torch.Generator().manual_seed(int(seed) * 1_000_003 + len(y))
    ps, stats = [], []
    for i, model in enumerate(members):
        mech = model.mechanisms[node]
        observed = float(score_statistics(mech, yt[None], xt, l2)[0])
        others = [j for j in range(len(members)) if j != i] or [i]
        picks = torch.randint(len(others), (draws,), generator=generator)
        null = torch.cat(
            [
                score_statistics(mech, _draw(members[j].mechanisms[node], xt, int(k), generator), xt, l2)
                for j, k in zip(others, torch.bincount(picks, minlength=len(others)).tolist(), strict=True)
                if k
            ]
        )
        ps.append((1 + int((null >= observed).sum())) / (1 + draws))
        stats.append(observed)
    df = 1 + len(members[0].parents[node])
    return ShiftTest(node, float(np.median(stats)), df, float(np.median(ps)), len(y))


SELECTION_NODES: Final = 32
"""Quadrature nodes of ``Selected``'s normalizer (standard normal quantiles at (k + 0.5) / K)."""


@dataclass(frozen=True)
class Selected:
    """Rows of a Gaussian node seen only because a child came out as it did (a first pour shown
    because it spilled): their likelihood is the node's density conditional on that selection,
    p(y | x) P(sel | y, x) / Z(x), with Z(x) = E_{y ~ p(.|x)} P(sel | y, x). Only Z depends on the
    node's mechanism beyond p(y | x), so ``fine_tune`` adds -log Z (by quadrature over the node's
    own Gaussian, differentiable through its location and scale).

    Args:
        y: The node's values (n,).
        parents: Its parents' values (n, k).
        accept: P(sel | node values) for a (n, K) tensor of node values, differentiable in them
            (e.g. the child's mechanism at the rows' other parents).
    """

    y: np.ndarray
    parents: np.ndarray
    accept: Callable[[torch.Tensor], torch.Tensor]


def _log_selection(mechanism: Mechanism, selected: Selected) -> torch.Tensor:
    """Sum over ``selected``'s rows of log p(y | x) - log Z(x) (``Selected``)."""
    if mechanism.family != "gaussian":
        raise ValueError(f"{mechanism.variable.name}: a selection model needs a Gaussian mechanism")
    yt = torch.as_tensor(np.asarray(selected.y, dtype=np.float32))
    xt = torch.as_tensor(np.asarray(selected.parents, dtype=np.float32).reshape(len(yt), -1))
    eps = torch.as_tensor(norm.ppf((np.arange(SELECTION_NODES) + 0.5) / SELECTION_NODES), dtype=torch.float32)
    out = mechanism(xt)
    mu, sd = out[:, :1], out[:, 1:2].clamp(-7, 3).exp()
    draws = mechanism.y_mid + mechanism.y_half * (mu + sd * eps[None, :])
    draws = draws.clamp(mechanism.variable.low, mechanism.variable.high)
    z = selected.accept(draws).mean(1).clamp_min(1e-6)
    return (mechanism.log_prob(yt, xt) - z.log()).sum()


def fine_tune(
    mechanism: Mechanism,
    y: np.ndarray,
    parents: np.ndarray,
    l2sp: float = 3.0,
    steps: int = 200,
    selected: Selected | None = None,
) -> Mechanism:
    """A copy of ``mechanism`` whose whole network is refitted on ``y`` given ``parents``, pulled
    towards the fitted weights by ``l2sp`` times their squared distance (L2-SP, Li et al. 2018):
    a correction of any shape, where the offset (``fit_shift``) can only tilt the fitted one.
    ``selected`` rows join the fit with their selection modelled (``Selected``)."""
    tuned = copy.deepcopy(mechanism)
    yt = torch.as_tensor(np.asarray(y, dtype=np.float32))
    xt = torch.as_tensor(np.asarray(parents, dtype=np.float32).reshape(len(yt), len(mechanism.parents)))
    params = list(tuned.net.parameters())
    start = [p.detach().clone() for p in params]
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.LBFGS(params, lr=0.5, max_iter=steps, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        penalty = sum(((p - q) ** 2).sum() for p, q in zip(params, start, strict=True))
        loss = -tuned.log_prob(yt, xt).sum() + l2sp * penalty
        if selected is not None:
            loss = loss - _log_selection(tuned, selected)
        loss.backward()
        return loss

    opt.step(closure)
    for p in params:
        p.requires_grad_(False)
    tuned.eval()
    return tuned


def fine_tuned_model(
    model: CausalModel, nodes: list[str], rows: Mapping[str, np.ndarray], l2sp: float = 3.0
) -> CausalModel:
    """A copy of ``model`` whose ``nodes`` are fine-tuned on ``rows`` (``fine_tune``); the other
    mechanisms are the original objects, unchanged."""
    return _replaced(model, nodes, rows, lambda m, y, x: fine_tune(m, y, x, l2sp))


def selection_fine_tuned_model(
    model: CausalModel,
    nodes: list[str],
    rows: Mapping[str, np.ndarray],
    first: Mapping[str, np.ndarray],
    child: str = "S",
    l2sp: float = 3.0,
) -> CausalModel:
    """``fine_tuned_model`` on ``rows`` (poured whatever their outcome), where the rows ``first``
    (shown only because ``child`` came out 1: spills) also inform each Gaussian parent of
    ``child`` among ``nodes``, with their selection modelled through ``child``'s mechanism
    (``Selected``; the child itself learns nothing from them: it is 1 by selection). ``child``
    is corrected first when it is among ``nodes``, so the selection is modelled with its
    corrected mechanism."""
    out = _replaced(model, [n for n in nodes if n == child], rows, lambda m, y, x: fine_tune(m, y, x, l2sp))

    def fit(mech: Mechanism, y: np.ndarray, x: np.ndarray) -> Mechanism:
        node = mech.variable.name
        selected = None
        if node in model.parents[child] and mech.family == "gaussian" and len(first[node]):
            fy, fx = _columns(model, node, first)
            selected = Selected(
                fy, fx, _child_accept(out.mechanisms[child], model.parents[child], node, first)
            )
        return fine_tune(mech, y, x, l2sp, selected=selected)

    return _replaced(out, [n for n in nodes if n != child], rows, fit)


def _child_accept(
    child: Mechanism, parents: Sequence[str], node: str, rows: Mapping[str, np.ndarray]
) -> Callable[[torch.Tensor], torch.Tensor]:
    """P(child = 1) at ``rows``' values of its parents, with ``node``'s replaced by draws (n, K)."""
    others = {p: torch.as_tensor(np.asarray(rows[p], dtype=np.float32)) for p in parents if p != node}

    def accept(draws: torch.Tensor) -> torch.Tensor:
        cols = [draws if p == node else others[p][:, None].expand_as(draws) for p in parents]
        return child.prob_one(torch.stack(cols, -1))

    return accept


def _replaced(
    model: CausalModel,
    nodes: list[str],
    rows: Mapping[str, np.ndarray],
    fit: Callable[[Mechanism, np.ndarray, np.ndarray], Mechanism],
) -> CausalModel:
    """A copy of ``model`` whose ``nodes`` are ``fit(mechanism, y, parents)`` on ``rows``; the
    other mechanisms are the original objects."""
    out = copy.copy(model)
    out.mechanisms = dict(model.mechanisms)
    out.extra = dict(model.extra)
    for node in nodes:
        y, x = _columns(model, node, rows)
        out.mechanisms[node] = fit(model.mechanisms[node], y, x)
    return out


def shifted_model(
    model: CausalModel, nodes: list[str], rows: Mapping[str, np.ndarray], l2: float = 1.0
) -> CausalModel:
    """A copy of ``model`` whose ``nodes`` carry offsets fitted on ``rows``; the other mechanisms
    are the original objects, unchanged."""
    return _replaced(model, nodes, rows, lambda m, y, x: fit_shift(m, y, x, l2)[0])
