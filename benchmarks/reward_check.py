"""Does the task's reward rank retry policies as common sense does? Measured on training spills.

The reward of every retry pour is ``1[no spill] - change_cost * D - pour_cost`` (D: summed
normalized change from the first pour; ``pouring_env.task.Reward``). This script runs constant
and model-based policies on spill trials of a design set (``data/train`` by default, never the
test set) through the evaluation harness and reports, with the package's analysis
(``pouring_env.analysis``), each policy's mean episode return with a bootstrap interval over
trials (seeds of a stochastic policy averaged inside a trial), its paired difference to a
reference policy (same trials, same marble arrangements per (trial, attempt): common random
numbers), and how the ranking moves when the costs do. The policies here never read the reward,
so returns under other costs are recomputed exactly from the same pours.

Run: ``python -m benchmarks.reward_check`` (resumes from ``out_dir/records.jsonl``).

The study is the package's (``causal_agent.reward_check.run_reward_check``); this is its command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from causal_agent.reward_check import RewardCheck, run_reward_check


@dataclass
class Args(RewardCheck):
    """The study's settings (``causal_agent.reward_check.RewardCheck``)."""


def main(args: Args) -> dict[str, Any]:
    return run_reward_check(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
