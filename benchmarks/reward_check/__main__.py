"""Does the task's reward rank retry policies as common sense does? Measured on training spills.
The check is the package's (``benchmarks.reward_check``, whose docstring says how); this is its
command line.

Run: ``python -m benchmarks.reward_check`` (resumes from ``out_dir/records.jsonl``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.reward_check import RewardCheck, run_reward_check


@dataclass
class Args(RewardCheck):
    """The study's settings (``benchmarks.reward_check.RewardCheck``)."""


def main(args: Args) -> dict[str, Any]:
    return run_reward_check(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
