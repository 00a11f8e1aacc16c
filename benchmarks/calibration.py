"""Calibration against the paper: does the simulator show the paper's causal structure?

Reads a generated dataset (default ``data/train``) or, with ``--simulate N``, simulates N fresh
paper-distribution trials. RC, FU and RD are sampled independently (root nodes), so the binned
observational spill rates are the interventional P(S | do(X)) under Table 1's distributions.

Writes ``benchmarks/results/calibration.json`` and ``calibration.png``. Intervals are 95% Wilson.
Run: ``python -m benchmarks.calibration`` (uses data/train) or ``--simulate 200``.

The study is the package's (``causal_agent.paper_calibration.run_paper_calibration``); this is
its command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from causal_agent.paper_calibration import PaperCalibration, run_paper_calibration


@dataclass
class Args(PaperCalibration):
    """The study's settings (``causal_agent.paper_calibration.PaperCalibration``)."""


def main(args: Args) -> dict[str, Any]:
    return run_paper_calibration(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
