"""Oracle ablation: is the causal agent's shortfall model error or selection error?

On a subset of the test set's spill trials, every variable (RC, FU, RD) is swept over a grid with
the others kept at the trial's values, and each grid point is poured ``grid_reps`` times: the
simulator's own spill probability P_sim(S | do(v = x)). The learned model predicts the same
points, P_model(S | do(RC, FU, RD)) (RV sampled from its mechanism, as the greedy baseline).

Two predictors (model, simulator) x two selection rules pick one single-variable change per trial:

* ``closest``: the smallest normalized change |x - x0| / range among grid points with P below
  ``threshold`` (the agent's rule; a simulator point qualifies when its empirical rate is below);
* ``lowest``: the grid point with the lowest P (ties: smallest change).

The shipped agent's own causal-auto proposal (continuous, not on the grid) is the fifth choice.
Every chosen point is then poured ``eval_reps`` times on fresh marble arrangements (the same ones
for every choice of a trial) and its success rate is the verdict. So:

* model error = what the model-based choice loses against the oracle with the same rule,
* selection error = what the oracle with the agent's rule loses against perfect knowledge: its
  success below 100% (threshold too close, noise in the estimate the choice was made on).

Records are appended to a JSONL file (one line per pour), so a killed run resumes with the same
command. Run: ``python -m benchmarks.oracle_ablation`` (``OracleAblation``'s fields as flags).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm.auto import tqdm

from benchmarks import RESULTS
from causal_agent.agents.causal import AutoCausal, CausalRetryAgent
from pouring_env.analysis import bootstrap_mean_ci
from pouring_env.dataset import TrialTask, load_dataset, map_trials
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, PourParams, normalized_changes
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.records import RecordStore
from pouring_env.seeding import derive_seed
from pouring_env.sim.pour import SimConfig
from pouring_env.task import FailedTrial

PREDICTORS = ("model", "simulator")
RULES = ("closest", "lowest")


@dataclass
class OracleAblation:
    """The study's settings."""

    dataset: Path = Path("data/test")
    n_trials: int = 20
    """spill trials (the first ones by trial index, a subset of the retry benchmark's)"""
    grid: int = 7
    """grid points per variable, evenly over its range"""
    grid_reps: int = 6
    eval_reps: int = 10
    threshold: float = 0.1
    workers: int = 2
    out: Path = RESULTS / "oracle_ablation.json"
    """results (``.json``, ``.md``, ``.png``) and the records beside them (``.jsonl``)"""


def _pour_all(
    jobs: dict[tuple, tuple[dict[str, float], int]], done: set[tuple], path: Path, workers: int, desc: str
) -> None:
    """Pour every job (key -> (params, seed)) not yet in ``done``, appending one record each."""
    todo = [k for k in jobs if k not in done]
    tasks = [
        TrialTask(i, PourParams.from_mapping(jobs[k][0]), jobs[k][1], SimConfig()) for i, k in enumerate(todo)
    ]
    with RecordStore(path) as store:
        for out in tqdm(map_trials(tasks, workers), total=len(tasks), desc=desc, unit="pour"):
            key = todo[out["trial"]]
            invalid = "invalid_reason" in out
            store.append(
                {"key": list(key), "invalid": invalid, "spilled": None if invalid else bool(out["spilled"])}
            )
            done.add(key)


def _choose(
    p: dict[str, np.ndarray], grids: dict[str, np.ndarray], trial: FailedTrial, rule: str, thr: float
):
    """(variable, value, P) of the chosen single-variable change, or None."""
    best: tuple[tuple[float, float], str, float, float] | None = None
    for v in PARAM_NAMES:
        lo, hi = PARAM_RANGES[v]
        for x, pv in zip(grids[v], p[v], strict=True):
            change = abs(x - getattr(trial, v)) / (hi - lo)
            if change < 1e-9 or not np.isfinite(pv) or (rule == "closest" and not pv < thr):
                continue
            score = (change, pv) if rule == "closest" else (pv, change)
            if best is None or score < best[0]:
                best = (score, v, float(x), float(pv))
    return None if best is None else best[1:]


