"""Causal discovery, per-node neural estimators, interventional queries, probabilistic actual
causation, and the retry agents of the pouring task.

Layers, each importing only those below it (checked by ``tests/test_layers.py``):

- ``causal_agent.core``: the domain-free causal model (DAG, mechanisms, discovery, queries,
  actual causation); it works on any DAG of continuous and binary nodes.
- ``causal_agent.pouring``: the pouring task's variables and the paper's DAG.
- ``causal_agent.agents.causal`` (the causal agents) and ``causal_agent.agents.baselines`` (the others).
- ``causal_agent.cli``: the ``pouring-spill`` command line.

Names are imported lazily, so ``import causal_agent`` (and the CLI) stays light until a model
is used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "AutoCausal": "causal_agent.agents.causal",
    "CausalRetryAgent": "causal_agent.agents.causal",
    "JointCausal": "causal_agent.agents.causal",
    "BreadthFirstSearch": "causal_agent.agents.baselines",
    "JointGreedy": "causal_agent.agents.baselines",
    "PredictiveGreedy": "causal_agent.agents.baselines",
    "RandomRetry": "causal_agent.agents.baselines",
    "SafeCorner": "causal_agent.agents.baselines",
    "CausalModel": "causal_agent.core.model",
    "ModelFileError": "causal_agent.core.model",
    "Variable": "causal_agent.core.variables",
    "POURING_VARIABLES": "causal_agent.pouring",
    "paper_dag": "causal_agent.pouring",
}

if TYPE_CHECKING:
    from causal_agent.agents.baselines import (
        BreadthFirstSearch,
        JointGreedy,
        PredictiveGreedy,
        RandomRetry,
        SafeCorner,
    )
    from causal_agent.agents.causal import AutoCausal, CausalRetryAgent, JointCausal
    from causal_agent.core.model import CausalModel, ModelFileError
    from causal_agent.core.variables import Variable
    from causal_agent.pouring import POURING_VARIABLES, paper_dag


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'causal_agent' has no attribute {name!r}")


__all__ = [
    "POURING_VARIABLES",
    "AutoCausal",
    "BreadthFirstSearch",
    "CausalModel",
    "CausalRetryAgent",
    "JointCausal",
    "JointGreedy",
    "ModelFileError",
    "PredictiveGreedy",
    "RandomRetry",
    "SafeCorner",
    "Variable",
    "paper_dag",
]
