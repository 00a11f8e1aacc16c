"""Oracle ablation: is the causal agent's shortfall model error or selection error? The study is
the package's (``benchmarks.oracle_ablation``: the grid of simulated spill probabilities, the
five choices, their judging pours, the results); this is its command line.

Run: ``python -m benchmarks.oracle_ablation`` (see Args); resumable from its records.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.oracle_ablation import OracleAblation, run_oracle_ablation


@dataclass
class Args(OracleAblation):
    """The study's settings (``benchmarks.oracle_ablation.OracleAblation``)."""


def main(args: Args) -> dict[str, Any]:
    return run_oracle_ablation(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
