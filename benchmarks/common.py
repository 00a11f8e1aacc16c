"""Helpers shared by the benchmark scripts: machine description, result files, proposal timing.
The analysis (intervals, rows, decision rule) is the package's: ``pouring_env.analysis``."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from pouring_env.sim import SimConfig
from pouring_env.task import FailedTrial, RetryPolicy


def machine() -> dict[str, Any]:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cores": cores,
        # outcomes are bitwise reproducible only within one MuJoCo version and architecture
        "mujoco": mujoco.__version__,
        "torch": _version("torch"),
    }


def _version(dist: str) -> str | None:
    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def write_json(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, sort_keys=False, default=float) + "\n")


def command_line() -> str:
    """The command that produced a result, as a user would type it from the repository root."""
    script = Path(sys.argv[0])
    try:
        rel = script.resolve().relative_to(Path.cwd().resolve())
        head = "python -m " + ".".join(rel.with_suffix("").parts)
    except ValueError:
        head = f"python {script.as_posix()}"
    return " ".join([head, *sys.argv[1:]])


def proposal_latency_ms(policy: RetryPolicy, trials: list[FailedTrial], n: int = 20) -> float:
    """Median wall time of one proposal (no simulation, one torch thread when torch is loaded),
    over up to ``n`` distinct trials; the first call warms up and is not counted."""
    unique = list(dict.fromkeys(trials))[:n]
    rng = np.random.default_rng(0)
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None else None
    if torch is not None:
        torch.set_num_threads(1)  # as benchmarks.agent_speed: comparable on a loaded machine
    times = []
    try:
        for trial in [unique[0], *unique] if unique else []:
            t0 = time.perf_counter()
            policy.propose(trial, rng)
            times.append(time.perf_counter() - t0)
    finally:
        if torch is not None:
            torch.set_num_threads(threads)
    return float(np.median(times[1:]) * 1e3) if times else float("nan")


MODELS_DIR = Path("benchmarks/results/models")
"""The committed models fitted on training budgets (``causal_agent.policies``' ``~n`` names)."""
BUDGETS = (100, 300, 1000, 3000, 6000)
"""Training pours of the data-efficiency and learning-curve points."""


_S = SimConfig()
_fast = {"trapped_exit": True, "tolerance": 1e-3}
LEVERS: dict[str, SimConfig] = {
    "shipped": _S,
    "iter10": dataclasses.replace(_S, iterations=10),
    "iter15": dataclasses.replace(_S, iterations=15),
    "tol1e-4": dataclasses.replace(_S, tolerance=1e-4),
    "sleep": dataclasses.replace(_S, sleep=True),
    "trapped": dataclasses.replace(_S, trapped_exit=True),
    "pyramidal": dataclasses.replace(_S, cone="pyramidal"),
    "dt5": dataclasses.replace(_S, timestep_s=0.005, solref=(0.01, 1.0)),
    "check20": dataclasses.replace(_S, check_every=20),
    "ls10": dataclasses.replace(_S, ls_iterations=10),
    "lstol0.1": dataclasses.replace(_S, ls_tolerance=0.1),
    "ls5+lstol0.1": dataclasses.replace(_S, ls_iterations=5, ls_tolerance=0.1),
    "dt6": dataclasses.replace(_S, timestep_s=0.006, solref=(0.012, 1.0)),
    "tol1e-3": dataclasses.replace(_S, tolerance=1e-3),
    "fast6": dataclasses.replace(
        _S,
        timestep_s=0.006,
        solref=(0.012, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        fallback_timestep_s=0.003,
    ),
    "fast5": dataclasses.replace(
        _S,
        timestep_s=0.005,
        solref=(0.01, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        fallback_timestep_s=0.0025,
    ),
    "fast6i10": dataclasses.replace(
        _S,
        timestep_s=0.006,
        solref=(0.012, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        iterations=10,
        fallback_timestep_s=0.003,
    ),
    "stiff-fast": dataclasses.replace(_S, trapped_exit=True, tolerance=1e-3),
    "stiff-fast-i15": dataclasses.replace(_S, trapped_exit=True, tolerance=1e-3, iterations=15),
    "dt8": dataclasses.replace(_S, timestep_s=0.008, solref=(0.016, 1.0), fallback_timestep_s=0.004),
    "fast8": dataclasses.replace(
        _S,
        timestep_s=0.008,
        solref=(0.016, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        fallback_timestep_s=0.004,
    ),
    "trapped+iter10": dataclasses.replace(_S, trapped_exit=True, iterations=10),
    "trapped+iter10+sleep": dataclasses.replace(_S, trapped_exit=True, iterations=10, sleep=True),
    "trapped+dt5": dataclasses.replace(_S, trapped_exit=True, timestep_s=0.005, solref=(0.01, 1.0)),
    "trapped+iter10+dt5": dataclasses.replace(
        _S, trapped_exit=True, iterations=10, timestep_s=0.005, solref=(0.01, 1.0)
    ),
}
"""The simulator levers measured by ``benchmarks.sim_levers`` and checked by
``benchmarks.sim_convergence``."""
