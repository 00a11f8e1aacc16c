"""Simulator speed and convergence.

Three measurements on paper-distribution trials (Table 1), all in one run:

1. Speed of the shipped configuration on one core: wall time per pour, pours per second and the
   real-time factor (simulated seconds per wall second).
2. The same trials, side by side in this process, with a naive configuration of the same scene
   (MuJoCo's default Newton solver, pyramidal cones, 2 ms, 100 iterations, a fixed 5 s pour with
   no early exit and no freezing): the paired wall-time ratio.
3. Convergence: spill rate and mean spilled fraction of the shipped configuration against a
   reference at half the timestep with 3x the iterations and a 100x tighter tolerance, on
   ``n_converge`` trials (all cores).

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

import numpy as np
import tyro

from benchmarks.common import bootstrap_mean_ci, command_line, machine, write_json
from pouring_env.dataset import TrialTask, map_trials, trial_params
from pouring_env.sim import NAIVE_CONFIG, SimConfig, reference_config, simulate_pour


@dataclass
class Args:
    n_speed: int = 30
    """trials timed on one core with the shipped configuration"""
    n_naive: int = 4
    """of those, trials also run with the naive configuration"""
    n_converge: int = 200
    """trials for the convergence check"""
    converge_start: int = 0
    """index of the first convergence trial (to extend an earlier run with new trials)"""
    workers: int = 2
    """processes for the convergence check"""
    seed: int = 1000
    out: Path = Path("benchmarks/results/sim_speed.json")
    quick: bool = False
    """tiny sizes, for a smoke test"""


NAIVE_FIXED = dataclasses.replace(NAIVE_CONFIG, max_sim_time_s=5.0)


def main(args: Args) -> dict[str, Any]:
    if args.quick:
        args = dataclasses.replace(args, n_speed=3, n_naive=1, n_converge=4)
    shipped = SimConfig()
    trials = [
        trial_params(args.seed, i) for i in range(max(args.n_speed, args.converge_start + args.n_converge))
    ]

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

    reference = reference_config(shipped)
    conv: dict[str, dict[str, np.ndarray]] = {}
    conv_records: dict[str, list[dict[str, Any]]] = {}
    invalid: dict[str, int] = {}
    for name, cfg in (("shipped", shipped), ("reference", reference)):
        span = range(args.converge_start, args.converge_start + args.n_converge)
        tasks = [TrialTask(i, *trials[i], cfg) for i in span]
        recs = sorted(map_trials(tasks, args.workers), key=lambda r: r["trial"])
        conv_records[name] = recs
        valid = [r for r in recs if "invalid_reason" not in r]
        conv[name] = {
            "spilled": np.array([r["spilled"] for r in valid], dtype=float),
            "fraction": np.array([r["spilled_fraction"] for r in valid]),
        }
        invalid[name] = len(recs) - len(valid)
        print(f"convergence {name}: spill rate {conv[name]['spilled'].mean():.3f}", flush=True)
    rng = np.random.default_rng(0)
    ds = conv["shipped"]["spilled"] - conv["reference"]["spilled"]
    df = conv["shipped"]["fraction"] - conv["reference"]["fraction"]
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
        "convergence": {
            "trials": args.n_converge,
            "first_trial": args.converge_start,
            "reference_config": dataclasses.asdict(reference),
            "per_trial": [
                {
                    "trial": a["trial"],
                    "spilled": [a.get("spilled"), b.get("spilled")],
                    "spilled_fraction": [a.get("spilled_fraction"), b.get("spilled_fraction")],
                }
                for a, b in zip(conv_records["shipped"], conv_records["reference"], strict=True)
            ],
            "spill_rate_shipped": float(conv["shipped"]["spilled"].mean()),
            "spill_rate_reference": float(conv["reference"]["spilled"].mean()),
            "spill_rate_diff_pp": 100 * float(ds.mean()),
            "spill_rate_diff_ci_pp": [100 * x for x in bootstrap_mean_ci(ds, rng)],
            "mean_spilled_fraction_shipped": float(conv["shipped"]["fraction"].mean()),
            "mean_spilled_fraction_reference": float(conv["reference"]["fraction"].mean()),
            "spilled_fraction_diff_pp": 100 * float(df.mean()),
            "per_trial_spill_agreement": float((ds == 0).mean()),
            "invalid": invalid,
            "within_2pp": bool(abs(ds.mean()) <= 0.02 and abs(df.mean()) <= 0.02),
        },
    }
    write_json(args.out, result)
    print(json.dumps({k: result[k] for k in ("speed_one_core", "naive_vs_shipped", "convergence")}, indent=1))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
