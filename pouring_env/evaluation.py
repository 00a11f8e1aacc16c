"""The evaluation harness: any ``RetryPolicy`` against the simulator on a suite of spill scenarios.

Every retry is judged by running the simulator, never by a learned model. Each scenario of a
suite (``pouring_env.suites``) is an episode whose rules are ``pouring_env.task.RetryEpisode``
(the rules of ``PouringSpill-v0``): the policy proposes retry parameters from the failed pour,
the pour is simulated, and on another spill the policy proposes again from the new outcome, up to
``max_retries``. The env cannot decline a step; here a policy that declines (a proposal without
parameters) ends its episode there.

The simulator seed of a retry depends only on (trial, seed, attempt) (``retry_seed``): every
policy faces the same marble arrangements (common random numbers), including the policies whose
records ship with the package, so a new policy's row pairs with every published row without
re-simulating them. A stochastic policy (``PolicyInfo(stochastic=True)``) runs once per seed,
the others once. With ``records`` given, every attempt is appended to that file as it finishes
(``pouring_env.records.RecordStore``), so a killed run continues where it stopped when called
again with the same file. The rows are computed by ``pouring_env.analysis``, the benchmark's one
analysis.

Example::

    from pouring_env.baselines import RepeatUnchanged
    from pouring_env.evaluation import evaluate

    result = evaluate({"repeat": RepeatUnchanged()}, suite="val-design", n_trials=20)
    print(result.markdown())
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from pouring_env.analysis import (
    MIN_VERDICT_TRIALS,
    RESAMPLES,
    EpisodeOutcome,
    analyse,
    bootstrap_mean_ci,
    family_of,
    outcomes_frame,
    paired_against,
    per_trial_returns,
    policy_row,
    table_markdown,
    wilson_interval,
)
from pouring_env.dataset import Backend, TrialTask, map_trials
from pouring_env.fingerprint import check_policies
from pouring_env.params import PourParams
from pouring_env.pour_cache import PourCache
from pouring_env.records import SEED_SCHEME, AttemptRecord, RecordStore, read_attempts
from pouring_env.seeding import RETRY_TAG, derive_seed, stream
from pouring_env.sim.pour import SimConfig
from pouring_env.suites import Reference, Scenario, Suite, get_suite, spill_scenarios
from pouring_env.task import (
    DEFAULT_MAX_RETRIES,
    TASK_REWARD,
    FailedTrial,
    Proposal,
    RetryEpisode,
    RetryPolicy,
    Reward,
    Transition,
    is_stochastic,
)


def retry_seed(trial: int, seed: int, attempt: int) -> int:
    """The simulator seed of a retry pour: the same for every policy (common random numbers)."""
    return derive_seed(trial, seed, attempt, RETRY_TAG)


@dataclass
class Episode:
    """One policy's episode from one scenario, with the record of every attempt."""

    policy: str
    seed: int
    trial: int
    rules: RetryEpisode
    attempts: list[AttemptRecord] = field(default_factory=list)
    declined: bool = False
    first_trial: Any = field(init=False)
    """the first pour as the policy saw it at the first retry (a ``FailedTrial``)"""

    def __post_init__(self) -> None:
        self.first_trial = self.rules.failed_trial()

    @property
    def done(self) -> bool:
        return self.declined or self.rules.done

    def apply(self, rec: AttemptRecord) -> AttemptRecord:
        """Account one attempt (a decline, or a pour and its outcome); returns it with the reward
        of this version's rules (not the file's)."""
        if rec.declined:
            self.declined = True
        else:
            rec = dataclasses.replace(rec, reward=_account(self.rules, rec).reward)
        self.attempts.append(rec)
        return rec

    @property
    def episode_return(self) -> float:
        return float(sum(a.reward for a in self.attempts))

    def outcome(self) -> EpisodeOutcome:
        """What the analysis needs of this episode."""
        first = self.attempts[0] if self.attempts else None
        return EpisodeOutcome(
            policy=self.policy,
            seed=self.seed,
            trial=self.trial,
            episode_return=self.episode_return,
            first_clean=first is not None and first.clean,
            fixed=any(a.clean for a in self.attempts),
            first_change=float(first.change) if first is not None and not first.declined else 0.0,
            pours=sum(a.poured for a in self.attempts),
            declined_first=first is not None and first.declined,
            attempted=first is not None,
        )

    def return_under(self, reward: Reward) -> float:
        """The episode's return had the task used another reward: its recorded pours replayed
        through the same rules (exact for policies that do not read the reward)."""
        first = self.first_trial
        rules = RetryEpisode(
            self.rules.original,
            rv=first.rv,
            spilled=first.spilled,
            spilled_fraction=first.spilled_fraction,
            max_retries=self.rules.max_retries,
            correct=self.rules.correct,
            reward=reward,
        )
        return sum(_account(rules, rec).reward for rec in self.attempts if not rec.declined)


