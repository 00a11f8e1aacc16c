"""Choose each RL algorithm's hyperparameter set on data/val, by the rule of benchmarks/PROTOCOL.md.

Seed 0 of every candidate in ``benchmarks.rl_train.HYPERPARAMETERS`` is trained to at least
``--pours`` (3,000); its snapshot kept at that many pours is run with deterministic actions on
the design split of ``data/val`` (spills 1-200, the marble arrangement of seed 0, up to 5
retries). Per algorithm the candidate with the higher mean return is chosen; a candidate beats
``default`` only by more than ``--tie`` (0.01). The choice goes to
``<rl-dir>/selection.md`` and ``selection.json``, before any sealed run.

Episodes go to the design split's records (``benchmarks/results/agent_v2/design/records.jsonl``),
shared with ``benchmarks.learning_curves``, which plots the same snapshots: nothing runs twice.

Run: ``python -m benchmarks.rl_select`` (after the candidates' training commands, which it prints
when a snapshot is missing).

The selection is the package's (``causal_agent.rl_select``); this is its command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import tyro

from causal_agent.rl_select import RLSelection, run_rl_selection


@dataclass
class Args(RLSelection):
    """The selection's settings (``causal_agent.rl_select.RLSelection``)."""


def main(args: Args) -> dict[str, Any]:
    try:
        return run_rl_selection(args)
    except FileNotFoundError as err:  # a snapshot is missing: name the commands, no traceback
        raise SystemExit(str(err)) from None


if __name__ == "__main__":
    main(tyro.cli(Args))
