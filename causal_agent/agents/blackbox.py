"""The black-box planner: the agent v2's planning on a model that ignores the DAG.

The training pours are randomized, so P(S | do(RC, FU, RD)) equals P(S | RC, FU, RD): a
classifier fitted directly on (RC, FU, RD) -> S answers the planner's only question without the
causal structure and without the observed RV. ``BlackBoxEnsemble`` is a bootstrap ensemble of such
classifiers, member k fitted on the resample drawn from ``(seed, k)`` exactly as the causal
ensemble's members are (``causal_agent.core.ensemble.ModelEnsemble.fit``), so at every training
budget both see the same pours. ``BlackBoxPlanner`` is ``ExpectedReturnAgent`` with greedy-v2's
settings on its spill table; its belief over members learns from the episode's spills through the
members' own P(S | RC, FU, RD) at the poured parameters (there is no RV to condition on).

Two families (``FAMILIES``): scikit-learn's histogram gradient boosting (``gbm``), and a small
torch MLP (``mlp``). Written here, not taken from a library: the planner needs the members'
probabilities on its grid and their likelihood of the episode's pours, which no library's
ensemble exposes; the classifiers themselves are the libraries'.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import pandas as pd
import torch

from causal_agent.agents.expected_return import ExpectedReturnAgent, SpillTable
from pouring_env.params import PARAM_NAMES, PARAM_RANGES
from pouring_env.task import FailedTrial

Family = Literal["gbm", "mlp"]
FAMILIES: Final = ("gbm", "mlp")
_EPS: Final = 1e-6


def _features(rc: Any, fu: Any, rd: Any) -> np.ndarray:
    """(n, 3) inputs scaled to [0, 1] by the parameters' ranges."""
    cols = [np.asarray(x, dtype=float).ravel() for x in (rc, fu, rd)]
    return np.stack(
        [
            (c - PARAM_RANGES[v][0]) / (PARAM_RANGES[v][1] - PARAM_RANGES[v][0])
            for c, v in zip(cols, PARAM_NAMES, strict=True)
        ],
        axis=1,
    )


