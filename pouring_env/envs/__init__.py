"""Gymnasium environments of the pouring task (one file per version)."""

from pouring_env.envs.pouring_spill_v0 import PouringSpillEnv
from pouring_env.envs.pouring_spill_v1 import PouringSpillV1Env, ScenarioBank
from pouring_env.envs.pouring_spill_v2 import PouringSpillV2Env

__all__ = ["PouringSpillEnv", "PouringSpillV1Env", "PouringSpillV2Env", "ScenarioBank"]
