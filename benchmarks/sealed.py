"""The sealed retry benchmark v2 (``benchmarks/PROTOCOL.md``): every policy on the sealed spill
scenarios, judged by the simulator, with the protocol's statistics and its decision rule.

Sealed set: the spill trials of ``data/test`` after its first 200 (``--dataset`` and ``--skip``
exist for the quick mode and for users' own sets; the protocol's run uses the defaults). Pours
run through the harness's backends: ``--backend process --workers N`` on one machine, ``--backend
ray`` on a cluster. Records are appended as pours finish (``records.jsonl``), so a killed run
continues with the same command. ``--quick`` runs the same code on 3 spill trials of
``data/val`` with three cheap policies and a committed RL snapshot (the CI smoke test; it never
touches the sealed set).

The RL runs come from ``benchmarks/results/rl-v2/selection.json`` (the sets chosen on data/val),
seeds 0-2 at their 10,000-pour snapshots; the run refuses to start until they exist
(``--no-rl``: the other policies only, e.g. while the RL runs train).

Run: ``python -m benchmarks.sealed`` (see Args). Results: ``benchmarks/results/sealed/``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import tyro

from benchmarks.agent_v2 import MAX_RETRIES, analyse
from benchmarks.common import command_line, machine, wilson_interval, write_json
from benchmarks.retry_policies import make_policy, proposal_latency_ms
from benchmarks.rl_train import policy_name, run_dir, snapshot_path, train_command
from causal_agent.agents import CausalRetryAgent
from pouring_env.dataset import Backend
from pouring_env.evaluation import Episode, Scenario, run_episodes, spill_scenarios
from pouring_env.params import PARAM_NAMES
from pouring_env.task import FailedTrial, RetryPolicy, is_stochastic

AGENT = "causal-v2"
FAMILIES: dict[str, tuple[str, ...]] = {
    "causal (paper, v1)": ("causal-rd", "causal-fu", "causal-rc", "causal-joint"),
    "search": ("bfs", "greedy-rc", "greedy-v2"),
    "model-free": ("random", "repeat", "corner", "give-up"),
    "RL": ("rl-",),
}


@dataclass
class Args:
    dataset: Path = Path("data/test")
    skip: int = 200
    """spill trials skipped first (the protocol: the first 200 of data/test were seen before)"""
    n_trials: int | None = None
    """at most this many spill trials after ``skip`` (default: all)"""
    policies: tuple[str, ...] = (
        "causal-v2",
        "greedy-v2",
        "causal-rd",
        "causal-fu",
        "causal-rc",
        "causal-joint@0.05,0.1",
        "greedy-rc+fu+rd",
        "bfs-rc+fu+rd",
        "repeat",
        "random-rc+fu+rd",
        "corner-rc+fu+rd",
        "give-up",
    )
    """the protocol's policies without RL (``--rl`` adds those); other RL runs can be named
    (``rl-ppo-s0``, ``rl-sac-s1-stochastic``, ``rl-ppo-explore-s0@3000``)"""
    rl_dir: Path = Path("benchmarks/results/rl-v2")
    rl: bool = True
    """add the RL runs the protocol names: the sets chosen in ``<rl_dir>/selection.json``
    (``benchmarks.rl_select``), seeds 0-2, their snapshots at ``rl_pours``, deterministic and
    sampled actions; ``--no-rl`` runs only ``policies``"""
    rl_pours: int = 10_000
    seeds: int = 3
    """episodes per scenario of a stochastic policy (random) other than RL with sampled actions"""
    rl_sample_seeds: int = 1
    """episodes per scenario of an RL run with sampled actions (the protocol's amendment of
    2026-12-16: 1, from 3, for compute; each algorithm still has 3 sampled episodes per scenario,
    one per training seed)"""
    workers: int = 2
    backend: Backend = "process"
    out_dir: Path = Path("benchmarks/results/sealed")
    quick: bool = False


def family(name: str) -> str:
    for fam, prefixes in FAMILIES.items():
        if any(name.startswith(p) for p in prefixes):
            return fam
    return "other"


def decide(stats: dict[str, Any], agent: str = AGENT) -> dict[str, Any]:
    """The protocol's decision rule: against each policy X, the agent wins when the 95% interval
    of its paired return difference lies above 0, loses when it lies below, ties otherwise; the
    headline is "wins" (against all), "loses" (to any) or "ties"; the same per family."""
    against: dict[str, str] = {}
    for other, d in stats[agent]["paired"].items():
        lo, hi = d["ci"]
        against[other] = "wins" if lo > 0 else "loses" if hi < 0 else "ties"

    def headline(names: list[str]) -> str:
        outcomes = {against[n] for n in names}
        if not names:
            return "none run"
        if "loses" in outcomes:
            return "loses to " + ", ".join(n for n in names if against[n] == "loses")
        if outcomes == {"wins"}:
            return "wins"
        return "ties with " + ", ".join(n for n in names if against[n] == "ties")

    by_family: dict[str, list[str]] = {}
    for other in against:
        by_family.setdefault(family(other), []).append(other)
    return {
        "agent": agent,
        "against": against,
        "verdict": headline(list(against)),
        "by_family": {fam: headline(names) for fam, names in by_family.items()},
    }


PAPER = {
    "alternative_found": {"rc": 0.027, "fu": 0.59, "rd": 0.979},
    "retry_success": {"rd": 0.887, "fu": 0.869},
}
"""The paper's Table: share of spills with an alternative below 0.1, and retry success with it."""


