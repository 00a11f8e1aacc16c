"""The adaptation study's summaries and tables, computed from the sequence files that
``pouring_env.adaptation.run_sequences`` writes: each policy's early and late returns with
bootstrap intervals, the pre-registered target, calibration and the return's decomposition."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from causal_agent.agents.adaptive import ALPHA, NODES
from pouring_env.adaptation import EARLY, poured, read_sequence, sequence_path
from pouring_env.analysis import estimate_text, wilson_interval
from pouring_env.evaluation import predicted_against_observed
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, PourParams
from pouring_env.task import TASK_REWARD, Reward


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


V2_TARGETS: Final = {
    "designed": ("lip-back", "sticky"),
    "held-out": ("lip-back-2cm", "sticky-lip-back", "lip-high", "bouncy"),
    "no-harm": ("shipped", "big-marbles", "fast-tilt"),
}
"""Adaptation v2's worlds by target (``PROTOCOL.md``, amendment of 2026-12-22)."""
V2_REGRET: Final = {"designed": 0.02, "held-out": 0.05}
V2_HARM: Final = 0.01
"""No-harm worlds: the paired 95% interval of (policy minus frozen) may not reach below -0.01."""


def v2_target(
    summaries: Mapping[str, Mapping[str, Any]], policy: str, worlds: Sequence[str] | None = None
) -> dict[str, Any]:
    """Adaptation v2's pre-registered targets for ``policy``, per world, episodes 11-30: regret
    against the upper bound at most 0.02 (point estimate) in the designed worlds and 0.05 in the
    held-out ones; in the no-harm worlds, the paired interval of (policy minus frozen) at or above
    -0.01 at its lower end. A world without a summary is pending; ``met`` is None while any is.

    Raises:
        ValueError: a world has no target, no upper bound, or no row of ``policy``.
    """
    kinds = {w: k for k, ws in V2_TARGETS.items() for w in ws}
    wanted = list(worlds or summaries)
    rows: dict[str, Any] = {}
    for world in wanted:
        if world not in kinds:
            raise ValueError(f"world {world!r} has no v2 target (worlds: {sorted(kinds)})")
        s = summaries.get(world)
        if s is None:
            continue
        if s.get("upper") is None or policy not in s["policies"]:
            raise ValueError(f"world {world!r} needs an upper bound and {policy!r} among its policies")
        late = [k for k in s["policies"][policy] if k.startswith("episodes")][-1]
        row = s["policies"][policy][late]
        regret, minus, kind = row["regret"], row["minus_frozen"], kinds[world]
        met = minus["ci"][0] >= -V2_HARM if kind == "no-harm" else regret["mean"] <= V2_REGRET[kind]
        rows[world] = {
            "kind": kind, "phase": late, "regret": regret["mean"], "regret_ci": regret["ci"],
            "minus_frozen": minus["mean"], "minus_frozen_ci": minus["ci"], "met": bool(met),
            "rule": f"minus frozen: lower end >= -{V2_HARM}" if kind == "no-harm"
            else f"regret <= {V2_REGRET[kind]}",
        }  # fmt: skip
    pending = [w for w in wanted if w not in rows]
    met = None if pending else all(r["met"] for r in rows.values())
    return {"policy": policy, "pending": pending, "met": met, "worlds": rows}


def v2_target_markdown(target: Mapping[str, Any], frozen: str, upper: str) -> str:
    """``v2_target`` as a row per world, met or not first."""
    yes = {True: "**met**", False: "**not met**"}
    lines = [
        f"Targets of {target['policy']} (episodes 11-30; regret against {upper}, difference from {frozen}, "
        "paired 95% intervals over sequences):",
        "",
        "| world | kind | target | met | regret (95% CI) | minus frozen (95% CI) |",
        "|---|---|---|---|---|---|",
    ]
    for world, w in target["worlds"].items():
        lines.append(
            f"| {world} | {w['kind']} | {w['rule']} | {yes[w['met']]} | "
            f"{estimate_text(w['regret'], w['regret_ci'])} | "
            f"{estimate_text(w['minus_frozen'], w['minus_frozen_ci'])} |"
        )
    lines += [f"| {w} | | | pending | | |" for w in target["pending"]]
    return "\n".join(lines) + "\n"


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
        with ``return == clean - change_cost - pour_cost`` (a change None where no first retry
        was poured).
    """
    episodes = [e for i in indices for e in read_sequence(sequence_path(out_dir, policy, i))[first:]]
    pours = [poured(e) for e in episodes]
    firsts = [(e["trial"], e["attempts"][0]) for e in episodes if not e["attempts"][0]["declined"]]
    # None where no first retry was poured (a policy that always declines): no lever pulled, and
    # no NaN in a result file (NaN is not JSON, and NaN != NaN fails a recomputation's equality)
    moves = {
        n: float(
            np.mean(
                [
                    (a[n] - getattr(originals[t], n)) / (PARAM_RANGES[n][1] - PARAM_RANGES[n][0])
                    for t, a in firsts
                ]
            )
        )
        if firsts
        else None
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
            moves = " | ".join("-" if m[n] is None else f"{m[n]:+.3f}" for n in ("rc", "fu", "rd"))
            lines.append(
                f"| {world} | {name} | {_term(d, ref, 'return')} | {_term(d, ref, 'clean')} | "
                f"{_term(d, ref, 'change_cost')} | {_term(d, ref, 'pour_cost')} | {moves} |"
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


def moved_markdown(worlds: Mapping[str, Mapping[str, Any]]) -> str:
    """Per world: the physics changed, the mechanisms that moved on 1,000 unselected pours (the
    reference, ``benchmarks.world_shift.mechanism_reference``) and how often each adaptive
    policy named each at the end of its sequences (``moved_shares``).

    Args:
        worlds: World -> ``{"changes": ..., "reference": [moved nodes], "moved": {policy: shares}}``;
            a reference of None was not measured (a world the world-shift study did not run: the
            held-out ones), which is not "none moved".
    """
    lines = [
        "| world | physics changed | moved (reference, 1,000 pours) | policy | "
        + " | ".join(f"found {n} moved (95% CI)" for n in NODES)
        + " |",
        "|---|---|---|---|" + "---|" * len(NODES),
    ]
    for world, w in worlds.items():
        changes = ", ".join(f"{k} {v}" for k, v in w["changes"].items())
        ref = w["reference"]
        reference = "not measured" if ref is None else ("+".join(ref) or "none")
        for policy, shares in w["moved"].items():
            cells = " | ".join(
                f"{shares[n]['moved']}/{shares[n]['sequences']} "
                f"({shares[n]['ci'][0]:.2f}-{shares[n]['ci'][1]:.2f})"
                for n in NODES
            )
            lines.append(f"| {world} | {changes} | {reference} | {policy} | {cells} |")
    return "\n".join(lines) + "\n"


def moved_shares(histories: Sequence[Sequence[Mapping[str, Any]]], alpha: float = ALPHA) -> dict[str, Any]:
    """Over sequences, how often each of ``NODES`` was found moved at the sequence's last test
    (p < ``alpha``; Wilson intervals); a sequence that never tested (too few retries) counts as
    none moved. The test's verdict, not what was corrected: ``dense`` corrects both nodes whatever
    its tests say."""
    last = [{n for n, p in h[-1]["p_values"].items() if p < alpha} if h else set() for h in histories]
    n = len(last)
    out: dict[str, Any] = {}
    for node in NODES:
        k = sum(node in m for m in last)
        share = k / n if n else None
        out[node] = {"moved": k, "sequences": n, "share": share, "ci": list(wilson_interval(k, n))}
    return out
