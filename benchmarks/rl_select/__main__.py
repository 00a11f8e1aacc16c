"""Choose each RL algorithm's hyperparameter set on data/val, by the rule of benchmarks/PROTOCOL.md
(the sealed v2 RL rows). The selection is the package's (``benchmarks.rl_select``, whose
docstring says how); this is its command line.

Run: ``python -m benchmarks.rl_select`` (after the candidates' training commands, which it prints
when a snapshot is missing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from benchmarks.rl_select import RLSelection, run_rl_selection


@dataclass
class Args(RLSelection):
    """The selection's settings (``benchmarks.rl_select.RLSelection``)."""


def main(args: Args) -> dict[str, Any]:
    try:
        return run_rl_selection(args)
    except FileNotFoundError as err:  # a snapshot is missing: name the commands, no traceback
        raise SystemExit(str(err)) from None


if __name__ == "__main__":
    main(tyro.cli(Args))
