"""The domain-free causal core: a DAG with one learned mechanism per node, causal discovery,
interventional queries and probabilistic actual causation (as DoWhy's gcm core knows no domain).

Nothing here knows the pouring task; ``causal_agent.pouring`` and the agents bring the domain.
"""

from causal_agent.core.actual_causation import (
    Alternative,
    PathAnalysis,
    analyse_path,
    default_path,
    directed_paths,
    select_alternative,
)
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.core.mechanisms import Family, TrainConfig
from causal_agent.core.model import CausalModel, ModelFileError
from causal_agent.core.variables import Variable

__all__ = [
    "Alternative",
    "CausalModel",
    "Family",
    "ModelEnsemble",
    "ModelFileError",
    "PathAnalysis",
    "TrainConfig",
    "Variable",
    "analyse_path",
    "default_path",
    "directed_paths",
    "select_alternative",
]