def paper_table(
    episodes: list[Episode], base: CausalRetryAgent, scenarios: list[Scenario], threshold: float = 0.1
) -> dict[str, Any]:
    """The paper's table with the paper's definitions: an alternative is found for a variable
    when its raising region holds a value with predicted P(S) < ``threshold`` (also when P at
    the actual value is already under it, where our agent would rather repeat); retry success
    counts the first retries that changed the variable (repeats left out)."""
    out: dict[str, Any] = {"paper": PAPER, "alternative_found": {}, "retry_success": {}}
    trials = {sc.trial: sc for sc in scenarios}
    for v in PARAM_NAMES:
        found = 0
        for sc in scenarios:
            trial = FailedTrial(rc=sc.params.rc, fu=sc.params.fu, rd=sc.params.rd, rv=sc.rv)
            a = base.explain(trial, variables=(v,), threshold=threshold)[v].analysis
            found += bool((a.actual_cause_mask & (a.contrast < threshold)).any())
        out["alternative_found"][v] = {
            "rate": found / len(scenarios),
            "ci": wilson_interval(found, len(scenarios)),
            "n": len(scenarios),
        }
        firsts = [
            ep.attempts[0]
            for ep in episodes
            if ep.policy == f"causal-{v}" and ep.trial in trials and ep.attempts
        ]
        changed = [a for a in firsts if not a["declined"] and v in a.get("changed", [])]
        ok = sum(a["success"] for a in changed)
        out["retry_success"][v] = {
            "rate": ok / len(changed) if changed else None,
            "ci": wilson_interval(ok, len(changed)),
            "n": len(changed),
        }
    return out


RL_SEEDS = (0, 1, 2)
RESAMPLES = 10_000
"""bootstrap resamples of the returns and paired differences (benchmarks/PROTOCOL.md)"""


def rl_runs(rl_dir: Path) -> list[tuple[str, str, int]]:
    """The protocol's RL runs as (algo, config, seed): every algorithm's chosen set
    (``selection.json``), seeds 0-2. Refuses when the sets have not been chosen."""
    selection = rl_dir / "selection.json"
    if not selection.exists():
        raise SystemExit(f"no {selection}: choose the RL sets first (python -m benchmarks.rl_select)")
    chosen: dict[str, str] = json.loads(selection.read_text())["chosen"]
    return [(algo, config, seed) for algo, config in chosen.items() for seed in RL_SEEDS]


def run_finished(rl_dir: Path, run: tuple[str, str, int], pours: int) -> bool:
    """Whether an (algo, config, seed) run of ``rl_runs`` has kept its snapshot at ``pours``."""
    algo, config, seed = run
    return snapshot_path(run_dir(rl_dir, algo, seed, config), pours).exists()


def run_policy_names(run: tuple[str, str, int], pours: int) -> list[str]:
    """A run's two sealed policies: its snapshot at ``pours``, deterministic then sampled."""
    stem = policy_name(run[0], run[2], run[1])
    return [f"{stem}@{pours}", f"{stem}-stochastic@{pours}"]


def rl_policies(rl_dir: Path, pours: int) -> tuple[str, ...]:
    """The protocol's RL policy names: each of ``rl_runs``, the snapshot kept at ``pours``,
    deterministic then sampled actions. Refuses, naming the commands to run, when a snapshot is
    missing: the sealed run evaluates final agents only."""
    names, missing = [], []
    for run in rl_runs(rl_dir):
        if not run_finished(rl_dir, run, pours):
            algo, config, seed = run
            missing.append(train_command(algo, seed, config, pours, rl_dir))
        names += run_policy_names(run, pours)
    if missing:
        raise SystemExit("RL runs not finished (or run with --no-rl):\n  " + "\n  ".join(missing))
    return tuple(names)


