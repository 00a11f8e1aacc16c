"""Gymnasium environments of the pouring task (one file per version)."""

from pouring_env.envs.pouring_spill_v0 import PouringSpillEnv

__all__ = ["PouringSpillEnv"]
