"""Issue 28, post hoc (``benchmarks.adaptation_design.run_retry_data_diagnostic``): is the
adaptive agent limited by the retries it learns from or by its correction? Its correction fitted
on its final sequences' retries, or on as many random pours of the world, planned and scored by
the world's fitted ensemble. No pour simulated.

Run: ``python -m benchmarks.adaptation_design.why`` (about 5 min a world on one core; until
2026-12-25 ``python -m benchmarks.adaptation_why``, the command the committed diagnostics record);
writes ``benchmarks/results/adaptation/final-diagnostics.json`` / ``.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.adaptation_design import RetryDataDiagnostic, run_retry_data_diagnostic


@dataclass
class Args(RetryDataDiagnostic):
    """The diagnostic's settings (``benchmarks.adaptation_design.RetryDataDiagnostic``)."""


def main(args: Args) -> dict[str, Any]:
    return run_retry_data_diagnostic(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
