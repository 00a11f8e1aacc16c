"""Train stable-baselines3 PPO or SAC on ``PouringSpill-v1`` for a budget of retry steps
(``causal_agent.rl_training``: resets draw recorded spills and cost no pour, so a step is a pour).

Resumable: the same command continues a killed run from its last chunk, and a larger
``--steps`` continues a finished one; the agent does not depend on how often it was interrupted.
The trained agent is evaluated by name, e.g.
``pouring-spill evaluate rl-sac-sb3-s0@2000 --rl-dir benchmarks/results/rl-v3 --suite val-design``.

Run: ``python -m benchmarks.rl_train --algo sac --config sb3 --steps 2000`` (see Args). The
published v0 runs (``benchmarks/results/rl-v2``) were trained by this script at commit 38d0bdf.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from causal_agent.rl import CHUNK_STEPS, SNAPSHOTS, V1_RL_DIR
from causal_agent.rl_training import Run, train


@dataclass
class Args:
    algo: Literal["ppo", "sac"] = "sac"
    config: str = "sb3"
    """a hyperparameter set of ``causal_agent.rl.SEARCH[algo]``"""
    seed: int = 0
    steps: int = 2000
    """retry steps (= pours on v1) to train for in all"""
    chunk: int = CHUNK_STEPS
    """retry steps between checkpoints (a multiple of PPO's n_steps)"""
    n_envs: int = 1
    """parallel envs, one process each; fixed for the life of a run"""
    snapshots: tuple[int, ...] = SNAPSHOTS
    out_dir: Path = V1_RL_DIR
    """runs go to out_dir/<algo>-<config>-s<seed>"""


def main(args: Args) -> None:
    run = Run(
        args.algo, args.config, args.seed, args.steps, args.chunk, args.n_envs, args.snapshots, args.out_dir
    )
    state = train(run)
    print(f"{run.dir}: {state['steps']} retry steps, {state['pours']} pours, {state['wall_s']:.0f} s")


if __name__ == "__main__":
    main(tyro.cli(Args))
