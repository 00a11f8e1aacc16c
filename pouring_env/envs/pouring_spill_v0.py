"""``PouringSpill-v0``: choose the retry parameters after a pour that spilled."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pouring_env.geometry import N_FULL
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, ParamName, PourParams, sample_params
from pouring_env.sim import Pour, PourResult, SimConfig, result_record, run_pour
from pouring_env.task import (
    DEFAULT_CHANGE_COST,
    DEFAULT_MAX_RETRIES,
    RetryEpisode,
    observation_bounds,
)

MAX_SPILL_DRAWS = 100


class PouringSpillEnv(gym.Env[np.ndarray, np.ndarray]):
    """Corrective pouring: after a pour, pick new (RC, FU, RD) and pour again until nothing spills.

    ## Description
    A source cup of 514.72 cm^3 holding ``round(FU * N_full)`` glass marbles (1.5 cm) is tilted
    at 1 rad/s about its lip, placed at a fixed pose over a target cup, to 15 degrees past
    horizontal. The target's capacity is ``RC`` times the source's and its rim diameter ``RD``
    times the source's. Each pour is a MuJoCo simulation (see ``pouring_env.sim``). An episode is
    one corrective-action task: the first pour happens in ``reset``; every ``step`` is a retry.

    ## Action Space
    ``Box(low, high, (k,), float32)`` with the retry values of the ``correct`` variables, in the
    order rc, fu, rd, in their physical ranges: RC in [0.5, 2.0], FU in [0.3, 1.0], RD in
    [0.5, 1.5]. Variables not in ``correct`` keep their original values. Out-of-range values are
    clipped (as ``gymnasium.wrappers.ClipAction`` would) and reported in ``info["action_clipped"]``;
    NaN/inf or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(float32, (10,))``: original rc, fu, rd; last attempted rc, fu, rd; last outcome S (0/1),
    spilled fraction, RV (poured volume / target capacity, in [0, 2]); retries left.

    ## Rewards
    The rules of an episode (reward, termination, observation) are
    ``pouring_env.task.RetryEpisode``, which the evaluation harness uses too.
    ``1 - change_cost * d`` for a pour without spill, ``-change_cost * d`` otherwise, where ``d`` is
    the mean over the corrected variables of ``|new - original| / (high - low)`` (in [0, 1]).

    ## Starting State
    RC, FU, RD drawn from the paper's truncated Gaussians (Table 1), or given by
    ``options={"params": {"rc": .., "fu": .., "rd": ..}}``. With ``only_spill=True`` (kwarg) or
    ``options={"only_spill": True}`` scenarios are redrawn until the first pour spills. The
    marbles' arrangement is random in every pour.

    ## Episode End
    Terminated when a pour does not spill (also possible at reset: a first pour without spill
    gives an observation with S = 0, and ``step`` then still runs a pour); truncated after
    ``max_retries`` retries.

    ## Arguments
    - ``max_retries`` (int, 5): retries per episode.
    - ``correct`` (sequence of "rc"/"fu"/"rd", all three): the variables the agent may change
      (the paper corrects one at a time, e.g. ``("rd",)``).
    - ``change_cost`` (float, 0.1): weight of the parameter-change penalty.
    - ``only_spill`` (bool, False): start only from scenarios whose first pour spills.
    - ``sim_config`` (SimConfig, shipped settings): solver and pose.
    - ``render_mode`` (None, "rgb_array", "human").
    - ``width``/``height`` (int): rendered frame size.

    ``env.unwrapped.pour_count`` counts the simulations run (resets included), the budget an
    RL agent's training spent. ``info`` holds every outcome field and the simulation diagnostics
    of the last pour (see ``pouring_env.sim.result_record``), plus ``action_clipped`` and
    ``clipped_variables``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self,
        max_retries: int = DEFAULT_MAX_RETRIES,
        correct: Sequence[ParamName] = PARAM_NAMES,
        change_cost: float = DEFAULT_CHANGE_COST,
        only_spill: bool = False,
        sim_config: SimConfig | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
    ) -> None:
        # the episode rules validate max_retries, correct and change_cost
        probe = RetryEpisode(
            PourParams(1.0, 0.7, 1.0),
            rv=0.0,
            spilled=True,
            spilled_fraction=0.0,
            max_retries=max_retries,
            correct=tuple(correct),
            change_cost=change_cost,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.max_retries = max_retries
        self.correct: tuple[ParamName, ...] = probe.correct
        self.change_cost = change_cost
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
        self._viewer: Any = None
        self.pour_count = 0
        """simulations run by this env so far (resets included): the simulator budget"""

    # ------------------------------------------------------------------ helpers
    def _pour(self, params: PourParams) -> PourResult:
        seed = int(self.np_random.integers(0, 2**31 - 1))
        result, pour = run_pour(params, seed, self.sim_config, N_FULL)
        self.pour_count += 1
        self._last, self._last_pour = result, pour
        if self.render_mode == "human":
            self.render()
        return result

    def _info(self, **extra: Any) -> dict[str, Any]:
        assert self._last is not None and self._episode is not None
        info: dict[str, Any] = result_record(self._last)
        info.pop("wall_time_s")  # not reproducible; infos are identical for one seed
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
        for _ in range(MAX_SPILL_DRAWS):
            original = params if given is not None else sample_params(self.np_random)
            result = self._pour(original)
            if not only_spill or result.outcome.spilled:
                break
        else:
            raise RuntimeError(f"no spilling first pour in {MAX_SPILL_DRAWS} draws; params={given}")
        out = result.outcome
        self._episode = RetryEpisode(
            original,
            rv=out.rv,
            spilled=out.spilled,
            spilled_fraction=out.spilled_fraction,
            max_retries=self.max_retries,
            correct=self.correct,
            change_cost=self.change_cost,
        )
        return self._episode.observation(), self._info(action_clipped=False, clipped_variables=[])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        values, clipped = self._parse_action(action)
        params = self._episode.retry_params([float(v) for v in values])
        result = self._pour(params)
        out = result.outcome
        t = self._episode.record(
            params, spilled=out.spilled, spilled_fraction=out.spilled_fraction, rv=out.rv
        )
        info = self._info(action_clipped=bool(clipped), clipped_variables=clipped, parameter_change=t.change)
        return self._episode.observation(), t.reward, t.terminated, t.truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None or self._last_pour is None:
            return None
        if self.render_mode == "rgb_array":
            from pouring_env.render import render_frame

            return render_frame(self._last_pour, self.width, self.height)
        import mujoco.viewer  # needs a display

        if self._viewer is None or not self._viewer.is_running():
            self._viewer = mujoco.viewer.launch_passive(self._last_pour.model, self._last_pour.data)
        self._viewer.sync()
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