class _MLP(torch.nn.Module):
    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        self.net = torch.nn.Sequential(
            torch.nn.Linear(3, hidden),
            torch.nn.Tanh(),
            torch.nn.Linear(hidden, hidden),
            torch.nn.Tanh(),
            torch.nn.Linear(hidden, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def _fit_member(family: Family, x: np.ndarray, y: np.ndarray, seed: int) -> Any:
    if family == "gbm":
        from sklearn.ensemble import HistGradientBoostingClassifier

        if len(np.unique(y)) < 2:  # a resample of one class: a constant member
            return float(y.mean())
        return HistGradientBoostingClassifier(
            max_iter=200, learning_rate=0.1, early_stopping=False, random_state=seed
        ).fit(x, y)
    torch.manual_seed(seed)
    net = _MLP()
    opt = torch.optim.Adam(net.parameters(), lr=1e-2, weight_decay=1e-4)
    xt, yt = torch.tensor(x, dtype=torch.float32), torch.tensor(y, dtype=torch.float32)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    for _ in range(500):  # full batch: at most 6,000 rows of 3 inputs
        opt.zero_grad()
        loss = loss_fn(net(xt), yt)
        loss.backward()
        opt.step()
    return net.eval()


def _predict_member(member: Any, x: np.ndarray) -> np.ndarray:
    if isinstance(member, float):
        return np.full(len(x), member)
    if isinstance(member, torch.nn.Module):
        with torch.no_grad():
            return torch.sigmoid(member(torch.tensor(x, dtype=torch.float32))).numpy().astype(float)
    return np.asarray(member.predict_proba(x)[:, 1], dtype=float)


class BlackBoxEnsemble:
    """Bootstrap members of P(S | RC, FU, RD), fitted on pours (dataset columns rc, fu, rd, spilled).

    Args:
        family: ``"gbm"`` or ``"mlp"`` (``FAMILIES``).
        members: Ensemble size (8, as the causal ensemble).
        seed: Member k is fitted on the resample drawn from ``(seed, k)``, with seed
            ``seed * 1000 + k``.
    """

    def __init__(self, family: Family = "gbm", members: int = 8, seed: int = 0) -> None:
        if family not in FAMILIES:
            raise ValueError(f"family must be one of {list(FAMILIES)}, got {family!r}")
        if members < 1:
            raise ValueError(f"members must be >= 1, got {members}")
        self.family: Family = family
        self.seed = seed
        self.n_members = members
        self.members: list[Any] = []
        self.extra: dict[str, Any] = {}

    def fit(self, pours: pd.DataFrame) -> BlackBoxEnsemble:
        """Fit every member on its bootstrap resample of ``pours``.

        Raises:
            ValueError: fewer than 2 pours, or columns missing.
        """
        missing = [c for c in ("rc", "fu", "rd", "spilled") if c not in pours]
        if missing:
            raise ValueError(f"pours must have columns rc, fu, rd, spilled; missing {missing}")
        if len(pours) < 2:
            raise ValueError(f"pours must hold at least 2 rows, got {len(pours)}")
        x = _features(pours["rc"], pours["fu"], pours["rd"])
        y = pours["spilled"].to_numpy(dtype=float)
        self.members = []
        for k in range(self.n_members):
            idx = np.random.default_rng([self.seed, k]).integers(0, len(pours), len(pours))
            self.members.append(_fit_member(self.family, x[idx], y[idx], self.seed * 1000 + k))
        self.extra = {"rows": len(pours), "family": self.family, "seed": self.seed}
        return self

    def __len__(self) -> int:
        return len(self.members)

    def predict(self, rc: Any, fu: Any, rd: Any) -> np.ndarray:
        """Every member's P(S) at the given parameters: shape (members, n)."""
        if not self.members:
            raise RuntimeError("fit the ensemble first")
        x = _features(rc, fu, rd)
        return np.stack([_predict_member(m, x) for m in self.members]).clip(_EPS, 1 - _EPS)

    def table(self, points: int = 25) -> SpillTable:
        """The members' P(S) on the planner's grid (``SpillTable``)."""
        axes = {v: np.linspace(*PARAM_RANGES[v], points) for v in PARAM_NAMES}
        mesh = np.meshgrid(*(axes[v] for v in PARAM_NAMES), indexing="ij")
        probs = self.predict(*(m.ravel() for m in mesh)).reshape(len(self), points, points, points)
        return SpillTable(axes, probs)

    def save(self, path: Path) -> None:
        """The fitted members and metadata, to one file (``torch.save``; members pickled)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(
            {"family": self.family, "seed": self.seed, "members": self.members, "extra": self.extra}, path
        )

    @classmethod
    def load(cls, path: Path) -> BlackBoxEnsemble:
        """A saved ensemble (a file this package wrote: its members are pickled objects)."""
        payload = torch.load(path, weights_only=False)
        out = cls(payload["family"], len(payload["members"]), payload["seed"])
        out.members, out.extra = list(payload["members"]), dict(payload["extra"])
        return out


class BlackBoxPlanner(ExpectedReturnAgent):
    """greedy-v2's planning (``ExpectedReturnAgent``, no actual-causation restriction) on a
    ``BlackBoxEnsemble``: the retry with the highest expected return of the rest of the episode,
    the members reweighted by the episode's spills."""

    version = "1"
    """The behaviour's version (``pouring_env.fingerprint``)."""

    def __init__(
        self, model: BlackBoxEnsemble, *, points: int = 25, name: str | None = None, **kwargs: Any
    ) -> None:
        if kwargs.get("actual_causation"):
            raise ValueError("a black-box model has no actual causes: actual_causation must be False")
        self.model = model
        kwargs["actual_causation"] = False
        super().__init__(model, table=model.table(points), name=name or "blackbox-v2", **kwargs)  # type: ignore[arg-type]

    def weights(self, trial: FailedTrial) -> np.ndarray:
        m = len(self.model)
        if not self.learn:
            return np.full(m, 1.0 / m)
        pours = trial.pours()
        p = self.model.predict([q.rc for q in pours], [q.fu for q in pours], [q.rd for q in pours])
        s = np.array([float(q.spilled) for q in pours])
        log_w = (s * np.log(p) + (1 - s) * np.log1p(-p)).sum(1)
        w = np.exp(log_w - log_w.max())
        return w / w.sum()


def calibration(
    predicted: Sequence[float] | np.ndarray, spilled: Sequence[bool] | np.ndarray, bins: int = 10
) -> Mapping[str, float]:
    """Brier score and expected calibration error (``bins`` equal-width bins) of predicted
    spill probabilities against outcomes."""
    p = np.asarray(predicted, dtype=float)
    y = np.asarray(spilled, dtype=float)
    if p.shape != y.shape or p.size == 0:
        raise ValueError(
            f"predicted and spilled must be non-empty and of one shape, got {p.shape} and {y.shape}"
        )
    edges = np.linspace(0, 1, bins + 1)
    which = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    ece = sum(
        abs(p[which == b].mean() - y[which == b].mean()) * (which == b).mean()
        for b in range(bins)
        if (which == b).any()
    )
    return {"brier": float(np.mean((p - y) ** 2)), "ece": float(ece), "n": int(p.size)}
