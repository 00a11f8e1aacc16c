"""Variables of a causal model, and the pouring task's configuration (paper, Table 1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

import networkx as nx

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


# Column names in the datasets: rc, fu, rd, rv, spilled. Node names follow the paper.
POURING_VARIABLES: Final = {
    "RC": Variable("RC", "continuous", 0.5, 2.0),
    "FU": Variable("FU", "continuous", 0.3, 1.0),
    "RD": Variable("RD", "continuous", 0.5, 1.5),
    "RV": Variable("RV", "continuous", 0.0, 2.0),
    "S": Variable("S", "binary", 0.0, 1.0),
}
POURING_COLUMNS: Final = {"RC": "rc", "FU": "fu", "RD": "rd", "RV": "rv", "S": "spilled"}
# Background knowledge as in the paper's Tetrad setup: parameters, then RV, then S.
POURING_TIERS: Final = (("RC", "FU", "RD"), ("RV",), ("S",))
PAPER_EDGES: Final = (("RC", "RV"), ("FU", "RV"), ("FU", "S"), ("RD", "S"), ("RV", "S"))


def paper_dag() -> nx.DiGraph:
    """The DAG the paper discovered: RC->RV, FU->RV, FU->S, RD->S, RV->S."""
    g = nx.DiGraph()
    g.add_nodes_from(POURING_VARIABLES)
    g.add_edges_from(PAPER_EDGES)
    return g