def _account(rules: RetryEpisode, rec: AttemptRecord) -> Transition:
    """One retry pour's record through the episode rules."""
    params = PourParams(rec.rc, rec.fu, rec.rd)
    if rec.invalid:  # a SimulationError ends the episode, as in the env
        return rules.abort(params)
    return rules.record(params, spilled=rec.spilled, spilled_fraction=rec.spilled_fraction, rv=rec.rv)


def start_episode(
    policy: str, seed: int, scenario: Scenario, max_retries: int, reward: Reward = TASK_REWARD
) -> Episode:
    """A policy's episode from a scenario (its first pour spilled), before any retry."""
    rules = RetryEpisode(
        scenario.params,
        rv=scenario.rv,
        spilled=True,
        spilled_fraction=scenario.spilled_fraction,
        max_retries=max_retries,
        reward=reward,
    )
    return Episode(policy, seed, scenario.trial, rules)


def new_episodes(
    policies: Mapping[str, RetryPolicy],
    scenarios: Sequence[Scenario],
    max_retries: int,
    seeds: int | Mapping[str, int],
    reward: Reward = TASK_REWARD,
    first_seed: int = 0,
) -> dict[tuple[str, int, int], Episode]:
    """Every (policy, seed, trial) episode, not started: a stochastic policy gets ``seeds``
    episodes per scenario (a mapping: per policy name), the others one; the harness seeds are
    ``first_seed``, ``first_seed + 1``, ... (a study that must not share retry marbles with an
    earlier one starts elsewhere)."""
    if first_seed < 0:
        raise ValueError(f"first_seed must be >= 0, got {first_seed}")
    episodes: dict[tuple[str, int, int], Episode] = {}
    for name, policy in policies.items():
        k = seeds.get(name, 1) if isinstance(seeds, Mapping) else seeds
        for seed in range(first_seed, first_seed + (k if is_stochastic(policy) else 1)):
            for sc in scenarios:
                episodes[(name, seed, sc.trial)] = start_episode(name, seed, sc, max_retries, reward)
    return episodes


def resume(episodes: Mapping[tuple[str, int, int], Episode], records: Iterable[AttemptRecord]) -> int:
    """Replay stored attempts into their episodes (in order; others ignored); returns how many."""
    n = 0
    for rec in records:
        ep = episodes.get((rec.policy, rec.seed, rec.trial))
        if ep is not None and not ep.done and rec.attempt == len(ep.attempts) + 1:
            ep.apply(rec)
            n += 1
    return n


def episodes_from_records(
    records: str | Path | Iterable[AttemptRecord],
    scenarios: Sequence[Scenario],
    max_retries: int,
    names: Sequence[str] | None = None,
) -> list[Episode]:
    """The episodes a records file holds on ``scenarios`` (of ``names``, default all), rebuilt
    without their policies: what the analysis of a finished run reads. Episodes in the order
    of the policies' first records (or of ``names``), then seed, then scenario.

    Raises:
        ValueError: an episode of the file is unfinished (its run has not ended).
    """
    recs = list(read_attempts(RecordStore(records))) if isinstance(records, str | Path) else list(records)
    by_trial = {sc.trial: sc for sc in scenarios}
    order = list(names) if names is not None else list(dict.fromkeys(r.policy for r in recs))
    seeds: dict[str, set[int]] = {}
    for r in recs:
        if r.policy in order and r.trial in by_trial:
            seeds.setdefault(r.policy, set()).add(r.seed)
    episodes: dict[tuple[str, int, int], Episode] = {}
    for name in order:
        for seed in sorted(seeds.get(name, ())):
            for sc in scenarios:
                episodes[(name, seed, sc.trial)] = start_episode(name, seed, sc, max_retries)
    resume(episodes, recs)
    unfinished = [key for key, ep in episodes.items() if not ep.done]
    if unfinished:
        raise ValueError(f"{len(unfinished)} episodes are unfinished in the records (first: {unfinished[0]})")
    return list(episodes.values())