def split_by_seeds(
    policies: dict[str, RetryPolicy], seeds: int, rl_sample_seeds: int
) -> list[tuple[dict[str, RetryPolicy], int]]:
    """The policies in the groups that run with one number of seeds each: every policy but RL
    with sampled actions (``seeds``), then RL with sampled actions (``rl_sample_seeds``); empty
    groups left out."""
    sampled = {n: p for n, p in policies.items() if n.startswith("rl-") and is_stochastic(p)}
    rest = {n: p for n, p in policies.items() if n not in sampled}
    return [(g, k) for g, k in ((rest, seeds), (sampled, rl_sample_seeds)) if g]


def sealed_scenarios(args: Args) -> list[Scenario]:
    """The spill scenarios ``args`` names: at most ``n_trials`` after the first ``skip``."""
    n_spills = len(spill_scenarios(args.dataset, 10**9, args.skip))
    return spill_scenarios(args.dataset, min(args.n_trials or n_spills, n_spills), args.skip)


def run_sealed_episodes(
    policies: dict[str, RetryPolicy], scenarios: list[Scenario], args: Args
) -> list[Episode]:
    """Every policy's episodes on ``scenarios``, appended to and resumed from
    ``<out_dir>/records.jsonl``."""
    args.out_dir.mkdir(parents=True, exist_ok=True)
    episodes: list[Episode] = []
    # Two passes over one records file, as each resumes from it: RL with sampled actions runs
    # its own number of seeds, and last (the protocol's amendment of 2026-12-16).
    for group, seeds in split_by_seeds(policies, args.seeds, args.rl_sample_seeds):
        episodes += run_episodes(
            group,
            scenarios,
            max_retries=MAX_RETRIES,
            seeds=seeds,
            records=args.out_dir / "records.jsonl",
            workers=args.workers,
            backend=args.backend,
        )
    return episodes


def run(args: Args) -> dict[str, Any]:
    if args.quick:
        args = dataclasses.replace(
            args,
            dataset=Path("data/val"),
            skip=0,
            n_trials=3,
            # the committed 1,000-pour PPO snapshot, sampled: the quick mode runs the RL pass too
            policies=("causal-v2", "bfs-rc+fu+rd", "random-rc+fu+rd", "rl-ppo-explore-s0-stochastic@1000"),
            seeds=2,
            rl_sample_seeds=1,
            out_dir=args.out_dir / "quick",
            rl=False,
        )
    if args.rl:
        args = dataclasses.replace(args, policies=(*args.policies, *rl_policies(args.rl_dir, args.rl_pours)))
    if AGENT not in args.policies:
        raise ValueError(f"policies must include {AGENT!r}, the agent the decision rule is about")
    base = CausalRetryAgent.load()
    policies = {}
    for name in args.policies:
        p = make_policy(name, base, rl_dir=args.rl_dir)
        policies[p.name if name.startswith("rl-") else name] = p
    scenarios = sealed_scenarios(args)
    episodes = run_sealed_episodes(policies, scenarios, args)
    names = list(policies)
    stats = analyse(episodes, names, AGENT, [sc.trial for sc in scenarios], resamples=RESAMPLES)
    firsts = [ep.first_trial for ep in episodes if ep.seed == 0 and ep.policy == AGENT][:20]
    for name, p in policies.items():
        stats[name]["proposal_ms"] = proposal_latency_ms(p, firsts)
        stats[name]["training_pours"] = getattr(p, "training_pours", None)
        stats[name]["training_wall_s"] = getattr(p, "training_wall_s", None)
    result = {
        "command": command_line(),
        "machine": machine(),
        "dataset": str(args.dataset),
        "skip": args.skip,
        "spill_trials": len(scenarios),
        "max_retries": MAX_RETRIES,
        "seeds": args.seeds,
        "rl_sample_seeds": args.rl_sample_seeds,
        "policies": stats,
        "decision": decide(stats),
    }
    if all(f"causal-{v}" in policies for v in PARAM_NAMES):
        result["paper_table"] = paper_table(episodes, base, scenarios)
    write_json(args.out_dir / "results.json", result)
    (args.out_dir / "results.md").write_text(markdown(result))
    pareto_plot(result, args.out_dir / "pareto.png")
    print(markdown(result))
    return result


def ranked_policies(stats: dict[str, Any]) -> list[str]:
    """The policies of ``stats`` (keys starting with "_" are metadata), best mean return first:
    the order of the results table and of the Pareto plot's legend."""
    return sorted((n for n in stats if not n.startswith("_")), key=lambda n: -stats[n]["mean_return"])


