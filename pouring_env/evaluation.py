"""The evaluation harness: any ``RetryPolicy`` against the simulator on a set of spill trials.

Every retry is judged by running the simulator, never by a learned model. For each policy and
seed, each spill trial is an episode whose rules are ``pouring_env.task.RetryEpisode`` (the same
rules as ``PouringSpill-v0``): the policy proposes retry parameters from the failed trial, the
pour is simulated, and on another spill the policy proposes again from the new outcome, up to
``max_retries``. The env cannot decline a step; here a policy that declines (a proposal without
parameters) ends its episode as a failure, and a decline at the first retry counts against its
coverage.

The simulator seed of a retry depends only on (trial, seed, attempt)
(``pouring_env.seeding.derive_seed``): every policy faces the same marble arrangements (common
random numbers). Stochastic policies (``stochastic = True``) run once per seed, the others once.
With ``records`` given, every proposal and pour is appended to that JSONL file as it finishes,
so a killed run continues where it stopped when called again with the same file.

Example::

    from pouring_env.evaluation import evaluate
    results = evaluate({"mine": MyPolicy()}, dataset="data/test", n_trials=20, max_retries=3)
    print(results["mine"]["first_retry_success"])
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from tqdm.auto import tqdm

from pouring_env.dataset import Backend, TrialTask, load_dataset, map_trials
from pouring_env.params import PourParams
from pouring_env.seeding import RETRY_TAG, derive_seed, stream
from pouring_env.sim import SimConfig
from pouring_env.task import (
    DEFAULT_MAX_RETRIES,
    FailedTrial,
    Proposal,
    RetryEpisode,
    RetryPolicy,
    Transition,
    is_stochastic,
)

SEED_SCHEME: Final = 2
"""Version of the retry-seed derivation written into every record (1: before
``pouring_env.seeding``, sha256 of "trial/seed/attempt"); records of another scheme are refused."""


def wilson_interval(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a proportion (well behaved near 0 and 1); ``successes`` may
    be fractional (a rate averaged over seeds, times ``n``)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return (float(max(0.0, centre - half)), float(min(1.0, centre + half)))


def bootstrap_mean_ci(
    values: np.ndarray, rng: np.random.Generator, resamples: int = 2000
) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the mean."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return (float("nan"), float("nan"))
    idx = rng.integers(0, values.size, size=(resamples, values.size))
    means = values[idx].mean(axis=1)
    return (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


@dataclass(frozen=True, slots=True)
class Scenario:
    """A first pour that spilled: where an episode starts."""

    trial: int
    params: PourParams
    rv: float
    spilled_fraction: float


def spill_scenarios(dataset: str | Path, n_trials: int, skip: int = 0) -> list[Scenario]:
    """The spill trials of a dataset by trial index, ``skip`` first, then ``n_trials``."""
    if n_trials < 1 or skip < 0:
        raise ValueError(f"n_trials must be >= 1 and skip >= 0, got {n_trials} and {skip}")
    df = load_dataset(Path(dataset))
    spills = df[df["spilled"]].sort_values("trial").iloc[skip : skip + n_trials]
    return [
        Scenario(int(r.trial), PourParams(r.rc, r.fu, r.rd), float(r.rv), float(r.spilled_fraction))
        for r in spills.itertuples()
    ]


@dataclass
class Episode:
    """One policy's episode from one scenario, with the record of every attempt."""

    policy: str
    seed: int
    trial: int
    rules: RetryEpisode
    attempts: list[dict[str, Any]] = field(default_factory=list)
    declined: bool = False
    first_trial: FailedTrial = field(init=False)
    """the first pour as the policy saw it at the first retry"""

    def __post_init__(self) -> None:
        self.first_trial = self.rules.failed_trial()

    @property
    def done(self) -> bool:
        return self.declined or self.rules.done

    def apply(self, rec: dict[str, Any]) -> None:
        """Account one attempt's record (a decline, or a pour and its outcome)."""
        self.attempts.append(rec)
        if rec["declined"]:
            self.declined = True
            return
        rec["reward"] = _account(self.rules, rec).reward  # from this version's rules, not the file

    def return_under(self, change_cost: float, pour_cost: float) -> float:
        """The episode's return had the reward used other costs: its recorded pours replayed
        through the same rules (exact for policies that do not read the reward)."""
        first = self.first_trial
        rules = RetryEpisode(
            self.rules.original,
            rv=first.rv,
            spilled=first.spilled,
            spilled_fraction=first.spilled_fraction,
            max_retries=self.rules.max_retries,
            correct=self.rules.correct,
            change_cost=change_cost,
            pour_cost=pour_cost,
        )
        return sum(_account(rules, rec).reward for rec in self.attempts if not rec["declined"])