def run_episodes(
    policies: Mapping[str, RetryPolicy],
    scenarios: Iterable[Scenario],
    *,
    max_retries: int = DEFAULT_MAX_RETRIES,
    seeds: int | Mapping[str, int] = 3,
    records: str | Path | None = None,
    workers: int | None = None,
    backend: Backend = "process",
    config: SimConfig | None = None,
    progress: bool = True,
    first_seed: int = 0,
    pours: PourCache | None = None,
) -> list[Episode]:
    """Run every policy's episodes; pours of one attempt run in parallel across episodes.

    Args:
        policies: Name -> policy.
        scenarios: Where episodes start (``Suite.scenarios``, ``spill_scenarios``).
        max_retries: Retries per episode.
        seeds: Episodes per scenario of a stochastic policy (a mapping: per policy name, 1 for
            the names it lacks); deterministic ones run once.
        records: JSON-lines file to append to and resume from (None: keep nothing); the
            policies' fingerprints go beside it (``pouring_env.fingerprint``).
        workers, backend: As for dataset generation (``pouring_env.dataset.map_trials``).
        config: Simulator settings (default: the shipped ones).
        progress: Show one progress bar (episodes finished; the retry and the pours so far).
        first_seed: The first harness seed (``new_episodes``); the retries' marbles are
            ``retry_seed(trial, seed, attempt)``.
        pours: Pours already simulated, read back instead of simulated again
            (``pouring_env.pour_cache``; None: simulate every pour).
    """
    scenarios = list(scenarios)
    config = config or SimConfig()
    episodes = new_episodes(policies, scenarios, max_retries, seeds, first_seed=first_seed)
    store = RecordStore(records) if records is not None else None
    if store is not None:
        stored = list(read_attempts(store))
        # records are reused by name: refuse those of another policy under the same name
        check_policies(store.path, policies, {r.policy for r in stored})
        resume(episodes, stored)
    todo = sum(not ep.done for ep in episodes.values())
    if store is None or todo == 0:
        return run_attempts(
            policies, episodes, max_retries, None, workers, backend, config, progress, pours=pours
        )
    with store:
        return run_attempts(
            policies, episodes, max_retries, store, workers, backend, config, progress, pours=pours
        )


def run_attempts(
    policies: Mapping[str, RetryPolicy],
    episodes: dict[tuple[str, int, int], Episode],
    max_retries: int,
    sink: RecordStore | None,
    workers: int | None,
    backend: Backend,
    config: SimConfig,
    progress: bool,
    observer: Callable[[Episode, AttemptRecord], None] | None = None,
    pours: PourCache | None = None,
) -> list[Episode]:
    """Every episode's retries, attempt by attempt (the pours of one attempt in parallel);
    ``observer`` is called after every attempt is accounted (``pouring_env.adaptation``);
    ``pours``: known pours read back (``pouring_env.pour_cache``)."""
    done = sum(ep.done for ep in episodes.values())
    bar = tqdm(total=len(episodes), initial=done, desc="episodes", unit="episode", disable=not progress)
    poured = 0

    def finished(ep: Episode) -> None:
        if ep.done:
            bar.update(1)

    for attempt in range(1, max_retries + 1):
        active = [ep for ep in episodes.values() if not ep.done and len(ep.attempts) == attempt - 1]
        if not active:
            continue
        bar.set_postfix(retry=attempt, pours=poured)
        tasks: list[TrialTask] = []
        pending: dict[int, tuple[Episode, Proposal]] = {}
        for ep in active:
            prop: Proposal = policies[ep.policy].propose(
                ep.rules.failed_trial(), stream(ep.seed, ep.trial, attempt)
            )
            if not isinstance(prop, Proposal):
                raise TypeError(
                    f"policy {ep.policy!r}: propose(trial, rng) must return a Proposal "
                    "(Proposal.change(trial, rd=...) or Proposal.none(reason), from pouring_env.task), "
                    f"got {type(prop).__name__} {prop!r:.80}"
                )
            if prop.params is None:
                rec = ep.apply(
                    AttemptRecord(
                        policy=ep.policy,
                        seed=ep.seed,
                        trial=ep.trial,
                        attempt=attempt,
                        declined=True,
                        reason=prop.reason,
                    )
                )
                if sink:
                    sink.append(rec.to_json())
                if observer is not None:
                    observer(ep, rec)
                finished(ep)
                continue
            key = len(tasks)
            params = ep.rules.retry_params(prop.params)
            tasks.append(TrialTask(key, params, retry_seed(ep.trial, ep.seed, attempt), config))
            pending[key] = (ep, prop)
        for out in (pours.map if pours is not None else map_trials)(tasks, workers, backend):
            ep, prop = pending[out["trial"]]
            assert prop.params is not None
            before = ep.rules.failed_trial()
            valid = "invalid_reason" not in out
            rec = ep.apply(
                AttemptRecord(
                    policy=ep.policy,
                    seed=ep.seed,
                    trial=ep.trial,
                    attempt=attempt,
                    declined=False,
                    invalid=not valid,
                    spilled=bool(valid and out["spilled"]),
                    rc=prop.params["rc"],
                    fu=prop.params["fu"],
                    rd=prop.params["rd"],
                    rv=float(out.get("rv", before.rv)),
                    spilled_fraction=float(out.get("spilled_fraction", float("nan"))),
                    wall_s=float(out.get("wall_time_s", float("nan"))),
                    changed=tuple(prop.changed),
                    change=ep.rules.change(PourParams.from_mapping(prop.params)),
                    predicted_spill=prop.predicted_spill,
                    reason=prop.reason,
                )
            )
            if sink:
                sink.append(rec.to_json())
            if observer is not None:
                observer(ep, rec)
            poured += 1
            bar.set_postfix(retry=attempt, pours=poured, refresh=False)
            finished(ep)
    bar.close()
    return list(episodes.values())


