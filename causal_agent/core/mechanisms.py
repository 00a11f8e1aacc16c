"""Per-node conditional estimators (the paper's NADE): one small network per DAG node.

Each network takes the node's parents (scaled to [-1, 1] by their ranges; a constant 1 for root
nodes) and outputs the parameters of the node's conditional distribution:

* ``gaussian``: mean and log-std (the paper's choice for continuous nodes),
* ``mixture``: a K-component Gaussian mixture (mixture density network), which can represent
  the sharp step of spillage at RV = 1 that a single Gaussian smooths away,
* ``bernoulli``: a logit (binary nodes).

The paper's settings are the defaults: two hidden layers of 16 tanh units, RMSProp, lr 0.01.
Unlike the reference implementation there is no width-1 bottleneck before the head, and
training shuffles, holds out a validation split and stops early.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from torch import nn

from causal_agent.core.variables import Variable

Family = Literal["gaussian", "mixture", "bernoulli"]
LOG_2PI = math.log(2 * math.pi)


@dataclass(frozen=True, slots=True)
class TrainConfig:
    hidden: tuple[int, ...] = (16, 16)
    lr: float = 0.01
    batch_size: int = 256
    max_epochs: int = 300
    patience: int = 20
    val_fraction: float = 0.2
    components: int = 5  # mixture family only


def _mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.Tanh()]
        n_in = h
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


class Mechanism(nn.Module):
    """P(node | parents) as a network; ``parents`` is a (possibly empty) ordered list of names."""

    def __init__(
        self,
        variable: Variable,
        parents: list[Variable],
        family: Family,
        config: TrainConfig | None = None,
    ) -> None:
        super().__init__()
        config = config or TrainConfig()
        if variable.kind == "binary" and family != "bernoulli":
            raise ValueError(f"{variable.name} is binary: family must be 'bernoulli', got {family!r}")
        if variable.kind == "continuous" and family == "bernoulli":
            raise ValueError(f"{variable.name} is continuous: family must be 'gaussian' or 'mixture'")
        self.variable = variable
        self.parents = parents
        self.family: Family = family
        self.components = config.components if family == "mixture" else 1
        n_out = {"gaussian": 2, "bernoulli": 1, "mixture": 3 * self.components}[family]
        self.net = _mlp(max(1, len(parents)), config.hidden, n_out)
        lows = torch.tensor([p.low for p in parents], dtype=torch.float32)
        highs = torch.tensor([p.high for p in parents], dtype=torch.float32)
        self.register_buffer("p_mid", (lows + highs) / 2)
        self.register_buffer("p_half", (highs - lows).clamp_min(1e-9) / 2)
        self.y_mid = (variable.low + variable.high) / 2
        self.y_half = max((variable.high - variable.low) / 2, 1e-9)

    def _inputs(self, parents: torch.Tensor) -> torch.Tensor:
        if not self.parents:
            return torch.ones((*parents.shape[:-1], 1), dtype=torch.float32)
        return (parents - self.p_mid) / self.p_half  # type: ignore[operator]

    def forward(self, parents: torch.Tensor) -> torch.Tensor:
        return self.net(self._inputs(parents))

    def log_prob(self, y: torch.Tensor, parents: torch.Tensor) -> torch.Tensor:
        """Log density (continuous, in the variable's own units) or log mass (binary)."""
        out = self(parents)
        if self.family == "bernoulli":
            return -nn.functional.binary_cross_entropy_with_logits(out[..., 0], y, reduction="none")
        z = (y - self.y_mid) / self.y_half
        jac = math.log(self.y_half)
        if self.family == "gaussian":
            mu, log_sd = out[..., 0], out[..., 1].clamp(-7, 3)
            return -0.5 * ((z - mu) / log_sd.exp()) ** 2 - log_sd - 0.5 * LOG_2PI - jac
        k = self.components
        logits, mu, log_sd = out[..., :k], out[..., k : 2 * k], out[..., 2 * k :].clamp(-7, 3)
        comp = -0.5 * ((z[..., None] - mu) / log_sd.exp()) ** 2 - log_sd - 0.5 * LOG_2PI
        return torch.logsumexp(torch.log_softmax(logits, -1) + comp, -1) - jac

    def prob_one(self, parents: torch.Tensor) -> torch.Tensor:
        """P(node = 1 | parents) for a binary node."""
        if self.family != "bernoulli":
            raise TypeError(f"{self.variable.name} is not binary")
        return torch.sigmoid(self(parents)[..., 0])

    def sample(self, parents: torch.Tensor, generator: torch.Generator, n: int | None = None) -> torch.Tensor:
        """Draws for parents of shape (..., m, n_parents), clipped to the node's range.

        With ``n`` given, ``parents`` may have m = 1 (the same parents for every draw: the network
        runs once per batch row) and the result has n draws per row. The noise has shape (n,)
        and is shared by all leading (batch) dimensions: common random numbers, so a query's
        result for one intervention value does not depend on which other values are in the
        batch, and contrastive curves are smooth.
        """
        out = self(parents)
        n = out.shape[-2] if n is None else n
        shape = (*out.shape[:-2], n)
        if self.family == "bernoulli":
            p = torch.sigmoid(out[..., 0])
            return (torch.rand(n, generator=generator) < p).float().expand(shape)
        if self.family == "gaussian":
            mu, sd = out[..., 0], out[..., 1].clamp(-7, 3).exp()
        else:
            k = self.components
            full = (*shape, k)
            cdf = torch.softmax(out[..., :k], -1).cumsum(-1).expand(full)
            u = torch.rand(n, generator=generator)
            idx = (u[:, None] > cdf).sum(-1, keepdim=True).clamp_max(k - 1)
            mu = out[..., k : 2 * k].expand(full).gather(-1, idx)[..., 0]
            sd = out[..., 2 * k :].clamp(-7, 3).exp().expand(full).gather(-1, idx)[..., 0]
        z = mu + sd * torch.randn(n, generator=generator)
        y = self.y_mid + self.y_half * z
        return y.clamp(self.variable.low, self.variable.high).expand(shape)


@dataclass
class FitReport:
    epochs: int
    best_val_nll: float
    train_nll: float
    history: list[float] = field(default_factory=list)


def fit_mechanism(
    mech: Mechanism,
    y: np.ndarray,
    parents: np.ndarray,
    config: TrainConfig,
    generator: torch.Generator,
) -> FitReport:
    """Train by maximum likelihood with RMSProp, a validation split and early stopping."""
    yt = torch.as_tensor(y, dtype=torch.float32)
    xt = torch.as_tensor(parents, dtype=torch.float32).reshape(len(y), -1)
    perm = torch.randperm(len(yt), generator=generator)
    n_val = max(1, int(config.val_fraction * len(yt)))
    val, tr = perm[:n_val], perm[n_val:]
    opt = torch.optim.RMSprop(mech.parameters(), lr=config.lr)
    best, best_state, bad, history = math.inf, None, 0, []
    for _ in range(config.max_epochs):
        mech.train()
        order = tr[torch.randperm(len(tr), generator=generator)]
        for start in range(0, len(order), config.batch_size):
            b = order[start : start + config.batch_size]
            loss = -mech.log_prob(yt[b], xt[b]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        mech.eval()
        with torch.no_grad():
            v = float(-mech.log_prob(yt[val], xt[val]).mean())
        history.append(v)
        if v < best - 1e-4:
            best, bad = v, 0
            best_state = {k: t.clone() for k, t in mech.state_dict().items()}
        else:
            bad += 1
            if bad >= config.patience:
                break
    if best_state is not None:
        mech.load_state_dict(best_state)
    with torch.no_grad():
        train_nll = float(-mech.log_prob(yt[tr], xt[tr]).mean())
    return FitReport(epochs=len(history), best_val_nll=best, train_nll=train_nll, history=history)
