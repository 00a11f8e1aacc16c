"""Issue 28, section 1: per world, 1,000 val-like pours (data/val's trials in that world), the
spill curves beside the shipped world's, and the frozen agent against one fitted on 2,000 of the
world's train-like pours, on 100 of its spills (``benchmarks.world_shift``). Measured before any
adaptation run; decides which worlds are kept. The measurement is the package's
(``benchmarks.world_shift.run_world_shift``); this is its command line.

Resumable: datasets and episodes are appended as they are simulated; the same command continues.
``--stage val`` simulates only the val-like pours (the curves), ``--stage all`` the rest too.

Run: ``python -m benchmarks.world_shift --workers 2`` (about 3,300 pours per world).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.world_shift import WorldShift, run_world_shift


@dataclass
class Args(WorldShift):
    """The measurement's settings (``benchmarks.world_shift.WorldShift``)."""


def main(args: Args) -> dict[str, Any]:
    return run_world_shift(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