def predicted_against_observed(predicted: Sequence[float], spilled: Sequence[bool]) -> dict[str, Any] | None:
    """A policy's predicted spill probabilities at the pours it chose, against whether they
    spilled: their mean, and the observed rate with its Wilson interval (None: no pour)."""
    n = len(predicted)
    if n != len(spilled):
        raise ValueError(f"predicted and spilled must have the same length, got {n} and {len(spilled)}")
    if not n:
        return None
    k = int(sum(bool(x) for x in spilled))
    return {
        "pours": n,
        "mean_predicted": float(np.mean(predicted)),
        "observed": {"rate": k / n, "successes": k, "n": n, "trials": n, "ci": wilson_interval(k, n)},
    }


def decision_calibration(episodes: Iterable[Episode]) -> dict[str, Any] | None:
    """A policy's own predicted spill probability at the retries it chose, against the spills
    observed there (a model is optimistic where its decisions put it: the optimizer's curse);
    None when it predicts nothing (``predicted_against_observed``)."""
    pours = [a for ep in episodes for a in ep.attempts if not a.declined and a.predicted_spill is not None]
    return predicted_against_observed([a.predicted_spill for a in pours], [not a.clean for a in pours])  # type: ignore[misc]


def outcomes(episodes: Iterable[Episode]) -> pd.DataFrame:
    """The episodes' outcomes as the analysis's table (``pouring_env.analysis.OUTCOME_COLUMNS``)."""
    return outcomes_frame(ep.outcome() for ep in episodes)


