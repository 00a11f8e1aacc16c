"""Trial parameters of the pouring task and the paper's sampling distributions (Table 1).

The three action variables are ratios against the fixed source cup:

* ``rc`` (RC): target capacity / source capacity,
* ``fu`` (FU): source fullness, the fraction of ``N_FULL`` marbles loaded,
* ``rd`` (RD): target inner rim diameter / source inner rim diameter.

and the outcome-side ratio RV = poured volume / target capacity, in [0, ``RV_MAX``].
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import ArrayLike

ParamName = Literal["rc", "fu", "rd"]
PARAM_NAMES: Final[tuple[ParamName, ...]] = ("rc", "fu", "rd")


@dataclass(frozen=True, slots=True)
class TruncatedGaussian:
    """A Gaussian N(mean, std) truncated to [low, high] (Table 1 of the paper)."""

    mean: float
    std: float
    low: float
    high: float

    def sample(self, rng: np.random.Generator, size: int | None = None) -> np.ndarray:
        """Draw by rejection: exact, and cheap because every range keeps >= 68% of the mass."""
        n = 1 if size is None else size
        out = np.empty(0)
        while out.size < n:
            draw = rng.normal(self.mean, self.std, size=2 * n + 8)
            out = np.concatenate([out, draw[(draw >= self.low) & (draw <= self.high)]])
        return out[:n]


# Table 1 of the paper. RD's distribution is also the range of the action space.
PAPER_DISTRIBUTIONS: Final[dict[ParamName, TruncatedGaussian]] = {
    "rc": TruncatedGaussian(mean=1.0, std=0.25, low=0.5, high=2.0),
    "fu": TruncatedGaussian(mean=0.7, std=0.2, low=0.3, high=1.0),
    "rd": TruncatedGaussian(mean=1.0, std=0.25, low=0.5, high=1.5),
}

PARAM_RANGES: Final[dict[ParamName, tuple[float, float]]] = {
    name: (dist.low, dist.high) for name, dist in PAPER_DISTRIBUTIONS.items()
}
"""The valid range of each parameter: the one definition every layer reads."""

RV_MAX: Final = 2.0
"""Largest relative poured volume: a full source (N_full marbles) into the smallest target (RC
0.5). RV's range is [0, RV_MAX]; observations, the causal model's RV node and queries clip to it."""


def from_unit(name: ParamName, a: ArrayLike) -> np.ndarray:
    """The physical value of ``name`` at ``a`` in [-1, 1] (clipped to it), mapped affinely onto its
    range (-1 the low end, +1 the high end): the action map of ``PouringSpill-v1``."""
    lo, hi = PARAM_RANGES[name]
    return lo + (np.clip(a, -1.0, 1.0) + 1.0) / 2.0 * (hi - lo)


def to_unit(name: ParamName, value: ArrayLike) -> np.ndarray:
    """The inverse of ``from_unit``: ``value`` of ``name`` as a point of [-1, 1]."""
    lo, hi = PARAM_RANGES[name]
    return 2 * (np.asarray(value, dtype=float) - lo) / (hi - lo) - 1


def normalized_changes(
    new: Mapping[str, ArrayLike], old: Mapping[str, float], names: Sequence[ParamName] = PARAM_NAMES
) -> np.ndarray:
    """|new - old| / range of each of ``names``, one row per name; ``new``'s values may be arrays
    (one candidate per column). Its sum over rows is D, the normalized change of the reward
    (``pouring_env.task.RetryEpisode``) and of the evaluation harness."""
    rows = []
    for n in names:
        lo, hi = PARAM_RANGES[n]
        rows.append(np.abs(np.asarray(new[n], dtype=float) - old[n]) / (hi - lo))
    return np.stack(rows)


@dataclass(frozen=True, slots=True)
class PourParams:
    """Parameters of one pour (all dimensionless ratios, see the module docstring)."""

    rc: float
    fu: float
    rd: float

    def __post_init__(self) -> None:
        for name in PARAM_NAMES:
            value = getattr(self, name)
            low, high = PARAM_RANGES[name]
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}; valid range [{low}, {high}]")
            if not low - 1e-9 <= value <= high + 1e-9:
                raise ValueError(f"{name}={value!r} is outside its valid range [{low}, {high}]")

    def as_array(self) -> np.ndarray:
        """The parameters as ``[rc, fu, rd]`` (float64)."""
        return np.array([self.rc, self.fu, self.rd], dtype=np.float64)

    def as_dict(self) -> dict[str, float]:
        return {"rc": self.rc, "fu": self.fu, "rd": self.rd}

    @classmethod
    def from_mapping(cls, values: dict[str, float]) -> PourParams:
        """Build from a mapping with exactly the keys ``rc``, ``fu``, ``rd``."""
        unknown = set(values) - set(PARAM_NAMES)
        missing = set(PARAM_NAMES) - set(values)
        if unknown or missing:
            raise ValueError(
                f"params needs exactly the keys {list(PARAM_NAMES)}; "
                f"unknown {sorted(unknown)}, missing {sorted(missing)}; valid ranges {PARAM_RANGES}"
            )
        return cls(**{name: float(values[name]) for name in PARAM_NAMES})


def sample_params(rng: np.random.Generator) -> PourParams:
    """Draw one trial's parameters from the paper's Table 1 distributions."""
    return PourParams(**{name: float(PAPER_DISTRIBUTIONS[name].sample(rng)[0]) for name in PARAM_NAMES})
