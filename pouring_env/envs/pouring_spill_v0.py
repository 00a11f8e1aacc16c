"""``PouringSpill-v0``: choose the retry parameters after a pour that spilled."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any, Final

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import DependencyNotInstalled

from pouring_env.params import PARAM_NAMES, PARAM_RANGES, ParamName, PourParams, sample_params
from pouring_env.sim.display import headless_linux
from pouring_env.sim.pour import Pour, PourResult, SimConfig, SimulationError, result_record, run_pour
from pouring_env.task import (
    DEFAULT_CHANGE_COST,
    DEFAULT_MAX_RETRIES,
    DEFAULT_POUR_COST,
    RetryEpisode,
    Reward,
    observation_bounds,
)

MAX_RESET_DRAWS: Final = 100
"""First pours ``reset`` may simulate (redrawn after a pour without spill or a SimulationError)."""


def human_render_problem() -> str | None:
    """Why ``render_mode="human"`` cannot open a window here, or None.

    MuJoCo's viewer (GLFW) aborts the whole process from C when there is no display, before any
    Python exception, so the env checks first and raises a catchable error instead."""
    gl = os.environ.get("MUJOCO_GL", "").lower()
    if gl in ("osmesa", "egl"):
        return f"MUJOCO_GL={gl} renders offscreen only"
    if headless_linux():
        return "there is no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    try:
        import glfw  # noqa: F401  (what mujoco.viewer opens windows with)
    except ImportError:
        return "glfw is not installed"
    return None


class PouringSpillEnv(gym.Env[np.ndarray, np.ndarray]):
    """Corrective pouring: after a pour that spilled, pick new (RC, FU, RD) and pour again.

    ## Description
    A source cup of 514.72 cm^3 holding ``round(FU * N_full)`` glass marbles (1.5 cm) is tilted
    at 1 rad/s about its lip, placed at a fixed pose over a target cup, to 15 degrees past
    horizontal. The target's capacity is ``RC`` times the source's and its rim diameter ``RD``
    times the source's. Each pour is a MuJoCo simulation (see ``pouring_env.sim.pour``). An episode is
    one corrective-action task: the first pour happens in ``reset``; every ``step`` is a retry.

    ## Action Space
    ``Box(low, high, (k,), float32)`` with the retry values of the ``correct`` variables, in the
    order rc, fu, rd, in their physical ranges: RC in [0.5, 2.0], FU in [0.3, 1.0], RD in
    [0.5, 1.5]. Variables not in ``correct`` keep their original values. Out-of-range values are
    clipped (as ``gymnasium.wrappers.ClipAction`` would) and reported in ``info["action_clipped"]``;
    NaN/inf or a wrong shape raise ``ValueError``. RL agents usually want
    ``gymnasium.wrappers.RescaleAction(env, -1.0, 1.0)``.

    ## Observation Space
    ``Box(float32, (10,))``: original rc, fu, rd; last attempted rc, fu, rd; last outcome S (0/1),
    spilled fraction, RV (poured volume / target capacity, in [0, 2]); retries left
    (``pouring_env.task.OBSERVATION_FIELDS``).

    ## Rewards
    Every retry pour earns ``1[no spill] - change_cost * D - pour_cost``, where
    ``D = sum over RC, FU, RD of |new - original| / (high - low)`` (in [0, 3]) is the change from
    the episode's first pour: the task is the least change that prevents the spill, and every
    pour costs time. Defaults ``change_cost = 0.5``, ``pour_cost = 0.1``: the safe corner (every
    variable to its safest end, D about 2) earns about -0.1, a repeat of the first pour that
    succeeds 0.9. The rules (reward, termination, truncation, observation) are
    ``pouring_env.task.RetryEpisode``, which the evaluation harness uses too, so the episode
    return here is the retry benchmark's primary metric.

    ## Starting State
    RC, FU, RD drawn from the paper's truncated Gaussians (Table 1), or given by
    ``options={"params": {"rc": .., "fu": .., "rd": ..}}``; the marbles' arrangement is random in
    every pour. By default (``only_spill=True``) the first pour is redrawn (new parameters, or
    a new arrangement for given parameters) until it spills, so every episode is the task.
    ``only_spill=False`` (kwarg, or ``options={"only_spill": False}``) keeps the first pour
    whatever it did: one without spill shows S = 0 and ``info["is_success"] = True`` at reset,
    and ``step`` still pours.

    ## Episode End
    Terminated when a retry does not spill. Truncated after exactly ``max_retries`` retries: the
    env owns its episode length, so the registration adds no ``TimeLimit`` (a
    ``max_episode_steps`` passed to ``gymnasium.make`` adds one, and cuts where it says).
    A retry whose simulation fails (``SimulationError``: unstable even at the fallback timestep)
    truncates the episode with reward 0, the last observation kept and the message in
    ``info["sim_error"]``; a first pour that fails in ``reset`` is redrawn, counted in
    ``info["sim_errors"]``. Neither ever raises out of ``reset`` or ``step``, so a training run
    survives them (``reset`` raises ``RuntimeError`` only after ``MAX_RESET_DRAWS`` draws
    without a usable first pour).

    ## Arguments
    - ``max_retries`` (int, 5): retries per episode.
    - ``correct`` (sequence of "rc"/"fu"/"rd", all three): the variables the agent may change
      (the paper corrects one at a time, e.g. ``("rd",)``).
    - ``change_cost`` (float, 0.5): reward lost per unit of D.
    - ``pour_cost`` (float, 0.1): reward lost by every retry pour.
    - ``only_spill`` (bool, True): start only from first pours that spilled.
    - ``sim_config`` (SimConfig, shipped settings): solver and pose.
    - ``render_mode`` (None, "rgb_array", "human"): "rgb_array" renders offscreen (headless
      machines: ``MUJOCO_GL=osmesa``) with one GL context for the env's life; "human" opens
      MuJoCo's viewer on the current pour and plays it live; without a display it raises
      ``gymnasium.error.DependencyNotInstalled`` at construction.
    - ``width``/``height`` (int, 480 x 360, at most 640 x 480): rendered frame size.

    ## Info
    Every outcome field and the simulation diagnostics of the last pour (see
    ``pouring_env.sim.pour.result_record``), ``is_success`` (the last pour did not spill; SB3's
    ``EvalCallback`` and loggers read it), ``original_params``, ``retries_left``,
    ``action_clipped``/``clipped_variables`` and ``parameter_change`` (D) after a step,
    ``sim_errors`` at reset and ``sim_error`` after a failed retry. ``env.unwrapped.pour_count``
    counts the simulations run (resets included, failed ones too): the budget an RL agent's
    training spent.

    ## Vector envs
    A reset is a real pour (about 1 s), and so is every autoreset. ``gymnasium.make_vec(...,
    vectorization_mode="async")`` uses Gymnasium's default next-step autoreset: the step after
    an episode ended pours the new episode's first pour and returns its observation with reward
    0. SB3's ``SubprocVecEnv`` resets inside the step that ended the episode (the final
    observation in ``info["terminal_observation"]``). Worker processes that are spawned or
    forkserver-started (SB3's default on every platform, Gymnasium's on macOS) import nothing
    of this package, so they need the id ``"pouring_env:PouringSpill-v0"``, which imports it;
    the plain ``"PouringSpill-v0"`` works only where ``pouring_env`` is imported.

    ## Version History
    - v1 (package 0.3): normalized actions and resets from recorded spills, a separate env
      (``PouringSpillV1Env``); v0 below is unchanged.
    - v0 (package 0.2): reward ``1[no spill] - 0.5 D - 0.1`` with D summed over RC, FU, RD;
      ``only_spill=True`` by default; episode length owned by the env (no registered
      ``TimeLimit``); ``info["is_success"]``; failed simulations truncate instead of raising;
      ``render_mode="human"`` checked for a display, the viewer follows the current pour.
    - v0 (package 0.1): reward ``1[no spill] - 0.1 d`` with d the mean change of the corrected
      variables; ``only_spill=False``; ``TimeLimit(5)`` from the registration.
    """

    _RESET_OPTIONS: tuple[str, ...] = ("params", "only_spill")

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self,
        max_retries: int = DEFAULT_MAX_RETRIES,
        correct: Sequence[ParamName] = PARAM_NAMES,
        change_cost: float = DEFAULT_CHANGE_COST,
        pour_cost: float = DEFAULT_POUR_COST,
        only_spill: bool = True,
        sim_config: SimConfig | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
    ) -> None:
        self.reward = Reward(change_cost, pour_cost)  # validates the costs
        if isinstance(correct, str):
            raise ValueError(
                f"correct must be a sequence of variable names from {list(PARAM_NAMES)}, such as "
                f"('rd',) or ('rc', 'fu', 'rd'); got the string {correct!r}"
            )
        # the episode rules validate max_retries and correct
        probe = RetryEpisode(
            PourParams(1.0, 0.7, 1.0),
            rv=0.0,
            spilled=True,
            spilled_fraction=0.0,
            max_retries=max_retries,
            correct=tuple(correct),
            reward=self.reward,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        if render_mode == "human":
            problem = human_render_problem()
            if problem is not None:
                raise DependencyNotInstalled(
                    f'render_mode="human" needs a display: {problem}. On a headless machine use '
                    'render_mode="rgb_array" with MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa '
                    "(apt-get install -y libosmesa6)."
                )
        if not (0 < width <= 640 and 0 < height <= 480):
            raise ValueError(f"width must be in [1, 640] and height in [1, 480], got {width} x {height}")
        self.max_retries = max_retries
        self.correct: tuple[ParamName, ...] = probe.correct
        self.change_cost = change_cost  # read-only copies of self.reward's, for users of 0.2
        self.pour_cost = pour_cost
        self.only_spill = only_spill
        self.sim_config = sim_config or SimConfig()
        self.render_mode = render_mode
        self.width, self.height = width, height

        lows = np.array([PARAM_RANGES[n][0] for n in self.correct], dtype=np.float32)
        highs = np.array([PARAM_RANGES[n][1] for n in self.correct], dtype=np.float32)
        self._action_box = spaces.Box(lows, highs, dtype=np.float32)
        self.action_space = self._action_box
        obs_low, obs_high = observation_bounds(max_retries)
        self._obs_box = spaces.Box(obs_low, obs_high, dtype=np.float32)
        self.observation_space = self._obs_box

        self._episode: RetryEpisode | None = None
        self._last: PourResult | None = None
        self._last_pour: Pour | None = None
        self._tracker: Any = None  # pouring_env.sim.render.SpillTracker while rendering
        self._renderer: Any = None  # one pouring_env.sim.render.PourRenderer for the env's life
        self._viewer: Any = None
        self._viewer_model: Any = None
        self.pour_count = 0
        """simulations run by this env so far (resets and failed ones included): the budget"""

    # ------------------------------------------------------------------ helpers
    def _on_check(self, pour: Pour) -> None:
        self._tracker(pour)
        if self.render_mode == "human":
            self._show(pour)

    def _pour(self, params: PourParams, seed: int | None = None) -> PourResult:
        """One simulation (marble seed drawn from the env's generator unless given); raises
        SimulationError (the callers decide what it means)."""
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        self.pour_count += 1
        on_check = None
        if self.render_mode is not None:
            from pouring_env.sim.render import SpillTracker

            self._tracker = SpillTracker()
            on_check = self._on_check
        result, pour = run_pour(params, seed, self.sim_config, on_check=on_check)
        self._last, self._last_pour = result, pour
        if self.render_mode == "human":
            self.render()
        return result

    def _info(self, **extra: Any) -> dict[str, Any]:
        assert self._last is not None and self._episode is not None
        info: dict[str, Any] = result_record(self._last)
        info.pop("wall_time_s")  # not reproducible; infos are identical for one seed
        info["is_success"] = not self._last.outcome.spilled
        info["original_params"] = self._episode.original.as_dict()
        info["retries_left"] = self._episode.retries_left
        info.update(extra)
        return info

    def _parse_action(self, action: Any) -> tuple[np.ndarray, list[ParamName]]:
        arr = np.asarray(action, dtype=np.float64)
        if arr.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape} (values of {list(self.correct)}), "
                f"got shape {arr.shape}"
            )
        for name, value in zip(self.correct, arr, strict=True):
            if not np.isfinite(value):
                lo, hi = PARAM_RANGES[name]
                raise ValueError(
                    f"action value for {name} must be finite, got {value}; valid range [{lo}, {hi}]"
                )
        clipped = np.clip(
            arr, self._action_box.low.astype(np.float64), self._action_box.high.astype(np.float64)
        )
        names = [n for n, a, c in zip(self.correct, arr, clipped, strict=True) if a != c]
        return clipped, names

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(
                f"options must be a dict (keys {self._RESET_OPTIONS}) or None, got {type(options).__name__} "
                f"{options!r:.60}"
            )
        options = dict(options or {})
        unknown = set(options) - {"params", "only_spill"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: 'params', 'only_spill'")
        only_spill = bool(options.get("only_spill", self.only_spill))
        given = options.get("params")
        if given is not None:
            if not isinstance(given, dict):
                raise ValueError(f"options['params'] must be a dict with keys rc, fu, rd in {PARAM_RANGES}")
            params = PourParams.from_mapping(given)
        result, sim_errors = self._draw_first_pour(
            params if given is not None else None, only_spill, MAX_RESET_DRAWS
        )
        if result is None:
            raise RuntimeError(
                f"no usable first pour in {MAX_RESET_DRAWS} draws (only_spill={only_spill}, "
                f"params={given}, simulation errors: {sim_errors})"
            )
        out = result.outcome
        self._begin(result.params, rv=out.rv, spilled=out.spilled, spilled_fraction=out.spilled_fraction)
        info = self._info(action_clipped=False, clipped_variables=[], sim_errors=sim_errors)
        return self._observation(), info

    def _draw_first_pour(
        self, params: PourParams | None, only_spill: bool, max_draws: int
    ) -> tuple[PourResult | None, int]:
        """Simulate first pours (``params``, or drawn from Table 1 each time) until one is usable:
        it spilled, or any that simulated when ``only_spill`` is False. Returns it (None after
        ``max_draws`` draws without one) and the number of draws that failed to simulate."""
        sim_errors = 0
        for _ in range(max_draws):
            original = params if params is not None else sample_params(self.np_random)
            try:
                result = self._pour(original)
            except SimulationError:
                sim_errors += 1
                continue
            if not only_spill or result.outcome.spilled:
                return result, sim_errors
        return None, sim_errors

    def _begin(self, original: PourParams, *, rv: float, spilled: bool, spilled_fraction: float) -> None:
        """Start an episode after a first pour of ``original`` with this outcome."""
        self._episode = RetryEpisode(
            original,
            rv=rv,
            spilled=spilled,
            spilled_fraction=spilled_fraction,
            max_retries=self.max_retries,
            correct=self.correct,
            reward=self.reward,
        )

    def _observation(self) -> np.ndarray:
        assert self._episode is not None
        return self._episode.observation()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        values, clipped = self._parse_action(action)
        params = self._episode.retry_params([float(v) for v in values])
        extra: dict[str, Any] = {"action_clipped": bool(clipped), "clipped_variables": clipped}
        try:
            result = self._pour(params)
        except SimulationError as err:
            t = self._episode.abort(params)
            info = self._info(**extra, parameter_change=t.change, sim_error=str(err))
            info["is_success"] = False
            return self._observation(), t.reward, t.terminated, t.truncated, info
        out = result.outcome
        t = self._episode.record(
            params, spilled=out.spilled, spilled_fraction=out.spilled_fraction, rv=out.rv
        )
        info = self._info(**extra, parameter_change=t.change)
        return self._observation(), t.reward, t.terminated, t.truncated, info

    # ------------------------------------------------------------------ rendering
    def _show(self, pour: Pour) -> None:
        """Show ``pour`` in the viewer, opening a new one when the pour is a new model."""
        import mujoco.viewer  # needs a display (checked in __init__)

        if self._viewer is not None and (
            self._viewer_model is not pour.model or not self._viewer.is_running()
        ):
            self._viewer.close()
            self._viewer = None
        if self._viewer is None:
            self._viewer = mujoco.viewer.launch_passive(pour.model, pour.data)
            self._viewer_model = pour.model
        self._viewer.sync()

    def render(self) -> np.ndarray | None:
        """The last pour's final state: an RGB frame (``rgb_array``), or shown in the viewer."""
        if self.render_mode is None or self._last_pour is None:
            if self.render_mode is None:
                gym.logger.warn('render() called without a render_mode; pass render_mode="rgb_array"')
            return None
        pour = self._last_pour
        if self.render_mode == "rgb_array":
            from pouring_env.sim.render import PourRenderer, RenderError, spilled_now

            if self._renderer is None:
                self._renderer = PourRenderer(self.width, self.height)
            positions = self._tracker.display_positions(pour) if self._tracker is not None else None
            try:
                return self._renderer.render(pour, positions=positions, spilled=spilled_now(pour, final=True))
            except RenderError as err:
                raise DependencyNotInstalled(str(err)) from err
        self._show(pour)
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
