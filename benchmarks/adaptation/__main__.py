"""Issue 28's adaptation benchmark in shifted worlds (pre-registered in ``benchmarks/PROTOCOL.md``).
The benchmark is the package's (``benchmarks.adaptation``: sequences, summaries, the
target, tables, plot); this is its command line. Resumable: the same command continues.

Run: ``python -m benchmarks.adaptation --stage final --workers 2`` (see Args; the design stage:
``--stage design --sequences 5 --policies ...``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.adaptation import Adaptation, run_adaptation


@dataclass
class Args(Adaptation):
    """The benchmark's settings (``benchmarks.adaptation.Adaptation``)."""


def main(args: Args) -> dict[str, Any]:
    return run_adaptation(args)


if __name__ == "__main__":
    main(tyro.cli(Args))
