"""Retry policies compared in the real simulator on held-out spill trials.

The episodes run through the installable harness ``pouring_env.evaluation`` (every retry judged
by a simulated pour, the episode rules of ``PouringSpill-v0``, common random numbers, resumable
records); this script builds the policies by name, adds proposal latency and training budgets,
and writes the results table, JSON and plot. Records are appended to ``records.jsonl`` as pours
finish, so a killed run continues where it stopped with the same command.

Run: ``python -m benchmarks.retry_policies`` (see Args), ``--quick`` for a smoke run.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
import tyro
from matplotlib.ticker import MaxNLocator

from benchmarks.common import command_line, machine, write_json
from causal_agent.agents import AutoCausal, CausalRetryAgent, JointCausal
from causal_agent.baselines import (
    BreadthFirstSearch,
    GiveUp,
    JointGreedy,
    PredictiveGreedy,
    RandomRetry,
    RepeatUnchanged,
    SafeCorner,
)
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.expected_return import SHIPPED_ENSEMBLE_PATH, ExpectedReturnAgent, SpillTable
from causal_agent.pouring import POURING_VARIABLES, paper_dag, to_model_frame
from pouring_env.dataset import load_dataset
from pouring_env.evaluation import run_episodes, spill_scenarios, summarize
from pouring_env.task import FailedTrial, RetryPolicy


@dataclass
class Args:
    dataset: Path = Path("data/test")
    n_trials: int = 200
    """spill trials evaluated (the first ones by trial index, after ``skip``)"""
    skip: int = 0
    """spill trials skipped first: e.g. ``--skip 100`` gives a validation set disjoint from the
    first 100 (tune a policy there, report it on the first 100)"""
    max_retries: int = 3
    seeds: int = 3
    """seeds for stochastic policies (deterministic policies run once)"""
    policies: tuple[str, ...] = (
        "causal-rd",
        "causal-fu",
        "causal-rc",
        "causal-auto",
        "random-rd",
        "random-fu",
        "greedy-rd",
        "bfs-rc+fu+rd",
    )
    workers: int = 2
    out_dir: Path = Path("benchmarks/results/retry")
    weights: Path | None = None
    quick: bool = False
    """a few trials and one retry, for a smoke test"""


MODELS_DIR = Path("benchmarks/results/models")


def budget_agent(rows: int, data: Path = Path("data/train")) -> CausalRetryAgent:
    """The causal agent refitted on the first ``rows`` pours of the training set (by trial
    index): the same agent at a smaller simulator budget, e.g. an RL agent's. Fitted once (seed
    0, the paper's DAG) and cached in ``benchmarks/results/models``."""
    path = MODELS_DIR / f"pouring_nade_{rows}rows.pt"
    if not path.exists():
        df = load_dataset(data).sort_values("trial")
        if not 0 < rows <= len(df):
            raise ValueError(f"rows must be in [1, {len(df)}] (the pours of {data}), got {rows}")
        fitted = CausalRetryAgent.fit(df.head(rows), seed=0)
        fitted.model.save(path, extra={"data": str(data), "rows": rows, "dag": "paper", "seed": 0})
    return CausalRetryAgent.load(path)


def budget_ensemble(rows: int, data: Path = Path("data/train"), members: int = 8) -> ModelEnsemble:
    """The agent v2's ensemble fitted on the first ``rows`` pours of the training set (seed 0,
    the paper's DAG, with its spill table), cached in ``benchmarks/results/models``."""
    path = MODELS_DIR / f"pouring_ensemble_{rows}rows.pt"
    if not path.exists():
        df = load_dataset(data).sort_values("trial")
        if not 2 <= rows <= len(df):
            raise ValueError(f"rows must be in [2, {len(df)}] (the pours of {data}), got {rows}")
        ensemble = ModelEnsemble.fit(
            paper_dag(), POURING_VARIABLES, to_model_frame(df.head(rows)), members=members, seed=0
        )
        SpillTable.compute(ensemble).store(ensemble)
        ensemble.save(path, extra={"data": str(data), "dag": "paper"})
    return ModelEnsemble.load(path, POURING_VARIABLES)


_V2 = {
    "causal-v2": (True, True),
    "greedy-v2": (False, True),
    "causal-v2-static": (True, False),
    "greedy-v2-static": (False, False),
}
"""agent v2 names -> (actual_causation, learn)"""


