"""Policies that learn from one episode to the next: the ``observe`` hook, and sequences of
episodes in one world (issue 28's adaptation benchmark).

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
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Protocol, runtime_checkable

import numpy as np
from tqdm.auto import tqdm

from pouring_env.analysis import estimate_text
from pouring_env.evaluation import (
    Episode,
    predicted_against_observed,
    run_attempts,
    run_episodes,
    start_episode,
)
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, PourParams
from pouring_env.provenance import atomic_write
from pouring_env.records import AttemptRecord
from pouring_env.seeding import stream
from pouring_env.sim import SimConfig
from pouring_env.suites import Scenario
from pouring_env.task import DEFAULT_MAX_RETRIES, TASK_REWARD, RetryPolicy, Reward

SEQUENCE_TAG: Final = 71
"""Seed tag of a sequence's scenario draw (``pouring_env.seeding``)."""
SEQUENCE_SEED: Final = 0
"""The harness seed of every episode of every sequence (``run_episodes``' first seed), so that a
scenario's retries see the same marbles in every sequence and for every policy."""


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
        """The pour a ``PouringSpill-v1`` ``reset`` (``info["retries_left"]`` at its maximum, no
        ``retry_params``) or ``step`` (``retry_params``) reported."""
        first = "retry_params" not in info
        p = info["original_params"] if first else info["retry_params"]
        return cls(
            PourParams(p["rc"], p["fu"], p["rd"]),
            bool(info["spilled"]),
            float(info["rv"]),
            float(info["spilled_fraction"]),
            selected=first,
            episode=episode,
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
) -> list[Episode]:
    """One policy instance through the scenarios in order, its hook called after every pour."""
    episodes = []
    for k, sc in enumerate(scenarios):
        ep = start_episode(policy.name, SEQUENCE_SEED, sc, max_retries)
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
            {(policy.name, SEQUENCE_SEED, sc.trial): ep},
            max_retries,
            None,
            1,
            "process",
            config,
            False,
            seen,
        )
        episodes.append(ep)
    return episodes


def sequence_path(out_dir: Path, policy: str, index: int) -> Path:
    return out_dir / policy / f"sequence-{index:03d}.json"


