"""The pour: stepping the fixed pouring motion, checking stability, and the result of a trial.

The physics is kept apart from the task (dm_control style): the scene is built per trial in
``pouring_env.sim.scene``, the outcome is classified by the plain functions of ``pouring_env.sim.outcome``,
and the settings live in ``pouring_env.sim.config``. This module only steps.

The pouring motion is fixed for every trial, as in the paper: the source cup's pouring lip is
placed at a fixed pose relative to the target's rim and the cup turns about the lip at 1 rad/s to
105 degrees (15 degrees past horizontal), then holds until every marble has left it and come to rest.
The UR5 arm is not a causal variable, so the cup is driven directly by a velocity servo on a hinge
about its lip (rather than a mocap body, whose zero velocity would make wall friction wrong).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from pouring_env.params import PourParams
from pouring_env.sim import geometry as geo
from pouring_env.sim.config import NAIVE_CONFIG, SimConfig, reference_config
from pouring_env.sim.outcome import (
    PourOutcome,
    classify,
    decided_spilled,
    in_source,
    in_target,
    marble_positions,
    marble_speeds,
)
from pouring_env.sim.scene import (
    FINAL_ANGLE_RAD,
    TARGET_RIM_Z_M,
    SceneIndex,
    build_spec,
    random_deposition,
    scene_layout,
)

__all__ = [
    "NAIVE_CONFIG",
    "Pour",
    "PourDiagnostics",
    "PourOutcome",
    "PourResult",
    "SimConfig",
    "SimulationError",
    "measure_n_full",
    "reference_config",
    "result_record",
    "run_pour",
    "simulate_pour",
]


GRAVITY_M_S2 = 9.81


class SimulationError(RuntimeError):
    """A pour that could not be simulated faithfully; it is never recorded as an outcome."""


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
# The pour


class Pour:
    """One compiled trial; ``run`` simulates it. Kept as a class so rendering can step it."""

    def __init__(self, params: PourParams, seed: int, config: SimConfig, n_full: int | None = None):
        n_full = config.n_full if n_full is None else n_full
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
        local = random_deposition(self.n_marbles, rng, radius=self.config.marble_radius_m)
        local = local + np.asarray(self.layout.source_bottom_local)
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
        d.qpos[self.index.marble_qpos[ids, 2]] = self.config.marble_radius_m
        d.qvel[self.index.marble_dofs[ids].ravel()] = 0.0
        self.frozen |= new

    def pour_step(self) -> bool:
        """Advance one check interval of the pour; return True when the pour is finished."""
        cfg = self.config
        angle = self.data.qpos[self.index.tilt_qpos]
        self.data.ctrl[0] = cfg.tilt_speed_rad_s if angle < FINAL_ANGLE_RAD - 1e-3 else 0.0
        self.step(cfg.check_every)
        pos = marble_positions(self.data, self.index)
        r = cfg.marble_radius_m
        source = in_source(pos, self.data, self.index, self.layout, r)
        if cfg.freeze_spilled:
            self.freeze(decided_spilled(pos, self.layout.target, r) & ~source)
        if not cfg.early_exit or angle < FINAL_ANGLE_RAD - 1e-2:
            return False
        # Marbles at rest inside the fully tilted source are jammed (e.g. against an overflowing
        # heap): they count as remaining in the source, so rest alone ends the pour.
        live = ~self.frozen
        speeds = marble_speeds(self.data, self.index)
        unsettled = live & (speeds >= cfg.rest_speed_m_s)
        if cfg.trapped_exit and unsettled.any():
            # trapped: in the target, below its rim, without the energy to climb out
            depth = TARGET_RIM_Z_M - pos[:, 2] - r
            trapped = in_target(pos, self.layout.target, r) & (depth > 0) & (speeds**2 < GRAVITY_M_S2 * depth)
            unsettled &= ~trapped
        return not unsettled.any()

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
        outcome = classify(pos, self.data, self.index, self.layout, self.n_full, self.config.marble_radius_m)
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
    n_full: int | None = None,
) -> PourResult:
    """Simulate one pour; see ``run_pour`` (this drops the final simulator state)."""
    return run_pour(params, seed, config, n_full)[0]


def run_pour(
    params: PourParams,
    seed: int,
    config: SimConfig | None = None,
    n_full: int | None = None,
    on_check: Callable[[Pour], None] | None = None,
) -> tuple[PourResult, Pour]:
    """Simulate one pour.

    Args:
        params: Trial parameters.
        seed: Seeds the marbles' random initial arrangement (the only randomness).
        config: Solver settings and pose; ``SimConfig()`` by default.
        n_full: Marbles that fill the source to its rim (default: ``config.n_full``).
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
    return int((local_z + config.marble_radius_m <= geo.SOURCE_CUP.height_m).sum())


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
