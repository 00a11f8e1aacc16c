"""Policies that learn from one episode to the next: the ``observe`` hook, and sequences of
episodes in one world.

The hook: a policy may define ``observe(pour: PourObservation) -> None``. It is called after
every pour of a sequence, in order: the episode's first pour (``selected=True``: it is shown
only because it spilled, so it is not a random sample of the world's pours) and then each retry
(``selected=False``: a retry is poured whatever its outcome). A policy without ``observe`` is
frozen. Env users call the same hook themselves, from ``PourObservation.from_info`` after
``reset`` and each ``step`` of ``PouringSpill-v1``. ``pouring_env.evaluation.evaluate`` runs
every policy frozen (it never calls the hook), as the published benchmark did.

A sequence is ``n_episodes`` spill scenarios of one world drawn without replacement by the
sequence's index, retried in order by one policy instance. Every policy sees the same scenarios
and the same marble arrangements (common random numbers): a retry's marbles are the harness's
``retry_seed(trial, SEQUENCE_SEED, attempt)``, so they depend on the scenario and the attempt,
not on the sequence. A frozen policy's episode therefore depends on its scenario alone, and
``run_sequences`` simulates each distinct scenario once per frozen policy (sequences of 30
drawn from a pool of a few hundred spills share many), assembling its sequences from those
episodes. A finished sequence is written to its own file at once (atomically), with the
policy's ``history`` when it keeps one (a JSON list, e.g. the mechanisms an adaptive agent found
moved); a killed run loses at most the sequences in flight (a frozen policy's episodes are
resumed from its records) and resumes with the same command.
"""

from __future__ import annotations

import json
import multiprocessing
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Protocol, runtime_checkable

import numpy as np
from tqdm.auto import tqdm

from pouring_env.dataset import TrialTask
from pouring_env.evaluation import (
    Episode,
    retry_seed,
    run_attempts,
    run_episodes,
    start_episode,
)
from pouring_env.params import PourParams
from pouring_env.pour_cache import PourCache
from pouring_env.provenance import atomic_write
from pouring_env.records import SEED_SCHEME, AttemptRecord
from pouring_env.seeding import stream
from pouring_env.sim.pour import SimConfig
from pouring_env.suites import Scenario
from pouring_env.task import DEFAULT_MAX_RETRIES, RetryPolicy

SEQUENCE_TAG: Final = 71
"""Seed tag of a sequence's scenario draw (``pouring_env.seeding``)."""
SEQUENCE_SEED: Final = 0
"""The default harness seed of every episode of every sequence (``run_episodes``' first seed), so
that a scenario's retries see the same marbles in every sequence and for every policy; a study
whose retries must not share marbles with an earlier one's passes its own (``run_sequences``'
``seed``)."""


@dataclass(frozen=True)
class PourObservation:
    """One pour a policy saw.

    Attributes:
        params: What was poured.
        spilled, rv, spilled_fraction: Its outcome.
        selected: True for an episode's first pour (shown because it spilled); False for a retry.
        episode: The episode's index in its sequence (0-based).
        attempt: 0 for the first pour, k for the k-th retry.
    """

    params: PourParams
    spilled: bool
    rv: float
    spilled_fraction: float
    selected: bool
    episode: int = 0
    attempt: int = 0

    @classmethod
    def from_info(cls, info: Mapping[str, Any], episode: int = 0) -> PourObservation:
        """The pour a ``PouringSpill-v1`` ``reset`` (no ``retry_params``) or ``step``
        (``retry_params``) reported; its attempt from ``info["attempt"]``."""
        first = "retry_params" not in info
        p = info["original_params"] if first else info["retry_params"]
        return cls(
            PourParams(p["rc"], p["fu"], p["rd"]),
            bool(info["spilled"]),
            float(info["rv"]),
            float(info["spilled_fraction"]),
            selected=first,
            episode=episode,
            attempt=int(info.get("attempt", 0)),
        )


@runtime_checkable
class Adaptive(Protocol):
    """A retry policy that learns from what it sees (the hook)."""

    name: str

    def propose(self, trial: Any, rng: np.random.Generator) -> Any: ...

    def observe(self, pour: PourObservation) -> None: ...


def observe(policy: object, pour: PourObservation) -> bool:
    """Give ``pour`` to ``policy``'s hook; False when it has none (a frozen policy)."""
    hook = getattr(policy, "observe", None)
    if not callable(hook):
        return False
    hook(pour)
    return True


EARLY: Final = 10
"""The protocol's first phase: episodes 1-10 (``adaptation_summary``); 11-30 is the target's."""


def draw_sequence(pool: Sequence[Scenario], index: int, n_episodes: int, tag: int = 0) -> list[Scenario]:
    """Sequence ``index``'s scenarios: ``n_episodes`` of ``pool`` without replacement, in order,
    from ``stream(index, tag, SEQUENCE_TAG)`` (``tag`` keeps design and final sequences apart).

    Raises:
        ValueError: the pool holds fewer than ``n_episodes`` scenarios.
    """
    if not 1 <= n_episodes <= len(pool):
        raise ValueError(f"n_episodes must be in [1, {len(pool)}] (the pool's scenarios), got {n_episodes}")
    picks = stream(index, tag, SEQUENCE_TAG).choice(len(pool), size=n_episodes, replace=False)
    return [pool[int(i)] for i in picks]


