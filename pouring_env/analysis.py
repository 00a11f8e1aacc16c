"""The benchmark's analysis, defined once: what every evaluation, study and published table
reports.

An episode's outcome is reduced to a few numbers (``episode_outcomes``); a policy's row is
computed from those over the suite's scenarios:

* ``mean_return``: the episode return (the task's reward summed over the retries), a stochastic
  policy's seeds averaged inside a scenario, then the mean over scenarios; ``return_ci``: 95%
  percentile bootstrap over scenarios.
* ``paired``: against every other policy, the mean over scenarios of the difference of the two
  per-scenario returns (common random numbers: both faced the same marble arrangements), with its
  bootstrap interval over scenarios.
* ``first_retry_success``, ``success_within_<k>``, ``later_retry_success`` (episodes whose first
  retry did not fix the spill): counts over episodes, 95% Wilson intervals over scenarios (a
  stochastic policy's seeds averaged inside a scenario: they are not independent draws of it).
* ``mean_first_retry_change_D``, ``mean_pours``, ``declined_first``.

``decide`` is the protocol's decision rule on these rows.
"""

from __future__ import annotations

import itertools
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import pandas as pd

RESAMPLES: Final = 10_000
"""bootstrap resamples of the returns and paired differences """
OUTCOME_COLUMNS: Final = (
    "policy",
    "seed",
    "trial",
    "episode_return",
    "first_clean",
    "fixed",
    "first_change",
    "pours",
    "declined_first",
    "attempted",
)
"""The columns of an episode-outcome table (``episode_outcomes``), one row per episode."""


FAMILIES: Final = {
    "causal (paper, v1)": ("causal-rd", "causal-fu", "causal-rc", "causal-joint"),
    "search": ("bfs", "greedy-rc", "greedy-v2"),
    "model-free": ("random", "repeat", "corner", "give-up"),
    "RL": ("rl-",),
    "agent v2 with actual causation": ("causal-v2",),
    "black-box planner": ("blackbox-",),
}
"""Policy families of the sealed benchmark's decision rule, by name prefix (the first match wins;
the protocol's four, then ``causal-v2`` for a decision about another agent, then greedy-v2's
planner on a model that ignores the DAG)."""


MIN_VERDICT_TRIALS: Final = 30
"""Fewer spill scenarios than this: the tables print intervals but no wins/loses verdict (a
handful of scenarios can put an interval on either side of 0 by luck of the draw)."""


def wilson_interval(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a proportion (well behaved near 0 and 1, never of zero width
    for n > 0); ``successes`` may be fractional (a rate averaged over seeds, times ``n``)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return (float(max(0.0, centre - half)), float(min(1.0, centre + half)))


SPILL_CURVE_BINS: Final[dict[str, list[float]]] = {
    "rc": [0.5, 0.8, 1.0, 1.2, 1.5, 2.0],
    "fu": [0.3, 0.5, 0.6, 0.7, 0.8, 1.0],
    "rd": [0.5, 0.8, 0.9, 1.0, 1.1, 1.5],
    "rv": [0.0, 0.5, 0.75, 1.0, 1.25, 2.0],
}
"""Bins of the binned spill curves P(S | X in bin): the simulator's convergence check and the
worlds' shift curves."""


def calibration_scores(p: np.ndarray, y: np.ndarray, bins: int = 10) -> dict[str, Any]:
    """How well predicted probabilities ``p`` match binary outcomes ``y``: the Brier score, the
    expected calibration error over ``bins`` equal-width bins, the log loss (``p`` clipped to
    [1e-6, 1 - 1e-6]) and the reliability curve (per bin: its pours, mean prediction, observed
    rate with a Wilson interval). The one definition of these metrics in the package."""
    p = np.asarray(p, dtype=float)
    y = np.asarray(y, dtype=float)
    p = np.clip(p, 1e-6, 1 - 1e-6)
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(p, edges) - 1, 0, bins - 1)
    ece, curve = 0.0, []
    for b in range(bins):
        m = idx == b
        if m.any():
            ece += m.mean() * abs(p[m].mean() - y[m].mean())
            k = int(y[m].sum())
            curve.append(
                {
                    "bin": [float(edges[b]), float(edges[b + 1])],
                    "n": int(m.sum()),
                    "predicted": float(p[m].mean()),
                    "observed": float(y[m].mean()),
                    "ci": wilson_interval(k, int(m.sum())),
                }
            )
    return {
        "brier": float(np.mean((p - y) ** 2)),
        "ece": float(ece),
        "log_loss": float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p))),
        "reliability": curve,
    }