def _account(rules: RetryEpisode, rec: dict[str, Any]) -> Transition:
    """One retry pour's record through the episode rules."""
    params = PourParams(rec["rc"], rec["fu"], rec["rd"])
    if rec.get("invalid", False):  # a SimulationError ends the episode, as in the env
        return rules.abort(params)
    return rules.record(
        params, spilled=not rec["success"], spilled_fraction=rec["spilled_fraction"], rv=rec["rv"]
    )


def retry_seed(trial: int, seed: int, attempt: int) -> int:
    """The simulator seed of a retry pour: the same for every policy (common random numbers)."""
    return derive_seed(trial, seed, attempt, RETRY_TAG)


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The records of a JSONL file appended to as work finishes (none if it does not exist); a
    line cut by a kill is skipped, so its work is simply redone."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def _load_records(path: Path) -> list[dict[str, Any]]:
    out = read_jsonl(path)
    for rec in out:
        if rec.get("seed_scheme", 1) != SEED_SCHEME:
            raise ValueError(
                f"{path} holds records of seed scheme {rec.get('seed_scheme', 1)}, this version "
                f"writes {SEED_SCHEME}: the marble arrangements differ, so they cannot be resumed; "
                "use another records file (or out_dir)"
            )
    return out


def run_episodes(
    policies: Mapping[str, RetryPolicy],
    scenarios: Iterable[Scenario],
    *,
    max_retries: int = DEFAULT_MAX_RETRIES,
    seeds: int = 3,
    records: str | Path | None = None,
    workers: int | None = None,
    backend: Backend = "process",
    config: SimConfig | None = None,
    progress: bool = True,
) -> list[Episode]:
    """Run every policy's episodes; pours of one attempt run in parallel across episodes.

    Args:
        policies: Name -> policy.
        scenarios: Where episodes start (``spill_scenarios``).
        max_retries: Retries per episode.
        seeds: Episodes per scenario for a stochastic policy (deterministic ones run once).
        records: JSONL file to append to and resume from (None: keep nothing).
        workers, backend: As for dataset generation (``pouring_env.dataset.map_trials``).
        config: Simulator settings (default: the shipped ones).
    """
    scenarios = list(scenarios)
    config = config or SimConfig()
    episodes: dict[tuple[str, int, int], Episode] = {}
    for name, policy in policies.items():
        for seed in range(seeds if is_stochastic(policy) else 1):
            for sc in scenarios:
                rules = RetryEpisode(
                    sc.params,
                    rv=sc.rv,
                    spilled=True,
                    spilled_fraction=sc.spilled_fraction,
                    max_retries=max_retries,
                )
                episodes[(name, seed, sc.trial)] = Episode(name, seed, sc.trial, rules)
    path = Path(records) if records is not None else None
    for rec in _load_records(path) if path is not None else []:  # resume
        ep = episodes.get((rec["policy"], rec["seed"], rec["trial"]))
        if ep is not None and not ep.done and rec["attempt"] == len(ep.attempts) + 1:
            ep.apply(rec)

    sink = path.open("a") if path is not None else None
    try:
        for attempt in range(1, max_retries + 1):
            active = [ep for ep in episodes.values() if not ep.done and len(ep.attempts) == attempt - 1]
            if not active:
                continue
            tasks: list[TrialTask] = []
            pending: dict[int, tuple[Episode, dict[str, Any], Proposal]] = {}
            for ep in active:
                trial = ep.rules.failed_trial()
                prop: Proposal = policies[ep.policy].propose(trial, stream(ep.seed, ep.trial, attempt))
                base = {
                    "policy": ep.policy,
                    "seed": ep.seed,
                    "trial": ep.trial,
                    "attempt": attempt,
                    "seed_scheme": SEED_SCHEME,
                }
                if prop.params is None:
                    rec = {**base, "declined": True, "success": False, "reason": prop.reason}
                    ep.apply(rec)
                    if sink:
                        sink.write(json.dumps(rec) + "\n")
                    continue
                key = len(tasks)
                params = ep.rules.retry_params(prop.params)
                tasks.append(TrialTask(key, params, retry_seed(ep.trial, ep.seed, attempt), config))
                pending[key] = (ep, base, prop)
            if sink:
                sink.flush()
            bar = tqdm(total=len(tasks), desc=f"retry {attempt}", unit="pour", disable=not progress)
            for out in map_trials(tasks, workers, backend):
                ep, base, prop = pending[out["trial"]]
                assert prop.params is not None
                before = ep.rules.failed_trial()
                valid = "invalid_reason" not in out
                rec = {
                    **base,
                    "declined": False,
                    "invalid": not valid,
                    "success": bool(valid and not out["spilled"]),
                    "rc": prop.params["rc"],
                    "fu": prop.params["fu"],
                    "rd": prop.params["rd"],
                    "rv": float(out.get("rv", before.rv)),
                    "spilled_fraction": float(out.get("spilled_fraction", float("nan"))),
                    "wall_s": float(out.get("wall_time_s", float("nan"))),
                    "changed": list(prop.changed),
                    # D, the reward's change: summed over RC, FU, RD, against the episode's first pour
                    "change": ep.rules.change(PourParams.from_mapping(prop.params)),
                    "predicted_spill": prop.predicted_spill,
                    "reason": prop.reason,
                }
                ep.apply(rec)
                if sink:
                    sink.write(json.dumps(rec) + "\n")
                    sink.flush()
                bar.update(1)
            bar.close()
    finally:
        if sink:
            sink.close()
    return list(episodes.values())


