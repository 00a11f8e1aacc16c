"""Issue 28's design diagnostics, no pour simulated (``benchmarks.adaptation_design``): the
Brier of corrections fitted on the design sequences' retries, and the planner on them scored by
the world's fitted ensemble. Design data only.

Run: ``python -m benchmarks.adaptation_design`` (about 10 min on one core); writes
``benchmarks/results/adaptation/design-diagnostics.json`` / ``.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.adaptation_design import DesignDiagnostics, run_design_diagnostics


@dataclass
class Args(DesignDiagnostics):
    """The diagnostics' settings (``benchmarks.adaptation_design.DesignDiagnostics``)."""


def main(args: Args) -> dict[str, Any]:
    return run_design_diagnostics(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