def bin_masks(values: np.ndarray, edges: Sequence[float]) -> Iterator[tuple[str, np.ndarray]]:
    """Each bin of ``edges`` as its label and the mask of ``values`` inside it (bins closed on the
    left, the last one on both sides)."""
    for lo, hi in itertools.pairwise(edges):
        last = hi == edges[-1]
        yield (
            f"[{lo}, {hi}{']' if last else ')'}",
            (values >= lo) & ((values <= hi) if last else (values < hi)),
        )


def spill_rate(spilled: np.ndarray) -> dict[str, Any]:
    """A spill rate with its Wilson interval."""
    k, n = int(np.sum(spilled)), len(spilled)
    return {"n": n, "p": k / n if n else float("nan"), "ci": list(wilson_interval(k, n))}


def binned_rates(df: pd.DataFrame, column: str, edges: Sequence[float]) -> list[dict[str, Any]]:
    """P(S | column in bin) per bin of ``edges`` (``bin_masks``), with Wilson intervals."""
    x, s = df[column].to_numpy(dtype=float), df["spilled"].to_numpy(dtype=bool)
    return [
        {"bin": [lo, hi], **spill_rate(s[inside])}
        for (lo, hi), (_, inside) in zip(itertools.pairwise(edges), bin_masks(x, edges), strict=True)
    ]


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
class EpisodeOutcome:
    """What the analysis needs of one episode."""

    policy: str
    seed: int
    trial: int
    episode_return: float
    first_clean: bool
    """the first retry was poured and did not spill"""
    fixed: bool
    """some retry was poured and did not spill"""
    first_change: float
    """D of the first retry (0 when it was declined)"""
    pours: int
    declined_first: bool
    attempted: bool
    """the episode has at least one attempt"""


def outcomes_frame(outcomes: Iterable[EpisodeOutcome]) -> pd.DataFrame:
    """Episode outcomes as a table (``OUTCOME_COLUMNS``), in the given order."""
    rows = [
        (
            o.policy,
            o.seed,
            o.trial,
            o.episode_return,
            o.first_clean,
            o.fixed,
            o.first_change,
            o.pours,
            o.declined_first,
            o.attempted,
        )
        for o in outcomes
    ]
    return pd.DataFrame(rows, columns=list(OUTCOME_COLUMNS))


def _per_trial(rows: pd.DataFrame, column: str) -> dict[int, float]:
    """``column`` averaged over a policy's seeds, per trial (trials in order of appearance)."""
    by_trial: dict[int, list[float]] = {}
    for t, v in zip(rows["trial"].to_numpy(), rows[column].to_numpy(dtype=float), strict=True):
        by_trial.setdefault(int(t), []).append(float(v))
    return {t: float(np.mean(v)) for t, v in by_trial.items()}


def _proportion(rows: pd.DataFrame, column: str) -> dict[str, Any]:
    """Episodes with ``column`` true, with the Wilson interval over trials (seeds averaged)."""
    x = rows[column].to_numpy(dtype=float)
    k, n = round(float(x.sum())), len(x)
    rates = np.asarray(list(_per_trial(rows, column).values()), dtype=float)
    m = len(rates)
    return {
        "rate": float(x.mean()) if n else float("nan"),
        "successes": k,
        "n": n,
        "trials": m,
        "ci": wilson_interval(float(rates.sum()), m),
    }