def markdown(result: dict[str, Any]) -> str:
    stats, decision = result["policies"], result["decision"]
    names = ranked_policies(stats)
    lines = [
        f"{result['spill_trials']} spill trials of `{result['dataset']}` after the first {result['skip']}, "
        f"up to {result['max_retries']} retries; command: `{result['command']}`",
        "",
        f"**Verdict (decision rule of benchmarks/PROTOCOL.md): {AGENT} {decision['verdict']}.** "
        + "; ".join(f"{fam}: {v}" for fam, v in decision["by_family"].items()),
        "",
        f"| policy | mean return (95% CI) | {AGENT} minus it (95% CI) | first-retry success (Wilson) "
        f"| within {result['max_retries']} | D of first retry | pours | ms per proposal | training pours |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        s = stats[n]
        d = stats[AGENT]["paired"].get(n)
        fr, wk = s["first_retry_success"], s[f"success_within_{result['max_retries']}"]
        lines.append(
            f"| {n} | {s['mean_return']:+.3f} ({s['return_ci'][0]:+.3f} to {s['return_ci'][1]:+.3f}) | "
            + (
                f"{d['mean']:+.3f} ({d['ci'][0]:+.3f} to {d['ci'][1]:+.3f}), {decision['against'][n]}"
                if d
                else "-"
            )
            + f" | {fr['successes']}/{fr['n']} ({100 * fr['ci'][0]:.1f}-{100 * fr['ci'][1]:.1f}%) "
            f"| {wk['successes']}/{wk['n']} | {s['mean_first_retry_change_D']:.3f} | {s['mean_pours']:.2f} "
            f"| {s['proposal_ms']:.1f} | {s['training_pours'] if s['training_pours'] is not None else '-'} |"
        )
    lines += [
        "",
        "Returns and paired differences: bootstrap over scenarios (a stochastic policy's seeds averaged "
        "inside a scenario). Success columns count episodes; their Wilson intervals are taken over "
        "scenarios, seeds averaged inside a scenario.",
    ]
    table = result.get("paper_table")
    if table:
        lines += [
            "",
            "The paper's table, with the paper's definitions (alternative below P = 0.1 in the raising "
            "region; retry success over first retries that changed the variable):",
            "",
            "| variable | alternative found (Wilson) | paper | retry success (Wilson) | paper |",
            "|---|---|---|---|---|",
        ]
        for v in PARAM_NAMES:
            f, r = table["alternative_found"][v], table["retry_success"][v]
            rs = (
                "-"
                if r["rate"] is None
                else f"{100 * r['rate']:.1f}% ({100 * r['ci'][0]:.1f}-{100 * r['ci'][1]:.1f}), n={r['n']}"
            )
            paper_rs = PAPER["retry_success"].get(v)
            lines.append(
                f"| {v.upper()} | {100 * f['rate']:.1f}% ({100 * f['ci'][0]:.1f}-{100 * f['ci'][1]:.1f}) | "
                f"{100 * PAPER['alternative_found'][v]:.1f}% | {rs} | "
                + ("-" if paper_rs is None else f"{100 * paper_rs:.1f}%")
                + " |"
            )
    return "\n".join(lines) + "\n"


def pareto_plot(result: dict[str, Any], path: Path) -> list[str]:
    """First-retry success (Wilson interval) against the first retry's change D: up and to the
    left is better; the reward's iso-lines (success - 0.5 D constant) are drawn faintly. The
    legend names every policy with its mean return, best first (labels on the points overlap
    where policies cluster). Returns the legend's labels, in its order."""
    stats = result["policies"]
    fig, ax = plt.subplots(figsize=(9.5, 5.5))
    for c in (0.2, 0.4, 0.6, 0.8):
        ax.plot([0, 2.2], [c, c + 1.1], color="0.85", lw=0.8, zorder=0)
    for i, name in enumerate(ranked_policies(stats)):
        s = stats[name]
        fr = s["first_retry_success"]
        err = [[fr["rate"] - fr["ci"][0]], [fr["ci"][1] - fr["rate"]]]
        ax.errorbar(
            s["mean_first_retry_change_D"],
            fr["rate"],
            yerr=err,
            marker="osD^v"[i // 10 % 5],
            color=plt.get_cmap("tab10")(i % 10),
            capsize=2,
            label=f"{name} ({s['mean_return']:+.3f})",
        )
    legend = ax.legend(
        title="policy (mean return)",
        fontsize=6,
        title_fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        frameon=False,
    )
    ax.set_xlabel("mean change D of the first retry (sum over RC, FU, RD)")
    ax.set_ylabel("first-retry success (95% Wilson)")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlim(left=-0.05)
    ax.grid(alpha=0.3)
    ax.set_title("success against change; grey lines: equal success - 0.5 D", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [text.get_text() for text in legend.get_texts()]


if __name__ == "__main__":
    run(tyro.cli(Args))
