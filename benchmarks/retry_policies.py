"""Retry policies compared in the real simulator on held-out spill trials.

Every retry is judged by running the simulator, never by the learned model. For each policy and
seed, each spill trial of the test set is an episode: the policy proposes retry parameters from
the failed trial, the pour is simulated, and on another spill the policy proposes again from the
new outcome, up to ``max_retries``. A policy that declines ends the episode as a failure (and
counts against its coverage when it declines at the first retry).

The simulator seed of a retry depends only on (trial, seed, attempt): every policy faces the same
marble arrangements (common random numbers). Records are appended to ``records.jsonl`` after each
batch of pours, so a killed run continues where it stopped with the same command.

Run: ``python -m benchmarks.retry_policies`` (see Args), ``--quick`` for a smoke run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
import tyro
from matplotlib.ticker import MaxNLocator
from tqdm.auto import tqdm

from benchmarks.common import bootstrap_mean_ci, command_line, machine, write_json
from causal_agent.agent import CausalRetryAgent
from causal_agent.baselines import (
    AutoCausal,
    BreadthFirstSearch,
    JointCausal,
    PredictiveGreedy,
    RandomRetry,
    SafeCorner,
)
from causal_agent.policy import FailedTrial, Proposal, RetryPolicy
from pouring_env.dataset import TrialTask, load_dataset, map_trials
from pouring_env.params import PourParams
from pouring_env.sim import SimConfig

STOCHASTIC = ("random",)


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


def make_policy(name: str, agent: CausalRetryAgent) -> RetryPolicy:
    """Policies by name: ``kind-variables[@threshold]``, e.g. ``causal-rd``, ``causal-auto@0.05``,
    ``causal-auto@0.05,0.1`` (a margin first, then the plain threshold: ``AutoCausal.thresholds``),
    ``causal-joint@0.05,0.1`` (actual causes changed together: ``JointCausal``; ``greedy-joint``
    is the same search without the actual-causation test),
    ``causal-auto~3000`` (any model-based policy, with the model fitted on 3000 training pours),
    ``random-fu``, ``greedy-rd``, ``bfs-rc+fu+rd``, ``corner-rc+fu+rd``; ``rl-ppo`` / ``rl-sac``
    (``rl-ppo-s1``: training seed 1) load the latest checkpoint of ``benchmarks.rl_train``
    (named with its seed and training pours, e.g. rl-ppo-s0-3000p)."""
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
    if spec in ("causal-joint", "greedy-joint"):  # greedy-joint: the same search, no AC test
        return JointCausal(
            CausalRetryAgent(agent.model, threshold=threshold),
            name=name,
            thresholds=thresholds,
            causes_only=kind == "causal",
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
    if kind == "rl":  # rl-ppo, rl-sac-s1: the latest checkpoint of benchmarks.rl_train (seed 0 default)
        from benchmarks.rl_train import load_policy

        algo, _, seed = variables.partition("-s")
        return load_policy(algo, int(seed or 0))
    raise ValueError(f"unknown policy {name!r}")


def retry_seed(trial: int, seed: int, attempt: int) -> int:
    digest = hashlib.sha256(f"{trial}/{seed}/{attempt}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


@dataclass
class Episode:
    policy: str
    seed: int
    trial: int
    state: FailedTrial
    original: FailedTrial
    attempts: list[dict[str, Any]] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return bool(self.attempts) and (self.attempts[-1]["success"] or self.attempts[-1]["declined"])


def _retry_state(ep: Episode, rec: dict[str, Any], max_retries: int) -> FailedTrial:
    """The failed retry as the next proposal's input (what the env would observe)."""
    o = ep.original
    return FailedTrial(
        rec["rc"],
        rec["fu"],
        rec["rd"],
        rec["rv"],
        True,
        rec["spilled_fraction"],
        (o.rc, o.fu, o.rd),
        max_retries - rec["attempt"],
    )


