"""``python -m benchmarks.rl_relabel --stage offline`` (then ``utd``, ``seeds``, ``sealed``): RL
given the causal agent's training pours (``benchmarks.rl_relabel``)."""

from __future__ import annotations

import tyro

from benchmarks.rl_relabel import RelabelStudy, markdown, run_stage

Args = RelabelStudy


def main(args: Args) -> dict:
    result = run_stage(args)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