def make_v2(name: str) -> ExpectedReturnAgent:
    """``causal-v2`` (the agent v2), ``greedy-v2`` (without the actual-causation restriction),
    ``...-static`` (without learning from the episode's pours); ``@k``: pessimism k (P(S) used is
    mean + k sd over the members); ``~n``: the ensemble fitted on the first n training pours."""
    base, _, rows = name.partition("~")
    spec, _, risk = base.partition("@")
    if spec not in _V2:
        raise ValueError(f"unknown agent v2 variant {spec!r}; known {sorted(_V2)}")
    ac, learn = _V2[spec]
    ensemble = (
        budget_ensemble(int(rows)) if rows else ModelEnsemble.load(SHIPPED_ENSEMBLE_PATH, POURING_VARIABLES)
    )
    return ExpectedReturnAgent(
        ensemble, actual_causation=ac, learn=learn, pessimism=float(risk) if risk else 0.0, name=name
    )


def make_policy(name: str, agent: CausalRetryAgent, rl_dir: Path | None = None) -> RetryPolicy:
    """Policies by name: ``kind-variables[@threshold]``, e.g. ``causal-rd``, ``causal-auto@0.05``,
    ``causal-auto@0.05,0.1`` (a margin first, then the plain threshold: ``AutoCausal.thresholds``),
    ``causal-joint@0.05,0.1`` (actual causes changed together: ``JointCausal``; ``greedy-joint``
    is the same search without the actual-causation test),
    ``causal-auto~3000`` (any model-based policy, with the model fitted on 3000 training pours),
    ``random-fu``, ``greedy-rd``, ``bfs-rc+fu+rd``, ``corner-rc+fu+rd``, ``repeat`` (unchanged),
    ``give-up`` (declines); ``causal-v2``, ``greedy-v2``, ``causal-v2-static`` (the agent v2 and
    its ablations: ``make_v2``); ``rl-ppo`` / ``rl-sac`` (``rl-ppo-s1``: training seed 1;
    ``rl-ppo-explore-s1``: hyperparameter set ``explore``; a ``-stochastic`` suffix samples its
    actions; ``@3000``: the snapshot kept at 3000 pours) load the latest checkpoint of
    ``benchmarks.rl_train`` (named with its seed and training pours, e.g. rl-ppo-s0-3000p), from
    ``rl_dir`` (default ``benchmarks/results/rl``)."""
    if name.partition("~")[0].partition("@")[0] in _V2:
        return make_v2(name)
    if name == "repeat":
        return RepeatUnchanged()
    if name == "give-up":
        return GiveUp()
    base, _, rows = name.partition("~")
    if rows:  # causal-auto~3000: the model fitted on the first 3000 training pours
        agent = budget_agent(int(rows))
    spec, _, thr = base.partition("@")
    thresholds = tuple(float(t) for t in thr.split(",")) if thr else (agent.threshold,)
    threshold = thresholds[-1]
    kind, _, variables = spec.partition("-")
    vars_ = tuple(variables.split("+")) if variables else ("rd",)
    if spec == "causal-auto":
        return AutoCausal(
            CausalRetryAgent(agent.model, threshold=threshold), name=name, thresholds=thresholds
        )
    if spec == "causal-joint":
        return JointCausal(
            CausalRetryAgent(agent.model, threshold=threshold), name=name, thresholds=thresholds
        )
    if spec == "greedy-joint":  # the same search over whole ranges, no actual-causation test
        return JointGreedy(
            CausalRetryAgent(agent.model, threshold=threshold), name=name, thresholds=thresholds
        )
    if kind == "causal":
        return CausalRetryAgent(agent.model, variables=vars_, threshold=threshold, name=name)
    if kind == "random":
        return RandomRetry(vars_, name=name)
    if kind == "corner":
        return SafeCorner(vars_, name=name)
    if kind == "greedy":
        return PredictiveGreedy(agent, vars_, threshold=threshold, name=name)
    if kind == "bfs":
        return BreadthFirstSearch(agent, vars_, threshold=threshold, name=name)
    if kind == "rl":  # rl-ppo, rl-sac-s1, rl-ppo-explore-s2-stochastic: benchmarks.rl_train's checkpoints
        from benchmarks.rl_train import load_policy

        parts = spec.split("-")[1:]  # rl-ppo-explore-s1@3000: the snapshot kept at 3000 pours
        stochastic = parts[-1] == "stochastic"
        parts = parts[:-1] if stochastic else parts
        seeds = [int(x[1:]) for x in parts[1:] if x[:1] == "s" and x[1:].isdigit()]
        configs = [x for x in parts[1:] if not (x[:1] == "s" and x[1:].isdigit())]
        return load_policy(
            parts[0],
            seeds[0] if seeds else 0,
            rl_dir or Path("benchmarks/results/rl"),
            config=configs[0] if configs else "default",
            deterministic=not stochastic,
            snapshot=int(thr) if thr else None,
        )
    raise ValueError(f"unknown policy {name!r}")