def _write_sequence(path: Path, episodes: Sequence[Episode], history: list[Any] | None = None) -> None:
    payload: dict[str, Any] = {
        "seed": SEQUENCE_SEED,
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


PolicyFactory = Callable[[], RetryPolicy]


def _one_thread() -> None:
    """A sequence worker's setting, before its policy imports torch: one thread per process (the
    workers are as many as the cores)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"


def _one(args: tuple[PolicyFactory, str, Sequence[Scenario], int, SimConfig, int, Path]) -> str:
    factory, name, scenarios, index, config, max_retries, out_dir = args
    policy = factory()
    episodes = run_sequence(policy, scenarios, config, max_retries)
    history = getattr(policy, "history", None)
    _write_sequence(sequence_path(out_dir, name, index), episodes, None if history is None else list(history))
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
) -> None:
    """A frozen policy's sequences from one episode per distinct scenario (module docstring)."""
    unique = {sc.trial: sc for scenarios in sequences.values() for sc in scenarios}
    episodes = run_episodes(
        {name: policy},
        list(unique.values()),
        max_retries=max_retries,
        seeds=1,  # run_episodes' seed 0: SEQUENCE_SEED
        records=records or out_dir / name / "episodes.jsonl",
        workers=workers,
        config=config,
        progress=progress,
    )
    by_trial = {ep.trial: ep for ep in episodes}
    for index, scenarios in sequences.items():
        _write_sequence(sequence_path(out_dir, name, index), [by_trial[sc.trial] for sc in scenarios])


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

    A policy is frozen when the one its factory makes has no ``observe`` hook.
    """
    todo = {
        name: {
            i: draw_sequence(pool, i, n_episodes, tag)
            for i in indices
            if not sequence_path(out_dir, name, i).exists()
        }
        for name in factories
    }
    for name, factory in factories.items():
        if not todo[name]:
            continue
        policy = factory()
        if not callable(getattr(policy, "observe", None)):
            _frozen_sequences(
                policy, name, todo.pop(name), config, max_retries, out_dir, workers, progress, records
            )
    jobs = [
        (factories[name], name, scenarios, i, config, max_retries, out_dir)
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


def adaptation_summary(
    returns: Mapping[str, Sequence[Sequence[float]]],
    frozen: str,
    upper: str | None,
    early: int = EARLY,
    resamples: int = 10_000,
    seed: int = 0,
    pairs: Sequence[tuple[str, str]] = (),
) -> dict[str, Any]:
    """Each policy's mean return over episodes 1-``early`` and the rest, with 95% bootstrap
    intervals over sequences (the unit resampled; every policy ran the same sequences, so one
    set of resampled sequence indices serves every policy and difference), its paired difference
    from ``frozen`` and its regret against ``upper`` (upper minus it; None: no regret), per phase.

    Args:
        returns: Policy -> one list of episode returns per sequence (the same sequences, in the
            same order, for every policy: ``run_sequences``).
        pairs: (a, b) pairs whose paired difference a - b is also wanted per phase
            (``out["pairs"]["a - b"]``), from the same resampled sequences.

    Raises:
        ValueError: policies ran different numbers of sequences or episodes, fewer than 2
            sequences, or ``frozen`` / ``upper`` is missing.
    """
    arrays = {name: np.asarray(r, dtype=float) for name, r in returns.items()}
    shapes = {a.shape for a in arrays.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"every policy must have the same sequences and episodes, got shapes {shapes}")
    for name in (frozen, upper):
        if name is not None and name not in arrays:
            raise ValueError(f"{name!r} must be among the policies {sorted(arrays)}")
    n_seq, n_ep = next(iter(shapes))
    if n_seq < 2:
        raise ValueError(f"an interval over sequences needs >= 2 sequences, got {n_seq}")
    if not 1 <= early < n_ep:
        raise ValueError(f"early must be in [1, {n_ep - 1}], got {early}")
    idx = np.random.default_rng(seed).integers(0, n_seq, size=(resamples, n_seq))
    phases = {f"episodes 1-{early}": slice(0, early), f"episodes {early + 1}-{n_ep}": slice(early, n_ep)}

    def stat(per_seq: np.ndarray) -> dict[str, Any]:
        boot = per_seq[idx].mean(1)
        return {
            "mean": float(per_seq.mean()),
            "ci": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))],
        }

    out: dict[str, Any] = {
        "sequences": n_seq,
        "episodes": n_ep,
        "early": early,
        "frozen": frozen,
        "upper": upper,
        "policies": {},
    }
    for name, a in arrays.items():
        row: dict[str, Any] = {}
        for phase, sl in phases.items():
            mine = a[:, sl].mean(1)
            row[phase] = {
                "return": stat(mine),
                "minus_frozen": stat(mine - arrays[frozen][:, sl].mean(1)),
            }
            if upper is not None:
                row[phase]["regret"] = stat(arrays[upper][:, sl].mean(1) - mine)
        row["per_episode"] = a.mean(0).tolist()
        out["policies"][name] = row
    out["pairs"] = {}
    for a_name, b_name in pairs:
        if a_name not in arrays or b_name not in arrays:
            raise ValueError(f"pair ({a_name!r}, {b_name!r}) must be among the policies {sorted(arrays)}")
        out["pairs"][f"{a_name} - {b_name}"] = {
            phase: stat(arrays[a_name][:, sl].mean(1) - arrays[b_name][:, sl].mean(1))
            for phase, sl in phases.items()
        }
    return out


TARGET_REGRET: Final = 0.05
"""Issue 28's target: the adaptive policy's later-phase return within this of the upper bound's."""


def adaptation_target(
    summaries: Mapping[str, Mapping[str, Any]],
    policy: str,
    width: float = TARGET_REGRET,
    worlds: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The pre-registered target (``benchmarks/PROTOCOL.md``, issue 28) for ``policy``: in every
    world, its return over the later phase within ``width`` of the upper bound (the regret's
    point estimate at most ``width``, as the protocol's other 0.05 rule reads its point
    estimate; whether the regret's whole interval is below ``width`` is reported too), and above
    the frozen policy with a paired 95% interval excluding 0.

    Args:
        summaries: World -> ``adaptation_summary`` (with an upper bound).
        policy: The adaptive policy the target is about.
        worlds: The worlds the target is about (default: those in ``summaries``). While some have
            no summary yet (a stage still running), ``met`` is None: undecided, not met.

    Returns:
        ``{"policy", "width", "met", "pending", "worlds": {world: {"regret", "regret_ci", "within",
        "within_whole_interval", "minus_frozen", "minus_frozen_ci", "above_frozen", "met"}}}``;
        ``pending`` lists the worlds without a summary.

    Raises:
        ValueError: a world has no upper bound, or ``policy`` did not run in it.
    """
    pending = [w for w in (worlds or summaries) if w not in summaries]
    rows: dict[str, Any] = {}
    for world, s in summaries.items():
        if s.get("upper") is None or policy not in s["policies"]:
            raise ValueError(f"world {world!r} needs an upper bound and {policy!r} among its policies")
        late = [k for k in s["policies"][policy] if k.startswith("episodes")][-1]
        row = s["policies"][policy][late]
        regret, minus = row["regret"], row["minus_frozen"]
        within = regret["mean"] <= width
        above = minus["ci"][0] > 0
        rows[world] = {
            "phase": late,
            "regret": regret["mean"],
            "regret_ci": regret["ci"],
            "within": within,
            "within_whole_interval": regret["ci"][1] <= width,
            "minus_frozen": minus["mean"],
            "minus_frozen_ci": minus["ci"],
            "above_frozen": above,
            "met": within and above,
        }
    return {
        "policy": policy,
        "width": width,
        "met": None if pending else bool(rows) and all(w["met"] for w in rows.values()),
        "pending": pending,
        "worlds": rows,
    }


def target_markdown(target: Mapping[str, Any], frozen: str, upper: str) -> str:
    """``adaptation_target``'s verdict as a sentence and a row per world."""

    pending = target.get("pending") or []
    verdict = (
        f"undecided until {', '.join(pending)} finish{'es' if len(pending) == 1 else ''}"
        if pending
        else "met"
        if target["met"]
        else "not met"
    )
    lines = [
        f"**Target ({target['policy']}, {next(iter(target['worlds'].values()))['phase']}): {verdict}** "
        f"(in every world: regret against {upper} at most {target['width']:.2f}, and above {frozen} "
        "with a paired 95% interval excluding 0).",
        "",
        f"| world | regret (95% CI) | within {target['width']:.2f} | whole interval within | "
        f"minus {frozen} (95% CI) | above {frozen} | met |",
        "|---|---|---|---|---|---|---|",
    ]
    yes = {True: "yes", False: "no"}
    for world, w in target["worlds"].items():
        lines.append(
            f"| {world} | {estimate_text(w['regret'], w['regret_ci'])} | {yes[w['within']]} | "
            f"{yes[w['within_whole_interval']]} | "
            f"{estimate_text(w['minus_frozen'], w['minus_frozen_ci'])} | "
            f"{yes[w['above_frozen']]} | {yes[w['met']]} |"
        )
    return "\n".join(lines) + "\n"


def poured(episode: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A written episode's retries that were poured (its attempts less the declined and invalid)."""
    return [a for a in episode["attempts"] if not a["declined"] and not a["invalid"]]


def sequence_pours(out_dir: Path, policy: str, indices: Sequence[int]) -> int:
    """The retries ``policy`` poured over its finished sequences (declined and invalid ones not
    counted; a frozen policy's scenarios shared by sequences count in each)."""
    return sum(len(poured(e)) for i in indices for e in read_sequence(sequence_path(out_dir, policy, i)))


def sequence_calibration(
    out_dir: Path, policy: str, indices: Sequence[int], first: int = EARLY
) -> dict[str, Any] | None:
    """``policy``'s own predicted spill at the retries it poured in episodes ``first`` + 1 on of
    its finished sequences, against their outcomes (``evaluation.predicted_against_observed``;
    None: it predicts nothing, e.g. RL)."""
    pours = [
        a
        for i in indices
        for e in read_sequence(sequence_path(out_dir, policy, i))[first:]
        for a in poured(e)
        if a.get("predicted_spill") is not None
    ]
    return predicted_against_observed([a["predicted_spill"] for a in pours], [a["spilled"] for a in pours])


def return_decomposition(
    out_dir: Path,
    policy: str,
    indices: Sequence[int],
    originals: Mapping[int, PourParams],
    first: int = EARLY,
    reward: Reward = TASK_REWARD,
) -> dict[str, Any]:
    """Where ``policy``'s return goes over episodes ``first`` + 1 on of its finished sequences:
    the mean episode return split into the reward's three terms (per episode: the retries that did
    not spill, minus ``change_cost`` times their summed D, minus ``pour_cost`` times the retries
    poured; declined and invalid retries earn 0 and count in none), and the first retry's mean
    signed change of each parameter over its range (which lever it pulls, and how far).

    Args:
        originals: Trial -> the episode's first pour (the scenario's parameters).

    Returns:
        ``{"return", "clean", "change_cost", "pour_cost", "first_retry_change": {rc, fu, rd}}``,
        with ``return == clean - change_cost - pour_cost``.
    """
    episodes = [e for i in indices for e in read_sequence(sequence_path(out_dir, policy, i))[first:]]
    pours = [poured(e) for e in episodes]
    firsts = [(e["trial"], e["attempts"][0]) for e in episodes if not e["attempts"][0]["declined"]]
    moves = {
        n: float(
            np.mean(
                [
                    (a[n] - getattr(originals[t], n)) / (PARAM_RANGES[n][1] - PARAM_RANGES[n][0])
                    for t, a in firsts
                ]
            )
        )
        for n in PARAM_NAMES
    }
    return {
        "return": float(np.mean([e["return"] for e in episodes])),
        "clean": float(np.mean([sum(not a["spilled"] for a in ps) for ps in pours])),
        "change_cost": float(np.mean([reward.change_cost * sum(a["change"] for a in ps) for ps in pours])),
        "pour_cost": float(np.mean([reward.pour_cost * len(ps) for ps in pours])),
        "first_retry_change": moves,
    }


def _term(d: Mapping[str, Any], upper: Mapping[str, Any] | None, key: str) -> str:
    """One term of ``return_decomposition`` with its share of the regret in brackets (the upper
    bound's minus the policy's for the return and the clean retries, the policy's minus the upper
    bound's for a cost), so that the shares of the three terms sum to the regret."""
    sign = -1.0 if key.endswith("_cost") else 1.0
    gap = "" if upper is None else f" ({sign * (upper[key] - d[key]):+.3f})"
    return f"{d[key]:+.3f}{gap}" if key == "return" else f"{d[key]:.3f}{gap}"


def pairs_markdown(summaries: Mapping[str, Mapping[str, Any]]) -> str:
    """``adaptation_summary``'s ``pairs`` of every world as a table (paired 95% intervals)."""
    rows = [
        (w, pair, phases) for w, s in summaries.items() for pair, phases in (s.get("pairs") or {}).items()
    ]
    if not rows:
        return ""
    names = list(rows[0][2])
    lines = [
        "| world | paired difference | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for world, pair, phases in rows:
        lines.append(
            f"| {world} | {pair} | "
            + " | ".join(estimate_text(phases[n]["mean"], phases[n]["ci"]) for n in names)
            + " |"
        )
    return "\n".join(lines) + "\n"


def decomposition_markdown(summaries: Mapping[str, Mapping[str, Any]], first: int = EARLY) -> str:
    """``return_decomposition`` of every world's policies (``summary["decomposition"]``) as a
    table, with each term's gap to the upper bound."""
    lines = [
        f"Where the return goes, episodes {first + 1} on: per episode, clean retries - change cost - "
        "pour cost, each term's share of the regret against the upper bound in brackets (the shares "
        "sum to the regret); and the first retry's mean signed change of each parameter over its range:",
        "",
        "| world | policy | return | clean retries | change cost | pour cost | first retry: RC | FU | RD |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for world, s in summaries.items():
        parts = s.get("decomposition") or {}
        upper = parts.get(s.get("upper") or "")
        for name, d in parts.items():
            ref = None if name == s.get("upper") else upper
            m = d["first_retry_change"]
            lines.append(
                f"| {world} | {name} | {_term(d, ref, 'return')} | {_term(d, ref, 'clean')} | "
                f"{_term(d, ref, 'change_cost')} | {_term(d, ref, 'pour_cost')} | "
                f"{m['rc']:+.3f} | {m['fu']:+.3f} | {m['rd']:+.3f} |"
            )
    return "\n".join(lines) + "\n"


def adaptation_markdown(summaries: Mapping[str, Mapping[str, Any]]) -> str:
    """One table of ``adaptation_summary`` results, a row per world and policy: the return of each
    phase, the later phase's difference from the frozen policy and its regret (95% intervals),
    the retries poured (``summary["pours"]`` when present) and, with ``summary["calibration"]``
    (``sequence_calibration``), the later phase's predicted spill against the observed. A
    policy's difference from itself (the frozen row's, the upper bound's regret) is shown as
    "-", not as a zero interval."""

    def cell(stat: Mapping[str, Any]) -> str:
        return estimate_text(stat["mean"], stat["ci"])

    lines: list[str] = []
    for world, s in summaries.items():
        early, late = (k for k in next(iter(s["policies"].values())) if k.startswith("episodes"))
        if not lines:
            lines += [
                f"| world | policy | return, {early} | return, {late} | minus {s['frozen']}, {late} "
                f"| regret, {late} | retries poured | own P(S) predicted / spilled (95% CI), {late} |",
                "|---|---|---|---|---|---|---|---|",
            ]
        for name, row in s["policies"].items():
            regret = cell(row[late]["regret"]) if "regret" in row[late] and name != s["upper"] else "-"
            minus = cell(row[late]["minus_frozen"]) if name != s["frozen"] else "-"
            pours = s.get("pours", {}).get(name, "-")
            cal = s.get("calibration", {}).get(name)
            own = (
                f"{cal['mean_predicted']:.2f} / {cal['observed']['rate']:.2f} "
                f"({cal['observed']['ci'][0]:.2f}-{cal['observed']['ci'][1]:.2f})"
                if cal
                else "-"
            )
            lines.append(
                f"| {world} | {name} | {cell(row[early]['return'])} | {cell(row[late]['return'])} "
                f"| {minus} | {regret} | {pours} | {own} |"
            )
    return "\n".join(lines) + "\n"
