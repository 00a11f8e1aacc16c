"""PouringSpill: a MuJoCo robot-pouring simulator and the ``PouringSpill-v0``, ``-v1`` and ``-v2``
Gymnasium envs.

Importing this package registers both; they are also reachable without an import as
``gymnasium.make("pouring_env:PouringSpill-v1")``, the form that works in fresh worker processes
(SB3's ``SubprocVecEnv``, ``gymnasium.make_vec(..., vectorization_mode="async")`` where workers
are spawned), which import nothing of this package.
"""

import os
import sys

from pouring_env.sim.display import headless_linux

# Headless Linux (no display) and no MUJOCO_GL chosen: render offscreen with OSMesa, as the README
# says, instead of GLFW, which cannot open a context there. MuJoCo reads MUJOCO_GL when it is
# first imported, so this only helps when pouring_env comes first; an explicit MUJOCO_GL wins.
if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules and headless_linux():
    os.environ["MUJOCO_GL"] = "osmesa"
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

from gymnasium.envs.registration import register, registry

from pouring_env.params import PourParams, sample_params
from pouring_env.sim.pour import PourOutcome, PourResult, SimConfig, SimulationError, simulate_pour
from pouring_env.task import FailedTrial, Proposal, RetryPolicy

__version__ = "0.2.0"

if "PouringSpill-v0" not in registry:
    # No max_episode_steps: the env truncates after exactly max_retries retries itself, so a
    # TimeLimit here would cut any other max_retries short.
    register(id="PouringSpill-v0", entry_point="pouring_env.envs.pouring_spill_v0:PouringSpillEnv")
if "PouringSpill-v1" not in registry:
    register(id="PouringSpill-v1", entry_point="pouring_env.envs.pouring_spill_v1:PouringSpillV1Env")
if "PouringSpill-v2" not in registry:
    register(id="PouringSpill-v2", entry_point="pouring_env.envs.pouring_spill_v2:PouringSpillV2Env")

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
