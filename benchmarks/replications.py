"""Empirical success of the causal agent's alternatives over replications (paper, Figure 10).

A random subset of the test set's spill trials (seeded); for each, the causal agent's RD and FU
alternatives (threshold 0.1) are each poured ``reps`` times with different marble arrangements.
The per-trial success rate (clean pours / reps) is histogrammed. Records are appended to a JSONL
file, so a killed run resumes.

Run: ``python -m benchmarks.replications`` (paper: 100 trials x 10 replications).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import tyro
from tqdm.auto import tqdm

from causal_agent.agents.causal import CausalRetryAgent
from pouring_env.dataset import TrialTask, load_dataset, map_trials
from pouring_env.params import PourParams
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.records import RecordStore
from pouring_env.seeding import derive_seed
from pouring_env.sim.pour import SimConfig
from pouring_env.task import FailedTrial


@dataclass
class Args:
    dataset: Path = Path("data/test")
    n_trials: int = 100
    reps: int = 10
    seed: int = 0
    workers: int = 2
    out: Path = Path("benchmarks/results/replications.json")


def main(args: Args) -> dict[str, Any]:
    df = load_dataset(args.dataset)
    spills = df[df["spilled"]]
    pick = np.random.default_rng(args.seed).choice(
        len(spills), size=min(args.n_trials, len(spills)), replace=False
    )
    rows = spills.iloc[np.sort(pick)].to_dict("records")
    agent = CausalRetryAgent.load()
    records_path = args.out.with_suffix(".jsonl")
    done = {(r["trial"], r["variable"], r["rep"]) for r in RecordStore(records_path).read()}
    tasks: list[TrialTask] = []
    meta: dict[int, tuple[int, str, int]] = {}
    proposals: dict[str, dict[int, float | None]] = {"rd": {}, "fu": {}}
    for row in rows:
        trial = FailedTrial.from_record(row)
        for v in ("rd", "fu"):
            prop = agent.propose(trial, variables=(v,))
            proposals[v][int(row["trial"])] = None if prop.params is None else prop.params[v]
            if prop.params is None:
                continue
            for rep in range(args.reps):
                if (int(row["trial"]), v, rep) in done:
                    continue
                key = len(tasks)
                seed = derive_seed(int(row["trial"]), rep, 17)
                tasks.append(TrialTask(key, PourParams.from_mapping(prop.params), seed, SimConfig()))
                meta[key] = (int(row["trial"]), v, rep)
    with RecordStore(records_path) as store:
        for out in tqdm(map_trials(tasks, args.workers), total=len(tasks), desc="replications", unit="pour"):
            index, v, rep = meta[out["trial"]]
            ok = "invalid_reason" not in out and not out["spilled"]
            store.append({"trial": index, "variable": v, "rep": rep, "success": ok})
    selected = {int(row["trial"]) for row in rows}
    recs = RecordStore(records_path).read()
    recs = [r for r in recs if r["trial"] in selected and r["rep"] < args.reps]  # this selection only
    result: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "trials": len(rows),
        "reps": args.reps,
    }
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, v in zip(axes, ("rd", "fu"), strict=True):
        per_trial: dict[int, list[bool]] = {}
        for r in recs:
            if r["variable"] == v:
                per_trial.setdefault(r["trial"], []).append(r["success"])
        rates = np.array([np.mean(s) for s in per_trial.values()])
        result[v] = {
            "trials_with_alternative": sum(p is not None for p in proposals[v].values()),
            "mean_success_rate": float(rates.mean()) if rates.size else None,
            "share_above_chance": float((rates > 0.5).mean()) if rates.size else None,
            "histogram": np.histogram(rates, bins=np.linspace(0, 1, 11))[0].tolist(),
        }
        ax.hist(rates, bins=np.linspace(0, 1, 11), edgecolor="k")
        ax.set_title(f"alternative {v.upper()} ({len(rates)} trials x {args.reps})")
        ax.set_xlabel("empirical success rate")
    axes[0].set_ylabel("trials")
    fig.tight_layout()
    fig.savefig(args.out.with_suffix(".png"), dpi=110)
    plt.close(fig)
    write_json(args.out, result)
    print(result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