def _load_records(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill: its pour is simply redone
            continue
    return out


def run(args: Args, extra_policies: dict[str, RetryPolicy] | None = None) -> dict[str, Any]:
    """Evaluate ``args.policies`` plus any ``extra_policies`` (name -> your own RetryPolicy)."""
    if args.quick:
        args = dataclasses.replace(args, n_trials=4, max_retries=1, seeds=1)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    df = load_dataset(args.dataset)
    spills = df[df["spilled"]].sort_values("trial").iloc[args.skip : args.skip + args.n_trials]
    agent = CausalRetryAgent.load(args.weights)
    policies = {p.name: p for p in (make_policy(name, agent) for name in args.policies)}
    policies.update(extra_policies or {})
    args = dataclasses.replace(args, policies=tuple(policies))
    records_path = args.out_dir / ("records-quick.jsonl" if args.quick else "records.jsonl")

    episodes: dict[tuple[str, int, int], Episode] = {}
    for name in policies:
        n_seeds = args.seeds if name.startswith(STOCHASTIC) else 1
        for seed in range(n_seeds):
            for row in spills.itertuples():
                trial = FailedTrial(
                    row.rc,
                    row.fu,
                    row.rd,
                    row.rv,
                    True,
                    float(row.spilled_fraction),
                    (row.rc, row.fu, row.rd),
                    args.max_retries,
                )
                episodes[(name, seed, int(row.trial))] = Episode(name, seed, int(row.trial), trial, trial)
    for rec in _load_records(records_path):  # resume
        ep = episodes.get((rec["policy"], rec["seed"], rec["trial"]))
        if ep is not None and rec["attempt"] == len(ep.attempts) + 1:
            ep.attempts.append(rec)
            if not rec["declined"]:
                ep.state = _retry_state(ep, rec, args.max_retries)

    with records_path.open("a") as sink:
        for attempt in range(1, args.max_retries + 1):
            active = [ep for ep in episodes.values() if not ep.done and len(ep.attempts) == attempt - 1]
            if not active:
                continue
            tasks: list[TrialTask] = []
            pending: dict[int, tuple[Episode, dict[str, Any], Proposal]] = {}
            for ep in active:
                policy = policies[ep.policy]
                rng = np.random.default_rng([ep.seed, ep.trial, attempt])
                prop: Proposal = policy.propose(ep.state, rng)
                base = {"policy": ep.policy, "seed": ep.seed, "trial": ep.trial, "attempt": attempt}
                if prop.params is None:
                    rec = {**base, "declined": True, "success": False, "reason": prop.reason}
                    ep.attempts.append(rec)
                    sink.write(json.dumps(rec) + "\n")
                    continue
                key = len(tasks)
                params = PourParams.from_mapping(prop.params)
                tasks.append(TrialTask(key, params, retry_seed(ep.trial, ep.seed, attempt), SimConfig()))
                pending[key] = (ep, base, prop)
            sink.flush()
            bar = tqdm(total=len(tasks), desc=f"retry {attempt}", unit="pour")
            for out in map_trials(tasks, args.workers):
                ep, base, prop = pending[out["trial"]]
                assert prop.params is not None
                rec = {
                    **base,
                    "declined": False,
                    "invalid": "invalid_reason" in out,
                    "success": bool("invalid_reason" not in out and not out["spilled"]),
                    "rc": prop.params["rc"],
                    "fu": prop.params["fu"],
                    "rd": prop.params["rd"],
                    "rv": float(out.get("rv", ep.state.rv)),
                    "spilled_fraction": float(out.get("spilled_fraction", float("nan"))),
                    "wall_s": float(out.get("wall_time_s", float("nan"))),
                    "changed": list(prop.changed),
                    "change": prop.normalized_change(ep.original),
                    "predicted_spill": prop.predicted_spill,
                    "reason": prop.reason,
                }
                ep.attempts.append(rec)
                ep.state = _retry_state(ep, rec, args.max_retries)
                sink.write(json.dumps(rec) + "\n")
                sink.flush()
                bar.update(1)
            bar.close()
    model_rows = int(agent.model.extra.get("rows", 0))
    train_walls = load_dataset(Path(agent.model.extra.get("data", "data/train"))).sort_values("trial")
    training, training_wall = {}, {}
    for name, policy in policies.items():
        declared = getattr(policy, "training_pours", None)
        if declared is None and "~" in name:
            declared = int(name.partition("~")[2])
        training[name] = (
            declared if declared is not None else 0 if name.startswith(STOCHASTIC) else model_rows
        )
        # model-based: the one-core simulation time of the pours the model learned from
        wall = getattr(policy, "training_wall_s", None)
        training_wall[name] = (
            float(wall) if wall is not None else float(train_walls["wall_time_s"].head(training[name]).sum())
        )
    latency = {
        name: proposal_latency_ms(p, [ep.original for ep in episodes.values()])
        for name, p in policies.items()
    }
    return summarize(args, episodes, latency, training, training_wall, float(df["wall_time_s"].median()))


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


def _measured(attempt: dict[str, Any]) -> bool:
    return bool(np.isfinite(attempt.get("wall_s", np.nan)))


def summarize(
    args: Args,
    episodes: dict,
    latency_ms: dict[str, float],
    training_pours: dict[str, int],
    training_wall_s: dict[str, float] | None = None,
    fallback_pour_s: float = float("nan"),
) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    results: dict[str, Any] = {}
    # records from before pours' wall times were kept: estimated at the median measured pour
    # (of these records, or else of the evaluation dataset's own pours)
    walls = [a["wall_s"] for ep in episodes.values() for a in ep.attempts if _measured(a)]
    median_pour_s = float(np.median(walls)) if walls else fallback_pour_s
    for name in args.policies:
        eps = [ep for ep in episodes.values() if ep.policy == name]
        if not eps:
            continue
        first = [ep.attempts[0] if ep.attempts else None for ep in eps]
        covered = np.array([a is not None and not a["declined"] for a in first], dtype=float)
        success_k = {}
        for k in range(1, args.max_retries + 1):
            s = np.array([any(a["success"] for a in ep.attempts[:k]) for ep in eps], dtype=float)
            success_k[k] = {"rate": float(s.mean()), "ci": bootstrap_mean_ci(s, rng)}
        first_ok = np.array([a is not None and a["success"] for a in first], dtype=float)
        given = first_ok[covered == 1]
        changes = np.array([a["change"] for a in first if a is not None and not a["declined"]])
        calls = sum(sum(1 for a in ep.attempts if not a["declined"]) for ep in eps)
        poured = [a for ep in eps for a in ep.attempts if not a["declined"]]
        unmeasured = sum(1 for a in poured if not _measured(a))
        sim_wall = sum(a["wall_s"] for a in poured if _measured(a))
        proposals = sum(len(ep.attempts) for ep in eps)
        ms = latency_ms.get(name)
        results[name] = {
            "episodes": len(eps),
            "coverage": {"rate": float(covered.mean()), "ci": bootstrap_mean_ci(covered, rng)},
            "first_retry_success": {"rate": float(first_ok.mean()), "ci": bootstrap_mean_ci(first_ok, rng)},
            "first_retry_success_given_proposal": float(given.mean()) if given.size else None,
            "success_within_k": success_k,
            "mean_normalized_change": float(changes.mean()) if changes.size else None,
            "simulator_calls_evaluation": calls,
            # model-based policies share the shipped model, fitted on the training set's pours
            "simulator_calls_training": training_pours.get(name, 0),
            "proposal_ms": ms,
            # one-core simulation time of the evaluation pours plus the proposals' compute
            "wall_s_evaluation": sim_wall
            + unmeasured * median_pour_s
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
        "every model-based policy (causal, greedy, bfs); RL agents and user policies report their "
        "own through a training_pours attribute (without one, a user policy is counted like the "
        "model-based ones unless its name starts with 'random'). Wall times: one-core simulation "
        "time of the pours (training: the training set's pours, or the RL run's wall time, "
        "learning included) plus the proposals' compute; wall_s_evaluation_estimated_pours "
        "pours recorded before wall times were kept count at the median measured pour",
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