def _measured(attempt: dict[str, Any]) -> bool:
    return bool(np.isfinite(attempt.get("wall_s", np.nan)))


def summarize(
    episodes: list[Episode], max_retries: int, names: Iterable[str] | None = None
) -> dict[str, Any]:
    """Metrics per policy: coverage, success within k, first-retry success (95% bootstrap
    intervals), the mean normalized change of the first retry (sum over RC, FU, RD), the mean
    episode return under the episode's reward, simulator calls and the pours' wall time."""
    rng = np.random.default_rng(0)
    names = list(names) if names is not None else list(dict.fromkeys(ep.policy for ep in episodes))
    results: dict[str, Any] = {}
    for name in names:
        eps = [ep for ep in episodes if ep.policy == name]
        if not eps:
            continue
        first = [ep.attempts[0] if ep.attempts else None for ep in eps]
        covered = np.array([a is not None and not a["declined"] for a in first], dtype=float)
        success_k = {}
        for k in range(1, max_retries + 1):
            s = np.array([any(a["success"] for a in ep.attempts[:k]) for ep in eps], dtype=float)
            success_k[k] = {"rate": float(s.mean()), "ci": bootstrap_mean_ci(s, rng)}
        first_ok = np.array([a is not None and a["success"] for a in first], dtype=float)
        given = first_ok[covered == 1]
        changes = np.array([a["change"] for a in first if a is not None and not a["declined"]])
        poured = [a for ep in eps for a in ep.attempts if not a["declined"]]
        returns = np.array([sum(a.get("reward", 0.0) for a in ep.attempts) for ep in eps])
        results[name] = {
            "episodes": len(eps),
            "coverage": {"rate": float(covered.mean()), "ci": bootstrap_mean_ci(covered, rng)},
            "first_retry_success": {"rate": float(first_ok.mean()), "ci": bootstrap_mean_ci(first_ok, rng)},
            "first_retry_success_given_proposal": float(given.mean()) if given.size else None,
            "success_within_k": success_k,
            "mean_normalized_change": float(changes.mean()) if changes.size else None,
            "mean_return": float(returns.mean()),
            "simulator_calls_evaluation": len(poured),
            "pours_wall_s": sum(a["wall_s"] for a in poured if _measured(a)),
            "pours_unmeasured": sum(1 for a in poured if not _measured(a)),
            "proposals": sum(len(ep.attempts) for ep in eps),
        }
    return results


def evaluate(
    policies: Mapping[str, RetryPolicy],
    dataset: str | Path = "data/test",
    n_trials: int = 100,
    skip: int = 0,
    max_retries: int = DEFAULT_MAX_RETRIES,
    seeds: int = 3,
    records: str | Path | None = None,
    workers: int | None = None,
    backend: Backend = "process",
    progress: bool = True,
) -> dict[str, Any]:
    """Run the policies on the first ``n_trials`` spill trials of ``dataset`` (after ``skip``)
    and return ``summarize``'s metrics per policy name."""
    scenarios = spill_scenarios(dataset, n_trials, skip)
    episodes = run_episodes(
        policies,
        scenarios,
        max_retries=max_retries,
        seeds=seeds,
        records=records,
        workers=workers,
        backend=backend,
        progress=progress,
    )
    return summarize(episodes, max_retries, policies)
