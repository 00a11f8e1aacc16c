"""Variables of a causal model: a node's kind and the range its values may take."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

VariableKind = Literal["continuous", "binary"]


@dataclass(frozen=True, slots=True)
class Variable:
    """One node of the model: its kind and the range its values may take."""

    name: str
    kind: VariableKind
    low: float
    high: float

    def check(self, value: float) -> None:
        """Raise ``ValueError`` if ``value`` is NaN or outside [low, high]."""
        if value != value:  # NaN
            raise ValueError(f"{self.name} is NaN; valid range [{self.low}, {self.high}]")
        if not self.low <= value <= self.high:
            raise ValueError(f"{self.name}={value} is outside its valid range [{self.low}, {self.high}]")