def run(args: Args, extra_policies: dict[str, RetryPolicy] | None = None) -> dict[str, Any]:
    """Evaluate ``args.policies`` plus any ``extra_policies`` (name -> your own RetryPolicy)."""
    if args.quick:
        args = dataclasses.replace(args, n_trials=4, max_retries=1, seeds=1)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    df = load_dataset(args.dataset)
    scenarios = spill_scenarios(args.dataset, args.n_trials, args.skip)
    agent = CausalRetryAgent.load(args.weights)
    policies = {p.name: p for p in (make_policy(name, agent) for name in args.policies)}
    policies.update(extra_policies or {})
    args = dataclasses.replace(args, policies=tuple(policies))
    records_path = args.out_dir / ("records-quick.jsonl" if args.quick else "records.jsonl")
    episodes = run_episodes(
        policies,
        scenarios,
        max_retries=args.max_retries,
        seeds=args.seeds,
        records=records_path,
        workers=args.workers,
    )
    model_rows = int(agent.model.extra.get("rows", 0))
    train_walls = load_dataset(Path(agent.model.extra.get("data", "data/train"))).sort_values("trial")
    training, training_wall = {}, {}
    for name, policy in policies.items():
        declared = getattr(policy, "training_pours", None)
        if declared is None and "~" in name:
            declared = int(name.partition("~")[2])
        training[name] = declared if declared is not None else model_rows
        # model-based: the one-core simulation time of the pours the model learned from
        wall = getattr(policy, "training_wall_s", None)
        training_wall[name] = (
            float(wall) if wall is not None else float(train_walls["wall_time_s"].head(training[name]).sum())
        )
    firsts = [ep.first_trial for ep in episodes if ep.seed == 0]
    latency = {name: proposal_latency_ms(p, firsts) for name, p in policies.items()}
    metrics = summarize(episodes, args.max_retries, policies)
    return report(args, metrics, latency, training, training_wall, float(df["wall_time_s"].median()))


def proposal_latency_ms(policy: RetryPolicy, trials: list[FailedTrial], n: int = 20) -> float:
    """Median wall time of one proposal (no simulation, one torch thread), over up to ``n``
    distinct trials; timed apart from the pours, so a resumed run reports it too."""
    unique = list(dict.fromkeys(trials))[:n]
    rng = np.random.default_rng(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as benchmarks.agent_speed: comparable on a loaded machine
    times = []
    try:
        for trial in [unique[0], *unique] if unique else []:  # the first call warms up
            t0 = time.perf_counter()
            policy.propose(trial, rng)
            times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    return float(np.median(times[1:]) * 1e3) if times else float("nan")


def report(
    args: Args,
    metrics: dict[str, Any],
    latency_ms: dict[str, float],
    training_pours: dict[str, int],
    training_wall_s: dict[str, float] | None = None,
    fallback_pour_s: float = float("nan"),
) -> dict[str, Any]:
    """The harness's metrics plus proposal latency, training budgets and wall times; written as
    JSON, a markdown table and a plot."""
    results: dict[str, Any] = {}
    # pours recorded without a wall time count at the median pour of the evaluation dataset
    for name in args.policies:
        if name not in metrics:
            continue
        m = dict(metrics[name])
        ms = latency_ms.get(name)
        unmeasured = m.pop("pours_unmeasured")
        sim_wall = m.pop("pours_wall_s")
        proposals = m.pop("proposals")
        results[name] = {
            **m,
            # model-based policies share the shipped model, fitted on the training set's pours
            "simulator_calls_training": training_pours.get(name, 0),
            "proposal_ms": ms,
            # one-core simulation time of the evaluation pours plus the proposals' compute
            "wall_s_evaluation": sim_wall
            + unmeasured * fallback_pour_s
            + (proposals * ms / 1e3 if ms is not None and np.isfinite(ms) else 0.0),
            "wall_s_evaluation_estimated_pours": unmeasured,
            "wall_s_training": (training_wall_s or {}).get(name),
        }
    out = {
        "command": command_line(),
        "machine": machine(),
        "dataset": str(args.dataset),
        "spill_trials": args.n_trials,
        "skipped_spill_trials": args.skip,
        "max_retries": args.max_retries,
        "note": "training simulator calls: the pours of the shipped model's training set, shared by "
        "every model-based policy (causal, greedy, bfs); RL agents, the model-free baselines and "
        "user policies declare their own through a training_pours attribute (without one, a user "
        "policy is counted like the model-based ones). Wall times: one-core simulation time of the "
        "pours (training: the training set's pours, or the RL run's wall time, learning included) "
        "plus the proposals' compute. mean_return: the episode return under PouringSpill-v0's "
        "reward (pouring_env.task.RetryEpisode)",
        "policies": results,
    }
    stem = "results-quick" if args.quick else "results"
    write_json(args.out_dir / f"{stem}.json", out)
    (args.out_dir / f"{stem}.md").write_text(markdown(out))
    plot(out, args.out_dir / f"{stem}.png")
    print(markdown(out))
    return out


def _num(x: float | None, unit: float = 1.0, digits: int = 1) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x / unit:.{digits}f}"


