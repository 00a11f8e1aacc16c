"""The sealed retry benchmark v2 (``benchmarks/PROTOCOL.md``): every policy on the suite
``sealed-v2`` (the spill trials of ``data/test`` after its first 200, 5 retries), judged by the
simulator, with the protocol's analysis and decision rule. The benchmark is the package's
(``benchmarks.sealed.run_sealed``: records, analysis, tables, plot); this is its command line.

Run: ``python -m benchmarks.sealed`` (see Args; ``--quick`` is the CI smoke test on 2 val-design
spills). Results: ``benchmarks/results/sealed/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.sealed import Sealed, run_sealed


@dataclass
class Args(Sealed):
    """The benchmark's settings (``benchmarks.sealed.Sealed``)."""


def main(args: Args) -> dict[str, Any]:
    try:
        return run_sealed(args)
    except FileNotFoundError as err:  # the RL runs are not chosen or not finished: say which
        raise SystemExit(str(err)) from None


if __name__ == "__main__":
    main(tyro.cli(Args))
