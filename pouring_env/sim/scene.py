"""The pour's scene, built per trial with ``mujoco.MjSpec``: floor, target cup, hinged source cup
with its temporary funnel, and the marbles; the ids looked up once after compiling; and the
marbles' random initial arrangement. Nothing here steps the simulation or judges an outcome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import mujoco
import numpy as np

from pouring_env.params import PourParams
from pouring_env.sim import geometry as geo

if TYPE_CHECKING:
    from pouring_env.sim.config import SimConfig

TARGET_RIM_Z_M: Final = 0.85  # target rims sit at a fixed height; the tallest target is 0.73 m
FINAL_ANGLE_RAD: Final = math.radians(105.0)  # "-15 deg": 15 deg past horizontal
ROTATION_SPEED_RAD_S: Final = 1.0

# Collision bits: cups and floor collide with marbles only, marbles with everything.
_CUP_BITS = (2, 1)
_MARBLE_BITS = (1, 3)


def _z_quat(angle: float) -> list[float]:
    return [math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0)]


def _add_cup_walls(
    body: mujoco.MjsBody,
    cup: geo.CupGeometry,
    center: tuple[float, float, float],
    prefix: str,
    z_range: tuple[float, float],
    rgba: list[float],
) -> None:
    """Add WALL_SEGMENTS box walls around the axis through ``center`` from z_range[0] to [1]."""
    t = geo.WALL_THICKNESS_M
    apothem = cup.apothem_m
    half_tangent = (apothem + t) * math.tan(math.pi / geo.WALL_SEGMENTS)
    z0, z1 = z_range
    for k in range(geo.WALL_SEGMENTS):
        phi = 2.0 * math.pi * k / geo.WALL_SEGMENTS
        r = apothem + t / 2.0
        body.add_geom(
            name=f"{prefix}_wall{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[t / 2.0, half_tangent, (z1 - z0) / 2.0],
            pos=[center[0] + r * math.cos(phi), center[1] + r * math.sin(phi), center[2] + (z0 + z1) / 2.0],
            quat=_z_quat(phi),
            contype=_CUP_BITS[0],
            conaffinity=_CUP_BITS[1],
            rgba=rgba,
        )


def _add_cup(
    body: mujoco.MjsBody,
    cup: geo.CupGeometry,
    center: tuple[float, float, float],
    prefix: str,
    rgba: list[float],
) -> None:
    """A cup whose inner bottom is at ``center`` and whose rim is ``cup.height_m`` above it."""
    _add_cup_walls(body, cup, center, prefix, (0.0, cup.height_m), rgba)
    half = cup.apothem_m + geo.WALL_THICKNESS_M
    body.add_geom(
        name=f"{prefix}_bottom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half, half, geo.BOTTOM_THICKNESS_M / 2.0],
        pos=[center[0], center[1], center[2] - geo.BOTTOM_THICKNESS_M / 2.0],
        contype=_CUP_BITS[0],
        conaffinity=_CUP_BITS[1],
        rgba=rgba,
    )


@dataclass(frozen=True, slots=True)
class SceneLayout:
    """Where the cups are, in world coordinates (metres)."""

    target: geo.CupGeometry
    lip_pos: tuple[float, float, float]
    source_bottom_local: tuple[float, float, float]  # inner bottom centre in the source frame


def scene_layout(params: PourParams, config: SimConfig) -> SceneLayout:
    """Place the target on the axis x = y = 0 and the source's lip relative to its near rim."""
    target = geo.target_cup(params)
    source = geo.SOURCE_CUP
    t = geo.WALL_THICKNESS_M
    # The lip is the top of the source's +x wall, on the target's -x side.
    lip_x = -(target.apothem_m + t / 2.0) + config.lip_dx_m
    lip_z = TARGET_RIM_Z_M + config.lip_dz_m
    if config.lip_dx_m > 0.0 and config.lip_dz_m < source.height_m + geo.BOTTOM_THICKNESS_M:
        raise ValueError(
            "lip_dx_m > 0 puts the upright source over the target: lip_dz_m must then exceed "
            f"the source height {source.height_m + geo.BOTTOM_THICKNESS_M:.3f} m"
        )
    return SceneLayout(
        target=target,
        lip_pos=(lip_x, 0.0, lip_z),
        source_bottom_local=(-(source.apothem_m + t / 2.0), 0.0, -source.height_m),
    )


