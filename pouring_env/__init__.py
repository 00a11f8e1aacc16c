"""PouringSpill: a MuJoCo robot-pouring simulator and the ``PouringSpill-v0`` Gymnasium env.

Importing this package registers ``PouringSpill-v0``; it is also reachable without an import as
``gymnasium.make("pouring_env:PouringSpill-v0")``.
"""

from gymnasium.envs.registration import register, registry

from pouring_env.params import PourParams, sample_params
from pouring_env.sim import PourOutcome, PourResult, SimConfig, SimulationError, simulate_pour
from pouring_env.task import DEFAULT_MAX_RETRIES, FailedTrial, Proposal, RetryPolicy

__version__ = "0.1.0"

if "PouringSpill-v0" not in registry:
    register(
        id="PouringSpill-v0",
        entry_point="pouring_env.envs.pouring_spill_v0:PouringSpillEnv",
        max_episode_steps=DEFAULT_MAX_RETRIES,
    )

__all__ = [
    "FailedTrial",
    "PourOutcome",
    "PourParams",
    "PourResult",
    "Proposal",
    "RetryPolicy",
    "SimConfig",
    "SimulationError",
    "__version__",
    "sample_params",
    "simulate_pour",
]
