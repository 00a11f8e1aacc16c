"""Simulator settings: the solver, the fixed pouring pose, and the hash that identifies them.

``SimConfig()`` is the shipped configuration. Its ``config_hash`` covers every setting, the
geometry and scene constants, and the MuJoCo version: outcomes are bitwise reproducible only
within one MuJoCo version (and CPU architecture), so datasets made with another version hash
differently and are not resumed into.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Final, Literal

import mujoco

from pouring_env.sim import geometry as geo
from pouring_env.sim import scene

SolverName = Literal["CG", "Newton", "PGS"]
ConeName = Literal["elliptic", "pyramidal"]


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Solver settings and the fixed pouring pose. The defaults are the shipped configuration.

    Attributes:
        timestep_s: Integration step.
        solver, cone, iterations, tolerance: MuJoCo constraint-solver settings.
        lip_dx_m: Horizontal position of the source's lip relative to the midline of the target's
            near wall; positive values move it over the target's opening.
        lip_dz_m: Height of the lip above the target's rim.
        early_exit: End the pour once every marble's fate is decided and all are at rest.
        freeze_spilled: Freeze marbles that are below the rim outside the target (decided).
        max_sim_time_s: Hard limit on simulated time after settling.
        settle_time_s: Maximum time allowed for the initial marble arrangement to settle.
        rest_speed_m_s: Marbles slower than this count as at rest.
        check_every: Steps between bookkeeping checks.
        friction: Sliding friction of every contact.
        solref: MuJoCo contact (time constant s, damping ratio).
        solimp: MuJoCo contact impedance (defaults; values near 1 proved unstable).
        rolling_damping: Angular damping of each marble (N m s / rad); a cheap stand-in for
            rolling resistance, so marbles come to rest.
        fallback_timestep_s: Timestep of the one re-run after an unstable pour.
        sleep: MuJoCo's body sleeping (``mjENBL_SLEEP``): islands at rest stop being stepped.
        trapped_exit: Also end the pour (once fully tilted) when every marble still simulated
            is at rest or trapped in the target: inside it, below its rim, with less kinetic
            energy than half of what climbing to the rim takes (v^2 < g * depth below the rim).
        ls_iterations, ls_tolerance: The solver's line search (MuJoCo's defaults 50, 0.01).
        marble_radius_m: Radius of every marble; the source's full load scales by volume
            (``n_full``), so FU and RV keep their meaning.
        tilt_speed_rad_s: Angular speed of the source's tilt.
    """

    timestep_s: float = 0.004
    solver: SolverName = "CG"
    cone: ConeName = "elliptic"
    iterations: int = 20
    tolerance: float = 1e-6
    lip_dx_m: float = 0.0
    lip_dz_m: float = 0.015
    early_exit: bool = True
    freeze_spilled: bool = True
    max_sim_time_s: float = 8.0
    settle_time_s: float = 0.8
    rest_speed_m_s: float = 0.05
    check_every: int = 10
    friction: float = 0.4
    solref: tuple[float, float] = (0.008, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    rolling_damping: float = 2e-6
    fallback_timestep_s: float | None = 0.002
    sleep: bool = False
    trapped_exit: bool = False
    ls_iterations: int = 50
    ls_tolerance: float = 0.01
    marble_radius_m: float = geo.MARBLE_RADIUS_M
    tilt_speed_rad_s: float = scene.ROTATION_SPEED_RAD_S

    def __post_init__(self) -> None:
        if not 0.004 <= self.marble_radius_m <= 0.0125:
            raise ValueError(f"marble_radius_m={self.marble_radius_m} must be in [0.004, 0.0125] (m)")
        if not 0.1 <= self.tilt_speed_rad_s <= 5.0:
            raise ValueError(f"tilt_speed_rad_s={self.tilt_speed_rad_s} must be in [0.1, 5.0] (rad/s)")
        if not 0.0 < self.timestep_s <= self.solref[0] / 2.0:
            raise ValueError(
                f"timestep_s={self.timestep_s} must be in (0, solref[0]/2 = {self.solref[0] / 2}]"
            )
        if self.iterations < 1:
            raise ValueError(f"iterations={self.iterations} must be >= 1")

    def config_hash(self) -> str:
        """A short hash of every setting, the geometry constants and the MuJoCo version."""
        settings = dataclasses.asdict(self)
        for name, default in ADDED_FIELDS.items():  # later fields enter only when set
            if settings[name] == default:
                del settings[name]
        payload = {
            "config": settings,
            "geometry": {
                "marble_radius": geo.MARBLE_RADIUS_M,
                "marble_density": geo.MARBLE_DENSITY_KG_M3,
                "source": [geo.SOURCE_CAPACITY_M3, geo.SOURCE_INNER_DIAMETER_M],
                "walls": [geo.WALL_SEGMENTS, geo.WALL_THICKNESS_M, geo.BOTTOM_THICKNESS_M],
                "n_full": geo.N_FULL,
                "rim_z": scene.TARGET_RIM_Z_M,
                "angle": scene.FINAL_ANGLE_RAD,
                "speed": scene.ROTATION_SPEED_RAD_S,
            },
            "mujoco": mujoco.__version__,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def n_full(self) -> int:
        """Marbles that fill the source to its rim: ``geo.N_FULL`` (measured for the shipped
        1.5 cm marbles) scaled by marble volume for another radius."""
        if self.marble_radius_m == geo.MARBLE_RADIUS_M:
            return geo.N_FULL
        return round(geo.N_FULL * (geo.MARBLE_RADIUS_M / self.marble_radius_m) ** 3)


ADDED_FIELDS: Final = {
    "sleep": False,
    "trapped_exit": False,
    "ls_iterations": 50,
    "ls_tolerance": 0.01,
    "marble_radius_m": geo.MARBLE_RADIUS_M,
    "tilt_speed_rad_s": scene.ROTATION_SPEED_RAD_S,
}
"""Settings added after the shipped datasets were made: at these values they leave the hash as it
was, so configurations that do not use them keep their hashes (datasets, stores)."""

NAIVE_CONFIG: Final = SimConfig(
    timestep_s=0.002,
    solver="Newton",
    cone="pyramidal",
    iterations=100,
    tolerance=1e-8,
    early_exit=False,
    freeze_spilled=False,
)
"""MuJoCo's defaults (Newton, pyramidal cones, 2 ms, 100 iterations) with no early exit."""


def reference_config(config: SimConfig) -> SimConfig:
    """Half the timestep and a tighter solver: the convergence reference for ``config``."""
    return dataclasses.replace(
        config,
        timestep_s=config.timestep_s / 2.0,
        iterations=config.iterations * 3,
        tolerance=config.tolerance / 100.0,
        check_every=config.check_every * 2,
    )