def build_spec(params: PourParams, config: SimConfig, n_marbles: int) -> mujoco.MjSpec:
    """The trial's scene: floor, target cup, hinged source cup, ``n_marbles`` free marbles."""
    layout = scene_layout(params, config)
    spec = mujoco.MjSpec()
    spec.modelname = "pouring_spill"
    spec.compiler.degree = False  # joint ranges below are in radians
    opt = spec.option
    opt.timestep = config.timestep_s
    opt.solver = {
        "CG": mujoco.mjtSolver.mjSOL_CG,
        "Newton": mujoco.mjtSolver.mjSOL_NEWTON,
        "PGS": mujoco.mjtSolver.mjSOL_PGS,
    }[config.solver]
    opt.cone = (
        mujoco.mjtCone.mjCONE_ELLIPTIC if config.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    )
    opt.iterations = config.iterations
    opt.tolerance = config.tolerance
    opt.ls_iterations = config.ls_iterations
    opt.ls_tolerance = config.ls_tolerance
    if config.sleep:
        opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.stat.center = [0.0, 0.0, TARGET_RIM_Z_M]
    spec.stat.extent = 0.4

    world = spec.worldbody
    world.add_light(pos=[0.0, -0.5, TARGET_RIM_Z_M + 1.0], dir=[0.0, 0.4, -1.0])
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[2.0, 2.0, 0.1],
        contype=_CUP_BITS[0],
        conaffinity=_CUP_BITS[1],
        rgba=[0.85, 0.85, 0.8, 1.0],
    )
    target_bottom = (0.0, 0.0, TARGET_RIM_Z_M - layout.target.height_m)
    _add_cup(world, layout.target, target_bottom, "target", [0.3, 0.5, 0.9, 0.6])
    world.add_camera(
        name="side",
        pos=[0.05, -0.55, TARGET_RIM_Z_M + 0.12],
        xyaxes=[1.0, 0.0, 0.0, 0.0, 0.2, 1.0],
    )

    source = world.add_body(name="source", pos=list(layout.lip_pos))
    source.add_joint(
        name="tilt",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0.0, 1.0, 0.0],
        range=[0.0, FINAL_ANGLE_RAD],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        armature=1.0,  # kg m^2: dominates the marble load so the servo tracks 1 rad/s
    )
    _add_cup(source, geo.SOURCE_CUP, layout.source_bottom_local, "source", [0.9, 0.6, 0.3, 0.5])
    # A temporary funnel above the rim holds a full load while it settles, then is removed.
    bx, by, bz = layout.source_bottom_local
    h = geo.SOURCE_CUP.height_m
    _add_cup_walls(source, geo.SOURCE_CUP, (bx, by, bz), "funnel", (h, 2.2 * h), [0.9, 0.6, 0.3, 0.15])
    source.add_geom(  # mass of the cup itself; armature dominates anyway
        name="source_mass",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.001],
        pos=[bx, by, bz],
        mass=0.3,
        contype=0,
        conaffinity=0,
        group=3,
    )
    act = spec.add_actuator(name="tilt_servo", target="tilt", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_velocity(kv=50.0)

    for i in range(n_marbles):
        # Gravity compensation lets frozen (decided) marbles stay put; it needs a non-zero value
        # at compile time for MuJoCo to compute it at all, so marbles get a negligible one.
        marble = world.add_body(name=f"marble{i}", pos=[0.0, 0.0, 0.0], gravcomp=1e-9)
        marble.add_freejoint(name=f"marble{i}_free")
        marble.add_geom(
            name=f"marble{i}_geom",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[config.marble_radius_m],
            density=geo.MARBLE_DENSITY_KG_M3,
            friction=[config.friction, 0.005, 0.0001],
            solref=list(config.solref),
            solimp=list(config.solimp),
            contype=_MARBLE_BITS[0],
            conaffinity=_MARBLE_BITS[1],
            rgba=[0.2, 0.7, 0.3, 1.0],
        )
    for g in spec.geoms:
        if not g.name.startswith("marble"):
            g.friction = [config.friction, 0.005, 0.0001]
            g.solref = list(config.solref)
            g.solimp = list(config.solimp)
    return spec


@dataclass(frozen=True, slots=True)
class SceneIndex:
    """Ids looked up once after compiling."""

    marble_bodies: np.ndarray
    marble_geoms: np.ndarray
    marble_qpos: np.ndarray  # (n, 7) qpos addresses of each free joint
    marble_dofs: np.ndarray  # (n, 6)
    source_body: int
    tilt_qpos: int
    funnel_geoms: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel, n_marbles: int) -> SceneIndex:
        bodies = np.array([model.body(f"marble{i}").id for i in range(n_marbles)], dtype=np.int64)
        geoms = np.array([model.geom(f"marble{i}_geom").id for i in range(n_marbles)], dtype=np.int64)
        joints = [model.joint(f"marble{i}_free") for i in range(n_marbles)]
        qpos = np.array([j.qposadr[0] + np.arange(7) for j in joints], dtype=np.int64).reshape(-1, 7)
        dofs = np.array([j.dofadr[0] + np.arange(6) for j in joints], dtype=np.int64).reshape(-1, 6)
        funnel = np.array(
            [model.geom(f"funnel_wall{k}").id for k in range(geo.WALL_SEGMENTS)], dtype=np.int64
        )
        return cls(
            marble_bodies=bodies,
            marble_geoms=geoms,
            marble_qpos=qpos,
            marble_dofs=dofs,
            source_body=model.body("source").id,
            tilt_qpos=int(model.joint("tilt").qposadr[0]),
            funnel_geoms=funnel,
        )


def random_deposition(
    n: int, rng: np.random.Generator, candidates: int = 6, radius: float = geo.MARBLE_RADIUS_M
) -> np.ndarray:
    """Random loose packing by sequential deposition in the source cup's frame (bottom at z=0).

    Each marble tries ``candidates`` random horizontal spots and drops to the lowest one where it
    rests on the bottom or on earlier marbles. The result is random in the seed and already close
    to a settled packing, so the physical settle is short. No library does this for a polygonal cup.
    """
    r = radius
    reach = geo.SOURCE_CUP.apothem_m - r - 0.0005
    pos = np.zeros((n, 3))
    for i in range(n):
        ang = rng.uniform(0.0, 2.0 * np.pi, candidates)
        rad = reach * np.sqrt(rng.uniform(0.0, 1.0, candidates))
        xy = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
        z = np.full(candidates, r + 1e-4)
        if i:
            d2 = ((xy[:, None, :] - pos[None, :i, :2]) ** 2).sum(-1)
            overlap = d2 < (2 * r) ** 2
            lift = np.where(overlap, pos[None, :i, 2] + np.sqrt(np.clip((2 * r) ** 2 - d2, 0, None)), 0.0)
            z = np.maximum(z, lift.max(axis=1) + 1e-4)
        best = int(np.argmin(z))
        pos[i] = (xy[best, 0], xy[best, 1], z[best])
    return pos