@dataclass
class Evaluation:
    """What ``evaluate`` measured, and how it compares with the suite's published rows.

    Attributes:
        suite: The suite run.
        trials: The scenarios' trials (the suite's, or the first ``n_trials``).
        episodes: Every episode, with its attempts.
        stats: The evaluated policies' rows (``pouring_env.analysis.analyse``), with paired
            differences between them.
        published: The published policies' rows on the same trials (None when the suite ships
            no reference).
        versus_published: Evaluated policy -> published policy -> its paired difference (the
            evaluated one minus the published one).
    """

    suite: Suite
    trials: list[int]
    episodes: list[Episode]
    stats: dict[str, Any]
    published: dict[str, Any] | None = None
    versus_published: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return [n for n in self.stats if not n.startswith("_")]

    def outcomes(self) -> pd.DataFrame:
        return outcomes(self.episodes)

    def to_json(self) -> dict[str, Any]:
        return {
            "suite": self.suite.name,
            "max_retries": self.suite.max_retries,
            "trials": len(self.trials),
            "full_suite": self.published is not None and self.published.get("_full_suite", False),
            "verdicts": self.verdicts,
            "policies": self.stats,
            "published": self.published,
            "versus_published": self.versus_published,
        }

    @property
    def verdicts(self) -> bool:
        """Whether the sample is large enough for wins/loses (``MIN_VERDICT_TRIALS`` scenarios)."""
        return len(self.trials) >= MIN_VERDICT_TRIALS

    def markdown(self, against: str | None = None, rows: Sequence[str] | str | None = None) -> str:
        """The evaluated rows inside the published table, best mean return first; the difference
        column is ``against`` (default: the first evaluated policy) minus each row.

        Args:
            against: The evaluated policy the differences are of.
            rows: The published rows shown: None for the best of each family (``FAMILIES``),
                ``"all"`` for every one, or a list of names.

        Raises:
            ValueError: ``against`` is not an evaluated policy, or ``rows`` names an unknown row.
        """
        k = self.suite.max_retries
        mine = against or self.names[0]
        if mine not in self.names:
            raise ValueError(f"against must be one of the evaluated policies {self.names}, got {mine!r}")
        table: dict[str, Any] = {n: self.stats[n] for n in self.names}
        diffs: dict[str, Any] = {n: d for n, d in self.stats[mine]["paired"].items()}
        published = {
            n: s for n, s in (self.published or {}).items() if not n.startswith("_") and n not in table
        }
        shown = self._published_shown(published, rows)
        for n in shown:
            table[f"{n} (published)"] = published[n]
            if n in self.versus_published.get(mine, {}):
                diffs[f"{n} (published)"] = self.versus_published[mine][n]
        head = (
            f"{self.suite.name}: {len(self.trials)} spill scenarios, up to {k} retries "
            f"(the suite: {self.suite.description})\n\n"
        )
        if published and len(shown) < len(published):
            head += (
                f"Published rows: the best of each family ({len(shown)} of {len(published)}; "
                "all of them: --rows all).\n\n"
            )
        if not self.verdicts:
            head += (
                f"Only {len(self.trials)} scenarios (under {MIN_VERDICT_TRIALS}): the intervals are "
                "printed, but no wins/loses verdict; the sample is too small for one.\n\n"
            )
        return head + table_markdown(table, k, mine, diffs, verdicts=self.verdicts)

    @staticmethod
    def _published_shown(published: Mapping[str, Any], rows: Sequence[str] | str | None) -> list[str]:
        if rows == "all":
            return list(published)
        if rows is not None and not isinstance(rows, str):
            unknown = [n for n in rows if n not in published]
            if unknown:
                raise ValueError(
                    f"rows must be published rows of the suite {sorted(published)}, got {unknown}"
                )
            return list(rows)
        if isinstance(rows, str):
            raise ValueError(f"rows must be None, 'all' or a list of published rows, got {rows!r}")
        best: dict[str, str] = {}
        for n in sorted(published, key=lambda n: -published[n]["mean_return"]):
            best.setdefault(family_of(n), n)
        return list(best.values())


def published_rows(
    reference: Reference, trials: Sequence[int], max_retries: int, resamples: int = RESAMPLES
) -> dict[str, Any]:
    """The published policies' rows on ``trials``: the published numbers themselves on the whole
    suite, else recomputed from the published records on those trials (each return's bootstrap
    with its own generator, seeded by the policy's name)."""
    if list(trials) == list(reference.summary["trials"]):
        rows = {
            n: {k: v for k, v in s.items() if k != "paired"} for n, s in reference.summary["policies"].items()
        }
        return {**rows, "_full_suite": True}
    table = reference.outcomes[reference.outcomes["trial"].isin(set(trials))]
    out: dict[str, Any] = {"_full_suite": False}
    for n in reference.names:
        r = per_trial_returns(table, n, trials)
        rng = np.random.default_rng([0, zlib.crc32(n.encode())])
        rows_n = table[table["policy"] == n]
        out[n] = {"mean_return": float(r.mean()), "return_ci": bootstrap_mean_ci(r, rng, resamples)}
        out[n].update(policy_row(rows_n, max_retries))
    return out


