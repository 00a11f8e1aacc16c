"""Causal discovery, per-node neural estimators, interventional queries, probabilistic actual
causation and the retry agent for the pouring task (and any DAG of continuous/binary nodes)."""

from causal_agent.agent import CausalRetryAgent
from causal_agent.model import CausalModel, ModelFileError
from causal_agent.policy import FailedTrial, PolicyPredictor, Proposal, RetryPolicy
from causal_agent.variables import POURING_VARIABLES, Variable, paper_dag

__all__ = [
    "POURING_VARIABLES",
    "CausalModel",
    "CausalRetryAgent",
    "FailedTrial",
    "ModelFileError",
    "PolicyPredictor",
    "Proposal",
    "RetryPolicy",
    "Variable",
    "paper_dag",
]