def policy_row(rows: pd.DataFrame, max_retries: int) -> dict[str, Any]:
    """A policy's metrics other than the bootstrap ones, from its episode outcomes."""
    failed = rows[rows["attempted"] & ~rows["first_clean"]]
    return {
        "first_retry_success": _proportion(rows, "first_clean"),
        f"success_within_{max_retries}": _proportion(rows, "fixed"),
        "later_retry_success": _proportion(failed, "fixed"),
        "mean_first_retry_change_D": float(rows["first_change"].to_numpy(dtype=float).mean()),
        "mean_pours": float(rows["pours"].to_numpy(dtype=float).mean()),
        "declined_first": int(rows["declined_first"].sum()),
    }


def per_trial_returns(table: pd.DataFrame, name: str, trials: Sequence[int]) -> np.ndarray:
    """A policy's return per trial of ``trials``, its seeds averaged inside a trial.

    Raises:
        ValueError: the policy has no episode on some of the trials.
    """
    ret = _per_trial(table[table["policy"] == name], "episode_return")
    missing = [t for t in trials if t not in ret]
    if missing:
        raise ValueError(f"{name} has no episode on {len(missing)} trials (first: {missing[:3]})")
    return np.array([ret[t] for t in trials])


def analyse(
    table: pd.DataFrame,
    names: Sequence[str],
    trials: Sequence[int],
    max_retries: int,
    *,
    reference: str | None = None,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> dict[str, Any]:
    """The rows of ``names`` (module docstring), with paired differences between every two.

    One generator seeded ``seed`` draws every bootstrap in a fixed order (policy by policy: its
    return, then its difference to each other policy in ``names`` order), so the same records and
    names give the same numbers.

    Args:
        table: Episode outcomes (``outcomes_frame``; ``Evaluation.outcomes``).
        names: Policies to analyse, in order.
        trials: The scenarios (trial indices) over which to average and resample.
        max_retries: Retries per episode (names the ``success_within_<k>`` metric).
        reference: Recorded as ``_reference`` (the policy a table reports differences against).
        seed, resamples: Of the bootstrap.
    """
    rng = np.random.default_rng(seed)
    ret = {n: per_trial_returns(table, n, trials) for n in names}
    out: dict[str, Any] = {}
    for n in names:
        r = ret[n]
        out[n] = {
            "mean_return": float(r.mean()),
            "return_ci": bootstrap_mean_ci(r, rng, resamples),
            **policy_row(table[table["policy"] == n], max_retries),
            "paired": {},
        }
        for other in names:
            if other == n:
                continue
            d = r - ret[other]
            out[n]["paired"][other] = {"mean": float(d.mean()), "ci": bootstrap_mean_ci(d, rng, resamples)}
    if reference is not None:
        out["_reference"] = reference
    return out


def paired_against(
    table: pd.DataFrame,
    name: str,
    others: pd.DataFrame,
    other_names: Sequence[str],
    trials: Sequence[int],
    *,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> dict[str, dict[str, Any]]:
    """``name``'s paired return differences (it minus each of ``other_names``, whose episodes are
    in ``others``, e.g. a suite's published records) over ``trials``. Each difference has its own
    generator, seeded by ``seed`` and the other policy's name, so it does not depend on which
    other rows are compared."""
    mine = per_trial_returns(table, name, trials)
    out = {}
    for other in other_names:
        rng = np.random.default_rng([seed, zlib.crc32(other.encode())])
        d = mine - per_trial_returns(others, other, trials)
        out[other] = {"mean": float(d.mean()), "ci": bootstrap_mean_ci(d, rng, resamples)}
    return out


def interval_text(ci: Sequence[float]) -> str:
    """A 95% interval as the tables print it: ``+0.012 to +0.034``."""
    return f"{ci[0]:+.3f} to {ci[1]:+.3f}"


def estimate_text(mean: float, ci: Sequence[float]) -> str:
    """An estimate with its 95% interval as the tables print it: ``+0.023 (+0.012 to +0.034)``."""
    return f"{mean:+.3f} ({interval_text(ci)})"


def verdict(ci: Sequence[float]) -> str:
    """A paired difference's verdict: "wins" when its 95% interval lies above 0, "loses" when
    below, "ties" otherwise."""
    lo, hi = ci
    return "wins" if lo > 0 else "loses" if hi < 0 else "ties"


def decide(
    stats: dict[str, Any], agent: str, families: dict[str, tuple[str, ...]] | None = None
) -> dict[str, Any]:
    """The protocol's decision rule: against each policy X, ``agent`` wins when the 95% interval
    of its paired return difference lies above 0, loses when it lies below, ties otherwise; the
    headline is "wins" (against all), "loses to ..." (any) or "ties with ..."; the same per family
    (name prefixes; names matching none are "other")."""
    against = {other: verdict(d["ci"]) for other, d in stats[agent]["paired"].items()}

    def headline(names: list[str]) -> str:
        outcomes = {against[n] for n in names}
        if not names:
            return "none run"
        if "loses" in outcomes:
            return "loses to " + ", ".join(n for n in names if against[n] == "loses")
        if outcomes == {"wins"}:
            return "wins"
        return "ties with " + ", ".join(n for n in names if against[n] == "ties")

    def family(name: str) -> str:
        for fam, prefixes in (families or {}).items():
            if any(name.startswith(p) for p in prefixes):
                return fam
        return "other"

    by_family: dict[str, list[str]] = {}
    for other in against:
        by_family.setdefault(family(other), []).append(other)
    return {
        "agent": agent,
        "against": against,
        "verdict": headline(list(against)),
        "by_family": {fam: headline(names) for fam, names in by_family.items()},
    }


def family_of(name: str, families: Mapping[str, tuple[str, ...]] = FAMILIES) -> str:
    """The family of a policy name (``FAMILIES``' prefixes, the first match; else "other")."""
    for fam, prefixes in families.items():
        if any(name.startswith(p) for p in prefixes):
            return fam
    return "other"


def ranked(stats: dict[str, Any]) -> list[str]:
    """The policies of ``stats`` (keys starting with "_" are metadata), best mean return first."""
    return sorted((n for n in stats if not n.startswith("_")), key=lambda n: -stats[n]["mean_return"])


Column = Callable[[dict[str, Any]], str]


def row_markdown(
    name: str,
    s: dict[str, Any],
    max_retries: int,
    paired: dict[str, Any] | None,
    extra: Mapping[str, Column] | None = None,
    verdicts: bool = True,
) -> str:
    """One policy's line of the results table (``table_markdown``); ``verdicts=False``: the
    paired interval without its wins/ties/loses word (too small a sample)."""
    fr, wk = s["first_retry_success"], s[f"success_within_{max_retries}"]
    if paired is None:
        diff = "-"
    else:
        word = verdict(paired["ci"]) if verdicts else "no verdict"
        diff = f"{estimate_text(paired['mean'], paired['ci'])}, {word}"
    return (
        f"| {name} | {estimate_text(s['mean_return'], s['return_ci'])} | "
        f"{diff} | {fr['successes']}/{fr['n']} ({100 * fr['ci'][0]:.1f}-{100 * fr['ci'][1]:.1f}%) "
        f"| {wk['successes']}/{wk['n']} | {s['mean_first_retry_change_D']:.3f} | {s['mean_pours']:.2f} |"
        + "".join(f" {fn(s)} |" for fn in (extra or {}).values())
    )


def table_markdown(
    stats: dict[str, Any],
    max_retries: int,
    against: str,
    paired: Mapping[str, dict[str, Any]],
    extra: Mapping[str, Column] | None = None,
    verdicts: bool = True,
) -> str:
    """The results table, best mean return first; ``paired``: ``against`` minus each row;
    ``extra``: more columns, header -> cell of a row; ``verdicts=False``: no wins/loses words."""
    extra = extra or {}
    lines = [
        f"| policy | mean return (95% CI) | {against} minus it (95% CI) | first-retry success (Wilson) "
        f"| within {max_retries} | D of first retry | pours |" + "".join(f" {h} |" for h in extra),
        "|---|---|---|---|---|---|---|" + "---|" * len(extra),
    ]
    lines += [row_markdown(n, stats[n], max_retries, paired.get(n), extra, verdicts) for n in ranked(stats)]
    return "\n".join(lines) + "\n"
