"""``PouringSpill-v1``: ``PouringSpill-v0`` for RL researchers: normalized actions, and resets that
draw a recorded spill instead of simulating one."""

from __future__ import annotations

import functools
import json
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd
from gymnasium import spaces

from pouring_env.dataset import MANIFEST, load_dataset
from pouring_env.envs.pouring_spill_v0 import PouringSpillEnv, human_render_problem
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, ParamName, PourParams, from_unit
from pouring_env.paths import dataset_dir, shipped_dir
from pouring_env.sim.pour import SimConfig
from pouring_env.task import (
    DEFAULT_CHANGE_COST,
    DEFAULT_MAX_RETRIES,
    DEFAULT_POUR_COST,
    check_observation,
    history_bounds,
)
from pouring_env.worlds import SHIPPED, get_world, world_dataset

GIVEN_PARAMS_DRAWS: Final = 10
"""Pours a reset with given parameters may simulate looking for a spill before it gives up."""


class ScenarioBank:
    """Recorded first pours that spilled, to start episodes from without simulating them.

    Each row is a dataset row (``pouring_env.dataset``): the parameters, the marble seed and the
    outcome of one simulated pour, which ``simulate_pour(params, seed, config)`` reproduces bit
    for bit under the configuration it was recorded with.

    Args:
        rows: Dataset rows, all of them spills.
        config_hash: The configuration they were simulated with (``SimConfig.config_hash``; a
            dataset's manifest records it).

    Raises:
        ValueError: empty, or a row that did not spill.
    """

    def __init__(self, rows: pd.DataFrame, config_hash: str) -> None:
        if len(rows) == 0:
            raise ValueError("a scenario bank needs at least one spill")
        if not rows["spilled"].all():
            raise ValueError("every scenario of a bank must be a first pour that spilled")
        self.rows = rows.reset_index(drop=True)
        self.config_hash = config_hash

    @classmethod
    def from_dataset(cls, dataset: str | Path = "train") -> ScenarioBank:
        """The spills of a dataset (default: the 2,574 of ``data/train``, the training pours);
        loaded once per process (vector envs make many envs from one bank)."""
        return _bank(str(dataset_dir(dataset).resolve()))

    @classmethod
    def _load(cls, dataset: str | Path) -> ScenarioBank:
        df = load_dataset(dataset)
        manifest = json.loads((dataset_dir(dataset) / MANIFEST).read_text())
        return cls(df[df["spilled"]].sort_values("trial"), str(manifest["config_hash"]))

    def __len__(self) -> int:
        return len(self.rows)

    def record(self, index: int) -> dict[str, Any]:
        """Scenario ``index`` as its dataset row."""
        return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in self.rows.iloc[index].items()}


@functools.cache
def _bank(path: str) -> ScenarioBank:
    return ScenarioBank._load(path)


