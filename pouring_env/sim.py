"""The MuJoCo pour: scene construction, the fixed pouring motion, and outcome classification.

The physics is kept apart from the task (dm_control style): the scene is built per trial with
``mujoco.MjSpec``; marble bookkeeping and outcome classification are plain functions of
``(model, data)`` that the environment, the dataset writer and the tests all call.

The pouring motion is fixed for every trial, as in the paper: the source cup's pouring lip is
placed at a fixed pose relative to the target's rim and the cup turns about the lip at 1 rad/s to
105 degrees (15 degrees past horizontal), then holds until every marble has left it and come to rest.
The UR5 arm is not a causal variable, so the cup is driven directly by a velocity servo on a hinge
about its lip (rather than a mocap body, whose zero velocity would make wall friction wrong).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Literal

import mujoco
import numpy as np

from pouring_env import geometry as geo
from pouring_env.params import PourParams

TARGET_RIM_Z_M: Final = 0.85  # target rims sit at a fixed height; the tallest target is 0.73 m
FINAL_ANGLE_RAD: Final = math.radians(105.0)  # "-15 deg": 15 deg past horizontal
ROTATION_SPEED_RAD_S: Final = 1.0

# Collision bits: cups and floor collide with marbles only, marbles with everything.
_CUP_BITS = (2, 1)
_MARBLE_BITS = (1, 3)

SolverName = Literal["CG", "Newton", "PGS"]
ConeName = Literal["elliptic", "pyramidal"]


class SimulationError(RuntimeError):
    """A pour that could not be simulated faithfully; it is never recorded as an outcome."""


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

    def __post_init__(self) -> None:
        if not 0.0 < self.timestep_s <= self.solref[0] / 2.0:
            raise ValueError(
                f"timestep_s={self.timestep_s} must be in (0, solref[0]/2 = {self.solref[0] / 2}]"
            )
        if self.iterations < 1:
            raise ValueError(f"iterations={self.iterations} must be >= 1")

    def config_hash(self) -> str:
        """A short hash of every setting and of the geometry constants (for datasets)."""
        payload = {
            "config": dataclasses.asdict(self),
            "geometry": {
                "marble_radius": geo.MARBLE_RADIUS_M,
                "marble_density": geo.MARBLE_DENSITY_KG_M3,
                "source": [geo.SOURCE_CAPACITY_M3, geo.SOURCE_INNER_DIAMETER_M],
                "walls": [geo.WALL_SEGMENTS, geo.WALL_THICKNESS_M, geo.BOTTOM_THICKNESS_M],
                "n_full": geo.N_FULL,
                "rim_z": TARGET_RIM_Z_M,
                "angle": FINAL_ANGLE_RAD,
                "speed": ROTATION_SPEED_RAD_S,
            },
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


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


@dataclass(frozen=True, slots=True)
class PourDiagnostics:
    """How the simulation went."""

    sim_time_s: float
    wall_time_s: float
    steps: int
    timestep_s: float
    settle_time_s: float
    early_exit: bool  # ended because everything was decided and at rest
    frozen_count: int
    max_marble_speed_m_s: float
    reruns: int  # re-runs at a smaller timestep after instability
    warnings: int


@dataclass(frozen=True, slots=True)
class PourResult:
    params: PourParams
    seed: int
    outcome: PourOutcome
    diagnostics: PourDiagnostics
    target_height_m: float
    target_diameter_m: float
    config_hash: str


# ---------------------------------------------------------------------------------------------
# Scene construction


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
            size=[geo.MARBLE_RADIUS_M],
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


# ---------------------------------------------------------------------------------------------
# Marble bookkeeping: plain functions of (model, data)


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


def in_target(positions: np.ndarray, target: geo.CupGeometry) -> np.ndarray:
    """Marbles whose centre is inside the target: within its walls and at most one radius above
    the rim (a marble resting on a level-full load is held by the target)."""
    bottom_z = TARGET_RIM_Z_M - target.height_m
    z = positions[:, 2]
    inside_z = (z > bottom_z) & (z < TARGET_RIM_Z_M + geo.MARBLE_RADIUS_M)
    return inside_z & _inside_polygon(positions[:, :2], target.apothem_m)


def in_source(
    positions: np.ndarray, data: mujoco.MjData, index: SceneIndex, layout: SceneLayout
) -> np.ndarray:
    """Marbles whose centre is inside the source cup (below its rim plane, within its walls)."""
    origin = data.xpos[index.source_body]
    rot = data.xmat[index.source_body].reshape(3, 3)
    local = (positions - origin) @ rot - np.asarray(layout.source_bottom_local)
    inside_z = (local[:, 2] > -geo.MARBLE_RADIUS_M) & (local[:, 2] < geo.SOURCE_CUP.height_m)
    return inside_z & _inside_polygon(local[:, :2], geo.SOURCE_CUP.apothem_m)


def decided_spilled(positions: np.ndarray, target: geo.CupGeometry) -> np.ndarray:
    """Marbles that can no longer end in the target: below its rim and outside its footprint."""
    r_xy = np.linalg.norm(positions[:, :2], axis=1)
    return (positions[:, 2] < TARGET_RIM_Z_M) & (r_xy > target.outer_radius_m + geo.MARBLE_RADIUS_M)


def classify(
    positions: np.ndarray,
    data: mujoco.MjData,
    index: SceneIndex,
    layout: SceneLayout,
    n_full: int = geo.N_FULL,
) -> PourOutcome:
    """Outcome of the marbles' current positions: spilled = neither in the target nor in the source;
    poured = out of the source (in the target or spilled)."""
    inside_t = in_target(positions, layout.target)
    inside_s = in_source(positions, data, index, layout) & ~inside_t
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


# ---------------------------------------------------------------------------------------------
# Initial arrangement


def random_deposition(n: int, rng: np.random.Generator, candidates: int = 6) -> np.ndarray:
    """Random loose packing by sequential deposition in the source cup's frame (bottom at z=0).

    Each marble tries ``candidates`` random horizontal spots and drops to the lowest one where it
    rests on the bottom or on earlier marbles. The result is random in the seed and already close
    to a settled packing, so the physical settle is short. No library does this for a polygonal cup.
    """
    r = geo.MARBLE_RADIUS_M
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


# ---------------------------------------------------------------------------------------------
# The pour


class Pour:
    """One compiled trial; ``run`` simulates it. Kept as a class so rendering can step it."""

    def __init__(self, params: PourParams, seed: int, config: SimConfig, n_full: int = geo.N_FULL):
        self.params = params
        self.seed = seed
        self.config = config
        self.n_full = n_full
        self.n_marbles = geo.marble_count(params.fu, n_full)
        self.layout = scene_layout(params, config)
        self.model = build_spec(params, config, self.n_marbles).compile()
        self.data = mujoco.MjData(self.model)
        self.index = SceneIndex.from_model(self.model, self.n_marbles)
        self.model.dof_damping[self.index.marble_dofs[:, 3:].ravel()] = config.rolling_damping
        self.frozen = np.zeros(self.n_marbles, dtype=bool)
        self.steps = 0
        self._place_marbles(np.random.default_rng(seed))

    def _place_marbles(self, rng: np.random.Generator) -> None:
        local = random_deposition(self.n_marbles, rng) + np.asarray(self.layout.source_bottom_local)
        world = local + np.asarray(self.layout.lip_pos)  # the source is upright: no rotation
        qpos = self.data.qpos
        qpos[self.index.marble_qpos[:, :3]] = world
        qpos[self.index.marble_qpos[:, 3]] = 1.0
        qpos[self.index.marble_qpos[:, 4:]] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def warnings(self) -> int:
        return int(sum(w.number for w in self.data.warning))

    def check_stable(self) -> str | None:
        """Reason the simulation is no longer trustworthy, or None."""
        d = self.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return "non-finite state (NaN/inf)"
        if self.warnings():
            names = [mujoco.mjtWarning(i).name for i, w in enumerate(d.warning) if w.number]
            return f"MuJoCo warnings: {', '.join(names)}"
        pos = marble_positions(d, self.index)
        if (np.abs(pos[:, :2]) > 1.5).any() or (pos[:, 2] < -0.05).any() or (pos[:, 2] > 3.0).any():
            return "a marble left the world"
        return None

    def step(self, n: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)
        self.steps += n

    def settle(self) -> float:
        """Let the deposited marbles settle with the funnel on, then remove the funnel."""
        cfg = self.config
        self.data.ctrl[0] = 0.0
        t0 = self.data.time
        while self.data.time - t0 < cfg.settle_time_s:
            self.step(cfg.check_every)
            if marble_speeds(self.data, self.index).max() < cfg.rest_speed_m_s / 2:
                break
        self.model.geom_contype[self.index.funnel_geoms] = 0
        self.model.geom_conaffinity[self.index.funnel_geoms] = 0
        self.model.geom_rgba[self.index.funnel_geoms, 3] = 0.0
        return self.data.time - t0

    def freeze(self, mask: np.ndarray) -> None:
        """Take decided marbles out of the dynamics: set them on the floor, contact-free, held."""
        new = mask & ~self.frozen
        if not new.any():
            return
        ids = np.flatnonzero(new)
        m, d = self.model, self.data
        m.geom_contype[self.index.marble_geoms[ids]] = 0
        m.geom_conaffinity[self.index.marble_geoms[ids]] = 0
        m.body_gravcomp[self.index.marble_bodies[ids]] = 1.0
        d.qpos[self.index.marble_qpos[ids, 2]] = geo.MARBLE_RADIUS_M
        d.qvel[self.index.marble_dofs[ids].ravel()] = 0.0
        self.frozen |= new

    def pour_step(self) -> bool:
        """Advance one check interval of the pour; return True when the pour is finished."""
        cfg = self.config
        angle = self.data.qpos[self.index.tilt_qpos]
        self.data.ctrl[0] = ROTATION_SPEED_RAD_S if angle < FINAL_ANGLE_RAD - 1e-3 else 0.0
        self.step(cfg.check_every)
        pos = marble_positions(self.data, self.index)
        source = in_source(pos, self.data, self.index, self.layout)
        if cfg.freeze_spilled:
            self.freeze(decided_spilled(pos, self.layout.target) & ~source)
        if not cfg.early_exit or angle < FINAL_ANGLE_RAD - 1e-2:
            return False
        # Marbles at rest inside the fully tilted source are jammed (e.g. against an overflowing
        # heap): they count as remaining in the source, so rest alone ends the pour.
        moving = ~self.frozen
        return not moving.any() or marble_speeds(self.data, self.index)[moving].max() < cfg.rest_speed_m_s

    def run(self, on_check: Callable[[Pour], None] | None = None) -> tuple[PourOutcome, PourDiagnostics]:
        """Settle, pour and classify. ``on_check`` is called after every check interval (video)."""
        wall0 = time.perf_counter()
        settle = self.settle()
        reason = self.check_stable()
        if reason:
            raise SimulationError(f"during settling: {reason}")
        t_pour0 = self.data.time
        done = False
        max_speed = 0.0
        while self.data.time - t_pour0 < self.config.max_sim_time_s:
            done = self.pour_step()
            reason = self.check_stable()
            if reason:
                raise SimulationError(f"at t={self.data.time:.3f}s: {reason}")
            max_speed = max(max_speed, float(marble_speeds(self.data, self.index).max()))
            if on_check is not None:
                on_check(self)
            if done:
                break
        pos = marble_positions(self.data, self.index)
        outcome = classify(pos, self.data, self.index, self.layout, self.n_full)
        diag = PourDiagnostics(
            sim_time_s=float(self.data.time),
            wall_time_s=time.perf_counter() - wall0,
            steps=self.steps,
            timestep_s=self.config.timestep_s,
            settle_time_s=float(settle),
            early_exit=bool(done),
            frozen_count=int(self.frozen.sum()),
            max_marble_speed_m_s=max_speed,
            reruns=0,
            warnings=self.warnings(),
        )
        return outcome, diag


def simulate_pour(
    params: PourParams,
    seed: int,
    config: SimConfig | None = None,
    n_full: int = geo.N_FULL,
) -> PourResult:
    """Simulate one pour; see ``run_pour`` (this drops the final simulator state)."""
    return run_pour(params, seed, config, n_full)[0]


def run_pour(
    params: PourParams,
    seed: int,
    config: SimConfig | None = None,
    n_full: int = geo.N_FULL,
    on_check: Callable[[Pour], None] | None = None,
) -> tuple[PourResult, Pour]:
    """Simulate one pour.

    Args:
        params: Trial parameters.
        seed: Seeds the marbles' random initial arrangement (the only randomness).
        config: Solver settings and pose; ``SimConfig()`` by default.
        n_full: Marbles that fill the source to its rim.
        on_check: Called with the running pour after every check interval (for video).

    Returns:
        The outcome with diagnostics, and the finished pour (model and data, for rendering).

    Raises:
        SimulationError: The pour was unstable at the configured timestep and again at
            ``config.fallback_timestep_s`` (or no fallback is configured).
    """
    config = config or SimConfig()
    reruns = 0
    pour = Pour(params, seed, config, n_full)
    try:
        outcome, diag = pour.run(on_check)
    except SimulationError as first:
        if config.fallback_timestep_s is None or config.fallback_timestep_s >= config.timestep_s:
            raise
        fallback = dataclasses.replace(config, timestep_s=config.fallback_timestep_s)
        pour = Pour(params, seed, fallback, n_full)
        try:
            outcome, diag = pour.run(on_check)
        except SimulationError as second:
            raise SimulationError(
                f"unstable at {config.timestep_s}s ({first}) and at {fallback.timestep_s}s ({second})"
            ) from second
        reruns = 1
    target = geo.target_cup(params)
    result = PourResult(
        params=params,
        seed=seed,
        outcome=outcome,
        diagnostics=dataclasses.replace(diag, reruns=reruns),
        target_height_m=target.height_m,
        target_diameter_m=target.inner_diameter_m,
        config_hash=config.config_hash(),
    )
    return result, pour


def measure_n_full(seed: int, overfill: int = 230, config: SimConfig | None = None) -> int:
    """Count the marbles that lie below the source's rim after an over-full load settles.

    The source is loaded with ``overfill`` marbles (more than fit), settled with the funnel on,
    and the marbles whose top is below the rim plane are counted: that many fill the cup to its rim.
    """
    config = config or SimConfig()
    probe = Pour(PourParams(rc=1.0, fu=1.0, rd=1.0), seed, config, n_full=overfill)
    probe.settle()
    pos = marble_positions(probe.data, probe.index)
    local_z = pos[:, 2] - (probe.layout.lip_pos[2] + probe.layout.source_bottom_local[2])
    return int((local_z + geo.MARBLE_RADIUS_M <= geo.SOURCE_CUP.height_m).sum())


def result_record(result: PourResult) -> dict[str, float | int | bool | str]:
    """Flatten a result into one flat dict (env ``info``, dataset rows)."""
    record: dict[str, float | int | bool | str] = {
        "rc": result.params.rc,
        "fu": result.params.fu,
        "rd": result.params.rd,
        "seed": result.seed,
    }
    for part in (result.outcome, result.diagnostics):
        for f in dataclasses.fields(part):
            value = getattr(part, f.name)
            record[f.name] = value.item() if isinstance(value, np.generic) else value
    record["target_height_m"] = result.target_height_m
    record["target_diameter_m"] = result.target_diameter_m
    record["config_hash"] = result.config_hash
    return record