def evaluate(
    policies: Mapping[str, RetryPolicy],
    suite: str | Suite = "val-design",
    *,
    n_trials: int | None = None,
    records: str | Path | None = None,
    workers: int | None = None,
    backend: Backend = "process",
    progress: bool = True,
    compare: bool = True,
    resamples: int = RESAMPLES,
    world: str | None = None,
) -> Evaluation:
    """Run policies on a suite and analyse them as the benchmark does, beside its published rows.

    Args:
        policies: Name -> policy (``RetryPolicy``).
        suite: A suite name (``pouring_env.suites.SUITES``) or a ``Suite``.
        n_trials: Only the suite's first ``n_trials`` scenarios (a quick check; the published
            rows are then recomputed on those too).
        records: JSON-lines file of the attempts, appended to and resumed from.
        workers, backend: Where the pours run (``pouring_env.dataset.map_trials``).
        progress: Progress bars.
        compare: Pair each policy with the suite's published rows (common random numbers).
        resamples: Bootstrap resamples.
        world: Run the suite in a shifted world (``Suite.in_world``: that world's spills,
            simulated there; no published rows).

    Raises:
        ValueError: an unknown suite, or ``n_trials`` out of range.
        PolicyChanged: ``records`` holds another policy's records under one of these names.
    """
    if not policies:
        raise ValueError("policies must name at least one policy")
    suite = get_suite(suite, world)
    scenarios = suite.scenarios(n_trials)
    episodes = run_episodes(
        policies,
        scenarios,
        max_retries=suite.max_retries,
        seeds=suite.seeds,
        records=records,
        workers=workers,
        backend=backend,
        config=suite.config(),
        progress=progress,
    )
    trials = [sc.trial for sc in scenarios]
    table = outcomes(episodes)
    stats = analyse(table, list(policies), trials, suite.max_retries, resamples=resamples)
    result = Evaluation(suite, trials, episodes, stats)
    reference = suite.reference() if compare else None
    if reference is not None:
        result.published = published_rows(reference, trials, suite.max_retries, resamples)
        result.versus_published = {
            n: paired_against(table, n, reference.outcomes, reference.names, trials, resamples=resamples)
            for n in policies
        }
    return result


def build_reference(
    suite: str | Suite,
    records: str | Path,
    names: Sequence[str] | None = None,
    *,
    out_dir: Path | None = None,
    source: Mapping[str, Any] | None = None,
    decisions: Sequence[str] = (),
    families: Mapping[str, tuple[str, ...]] | None = None,
    resamples: int = RESAMPLES,
) -> Reference:
    """Write a suite's reference (what ``Suite.reference`` loads) from a finished run's records:
    the episode outcomes of ``names`` (default: every policy of the file) on the whole suite, and
    their rows (``analyse``, seed 0, in ``names`` order: the same numbers as the run's own
    results from the same records), with the decision rule for each agent of ``decisions``.

    Raises:
        ValueError: a policy's episodes are unfinished, or missing on some scenarios.
    """
    from pouring_env.analysis import decide
    from pouring_env.paths import REFERENCE_DIR
    from pouring_env.suites import load_reference, reference_paths

    suite = get_suite(suite)
    scenarios = suite.scenarios()
    episodes = episodes_from_records(records, scenarios, suite.max_retries, names)
    table = outcomes(episodes)
    order = list(names) if names is not None else list(dict.fromkeys(table["policy"]))
    trials = [sc.trial for sc in scenarios]
    stats = analyse(table, order, trials, suite.max_retries, resamples=resamples)
    summary: dict[str, Any] = {
        "suite": suite.name,
        "max_retries": suite.max_retries,
        "trials": trials,
        "resamples": resamples,
        "source": dict(source or {}),
        "policies": stats,
        "decisions": {agent: decide(stats, agent, dict(families or {})) for agent in decisions},
    }
    folder = out_dir or REFERENCE_DIR
    folder.mkdir(parents=True, exist_ok=True)
    table_path, summary_path = reference_paths(suite.name, folder)
    table.to_parquet(table_path, index=False)
    summary_path.write_text(json.dumps(summary, indent=1, default=float) + "\n")
    load_reference.cache_clear()
    return Reference(suite.name, table, summary)


def proposal_latency_ms(policy: RetryPolicy, trials: list[FailedTrial], n: int = 20) -> float:
    """Median wall time of one proposal (no simulation, one torch thread when torch is loaded),
    over up to ``n`` distinct trials; the first call warms up and is not counted."""
    unique = list(dict.fromkeys(trials))[:n]
    rng = np.random.default_rng(0)
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None else None
    if torch is not None:
        torch.set_num_threads(1)  # one thread per timing: comparable on a loaded machine
    times = []
    try:
        for trial in [unique[0], *unique] if unique else []:
            t0 = time.perf_counter()
            policy.propose(trial, rng)
            times.append(time.perf_counter() - t0)
    finally:
        if torch is not None:
            torch.set_num_threads(threads)
    return float(np.median(times[1:]) * 1e3) if times else float("nan")


__all__ = [
    "SEED_SCHEME",
    "Episode",
    "Evaluation",
    "Scenario",
    "bootstrap_mean_ci",
    "build_reference",
    "decision_calibration",
    "episodes_from_records",
    "evaluate",
    "outcomes",
    "proposal_latency_ms",
    "retry_seed",
    "run_episodes",
    "spill_scenarios",
    "wilson_interval",
]
