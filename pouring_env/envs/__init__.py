"""Gymnasium environments of the pouring task (one file per version)."""

from pouring_env.envs.pouring_spill_v0 import PouringSpillEnv
from pouring_env.envs.pouring_spill_v1 import PouringSpillV1Env, ScenarioBank

__all__ = ["PouringSpillEnv", "PouringSpillV1Env", "ScenarioBank"]
