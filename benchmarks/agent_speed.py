"""Causal-agent speed: fit time, latency of one full analysis + proposal, batch throughput.

Latency: ``CausalRetryAgent.propose`` on a failed trial analysing RD, FU and RC (default grid and
Monte Carlo size), on one torch thread, median over spill trials of the test set. Target: at most
10 ms per failed trial on one core of the 2-core development machine.

Run: ``python -m benchmarks.agent_speed``.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import tyro

from causal_agent.agents.causal import CausalRetryAgent
from causal_agent.core.model import CausalModel
from pouring_env.dataset import load_dataset
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.task import FailedTrial


@dataclass
class Args:
    train: Path = Path("data/train")
    test: Path = Path("data/test")
    n_trials: int = 100
    fit: bool = True
    """also time a fit on the training set"""
    out: Path = Path("benchmarks/results/agent_speed.json")


def main(args: Args) -> dict[str, Any]:
    torch.set_num_threads(1)
    result: dict[str, Any] = {"command": command_line(), "machine": machine(), "torch_threads": 1}
    if args.fit:
        train = load_dataset(args.train)
        t0 = time.perf_counter()
        model = CausalRetryAgent.fit(train).model
        assert isinstance(model, CausalModel)
        result["fit"] = {
            "rows": len(train),
            "seconds": time.perf_counter() - t0,
            "epochs": {k: r.epochs for k, r in model.reports.items()},
        }
    agent = CausalRetryAgent.load(variables=("rd", "fu", "rc"))
    test = load_dataset(args.test)
    spills = test[test["spilled"]].head(args.n_trials)
    trials = [FailedTrial.from_record(r) for r in spills.to_dict("records")]
    agent.propose(trials[0])  # warm-up (first-call allocations)
    lat = []
    for trial in trials:
        t0 = time.perf_counter()
        agent.propose(trial)
        lat.append(time.perf_counter() - t0)
    result["latency_ms"] = {
        "trials": len(lat),
        "median": 1000 * statistics.median(lat),
        "p90": 1000 * sorted(lat)[int(0.9 * (len(lat) - 1))],
        "n_grid": agent.n_grid,
        "n_mc": agent.n_mc,
        "variables": list(agent.variables),
        "target_ms": 10.0,
    }
    result["throughput_trials_per_s"] = len(lat) / sum(lat)
    write_json(args.out, result)
    print(result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