def run_sequence(
    policy: RetryPolicy,
    scenarios: Sequence[Scenario],
    config: SimConfig,
    max_retries: int = DEFAULT_MAX_RETRIES,
    seed: int = SEQUENCE_SEED,
    pours: PourCache | None = None,
) -> list[Episode]:
    """One policy instance through the scenarios in order, its hook called after every pour;
    ``seed``: the harness seed of every episode (the retries' marbles); ``pours``: known pours
    read back (``pouring_env.pour_cache``)."""
    episodes = []
    for k, sc in enumerate(scenarios):
        ep = start_episode(policy.name, seed, sc, max_retries)
        observe(policy, PourObservation(sc.params, True, sc.rv, sc.spilled_fraction, True, k, 0))

        def seen(ep: Episode, rec: AttemptRecord, k: int = k) -> None:
            if not rec.declined and not rec.invalid:
                params = PourParams(rec.rc, rec.fu, rec.rd)
                observe(
                    policy,
                    PourObservation(params, rec.spilled, rec.rv, rec.spilled_fraction, False, k, rec.attempt),
                )

        run_attempts(
            {policy.name: policy},
            {(policy.name, seed, sc.trial): ep},
            max_retries,
            None,
            1,
            "process",
            config,
            False,
            seen,
            pours=pours,
        )
        episodes.append(ep)
    return episodes


def sequence_path(out_dir: Path, policy: str, index: int) -> Path:
    return out_dir / policy / f"sequence-{index:03d}.json"


def _write_sequence(
    path: Path, episodes: Sequence[Episode], history: list[Any] | None = None, seed: int = SEQUENCE_SEED
) -> None:
    payload: dict[str, Any] = {
        "seed": seed,
        "episodes": [
            {"trial": ep.trial, "return": ep.episode_return, "attempts": [a.to_json() for a in ep.attempts]}
            for ep in episodes
        ],
    }
    if history is not None:
        payload["history"] = history
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text))


def read_sequence(path: Path) -> list[dict[str, Any]]:
    """A finished sequence's episodes (trial, return, attempts as records' JSON)."""
    return list(json.loads(path.read_text())["episodes"])


def read_history(path: Path) -> list[Any] | None:
    """The ``history`` its policy kept over a finished sequence (None: it keeps none)."""
    history = json.loads(path.read_text()).get("history")
    return None if history is None else list(history)


def prefill_pour_cache(cache: PourCache, paths: Iterable[Path], config: SimConfig) -> int:
    """Read the retries poured in finished sequence files (simulated with ``config``) into
    ``cache``; returns how many pours were new to it. A cache file lost with a machine is made
    again from the committed sequences rather than by pouring again; what is read in is audited
    like every pour (the cache re-simulates every ``verify_every``-th hit and compares).

    A sequence's episodes correct every variable (``start_episode``), so a record's parameters
    are its pour's; declined and unstable attempts are skipped (an unstable pour's reason is not
    in the record: it is simulated again when met).

    Raises:
        ValueError: a record of another seed scheme (its marbles are not ``retry_seed``'s).
    """
    added = 0
    for path in paths:
        for episode in read_sequence(path):
            for att in episode["attempts"]:
                if att["declined"] or att["invalid"]:
                    continue
                if att.get("seed_scheme", 1) != SEED_SCHEME:
                    raise ValueError(
                        f"{path}: attempt {att['attempt']} of trial {att['trial']} has seed scheme "
                        f"{att.get('seed_scheme', 1)}, this version pours with scheme {SEED_SCHEME}"
                    )
                params = PourParams.from_mapping({k: att[k] for k in ("rc", "fu", "rd")})
                task = TrialTask(0, params, retry_seed(att["trial"], att["seed"], att["attempt"]), config)
                out = {
                    "spilled": bool(att["spilled"]),
                    "rv": att["rv"],
                    "spilled_fraction": att["spilled_fraction"],
                    "wall_time_s": att["wall_s"],
                }
                added += cache.add(task, out)
    return added


PolicyFactory = Callable[[], RetryPolicy]


