"""Named evaluation suites: fixed sets of spill scenarios with fixed rules, and the published
records of the policies run on them.

A scenario is a spill trial of a shipped dataset (its first pour spilled); an episode starts
there and a policy has ``max_retries`` retries. The retry pours' marble arrangements depend only
on (trial, seed, attempt) (``pouring_env.evaluation.retry_seed``), so a new policy's episodes on
a suite pair exactly with the published ones (common random numbers) without re-simulating them.

Suites (``SUITES``):

* ``val-design``: spill trials 1-200 of ``data/val``, where every design choice was made;
* ``val-confirm``: the spill trials of ``data/val`` after the first 200 (run once per design);
* ``sealed-v2``: the spill trials of ``data/test`` after the first 200, the sealed benchmark v2
  under a protocol written before it was run. Tune nothing on it.

All with 5 retries and the task's reward (``pouring_env.task.TASK_REWARD``); a stochastic policy
runs 3 seeds per scenario.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Final

import pandas as pd

from pouring_env.dataset import is_complete_dataset, load_dataset
from pouring_env.params import PourParams
from pouring_env.paths import REFERENCE_DIR, shipped_dir
from pouring_env.sim.config import SimConfig
from pouring_env.worlds import SHIPPED, get_world, world_dataset


@dataclass(frozen=True, slots=True)
class Scenario:
    """A first pour that spilled: where an episode starts."""

    trial: int
    params: PourParams
    rv: float
    spilled_fraction: float


def spill_scenarios(dataset: str | Path, n_trials: int | None = None, skip: int = 0) -> list[Scenario]:
    """The spill trials of a dataset by trial index: ``skip`` first, then ``n_trials`` (None: all).

    Raises:
        ValueError: ``n_trials`` < 1 or ``skip`` < 0.
    """
    if (n_trials is not None and n_trials < 1) or skip < 0:
        raise ValueError(f"n_trials must be >= 1 (or None) and skip >= 0, got {n_trials} and {skip}")
    return spills_of(load_dataset(dataset), n_trials, skip)


def spills_of(df: pd.DataFrame, n_trials: int | None = None, skip: int = 0) -> list[Scenario]:
    """``spill_scenarios`` of pours already loaded (a dataset's rows, or some of them)."""
    spills = df[df["spilled"]].sort_values("trial").iloc[skip : None if n_trials is None else skip + n_trials]
    return [
        Scenario(int(r.trial), PourParams(r.rc, r.fu, r.rd), float(r.rv), float(r.spilled_fraction))
        for r in spills.itertuples()
    ]


@dataclass(frozen=True, slots=True)
class Suite:
    """A fixed set of spill scenarios and the rules of its episodes.

    Args:
        name: The suite's name (``SUITES``).
        dataset: The shipped split its scenarios come from.
        skip: Spill trials skipped first (by trial index).
        n_trials: Spill trials after those (None: all the rest).
        max_retries: Retries per episode.
        seeds: Episodes per scenario of a stochastic policy.
        description: One line for tables.
        world: The world its pours are simulated in (``pouring_env.worlds``).
    """

    name: str
    dataset: str
    skip: int
    n_trials: int | None
    max_retries: int = 5
    seeds: int = 3
    description: str = ""
    world: str = SHIPPED

    def config(self) -> SimConfig:
        """The simulator settings of the suite's world."""
        return get_world(self.world).config()

    def in_world(self, world: str) -> Suite:
        """The same suite in a shifted world: the same rules on the spills of that world's
        shipped pours (``worlds/<world>/val``), simulated there; no published rows.

        Raises:
            ValueError: an unknown world, or a suite on a split no world ships (``test``).
        """
        get_world(world)
        if world == self.world:
            return self
        if self.dataset not in ("val", "train"):
            raise ValueError(
                f"suite {self.name!r} is on data/{self.dataset}, which the worlds do not ship (they ship "
                "train and val): use val-design or val-confirm with a world"
            )
        return dataclasses.replace(
            self,
            name=f"{self.name}@{world}",
            dataset=world_dataset(world, self.dataset),
            description=f"{self.description}, in world {world}",
            world=world,
        )

    def scenarios(self, n_trials: int | None = None) -> list[Scenario]:
        """The suite's scenarios, or its first ``n_trials`` (a slice, e.g. for a quick check).

        Raises:
            ValueError: ``n_trials`` < 1 or more than the suite holds, or the suite's dataset
                is missing shards (a generation still running or killed: the suite would be
                another set of scenarios).
        """
        shipped = shipped_dir(self.dataset)  # the package's pours, whatever the cwd holds
        if not is_complete_dataset(shipped):
            raise ValueError(
                f"suite {self.name!r} needs every shard of {self.dataset}, which is not complete "
                "(a generation still running, or killed): finish it first with pouring-spill generate "
                f"(same --n, --seed and --out; --world {self.world})"
            )
        every = spill_scenarios(shipped, self.n_trials, self.skip)
        if n_trials is None:
            return every
        if not 1 <= n_trials <= len(every):
            raise ValueError(
                f"n_trials must be in [1, {len(every)}] (the scenarios of {self.name}), got {n_trials}"
            )
        return every[:n_trials]

    def reference(self) -> Reference | None:
        """The published records of this suite (None when none ship, as in a shifted world)."""
        return load_reference(self.name) if self.world == SHIPPED else None


SUITES: Final[dict[str, Suite]] = {
    s.name: s
    for s in (
        Suite("val-design", "val", 0, 200, description="spill trials 1-200 of data/val (design)"),
        Suite("val-confirm", "val", 200, None, description="spill trials of data/val after the first 200"),
        Suite(
            "sealed-v2",
            "test",
            200,
            None,
            description="spill trials of data/test after the first 200 (sealed)",
        ),
    )
}


def get_suite(name: str | Suite, world: str | None = None) -> Suite:
    """A suite by name (or the suite itself), in ``world`` when one is given
    (``Suite.in_world``; ``"val-design@lip-back"`` names the same).

    Raises:
        ValueError: an unknown name or world.
    """
    if isinstance(name, Suite):
        return name if world is None else name.in_world(world)
    base, _, at = name.partition("@")
    if base not in SUITES:
        raise ValueError(f"suite must be one of {list(SUITES)}, got {name!r}")
    if at and world is not None and at != world:
        raise ValueError(f"suite {name!r} is in world {at!r}, but world={world!r} was given")
    return SUITES[base].in_world(world or at or SHIPPED)


@dataclass(frozen=True)
class Reference:
    """A suite's published records: every published policy's episode outcomes on the whole suite
    (``pouring_env.analysis.OUTCOME_COLUMNS``) and the published rows computed from them."""

    suite: str
    outcomes: pd.DataFrame
    summary: dict[str, Any]
    """``policies`` (the published rows), ``trials``, ``source`` (records file, command, commit)
    and, for a benchmark with a decision rule, ``decision``"""

    @property
    def names(self) -> list[str]:
        return [n for n in self.summary["policies"] if not n.startswith("_")]


def reference_paths(suite: str, folder: Path = REFERENCE_DIR) -> tuple[Path, Path]:
    """The files of a suite's reference: outcomes (Parquet) and summary (JSON)."""
    return folder / f"{suite}.parquet", folder / f"{suite}.json"


@cache
def load_reference(suite: str) -> Reference | None:
    """The shipped reference of a suite (None when none ships)."""
    table, summary = reference_paths(suite)
    if not table.exists() or not summary.exists():
        return None
    outcomes = pd.read_parquet(table)
    outcomes["policy"] = outcomes["policy"].astype(str)
    return Reference(suite, outcomes, json.loads(summary.read_text()))