class PouringSpillV1Env(PouringSpillEnv):
    """``PouringSpill-v0``'s task (the same episode rules, reward and observation), with an action
    space and resets made for RL training.

    ## Action Space
    ``Box(-1, 1, (k,), float32)`` for the ``correct`` variables in the order rc, fu, rd, mapped
    affinely onto their ranges (-1 the low end, +1 the high end: RC [0.5, 2.0], FU [0.3, 1.0], RD
    [0.5, 1.5]), so an untrained policy's mean action (0) is the middle of every range and no
    ``RescaleAction`` wrapper is needed. Values outside [-1, 1] are clipped and reported in
    ``info["action_clipped"]``; ``info["retry_params"]`` holds the physical values poured.

    ## Starting State
    A scenario drawn uniformly from a bank of recorded first pours that spilled
    (``ScenarioBank``; default: the 2,574 spills of ``data/train``, the pours the causal agent
    learned from, drawn from the paper's distribution): its parameters, marble seed and outcome.
    A reset simulates nothing (``info["reset_pours"]`` is 0); ``info["scenario"]`` names the
    record. ``options={"scenario": i}`` picks one. ``simulated_resets=True`` draws and simulates
    first pours as ``PouringSpill-v0`` does (``info["reset_pours"]`` counts them), and so does
    ``options={"params": {...}}``, which gives up after 10 pours without a spill (with
    ``only_spill=True``) rather than pouring for minutes.

    ## Observation Space
    ``PouringSpill-v0``'s 10 fields (``pouring_env.task.OBSERVATION_FIELDS``: the original pour,
    the last pour and its outcome, the retries left). ``observation="history"`` appends, for each
    of the episode's earlier pours (``max_retries`` slots, oldest first, zeros until filled),
    rc, fu, rd, rv, spilled and a presence flag (``HISTORY_FIELDS``): every pour the episode has
    made, which a policy that plans from the whole episode sees too. A retry policy built on such
    an agent passes ``kind="history"`` to ``FailedTrial.to_observation``.

    ## Episode End
    As ``PouringSpill-v0`` (a retry without spill ends it), except that running out of retries
    (or a retry the simulator could not run) is a termination, not a truncation: the retries
    left are in the observation, so the end is part of the task (``info["retries_exhausted"]``
    says which end it was). A ``step`` after the episode ended raises before simulating.

    ## Arguments
    As ``PouringSpill-v0``, plus ``scenarios`` (a ``ScenarioBank`` or a dataset: its spills;
    default ``"train"``), ``simulated_resets`` (bool; default False in the shipped world) and
    ``world`` (a name of ``pouring_env.worlds.WORLDS``, default ``"shipped"``: physics variants
    such as ``"lip-back"``; reported in ``info["world"]``) and ``observation`` (``"last"``, the
    default, or ``"history"``; ``pouring_env.task.OBSERVATIONS``). A world other than the shipped one
    ships no bank: its resets are simulated (with a warning) unless ``scenarios`` is a dataset
    recorded in that world. ``only_spill`` applies to simulated resets only. On a machine where
    ``render_mode="human"`` cannot open a window, it is left out of ``metadata["render_modes"]``,
    so Gymnasium's ``check_env(env)`` passes there.

    ## Version History
    - v1 (package 0.3): actions in [-1, 1]; resets from a scenario bank at no pour; ``step``
      after the end raises before pouring; reset options type-checked; given parameters that
      rarely spill fail fast; ``info["reset_pours"]``, ``info["scenario"]``,
      ``info["retry_params"]``; the last retry terminates the episode (v0: truncates), with
      ``info["retries_exhausted"]``; ``world=`` (physics variants, ``info["world"]``). Since
      package 0.3.1: ``info["attempt"]`` (0 at reset, k after the k-th retry), and
      ``info["config_hash"]`` at a reset from the bank is the env's configuration, as in
      ``step`` (it was the row's older hash, now ``info["recorded_config_hash"]``). Then:
      ``observation="history"``, an option (the default observation is unchanged).
    - v0: see ``PouringSpillEnv``; unchanged, for the published results.
    """

    _RESET_OPTIONS: tuple[str, ...] = ("params", "only_spill", "scenario")

    def __init__(
        self,
        max_retries: int = DEFAULT_MAX_RETRIES,
        correct: Sequence[ParamName] = PARAM_NAMES,
        change_cost: float = DEFAULT_CHANGE_COST,
        pour_cost: float = DEFAULT_POUR_COST,
        only_spill: bool = True,
        scenarios: ScenarioBank | str | Path | None = None,
        simulated_resets: bool | None = None,
        sim_config: SimConfig | None = None,
        world: str = SHIPPED,
        observation: str = "last",
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
    ) -> None:
        for name, flag in (("only_spill", only_spill), ("simulated_resets", simulated_resets)):
            if not isinstance(flag, bool) and not (name == "simulated_resets" and flag is None):
                raise TypeError(f"{name} must be a bool, got {flag!r}")
        self.world = get_world(world)
        if sim_config is not None and world != SHIPPED:
            raise ValueError(f"pass world={world!r} or sim_config, not both (a world is a sim_config)")
        sim_config = sim_config or self.world.config()
        if simulated_resets is None:
            # no bank is shipped for the other worlds: their first pours are simulated, unless a
            # bank recorded in that world is given
            simulated_resets = world != SHIPPED and scenarios is None
            if simulated_resets:
                warnings.warn(
                    f"PouringSpill-v1 in world {world!r} simulates first pours until one spills "
                    f"(info['reset_pours'] counts them); for free resets pass "
                    f"scenarios={world_dataset(world, 'train')!r} (its shipped pours, where the world "
                    "ships them) "
                    "or use PouringSpill-v2, which does so by default",
                    stacklevel=2,
                )
        scenarios = shipped_dir("train") if scenarios is None else scenarios  # never a cwd train/
        super().__init__(
            max_retries, correct, change_cost, pour_cost, only_spill, sim_config, render_mode, width, height
        )
        self.simulated_resets = simulated_resets
        self.bank: ScenarioBank | None = None
        if not simulated_resets:
            self.bank = (
                scenarios if isinstance(scenarios, ScenarioBank) else ScenarioBank.from_dataset(scenarios)
            )
            if self.bank.config_hash != self.sim_config.config_hash():
                raise ValueError(
                    f"the scenarios were recorded under configuration {self.bank.config_hash}, this env "
                    f"simulates {self.sim_config.config_hash()}: their outcomes would not be this env's "
                    "(pass scenarios recorded with this sim_config, or simulated_resets=True)"
                )
        k = len(self.correct)
        self.action_space = spaces.Box(-1.0, 1.0, (k,), dtype=np.float32)
        self.observation_kind = check_observation(observation)
        if observation == "history":
            self.observation_space = spaces.Box(*history_bounds(self.max_retries), dtype=np.float32)
        if human_render_problem() is not None:  # no window here: check_env must not try one
            self.metadata = {**self.metadata, "render_modes": ["rgb_array"]}
        self._first_record: dict[str, Any] | None = None

    def _observation(self) -> np.ndarray:
        assert self._episode is not None
        return self._episode.observation(self.observation_kind)

    # ------------------------------------------------------------------ actions
    def physical(self, action: Any) -> dict[str, float]:
        """The physical values of a normalized action (clipped to [-1, 1])."""
        values, _ = self._parse_action(action)
        return {n: float(v) for n, v in zip(self.correct, values, strict=True)}

    def _parse_action(self, action: Any) -> tuple[np.ndarray, list[ParamName]]:
        arr = np.asarray(action, dtype=np.float64)
        if arr.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape} (values in [-1, 1] of "
                f"{list(self.correct)}), got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            raise ValueError(f"action values must be finite, in [-1, 1], got {arr.tolist()}")
        clipped = np.clip(arr, -1.0, 1.0)
        names = [n for n, a, c in zip(self.correct, arr, clipped, strict=True) if a != c]
        return np.array([from_unit(n, c) for n, c in zip(self.correct, clipped, strict=True)]), names

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(
                f"options must be a dict (keys {self._RESET_OPTIONS}) or None, got {type(options).__name__} "
                f"{options!r:.60}"
            )
        options = dict(options or {})
        unknown = set(options) - {"params", "only_spill", "scenario"}
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; valid: 'params', 'only_spill', 'scenario'"
            )
        only_spill = options.get("only_spill", self.only_spill)
        if not isinstance(only_spill, bool):
            raise TypeError(f"options['only_spill'] must be a bool, got {only_spill!r}")
        scenario = options.get("scenario")
        if scenario is not None and (
            not isinstance(scenario, int | np.integer) or isinstance(scenario, bool)
        ):
            raise TypeError(f"options['scenario'] must be an int, got {scenario!r}")
        if "params" in options or self.simulated_resets:
            if scenario is not None:
                raise ValueError("options['scenario'] and options['params'] exclude each other")
            return self._simulated_reset(seed, options, only_spill)
        assert self.bank is not None
        super(PouringSpillEnv, self).reset(seed=seed)  # gymnasium.Env.reset: seeds self.np_random
        index = int(self.np_random.integers(len(self.bank))) if scenario is None else int(scenario)
        if not 0 <= index < len(self.bank):
            raise ValueError(f"options['scenario'] must be in [0, {len(self.bank) - 1}], got {index}")
        row = self.bank.record(index)
        original = PourParams(row["rc"], row["fu"], row["rd"])
        self._last = self._last_pour = None
        self._first_record = row
        self._begin(
            original, rv=float(row["rv"]), spilled=True, spilled_fraction=float(row["spilled_fraction"])
        )
        info = {k: v for k, v in row.items() if k not in ("trial", "wall_time_s")}
        info.update(
            is_success=False,
            original_params=original.as_dict(),
            retries_left=self.max_retries,
            action_clipped=False,
            clipped_variables=[],
            sim_errors=0,
            reset_pours=0,
            world=self.world.name,
            scenario={"index": index, "trial": int(row["trial"]), "seed": int(row["seed"])},
            # one meaning in reset and step: the configuration this env simulates (the bank's
            # rows keep the hash they were recorded under, before the MuJoCo version entered it)
            config_hash=self.sim_config.config_hash(),
            recorded_config_hash=row.get("config_hash"),
            attempt=0,
        )
        return self._observation(), info

    def _simulated_reset(
        self, seed: int | None, options: dict[str, Any], only_spill: bool
    ) -> tuple[np.ndarray, dict[str, Any]]:
        given = options.get("params")
        if given is not None:
            if not isinstance(given, dict) or set(given) != set(PARAM_NAMES):
                raise TypeError(f"options['params'] must be a dict with keys rc, fu, rd in {PARAM_RANGES}")
            PourParams.from_mapping(given)  # validates the ranges before any pour
        before = self.pour_count
        self._first_record = None
        if given is None or not only_spill:  # v0's simulated reset
            obs, info = PouringSpillEnv.reset(self, seed=seed, options={**options, "only_spill": only_spill})
        else:
            super(PouringSpillEnv, self).reset(seed=seed)  # gymnasium.Env.reset: seeds self.np_random
            # only_spill: v0 would redraw up to 100 pours of parameters that may almost never spill
            result, sim_errors = self._draw_first_pour(
                PourParams.from_mapping(given), only_spill, GIVEN_PARAMS_DRAWS
            )
            if result is None:
                raise RuntimeError(
                    f"params {given} did not spill in {GIVEN_PARAMS_DRAWS} pours: with only_spill=True an "
                    "episode needs a first pour that spills; pass other params, or "
                    "options={'only_spill': False}"
                )
            out = result.outcome
            self._begin(result.params, rv=out.rv, spilled=out.spilled, spilled_fraction=out.spilled_fraction)
            obs = self._observation()
            info = self._info(action_clipped=False, clipped_variables=[], sim_errors=sim_errors)
        info["reset_pours"] = self.pour_count - before
        info["world"] = self.world.name
        info["attempt"] = 0
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        if self._episode.done:
            raise RuntimeError("the episode is over (terminated or truncated): call reset() before step()")
        params = self._episode.retry_params(list(self.physical(action).values()))
        obs, reward, terminated, truncated, info = super().step(action)
        info["retry_params"] = params.as_dict()  # what was poured, in physical units
        # The retries left are in the observation, so the end of the budget is part of the MDP:
        # a termination, not a time-limit truncation (Gymnasium's convention; a truncation would
        # make SB3 bootstrap from a state in which no action is ever taken). v0 truncates.
        info["retries_exhausted"] = bool(truncated)
        info["world"] = self.world.name
        info["attempt"] = self.max_retries - self._episode.retries_left
        return obs, reward, terminated or truncated, False, info

    def render(self) -> np.ndarray | None:
        """As ``PouringSpill-v0``; after a reset from the bank, the recorded first pour is simulated
        again (bit for bit, one pour) to be shown."""
        if self.render_mode is not None and self._last_pour is None and self._first_record is not None:
            row = self._first_record
            self._pour(PourParams(row["rc"], row["fu"], row["rd"]), seed=int(row["seed"]))
        return super().render()