def _one_thread() -> None:
    """A sequence worker's setting, before its policy imports torch: one thread per process (the
    workers are as many as the cores)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"


def _one(
    args: tuple[PolicyFactory, str, Sequence[Scenario], int, SimConfig, int, Path, int, Path | None],
) -> str:
    factory, name, scenarios, index, config, max_retries, out_dir, seed, cache = args
    policy = factory()
    pours = PourCache(cache) if cache is not None else None  # read afresh: other workers add to it
    episodes = run_sequence(policy, scenarios, config, max_retries, seed, pours)
    history = getattr(policy, "history", None)
    _write_sequence(
        sequence_path(out_dir, name, index), episodes, None if history is None else list(history), seed
    )
    return name


def _frozen_sequences(
    policy: RetryPolicy,
    name: str,
    sequences: Mapping[int, Sequence[Scenario]],
    config: SimConfig,
    max_retries: int,
    out_dir: Path,
    workers: int,
    progress: bool,
    records: Path | None,
    seed: int = SEQUENCE_SEED,
    pours: PourCache | None = None,
) -> None:
    """A frozen policy's sequences from one episode per distinct scenario (module docstring)."""
    unique = {sc.trial: sc for scenarios in sequences.values() for sc in scenarios}
    episodes = run_episodes(
        {name: policy},
        list(unique.values()),
        max_retries=max_retries,
        seeds=1,  # one episode, harness seed ``seed``
        records=records or out_dir / name / "episodes.jsonl",
        workers=workers,
        config=config,
        progress=progress,
        first_seed=seed,
        pours=pours,
    )
    by_trial = {ep.trial: ep for ep in episodes}
    for index, scenarios in sequences.items():
        _write_sequence(
            sequence_path(out_dir, name, index), [by_trial[sc.trial] for sc in scenarios], seed=seed
        )


def run_sequences(
    factories: Mapping[str, PolicyFactory],
    pool: Sequence[Scenario],
    indices: Sequence[int],
    config: SimConfig,
    out_dir: Path,
    n_episodes: int = 30,
    tag: int = 0,
    max_retries: int = DEFAULT_MAX_RETRIES,
    workers: int = 1,
    progress: bool = True,
    records: Path | None = None,
    seed: int = SEQUENCE_SEED,
    pour_cache: Path | None = None,
) -> dict[str, list[list[float]]]:
    """Every policy through every sequence (skipping those already written); returns each
    policy's returns, one list per sequence, episodes in order.

    Args:
        factories: Name -> a function making a fresh policy (picklable for ``workers`` > 1).
        pool: The scenarios sequences draw from (the world's spills).
        indices: The sequences to run (common to every policy).
        config: The world's simulator settings.
        out_dir: ``out_dir/<policy>/sequence-<i>.json``.
        n_episodes, tag, max_retries: The sequences' shape (``draw_sequence``).
        workers: Sequences of an adaptive policy run side by side (one process each); a frozen
            policy's pours run side by side across its scenarios.

        records: The frozen policies' episodes (the harness's resumable records). Any run of the
            same policies in the same world with the harness's seed 0 and the same retries may
            share the file, its episodes being the same (default: ``out_dir/<policy>/episodes.jsonl``).
        seed: The harness seed of every episode (the retries' marbles, ``retry_seed``).
        pour_cache: A ``pouring_env.pour_cache`` file shared by every policy's pours: a retry
            another policy already poured (same parameters, same marbles) is read back, not
            simulated again (None: every pour simulated).

    A policy is frozen when the one its factory makes has no ``observe`` hook.

    Raises:
        ValueError: a finished sequence in ``out_dir`` was run with another harness seed.
    """
    for name in factories:
        for i in indices:
            path = sequence_path(out_dir, name, i)
            if path.exists() and json.loads(path.read_text()).get("seed", SEQUENCE_SEED) != seed:
                raise ValueError(
                    f"{path} was run with another harness seed than {seed}: "
                    "run this seed into another out_dir"
                )
    todo = {
        name: {
            i: draw_sequence(pool, i, n_episodes, tag)
            for i in indices
            if not sequence_path(out_dir, name, i).exists()
        }
        for name in factories
    }
    pours = None
    if pour_cache is not None:
        pours = PourCache(pour_cache)
        done = [sequence_path(out_dir, n, i) for n in factories for i in indices if i not in todo[n]]
        prefill_pour_cache(pours, (p for p in done if p.exists()), config)
    for name, factory in factories.items():
        if not todo[name]:
            continue
        policy = factory()
        if not callable(getattr(policy, "observe", None)):
            _frozen_sequences(
                policy,
                name,
                todo.pop(name),
                config,
                max_retries,
                out_dir,
                workers,
                progress,
                records,
                seed,
                pours,
            )
    jobs = [
        (factories[name], name, scenarios, i, config, max_retries, out_dir, seed, pour_cache)
        for name, sequences in todo.items()
        for i, scenarios in sequences.items()
    ]
    bar = tqdm(total=len(jobs), desc="sequences", unit="sequence", disable=not progress)
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            _one(job)
            bar.update(1)
    else:
        # spawned, not forked: the policies run torch, whose thread pool a forked child of a
        # process that has used it can deadlock on (seen: two idle workers, no pour in 15 min)
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_thread) as ex:
            for _ in ex.map(_one, jobs):
                bar.update(1)
    bar.close()
    return {
        name: [[e["return"] for e in read_sequence(sequence_path(out_dir, name, i))] for i in indices]
        for name in factories
    }


def poured(episode: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A written episode's retries that were poured (its attempts less the declined and invalid)."""
    return [a for a in episode["attempts"] if not a["declined"] and not a["invalid"]]


def sequence_pours(out_dir: Path, policy: str, indices: Sequence[int]) -> int:
    """The retries ``policy`` poured over its finished sequences (declined and invalid ones not
    counted; a frozen policy's scenarios shared by sequences count in each)."""
    return sum(len(poured(e)) for i in indices for e in read_sequence(sequence_path(out_dir, policy, i)))