def markdown(out: dict[str, Any]) -> str:
    k = out["max_retries"]
    lines = [
        f"Spill trials: {out['spill_trials']} of `{out['dataset']}`"
        + (f" after the first {out['skipped_spill_trials']}" if out.get("skipped_spill_trials") else "")
        + f"; command: `{out['command']}`",
        "",
        f"| policy | coverage | first-retry success (95% CI) | success within {k} | given a proposal | "
        "mean change | sim calls (evaluation) | sim calls (training) | ms per proposal | "
        "wall, evaluation (min) | wall, training (h) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in out["policies"].items():
        fr = r["first_retry_success"]
        sk = r["success_within_k"][k] if k in r["success_within_k"] else r["success_within_k"][str(k)]
        given = r["first_retry_success_given_proposal"]
        change = r["mean_normalized_change"]
        lines.append(
            f"| {name} | {100 * r['coverage']['rate']:.1f}% | {100 * fr['rate']:.1f}% "
            f"({100 * fr['ci'][0]:.1f}-{100 * fr['ci'][1]:.1f}) | {100 * sk['rate']:.1f}% | "
            f"{'-' if given is None else f'{100 * given:.1f}%'} | "
            f"{'-' if change is None else f'{change:.3f}'} | {r['simulator_calls_evaluation']} | "
            f"{r['simulator_calls_training']} | {_num(r.get('proposal_ms'))} | "
            f"{_num(r.get('wall_s_evaluation'), 60, 2)} | {_num(r.get('wall_s_training'), 3600, 2)} |"
        )
    return "\n".join(lines) + "\n"


def plot(out: dict[str, Any], path: Path) -> None:
    """Success within k retries per policy; first-retry success against the size of the change
    (up and to the left is better: a clean pour with a smaller change); and that panel zoomed
    on the policies that fix at least 85% with a change under 0.6, labelled."""
    fig, (ax, bx, cx) = plt.subplots(1, 3, figsize=(16, 5.2))
    for i, (name, r) in enumerate(out["policies"].items()):
        color, marker = f"C{i % 10}", "osD^v"[i // 10 % 5]
        ks = sorted(int(k) for k in r["success_within_k"])
        rates = [r["success_within_k"][k if k in r["success_within_k"] else str(k)]["rate"] for k in ks]
        ax.plot(ks, rates, marker=marker, color=color, label=name)
        fr, change = r["first_retry_success"], r["mean_normalized_change"]
        if change is None:
            continue
        err = [[fr["rate"] - fr["ci"][0]], [fr["ci"][1] - fr["rate"]]]
        bx.errorbar(change, fr["rate"], yerr=err, marker=marker, color=color, capsize=2)
        if fr["rate"] >= 0.85 and change <= 0.6:
            cx.errorbar(change, fr["rate"], yerr=err, marker=marker, color=color, capsize=2)
            cx.annotate(name, (change, fr["rate"]), fontsize=6, xytext=(3, 2), textcoords="offset points")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("retries allowed")
    ax.set_ylabel("share of spill trials fixed")
    ax.set_ylim(0, 1.02)
    for axis in (bx, cx):
        axis.set_xlabel("mean normalized change of the first retry (sum over RC, FU, RD)")
        axis.set_ylabel("first-retry success (95% CI)")
    bx.set_ylim(0, 1.02)
    cx.set_title("zoom: success >= 0.85, change <= 0.6", fontsize=9)
    for axis in (ax, bx, cx):
        axis.grid(alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=6, fontsize=7)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    run(tyro.cli(Args))
