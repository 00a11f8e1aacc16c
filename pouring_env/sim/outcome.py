"""Outcome classification: plain functions of the marbles' positions and ``(model, data)``.

What counts as in the target, in the source, spilled and decided lives here once; the pour
(``pouring_env.sim.pour``), the environment and the datasets all read these.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from pouring_env.sim import geometry as geo
from pouring_env.sim.scene import TARGET_RIM_Z_M, SceneIndex, SceneLayout


@dataclass(frozen=True, slots=True)
class PourOutcome:
    """What a pour produced (counts of marbles; ``rv`` is dimensionless)."""

    spilled: bool  # S: any marble ended outside the target
    spilled_count: int
    spilled_fraction: float  # of the marbles loaded
    poured_count: int  # marbles that left the source (the paper's "poured amount")
    in_target_count: int  # marbles that ended inside the target
    rv: float  # RV = poured volume / target capacity, poured volume = poured_count * V_source / N_full
    marble_count: int
    remaining_in_source: int


def marble_positions(data: mujoco.MjData, index: SceneIndex) -> np.ndarray:
    """World positions of the marble centres, shape (n, 3)."""
    return data.qpos[index.marble_qpos[:, :3]]


def marble_speeds(data: mujoco.MjData, index: SceneIndex) -> np.ndarray:
    return np.linalg.norm(data.qvel[index.marble_dofs[:, :3]], axis=1)


def _inside_polygon(xy: np.ndarray, apothem: float) -> np.ndarray:
    """Whether points (n, 2) lie inside the cup's inner polygon centred at the origin."""
    phis = 2.0 * np.pi * np.arange(geo.WALL_SEGMENTS) / geo.WALL_SEGMENTS
    normals = np.stack([np.cos(phis), np.sin(phis)], axis=1)
    return (xy @ normals.T).max(axis=1) < apothem


def in_target(
    positions: np.ndarray, target: geo.CupGeometry, radius: float = geo.MARBLE_RADIUS_M
) -> np.ndarray:
    """Marbles whose centre is inside the target: within its walls and at most one radius above
    the rim (a marble resting on a level-full load is held by the target)."""
    bottom_z = TARGET_RIM_Z_M - target.height_m
    z = positions[:, 2]
    inside_z = (z > bottom_z) & (z < TARGET_RIM_Z_M + radius)
    return inside_z & _inside_polygon(positions[:, :2], target.apothem_m)


def in_source(
    positions: np.ndarray,
    data: mujoco.MjData,
    index: SceneIndex,
    layout: SceneLayout,
    radius: float = geo.MARBLE_RADIUS_M,
) -> np.ndarray:
    """Marbles whose centre is inside the source cup (below its rim plane, within its walls)."""
    origin = data.xpos[index.source_body]
    rot = data.xmat[index.source_body].reshape(3, 3)
    local = (positions - origin) @ rot - np.asarray(layout.source_bottom_local)
    inside_z = (local[:, 2] > -radius) & (local[:, 2] < geo.SOURCE_CUP.height_m)
    return inside_z & _inside_polygon(local[:, :2], geo.SOURCE_CUP.apothem_m)


def decided_spilled(
    positions: np.ndarray, target: geo.CupGeometry, radius: float = geo.MARBLE_RADIUS_M
) -> np.ndarray:
    """Marbles that can no longer end in the target: below its rim and outside its footprint."""
    r_xy = np.linalg.norm(positions[:, :2], axis=1)
    return (positions[:, 2] < TARGET_RIM_Z_M) & (r_xy > target.outer_radius_m + radius)


def classify(
    positions: np.ndarray,
    data: mujoco.MjData,
    index: SceneIndex,
    layout: SceneLayout,
    n_full: int = geo.N_FULL,
    radius: float = geo.MARBLE_RADIUS_M,
) -> PourOutcome:
    """Outcome of the marbles' current positions: spilled = neither in the target nor in the source;
    poured = out of the source (in the target or spilled)."""
    inside_t = in_target(positions, layout.target, radius)
    inside_s = in_source(positions, data, index, layout, radius) & ~inside_t
    spilled = ~inside_t & ~inside_s
    n = len(positions)
    # RV is the paper's: the amount poured out of the source against the target's capacity
    # ("recall that all the marbles are poured"), a cause of S, not a count of what landed.
    poured = n - int(inside_s.sum())
    return PourOutcome(
        spilled=bool(spilled.any()),
        spilled_count=int(spilled.sum()),
        spilled_fraction=float(spilled.sum()) / n,
        poured_count=poured,
        in_target_count=int(inside_t.sum()),
        rv=geo.poured_volume_m3(poured, n_full) / layout.target.capacity_m3,
        marble_count=n,
        remaining_in_source=int(inside_s.sum()),
    )
