"""Does the task's reward rank retry policies as common sense does? Measured on training spills.

The reward of every retry pour is ``1[no spill] - change_cost * D - pour_cost`` (D: summed
normalized change from the first pour; ``pouring_env.task.Reward``). The check runs constant
and model-based policies on spill trials of a design set (``data/train`` by default, never the
test set) through the evaluation harness and reports, with the package's analysis
(``pouring_env.analysis``), each policy's mean episode return with a bootstrap interval over
trials (seeds of a stochastic policy averaged inside a trial), its paired difference to a
reference policy (same trials, same marble arrangements per (trial, attempt): common random
numbers), and how the ranking moves when the costs do. The policies here never read the reward,
so returns under other costs are recomputed exactly from the same pours.

Run: ``python -m benchmarks.reward_check`` (resumes from ``out_dir/records.jsonl``).

The script ``benchmarks/reward_check.py`` is its command line (RewardCheck's fields as flags).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from causal_agent.policies import make_policy
from pouring_env.analysis import analyse, estimate_text
from pouring_env.evaluation import outcomes, run_episodes, spill_scenarios
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.task import TASK_REWARD, Reward


@dataclass
class RewardCheck:
    """The study's settings (the script's flags)."""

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


def run_reward_check(args: RewardCheck) -> dict[str, Any]:
    policies = {p.name: p for p in (make_policy(n) for n in args.policies)}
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
    trials = [sc.trial for sc in scenarios]
    names = list(policies)
    out: dict[str, Any] = {"policies": {n: {"returns": {}} for n in names}, "rankings": {}}
    base = outcomes(episodes)  # the pours do not depend on the costs; only the returns do
    for change_cost, pour_cost in args.costs:
        key = f"change_cost={change_cost},pour_cost={pour_cost}"
        reward = Reward(change_cost, pour_cost)
        table = base.assign(episode_return=[ep.return_under(reward) for ep in episodes])
        stats = analyse(table, names, trials, args.max_retries, reference=args.reference, resamples=2000)
        for name in names:
            s = stats[name]
            row = out["policies"][name]
            if f"success_within_{args.max_retries}" not in row:  # outcomes do not depend on the costs
                row.update({k: v for k, v in s.items() if k not in ("paired", "mean_return", "return_ci")})
            d = s["paired"].get(args.reference)  # None for the reference itself
            row["returns"][key] = {
                "mean": s["mean_return"],
                "ci": s["return_ci"],
                "paired_diff_vs_reference": None if d is None else d["mean"],
                "paired_diff_ci": None if d is None else d["ci"],
            }
        means = {n: float(stats[n]["mean_return"]) for n in names}
        out["rankings"][key] = sorted(names, key=lambda n: -means[n])
    payload = {
        "command": command_line(),
        "machine": machine(),
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(args).items()},
        "trials": trials,
        "default_costs": [TASK_REWARD.change_cost, TASK_REWARD.pour_cost],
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
        f"| policy | success within {p['args']['max_retries']} (95% Wilson) | D of the first retry | pours "
        f"| mean return, {default} (95% CI) | paired difference vs {ref} (95% CI) |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in p["policies"].items():
        s, r = m[f"success_within_{p['args']['max_retries']}"], m["returns"][default]
        lines.append(
            f"| {name} | {s['rate']:.2f} ({s['ci'][0]:.2f}-{s['ci'][1]:.2f}) | "
            f"{m['mean_first_retry_change_D']:.2f} | {m['mean_pours']:.2f} | "
            f"{estimate_text(r['mean'], r['ci'])} | "
            + (
                "-"
                if r["paired_diff_ci"] is None
                else estimate_text(r["paired_diff_vs_reference"], r["paired_diff_ci"])
            )
            + " |"
        )
    lines += ["", "Ranking by mean return under other costs (best first):", ""]
    for key in keys:
        ranked = p["rankings"][key]
        means = [p["policies"][n]["returns"][key]["mean"] for n in ranked]
        lines.append(f"- {key}: " + " > ".join(f"{n} ({m:+.2f})" for n, m in zip(ranked, means, strict=True)))
    return "\n".join(lines) + "\n"
