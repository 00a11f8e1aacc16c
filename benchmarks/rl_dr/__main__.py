"""``python -m benchmarks.rl_dr``: train RL across the design worlds, the adaptation final's RL
baseline (``benchmarks.rl_dr``); resumable."""

from __future__ import annotations

import tyro

from benchmarks.rl_dr import DomainRandomized, markdown, train_stage


def main(args: DomainRandomized) -> dict:
    result = train_stage(args)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(DomainRandomized))
