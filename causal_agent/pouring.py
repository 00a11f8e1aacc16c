"""The pouring task as a causal model: its variables, the paper's DAG and background knowledge.

This is where the domain meets the domain-free core (``causal_agent.core``): node ranges come
from the task's one definition (``pouring_env.params``), dataset columns map to node names.
"""

from __future__ import annotations

from typing import Final

import networkx as nx
import pandas as pd

from causal_agent.core.variables import Variable
from pouring_env.params import PARAM_RANGES, RV_MAX, ParamName

NODE: Final[dict[ParamName, str]] = {"rc": "RC", "fu": "FU", "rd": "RD"}
"""Task parameter -> model node."""

# Column names in the datasets: rc, fu, rd, rv, spilled. Node names follow the paper.
POURING_VARIABLES: Final = {
    **{node: Variable(node, "continuous", *PARAM_RANGES[param]) for param, node in NODE.items()},
    "RV": Variable("RV", "continuous", 0.0, RV_MAX),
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


def to_model_frame(df: pd.DataFrame) -> pd.DataFrame:
    """Dataset columns (rc, fu, rd, rv, spilled) as model nodes (RC, FU, RD, RV, S)."""
    missing = [c for c in POURING_COLUMNS.values() if c not in df.columns]
    if missing:
        raise ValueError(f"dataset lacks columns {missing}")
    return pd.DataFrame({node: df[col].astype(float) for node, col in POURING_COLUMNS.items()})
