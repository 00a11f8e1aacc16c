"""The simulator's speed levers: named solver settings measured against the shipped one for speed
and agreement (``python -m benchmarks.sim_levers``) and for convergence
(``python -m benchmarks.sim_convergence``)."""

from __future__ import annotations

import dataclasses
from typing import Final

from pouring_env.sim.config import SimConfig

_SHIPPED = SimConfig()
LEVERS: Final[dict[str, SimConfig]] = {
    "shipped": _SHIPPED,
    "iter10": dataclasses.replace(_SHIPPED, iterations=10),
    "iter15": dataclasses.replace(_SHIPPED, iterations=15),
    "tol1e-4": dataclasses.replace(_SHIPPED, tolerance=1e-4),
    "sleep": dataclasses.replace(_SHIPPED, sleep=True),
    "trapped": dataclasses.replace(_SHIPPED, trapped_exit=True),
    "pyramidal": dataclasses.replace(_SHIPPED, cone="pyramidal"),
    "dt5": dataclasses.replace(_SHIPPED, timestep_s=0.005, solref=(0.01, 1.0)),
    "check20": dataclasses.replace(_SHIPPED, check_every=20),
    "ls10": dataclasses.replace(_SHIPPED, ls_iterations=10),
    "lstol0.1": dataclasses.replace(_SHIPPED, ls_tolerance=0.1),
    "ls5+lstol0.1": dataclasses.replace(_SHIPPED, ls_iterations=5, ls_tolerance=0.1),
    "dt6": dataclasses.replace(_SHIPPED, timestep_s=0.006, solref=(0.012, 1.0)),
    "tol1e-3": dataclasses.replace(_SHIPPED, tolerance=1e-3),
    "fast6": dataclasses.replace(
        _SHIPPED,
        timestep_s=0.006,
        solref=(0.012, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        fallback_timestep_s=0.003,
    ),
    "fast5": dataclasses.replace(
        _SHIPPED,
        timestep_s=0.005,
        solref=(0.01, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        fallback_timestep_s=0.0025,
    ),
    "fast6i10": dataclasses.replace(
        _SHIPPED,
        timestep_s=0.006,
        solref=(0.012, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        iterations=10,
        fallback_timestep_s=0.003,
    ),
    "stiff-fast": dataclasses.replace(_SHIPPED, trapped_exit=True, tolerance=1e-3),
    "stiff-fast-i15": dataclasses.replace(_SHIPPED, trapped_exit=True, tolerance=1e-3, iterations=15),
    "dt8": dataclasses.replace(_SHIPPED, timestep_s=0.008, solref=(0.016, 1.0), fallback_timestep_s=0.004),
    "fast8": dataclasses.replace(
        _SHIPPED,
        timestep_s=0.008,
        solref=(0.016, 1.0),
        trapped_exit=True,
        tolerance=1e-3,
        fallback_timestep_s=0.004,
    ),
    "trapped+iter10": dataclasses.replace(_SHIPPED, trapped_exit=True, iterations=10),
    "trapped+iter10+sleep": dataclasses.replace(_SHIPPED, trapped_exit=True, iterations=10, sleep=True),
    "trapped+dt5": dataclasses.replace(_SHIPPED, trapped_exit=True, timestep_s=0.005, solref=(0.01, 1.0)),
    "trapped+iter10+dt5": dataclasses.replace(
        _SHIPPED, trapped_exit=True, iterations=10, timestep_s=0.005, solref=(0.01, 1.0)
    ),
}
"""Named solver settings (speed levers) against the shipped one: measured for speed and agreement
by ``benchmarks.sim_levers`` and for convergence by ``benchmarks.sim_convergence``."""
