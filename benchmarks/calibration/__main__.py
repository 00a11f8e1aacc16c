"""Calibration against the paper: does the simulator show the paper's causal structure? The study
is the package's (``benchmarks.calibration``, whose docstring says how); this is its
command line.

Run: ``python -m benchmarks.calibration`` (uses data/train) or ``--simulate 200``; writes
``benchmarks/results/calibration.json`` and ``calibration.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.calibration import PaperCalibration, run_paper_calibration


@dataclass
class Args(PaperCalibration):
    """The study's settings (``benchmarks.calibration.PaperCalibration``)."""


def main(args: Args) -> dict[str, Any]:
    return run_paper_calibration(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
