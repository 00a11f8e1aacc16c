"""``python -m benchmarks.shift_calibration``: the shift test's false alarms (shipped world) and
power (shifted design worlds), the likelihood-ratio test against the ensemble test, on random
subsamples of the design pools (``benchmarks.shift_calibration``; no simulation, about 30 min on
one core). Resumable: the records are ``benchmarks/results/adaptation/shift-calibration.jsonl``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.shift_calibration import ShiftCalibration, markdown, run_shift_calibration


@dataclass
class Args(ShiftCalibration):
    """The study's settings (``benchmarks.shift_calibration.ShiftCalibration``)."""


def main(args: Args) -> dict[str, Any]:
    result = run_shift_calibration(args)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
