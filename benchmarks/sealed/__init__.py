"""The sealed retry benchmark v2 (``benchmarks/PROTOCOL.md``): every policy on the suite
``sealed-v2`` (the spill trials of ``data/test`` after its first 200, 5 retries), judged by the
simulator, with the protocol's analysis and decision rule (``pouring_env.analysis``).

Records are appended as pours finish (``records.jsonl``), so a killed run continues with the same
command; with every episode recorded the command re-simulates nothing and rewrites the results
from the records. A policy's proposal latency is measured once and kept in ``policies.json``
beside them (timings are not records: a re-analysis does not re-time). ``quick`` runs the same
code on 2 spill trials of ``val-design`` with cheap policies and a committed RL snapshot (the CI
smoke test; it never touches the sealed set).

The RL runs come from ``<rl_dir>/selection.json`` (the sets chosen on data/val), seeds 0-2 at
their 10,000-pour snapshots; the run refuses to start until they exist (``rl=False``, the
script's ``--no-rl``: the others).

The results name two decisions: the protocol's, about ``causal-v2`` (the agent it was written
for), and the same rule applied to the package's default agent (``greedy-v2``, chosen after this
run: ``causal_agent.policies.DEFAULT_AGENT``).

Run: ``python -m benchmarks.sealed`` (``run_sealed``'s arguments as flags). Results:
``benchmarks/results/sealed/``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from benchmarks import RESULTS, RL_V2, v0_train_command
from benchmarks.sealed.paper import paper_table, paper_table_markdown
from causal_agent.policies import DEFAULT_AGENT, Context, make_policy
from causal_agent.rl import policy_name, run_dir, snapshot_path
from pouring_env.analysis import FAMILIES, RESAMPLES, analyse, decide, ranked, table_markdown
from pouring_env.dataset import Backend
from pouring_env.evaluation import decision_calibration, outcomes, proposal_latency_ms, run_episodes
from pouring_env.params import PARAM_NAMES
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.suites import SUITES, Suite
from pouring_env.task import RetryPolicy, is_stochastic, policy_info

PROTOCOL_AGENT: Final = "causal-v2"
"""The agent the sealed benchmark's decision rule is about (``benchmarks/PROTOCOL.md``)."""
AGENT = PROTOCOL_AGENT
"""the agent the protocol's decision rule is about"""
RL_SEEDS: Final = (0, 1, 2)
POLICIES: Final = (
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
"""the protocol's policies without RL (``causal_agent.policies`` names; ``rl`` adds those)"""
RL_DIR: Final = RL_V2
"""the protocol's RL runs (on ``PouringSpill-v0``; issue 27's amended rows: ``benchmarks.rl_search``)"""
OUT_DIR: Final = RESULTS / "sealed"
"""the published results and records (in the clone an editable install points at, from any directory)"""


def rl_runs(rl_dir: Path) -> list[tuple[str, str, int]]:
    """The protocol's RL runs as (algo, config, seed): every algorithm's chosen set, seeds 0-2."""
    selection = rl_dir / "selection.json"
    if not selection.exists():
        raise FileNotFoundError(f"no {selection}: choose the RL sets first (python -m benchmarks.rl_select)")
    chosen: dict[str, str] = json.loads(selection.read_text())["chosen"]
    return [(algo, config, seed) for algo, config in chosen.items() for seed in RL_SEEDS]


def rl_policies(rl_dir: Path, pours: int) -> tuple[str, ...]:
    """The protocol's RL policy names (deterministic, then sampled, per run); refuses, naming the
    training commands, while a snapshot is missing: the sealed run evaluates final agents only.

    Raises:
        FileNotFoundError: no ``selection.json``, or a run's snapshot at ``pours`` is missing.
    """
    names, missing = [], []
    for algo, config, seed in rl_runs(rl_dir):
        if not snapshot_path(run_dir(rl_dir, algo, seed, config), pours).exists():
            missing.append(v0_train_command(algo, seed, config, pours, rl_dir))
        stem = policy_name(algo, seed, config)
        names += [f"{stem}@{pours}", f"{stem}-stochastic@{pours}"]
    if missing:
        raise FileNotFoundError("RL runs not finished (or run with --no-rl):\n  " + "\n  ".join(missing))
    return tuple(names)


def seeds_per_policy(policies: dict[str, RetryPolicy], seeds: int, rl_sample_seeds: int) -> dict[str, int]:
    """Episodes per scenario: ``rl_sample_seeds`` for RL with sampled actions, ``seeds`` else."""
    return {
        n: rl_sample_seeds if n.startswith("rl-") and is_stochastic(p) else seeds for n, p in policies.items()
    }


def policy_facts(
    policies: dict[str, RetryPolicy], firsts: list[Any], path: Path
) -> dict[str, dict[str, Any]]:
    """Per policy: proposal latency (measured once, kept in ``path``), training pours and wall."""
    facts: dict[str, dict[str, Any]] = json.loads(path.read_text()) if path.exists() else {}
    for name, p in policies.items():
        if name not in facts:
            info = policy_info(p)
            facts[name] = {
                "proposal_ms": proposal_latency_ms(p, firsts),
                "training_pours": info.training_pours,
                "training_wall_s": info.training_wall_s,
            }
    write_json(path, facts)
    return facts


@dataclass
class Sealed:
    """The sealed benchmark's settings (the script's flags)."""

    policies: tuple[str, ...] = POLICIES
    """the protocol's policies without RL (``causal_agent.policies`` names; ``rl`` adds those); must
    include ``causal-v2`` and ``greedy-v2``, whom the decisions are about"""
    n_trials: int | None = None
    """only the first n scenarios (default: all 1,062)"""
    rl_dir: Path = RL_DIR
    rl: bool = True
    """add the RL runs the protocol names (``<rl_dir>/selection.json``, seeds 0-2, snapshots at
    ``rl_pours``, deterministic and sampled actions)"""
    rl_pours: int = 10_000
    seeds: int = 3
    """episodes per scenario of a stochastic policy (random) other than RL with sampled actions"""
    rl_sample_seeds: int = 1
    """episodes per scenario of an RL run with sampled actions (the protocol's amendment of
    2026-12-16: 1, from 3, for compute; one per training seed)"""
    workers: int = 2
    backend: Backend = "process"
    out_dir: Path = OUT_DIR
    """results and records (``records.jsonl``: a killed run continues from them)"""
    quick: bool = False
    """the CI smoke test: 2 val-design spills, cheap policies, a committed RL snapshot, under
    ``out_dir/quick``; never the sealed set"""


def run_sealed(settings: Sealed | None = None) -> dict[str, Any]:
    """The sealed benchmark (module docstring): its episodes, analysis, decisions, tables and plot;
    returns ``results.json``'s content.

    Raises:
        ValueError: ``policies`` lacks ``causal-v2`` or ``greedy-v2``.
        FileNotFoundError: ``rl`` and the RL runs are not chosen or not finished (``rl_policies``).
    """
    a = settings or Sealed()
    suite: Suite = SUITES["val-design"] if a.quick else SUITES["sealed-v2"]
    if a.quick:
        a = dataclasses.replace(
            a,
            n_trials=2,
            # the committed 1,000-pour PPO snapshot, sampled: the quick mode runs the RL seeds too
            policies=("causal-v2", "greedy-v2", "random-rc+fu+rd", "rl-ppo-explore-s0-stochastic@1000"),
            seeds=2,
            out_dir=a.out_dir / "quick",
            rl=False,
        )
    policies = (*a.policies, *(rl_policies(a.rl_dir, a.rl_pours) if a.rl else ()))
    if AGENT not in policies or DEFAULT_AGENT not in policies:
        raise ValueError(
            f"policies must include {AGENT!r} and {DEFAULT_AGENT!r} (the decisions are about them), "
            f"got {list(policies)}"
        )
    context = Context(rl_dir=a.rl_dir)
    made: dict[str, RetryPolicy] = {}
    for name in policies:
        p = make_policy(name, context)
        made[p.name if name.startswith("rl-") else name] = p
    scenarios = suite.scenarios(a.n_trials)
    episodes = run_episodes(
        made,
        scenarios,
        max_retries=suite.max_retries,
        seeds=seeds_per_policy(made, a.seeds, a.rl_sample_seeds),
        records=a.out_dir / "records.jsonl",
        workers=a.workers,
        backend=a.backend,
    )
    names = list(made)
    trials = [sc.trial for sc in scenarios]
    stats = analyse(
        outcomes(episodes), names, trials, suite.max_retries, reference=AGENT, resamples=RESAMPLES
    )
    firsts = [ep.first_trial for ep in episodes if ep.seed == 0 and ep.policy == AGENT][:20]
    facts = policy_facts(made, firsts, a.out_dir / "policies.json")
    for name in names:
        stats[name]["predicted_vs_observed_at_retries"] = decision_calibration(
            ep for ep in episodes if ep.policy == name
        )
        stats[name].update(facts[name])
    result: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "suite": suite.name,
        "dataset": f"data/{suite.dataset}",
        "skip": suite.skip,
        "spill_trials": len(scenarios),
        "max_retries": suite.max_retries,
        "seeds": a.seeds,
        "rl_sample_seeds": a.rl_sample_seeds,
        "policies": stats,
        "decision": decide(stats, AGENT, FAMILIES),
        "default_agent": {
            "name": DEFAULT_AGENT,
            "decision": decide(stats, DEFAULT_AGENT, FAMILIES),
            "note": "the package's default agent, chosen after the sealed run of 2026-12-17 because the "
            "protocol's decision rule found causal-v2 beaten by it; the same rule applied to it, "
            "on the same records (no new pours)",
        },
    }
    if all(f"causal-{v}" in made for v in PARAM_NAMES):
        result["paper_table"] = paper_table(episodes, make_policy("causal-rd", context), scenarios)  # type: ignore[arg-type]
    write_json(a.out_dir / "results.json", result)
    (a.out_dir / "results.md").write_text(markdown(result))
    pareto_plot(result, a.out_dir / "pareto.png")
    print(markdown(result))
    return result


