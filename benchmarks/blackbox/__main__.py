"""``python -m benchmarks.blackbox --stage choose`` (then ``budgets``, ``calibration``): the
black-box planner against greedy-v2 at the causal agent's budgets (``benchmarks.blackbox``)."""

from __future__ import annotations

import tyro

from benchmarks.blackbox import BlackBox, markdown, run_stage

Args = BlackBox


def main(args: Args) -> dict:
    result = run_stage(args)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
