"""Simulator speed.

Two measurements on paper-distribution trials (Table 1), in one run (convergence, the accuracy
side, is ``benchmarks/sim_convergence.py``: paired, resumable, on 1,500 trials):

1. Speed of the shipped configuration on one core: wall time per pour, pours per second and the
   real-time factor (simulated seconds per wall second).
2. The same trials, side by side in this process, with a naive configuration of the same scene
   (MuJoCo's default Newton solver, pyramidal cones, 2 ms, 100 iterations, a fixed 5 s pour with
   no early exit and no freezing): the paired wall-time ratio.

Run: ``python benchmarks/sim_speed.py`` (defaults as committed), or ``--quick`` for a smoke run.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from pouring_env.dataset import trial_params
from pouring_env.params import PourParams
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.sim.pour import NAIVE_CONFIG, SimConfig, simulate_pour


@dataclass
class Args:
    n_speed: int = 30
    """trials timed on one core with the shipped configuration"""
    n_naive: int = 4
    """of those, trials also run with the naive configuration"""
    seed: int = 1000
    out: Path = Path("benchmarks/results/sim_speed.json")
    quick: bool = False
    """tiny sizes, for a smoke test"""


NAIVE_FIXED = dataclasses.replace(NAIVE_CONFIG, max_sim_time_s=5.0)


def main(args: Args) -> dict[str, Any]:
    if args.quick:
        args = dataclasses.replace(args, n_speed=2, n_naive=1)
    shipped = SimConfig()
    trials = [trial_params(args.seed, i) for i in range(args.n_speed)]
    if args.quick:  # the same code on one small load (few marbles: the naive solver is slow)
        trials = [(PourParams(rc=1.5, fu=0.3, rd=1.2), sim_seed) for _, sim_seed in trials]

    walls, sims, marbles = [], [], []
    pairs = []
    for i, (params, sim_seed) in enumerate(trials[: args.n_speed]):
        t0 = time.perf_counter()
        res = simulate_pour(params, sim_seed, shipped)
        wall = time.perf_counter() - t0
        walls.append(wall)
        sims.append(res.diagnostics.sim_time_s)
        marbles.append(res.outcome.marble_count)
        if i < args.n_naive:
            t0 = time.perf_counter()
            simulate_pour(params, sim_seed, NAIVE_FIXED)
            pairs.append((time.perf_counter() - t0) / wall)
        print(
            f"speed {i + 1}/{args.n_speed}: {wall:.2f} s wall, {res.diagnostics.sim_time_s:.2f} s sim",
            flush=True,
        )

    result = {
        "command": command_line(),
        "machine": machine(),
        "shipped_config": dataclasses.asdict(shipped),
        "speed_one_core": {
            "trials": args.n_speed,
            "median_wall_s": statistics.median(walls),
            "mean_wall_s": statistics.fmean(walls),
            "pours_per_s": len(walls) / sum(walls),
            "real_time_factor": sum(sims) / sum(walls),
            "median_marbles": statistics.median(marbles),
        }
        if walls
        else None,
        "naive_vs_shipped": {
            "trials": len(pairs),
            "naive_config": dataclasses.asdict(NAIVE_FIXED),
            "median_wall_ratio": statistics.median(pairs) if pairs else None,
            "ratios": pairs,
        },
    }
    write_json(args.out, result)
    print(json.dumps({k: result[k] for k in ("speed_one_core", "naive_vs_shipped")}, indent=1))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
