"""Does the task's reward rank retry policies as common sense does? Measured on training spills.

The reward of every retry pour is ``1[no spill] - change_cost * D - pour_cost`` (D: summed
normalized change from the first pour; ``pouring_env.task.RetryEpisode``). This script runs
constant and model-based policies on spill trials of a design set (``data/train`` by default,
never the test set) through the evaluation harness and reports each policy's mean episode
return with a bootstrap interval over trials (seeds of a stochastic policy averaged inside a
trial), its paired difference to a reference policy (same trials, same marble arrangements per
(trial, attempt): common random numbers), and how the ranking moves when the costs do. The
policies here never read the reward, so returns under other costs are recomputed exactly from
the same pours.

Run: ``python -m benchmarks.reward_check`` (resumes from ``out_dir/records.jsonl``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tyro

from benchmarks.common import command_line, machine, write_json
from benchmarks.retry_policies import make_policy
from causal_agent.agents import CausalRetryAgent
from pouring_env.evaluation import Episode, bootstrap_mean_ci, run_episodes, spill_scenarios
from pouring_env.task import DEFAULT_CHANGE_COST, DEFAULT_POUR_COST


@dataclass
class Args:
    dataset: Path = Path("data/train")
    """a design set: the agent's own training data (its in-sample optimism is small next to the
    gaps this check looks for), never the sealed test set"""
    n_trials: int = 60
    skip: int = 0
    max_retries: int = 5
    seeds: int = 2
    """seeds for stochastic policies (random)"""
    policies: tuple[str, ...] = (
        "causal-joint@0.05,0.1",
        "bfs-rc+fu+rd",
        "repeat",
        "random-rc+fu+rd",
        "corner-rc+fu+rd",
        "give-up",
    )
    reference: str = "causal-joint@0.05,0.1"
    """paired differences are against this policy"""
    costs: tuple[tuple[float, float], ...] = (
        (0.5, 0.1),
        (0.1, 0.1),
        (0.25, 0.1),
        (1.0, 0.1),
        (0.5, 0.0),
        (0.5, 0.2),
    )
    """(change_cost, pour_cost) settings to rank under; the first is the default"""
    workers: int = 2
    out_dir: Path = Path("benchmarks/results/reward_check")


def per_trial(episodes: list[Episode], name: str, fn: Any) -> dict[int, float]:
    """``fn(episode)`` averaged over a policy's seeds, per trial."""
    by_trial: dict[int, list[float]] = {}
    for ep in episodes:
        if ep.policy == name:
            by_trial.setdefault(ep.trial, []).append(fn(ep))
    return {t: float(np.mean(v)) for t, v in by_trial.items()}


def run(args: Args) -> dict[str, Any]:
    agent = CausalRetryAgent.load()
    policies = {p.name: p for p in (make_policy(n, agent) for n in args.policies)}
    scenarios = spill_scenarios(args.dataset, args.n_trials, args.skip)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    episodes = run_episodes(
        policies,
        scenarios,
        max_retries=args.max_retries,
        seeds=args.seeds,
        records=args.out_dir / "records.jsonl",
        workers=args.workers,
    )
    rng = np.random.default_rng(0)
    trials = [sc.trial for sc in scenarios]
    out: dict[str, Any] = {"policies": {}, "rankings": {}}
    for name in policies:
        success = per_trial(episodes, name, lambda ep: float(any(a["success"] for a in ep.attempts)))
        first_d = per_trial(
            episodes,
            name,
            lambda ep: ep.attempts[0]["change"] if ep.attempts and not ep.attempts[0]["declined"] else 0.0,
        )
        pours = per_trial(episodes, name, lambda ep: sum(not a["declined"] for a in ep.attempts))
        s = np.array([success[t] for t in trials])
        out["policies"][name] = {
            "success_within_max_retries": {"rate": float(s.mean()), "ci": bootstrap_mean_ci(s, rng)},
            "mean_first_retry_change_D": float(np.mean([first_d[t] for t in trials])),
            "mean_pours": float(np.mean([pours[t] for t in trials])),
            "returns": {},
        }
    for change_cost, pour_cost in args.costs:
        key = f"change_cost={change_cost},pour_cost={pour_cost}"
        returns = {
            name: per_trial(episodes, name, lambda ep, c=change_cost, p=pour_cost: ep.return_under(c, p))
            for name in policies
        }
        ref = np.array([returns[args.reference][t] for t in trials])
        for name in policies:
            r = np.array([returns[name][t] for t in trials])
            out["policies"][name]["returns"][key] = {
                "mean": float(r.mean()),
                "ci": bootstrap_mean_ci(r, rng),
                "paired_diff_vs_reference": float((r - ref).mean()),
                "paired_diff_ci": bootstrap_mean_ci(r - ref, rng),
            }
        means = {n: out["policies"][n]["returns"][key]["mean"] for n in policies}
        out["rankings"][key] = sorted(policies, key=lambda n: -means[n])
    payload = {
        "command": command_line(),
        "machine": machine(),
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(args).items()},
        "trials": trials,
        "default_costs": [DEFAULT_CHANGE_COST, DEFAULT_POUR_COST],
        **out,
    }
    write_json(args.out_dir / "results.json", payload)
    (args.out_dir / "results.md").write_text(markdown(payload))
    print(markdown(payload))
    return payload


def markdown(p: dict[str, Any]) -> str:
    keys = list(p["rankings"])
    default = keys[0]
    ref = p["args"]["reference"]
    lines = [
        f"Reward check on {len(p['trials'])} spill trials of {p['args']['dataset']} "
        f"(`{p['command']}`), up to {p['args']['max_retries']} retries.",
        "",
        f"| policy | success within {p['args']['max_retries']} (95% CI) | D of the first retry | pours "
        f"| mean return, {default} (95% CI) | paired difference vs {ref} (95% CI) |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in p["policies"].items():
        s, r = m["success_within_max_retries"], m["returns"][default]
        lines.append(
            f"| {name} | {s['rate']:.2f} ({s['ci'][0]:.2f}-{s['ci'][1]:.2f}) | "
            f"{m['mean_first_retry_change_D']:.2f} | {m['mean_pours']:.2f} | "
            f"{r['mean']:+.3f} ({r['ci'][0]:+.3f} to {r['ci'][1]:+.3f}) | "
            f"{r['paired_diff_vs_reference']:+.3f} "
            f"({r['paired_diff_ci'][0]:+.3f} to {r['paired_diff_ci'][1]:+.3f}) |"
        )
    lines += ["", "Ranking by mean return under other costs (best first):", ""]
    for key in keys:
        ranked = p["rankings"][key]
        means = [p["policies"][n]["returns"][key]["mean"] for n in ranked]
        lines.append(f"- {key}: " + " > ".join(f"{n} ({m:+.2f})" for n, m in zip(ranked, means, strict=True)))
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    run(tyro.cli(Args))