def markdown(result: dict[str, Any]) -> str:
    stats, decision, default = result["policies"], result["decision"], result["default_agent"]
    k = result["max_retries"]
    table = table_markdown(
        stats,
        k,
        AGENT,
        stats[AGENT]["paired"],
        extra={
            "ms per proposal": lambda s: f"{s['proposal_ms']:.1f}",
            "training pours": lambda s: "-" if s["training_pours"] is None else str(s["training_pours"]),
        },
    )
    lines = [
        f"{result['spill_trials']} spill trials of `{result['dataset']}` after the first {result['skip']} "
        f"(suite {result['suite']}), up to {k} retries; command: `{result['command']}`",
        "",
        f"**Verdict (decision rule of benchmarks/PROTOCOL.md): {AGENT} {decision['verdict']}.** "
        + "; ".join(f"{fam}: {v}" for fam, v in decision["by_family"].items()),
        "",
        f"The same rule for the default agent, {default['name']} (chosen after this run): "
        f"{default['decision']['verdict']}.",
        "",
        table,
        "Returns and paired differences: bootstrap over scenarios (a stochastic policy's seeds averaged "
        "inside a scenario). Success columns count episodes; their Wilson intervals are taken over "
        "scenarios, seeds averaged inside a scenario. ms per proposal: timed during the run, with both "
        "cores simulating (benchmarks/agent_speed.py times it on an idle core).",
    ]
    if result.get("paper_table"):
        lines += [
            "",
            "The paper's table, with the paper's definitions (alternative below P = 0.1 in the raising "
            "region; retry success over first retries that changed the variable):",
            "",
            paper_table_markdown(result["paper_table"]),
        ]
    return "\n".join(lines) + "\n"


def pareto_plot(result: dict[str, Any], path: Path) -> list[str]:
    """First-retry success (Wilson interval) against the first retry's change D: up and to the
    left is better; the reward's iso-lines (success - 0.5 D constant) are drawn faintly. The
    legend names every policy with its mean return, best first. Returns the legend's labels."""
    stats = result["policies"]
    fig, ax = plt.subplots(figsize=(9.5, 5.5))
    for c in (0.2, 0.4, 0.6, 0.8):
        ax.plot([0, 2.2], [c, c + 1.1], color="0.85", lw=0.8, zorder=0)
    for i, name in enumerate(ranked(stats)):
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