def run_oracle_ablation(args: OracleAblation) -> dict[str, Any]:
    """Pour the grid and the chosen points (resumable from the records) and write the results."""
    df = load_dataset(args.dataset)
    rows = df[df["spilled"]].sort_values("trial").head(args.n_trials).to_dict("records")
    agent = CausalRetryAgent.load(threshold=args.threshold)
    auto = AutoCausal(agent)
    records_path = args.out.with_suffix(".jsonl")
    records = RecordStore(records_path).read()
    spilled: dict[tuple, bool] = {tuple(r["key"]): r["spilled"] for r in records if not r["invalid"]}
    done = {tuple(r["key"]) for r in records}
    grids: dict[str, np.ndarray] = {v: np.linspace(*PARAM_RANGES[v], args.grid) for v in PARAM_NAMES}

    # phase 1: the simulator's spill probability on the grid
    jobs: dict[tuple, tuple[dict[str, float], int]] = {}
    for row in rows:
        t = int(row["trial"])
        for vi, v in enumerate(PARAM_NAMES):
            for gi, x in enumerate(grids[v]):
                for rep in range(args.grid_reps):
                    params: dict[str, float] = {k: float(row[k]) for k in PARAM_NAMES}
                    params[v] = float(x)
                    jobs[("grid", t, v, gi, rep)] = (params, derive_seed(t, vi, gi, rep, 23))
    _pour_all(jobs, done, records_path, args.workers, "grid")
    spilled |= {tuple(r["key"]): r["spilled"] for r in RecordStore(records_path).read() if not r["invalid"]}

    # choices of every predictor x rule, plus the agent's own proposal
    per_trial: list[dict[str, Any]] = []
    errors: list[tuple[float, float]] = []  # (P_model, P_sim) at every grid point
    for row in rows:
        t = int(row["trial"])
        trial = FailedTrial.from_record(row)
        p_model: dict[str, np.ndarray] = {}
        p_sim: dict[str, np.ndarray] = {}
        for v in PARAM_NAMES:
            sweep: dict[str, np.ndarray] = {k: np.full(args.grid, float(row[k])) for k in PARAM_NAMES}
            sweep[v] = grids[v]
            p_model[v] = agent.predict_spill(sweep)
            rates = []
            for gi in range(args.grid):
                s = [spilled[k] for rep in range(args.grid_reps) if (k := ("grid", t, v, gi, rep)) in spilled]
                rates.append(np.mean(s) if s else np.nan)
            p_sim[v] = np.array(rates)
            errors += list(zip(p_model[v], p_sim[v], strict=True))
        choices: dict[str, Any] = {}
        for pred, p in (("model", p_model), ("simulator", p_sim)):
            for rule in RULES:
                c = _choose(p, grids, trial, rule, args.threshold)
                choices[f"{pred}-{rule}"] = (
                    None if c is None else {"variable": c[0], "value": c[1], "p": c[2]}
                )
        prop = auto.propose(trial, np.random.default_rng(0))
        choices["agent-auto"] = (
            None
            if prop.params is None
            else {"params": prop.params, "changed": list(prop.changed), "p": prop.predicted_spill}
        )
        per_trial.append({"trial": t, "row": row, "choices": choices})

    # phase 2: judge each chosen point on fresh arrangements (common to all choices of a trial)
    jobs = {}
    for item in per_trial:
        t, row = item["trial"], item["row"]
        for name, c in item["choices"].items():
            if c is None:
                continue
            params = c.get("params") or (
                {k: float(row[k]) for k in PARAM_NAMES} | {c["variable"]: c["value"]}
            )
            c["params"] = params
            for rep in range(args.eval_reps):
                jobs[("eval", t, name, rep)] = (params, derive_seed(t, rep, 29))
    _pour_all(jobs, done, records_path, args.workers, "evaluate")
    spilled |= {tuple(r["key"]): r["spilled"] for r in RecordStore(records_path).read() if not r["invalid"]}

    rng = np.random.default_rng(0)
    names = [f"{p}-{r}" for p in PREDICTORS for r in RULES] + ["agent-auto"]
    summary: dict[str, Any] = {}
    for name in names:
        succ, chg, cover, pred_p = [], [], [], []
        for item in per_trial:
            c = item["choices"][name]
            cover.append(c is not None)
            if c is None:
                succ.append(0.0)
                continue
            ok = [
                not spilled[e]
                for rep in range(args.eval_reps)
                if (e := ("eval", item["trial"], name, rep)) in spilled
            ]
            succ.append(float(np.mean(ok)) if ok else np.nan)
            trial = FailedTrial.from_record(item["row"])
            chg.append(float(normalized_changes(c["params"], trial.params()).sum()))
            pred_p.append(c["p"])
        succ_a = np.array(succ)
        covered = np.array(cover)
        summary[name] = {
            "coverage": float(covered.mean()),
            "success_rate": float(np.nanmean(succ_a)),
            "success_ci": bootstrap_mean_ci(succ_a[np.isfinite(succ_a)], rng),
            "success_given_proposal": float(np.nanmean(succ_a[covered])) if covered.any() else None,
            "mean_p_at_choice": float(np.mean(pred_p)) if pred_p else None,
            "mean_normalized_change": float(np.mean(chg)) if chg else None,
            "variables": {
                v: sum(
                    1
                    for it in per_trial
                    if (c := it["choices"][name]) and v in c.get("changed", [c.get("variable")])
                )
                for v in PARAM_NAMES
            },
        }
    err = np.array(errors, dtype=float)
    err = err[np.isfinite(err).all(axis=1)]
    result = {
        "command": command_line(),
        "machine": machine(),
        "trials": len(rows),
        "grid": args.grid,
        "grid_reps": args.grid_reps,
        "eval_reps": args.eval_reps,
        "threshold": args.threshold,
        "simulator_calls": len({tuple(r["key"]) for r in RecordStore(records_path).read()}),
        "model_vs_simulator": {
            "points": len(err),
            "mean_abs_error": float(np.abs(err[:, 0] - err[:, 1]).mean()),
            "mean_signed_error": float((err[:, 0] - err[:, 1]).mean()),
            "below_threshold_model_share_sim_below": float(
                (err[err[:, 0] < args.threshold, 1] < args.threshold).mean()
            )
            if (err[:, 0] < args.threshold).any()
            else None,
        },
        "choices": summary,
        "per_trial": [{"trial": it["trial"], **{n: it["choices"][n] for n in names}} for it in per_trial],
    }
    write_json(args.out, result)
    args.out.with_suffix(".md").write_text(markdown(result))
    plot(err, summary, args.out.with_suffix(".png"), args.threshold)
    print(markdown(result))
    return result


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def markdown(r: dict[str, Any]) -> str:
    m = r["model_vs_simulator"]
    lines = [
        f"{r['trials']} spill trials; grid {r['grid']} points x {r['grid_reps']} pours per variable; "
        f"each choice judged on {r['eval_reps']} fresh pours; threshold {r['threshold']}; "
        f"{r['simulator_calls']} simulator calls. Command: `{r['command']}`",
        "",
        f"Model vs simulator on {m['points']} grid points: mean |P_model - P_sim| {m['mean_abs_error']:.3f}, "
        f"mean signed {m['mean_signed_error']:+.3f}.",
        "",
        "| choice | coverage | success (95% CI) | given a proposal | P at choice | mean change |",
        "|---|---|---|---|---|---|",
    ]
    for name, s in r["choices"].items():
        g = s["success_given_proposal"]
        lines.append(
            f"| {name} | {100 * s['coverage']:.0f}% | {100 * s['success_rate']:.1f}% "
            f"({100 * s['success_ci'][0]:.1f}-{100 * s['success_ci'][1]:.1f}) | "
            f"{'-' if g is None else f'{100 * g:.1f}%'} | "
            f"{_fmt(s['mean_p_at_choice'])} | {_fmt(s['mean_normalized_change'])} |"
        )
    return "\n".join(lines) + "\n"


def plot(err: np.ndarray, summary: dict[str, Any], path: Path, threshold: float) -> None:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.scatter(
        err[:, 0], err[:, 1] + np.random.default_rng(0).uniform(-0.015, 0.015, len(err)), s=8, alpha=0.5
    )
    a.plot([0, 1], [0, 1], "k--", lw=1)
    a.axvline(threshold, color="r", lw=0.8)
    a.set_xlabel("P_model(S | do(v = x))")
    a.set_ylabel("P_sim measured (jittered)")
    a.set_title("grid points: model vs simulator")
    names = list(summary)
    rates = [summary[n]["success_rate"] for n in names]
    lo = [summary[n]["success_rate"] - summary[n]["success_ci"][0] for n in names]
    hi = [summary[n]["success_ci"][1] - summary[n]["success_rate"] for n in names]
    b.bar(range(len(names)), rates, yerr=[lo, hi], capsize=3, color="C1")
    b.set_xticks(range(len(names)), names, rotation=30, ha="right")
    b.set_ylim(0, 1.05)
    b.axhline(0.95, color="k", ls=":", lw=1)
    b.set_ylabel("success rate of the chosen retry")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
