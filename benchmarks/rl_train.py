"""Train stable-baselines3 PPO or SAC on ``PouringSpill-v1`` for a budget of retry steps
(``causal_agent.rl.training``: resets draw recorded spills and cost no pour, so a step is a pour).

Resumable: the same command continues a killed run from its last chunk, and a larger
``--steps`` continues a finished one; the agent does not depend on how often it was interrupted.
The trained agent is evaluated by name, e.g.
``pouring-spill evaluate rl-sac-sb3-s0@2000 --rl-dir benchmarks/results/rl-v3 --suite val-design``.

Run: ``python -m benchmarks.rl_train --algo sac --config sb3 --steps 2000`` (see Args). The
published v0 runs (``benchmarks/results/rl-v2``) were trained by this script at commit 38d0bdf.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import tyro

from causal_agent.rl.training import Run, train


@dataclass(frozen=True)
class Args(Run):
    """A run (``causal_agent.rl.training.Run``), with a default set for the command line."""

    algo: Literal["ppo", "sac"] = "sac"
    config: str = "sb3"


def main(args: Args) -> None:
    state = train(args)
    print(f"{args.dir}: {state['steps']} retry steps, {state['pours']} pours, {state['wall_s']:.0f} s")


if __name__ == "__main__":
    main(tyro.cli(Args))
