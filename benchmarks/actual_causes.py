"""How often each parameter is an actual cause of a spill, and how much of its range the
actual-cause region covers, on the first spill trials of a dataset (model only, no simulation).

Uses the one definition of an actual cause (``PathAnalysis.actual_cause_mask``: probability
raising at a contrastive value distinct from the actual one), the shipped model and the
agent's grid (101 values per variable, 500 Monte Carlo samples).

Run: ``python -m benchmarks.actual_causes`` (see Args).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tyro

from causal_agent.agents.causal import CausalRetryAgent
from pouring_env.evaluation import spill_scenarios, wilson_interval
from pouring_env.params import PARAM_NAMES
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.task import FailedTrial


@dataclass
class Args:
    dataset: Path = Path("data/test")
    n_trials: int = 100
    """spill trials (the first ones by trial index, after ``skip``)"""
    skip: int = 0
    out: Path = Path("benchmarks/results/actual_causes.json")


def main(args: Args) -> dict[str, Any]:
    agent = CausalRetryAgent.load()
    scenarios = spill_scenarios(args.dataset, args.n_trials, args.skip)
    counts: dict[str, int] = {v: 0 for v in PARAM_NAMES}
    coverage: dict[str, list[float]] = {v: [] for v in PARAM_NAMES}
    for sc in scenarios:
        p = sc.params
        trial = FailedTrial(rc=p.rc, fu=p.fu, rd=p.rd, rv=sc.rv, spilled_fraction=sc.spilled_fraction)
        for v, e in agent.explain(trial, variables=PARAM_NAMES).items():
            mask = e.analysis.actual_cause_mask
            counts[v] += int(mask.any())
            coverage[v].append(float(mask.mean()))
    n = len(scenarios)
    share = {v: float(np.mean(coverage[v])) for v in PARAM_NAMES}
    out: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "dataset": str(args.dataset),
        "spill_trials": n,
        "skipped_spill_trials": args.skip,
        "actual_cause": {
            v: {"trials": counts[v], "share": counts[v] / n, "wilson_95": wilson_interval(counts[v], n)}
            for v in PARAM_NAMES
        },
        "mean_share_of_range_in_region": share,
    }
    write_json(args.out, out)
    for v in PARAM_NAMES:
        print(
            f"{v}: an actual cause in {counts[v]} of {n} spills; region covers "
            f"{100 * share[v]:.0f}% of its range on average"
        )
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
