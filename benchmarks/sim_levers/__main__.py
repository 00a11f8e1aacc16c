"""What each simulator lever buys: wall time per pour on one core, paired on the same trials.

Every configuration runs every trial in this one process, trial by trial (so a change in the
machine's load hits all configurations alike); the ratio to the shipped configuration is taken
per trial, and its median reported with the median wall time and the spill count (a first
sign of a physics change; ``benchmarks.sim_convergence`` is the test).

Run: ``python -m benchmarks.sim_levers --n 12 --levers shipped iter10 trapped ...``.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from benchmarks.sim_levers import LEVERS
from pouring_env.dataset import trial_params
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.sim.pour import SimulationError, simulate_pour


@dataclass
class Args:
    levers: tuple[str, ...] = ("shipped", "iter10", "sleep", "trapped", "trapped+iter10")
    n: int = 12
    seed: int = 1000
    first: int = 5000
    """index of the first trial (away from the convergence trials 0 .. 1499)"""
    out: Path = Path("benchmarks/results/sim_levers.json")


def main(args: Args) -> dict[str, Any]:
    unknown = [name for name in args.levers if name not in LEVERS]
    if unknown or "shipped" not in args.levers:
        raise SystemExit(f"levers must include 'shipped' and be names in {sorted(LEVERS)}, got {unknown}")
    walls: dict[str, list[float]] = {name: [] for name in args.levers}
    spills: dict[str, int] = dict.fromkeys(args.levers, 0)
    sims: dict[str, list[float]] = {name: [] for name in args.levers}
    for i in range(args.first, args.first + args.n):
        params, sim_seed = trial_params(args.seed, i)
        for name in args.levers:
            t0 = time.perf_counter()
            try:
                res = simulate_pour(params, sim_seed, LEVERS[name])
            except SimulationError:
                walls[name].append(float("nan"))
                continue
            walls[name].append(time.perf_counter() - t0)
            sims[name].append(res.diagnostics.sim_time_s)
            spills[name] += int(res.outcome.spilled)
        print(f"trial {i}: " + ", ".join(f"{n} {walls[n][-1]:.2f}s" for n in args.levers), flush=True)
    base = walls["shipped"]
    out: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "trials": list(range(args.first, args.first + args.n)),
        "levers": {
            name: {
                "config": dataclasses.asdict(LEVERS[name]),
                "median_wall_s": statistics.median(walls[name]),
                "median_ratio_to_shipped": statistics.median(
                    w / b for w, b in zip(walls[name], base, strict=True) if w == w and b == b
                ),
                "median_sim_time_s": statistics.median(sims[name]) if sims[name] else None,
                "spills": spills[name],
            }
            for name in args.levers
        },
    }
    write_json(args.out, out)
    for name, m in out["levers"].items():
        print(
            f"{name:24s} median {m['median_wall_s']:.3f} s, ratio {m['median_ratio_to_shipped']:.3f}, "
            f"sim {m['median_sim_time_s']:.2f} s, spills {m['spills']}/{args.n}"
        )
    return out


if __name__ == "__main__":
    main(tyro.cli(Args))
