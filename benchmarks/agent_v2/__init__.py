"""The causal agent v2 on the validation set: retry episodes, calibration, data efficiency, speed.

Every design choice of the agent v2 (``causal_agent.agents.expected_return``) is made here, on
``data/val`` only; ``data/test`` stays sealed. The validation spills are split once, by trial
order, before any run: the first 200 spill trials are the *design* split (variants are compared
there and the shipped one is picked), the remaining ones the *confirm* split (run once, with the
picked variant and the baselines, for the target).

Functions (each resumable and writing under ``benchmarks/results/agent_v2/``; the subcommands of
``python -m benchmarks.agent_v2``):

* ``episodes`` (``--split design|confirm``): retry episodes judged by the simulator (the harness of
  ``pouring_env.evaluation``, up to 5 retries, the task's reward), with the mean return, its
  paired difference to BFS and to the other policies (bootstrap over trials, common random
  numbers), first-retry success and success within 5 (Wilson), the first retry's change D, and
  later-retry success (episodes whose first retry spilled).
* ``calibration``: P(S | do(RC, FU, RD)) of the single shipped model and of ensembles of 1-16
  members against the outcomes of every ``data/val`` pour: Brier score, ECE, log loss and a
  reliability plot.
* ``data_efficiency`` (``data-efficiency``): the agent v2 with and without the actual-causation
  restriction, its ensemble fitted on the first 100 / 300 / 1,000 / 3,000 / 6,000 training
  pours, on the design split.
* ``speed``: proposal latency (one core, one torch thread) and the ensemble's fit time on 6,000
  pours.

Run: ``python -m benchmarks.agent_v2 episodes --split design`` (and the other subcommands).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from benchmarks import RESULTS
from benchmarks.learning_curves import BUDGETS, MODELS_DIR
from causal_agent.agents.causal import CausalRetryAgent
from causal_agent.agents.expected_return import SHIPPED_ENSEMBLE_PATH, ExpectedReturnAgent
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.policies import Context, make_policy
from causal_agent.pouring import NODE, POURING_VARIABLES, paper_dag, to_model_frame
from pouring_env.analysis import analyse, calibration_scores, estimate_text
from pouring_env.dataset import load_dataset
from pouring_env.evaluation import (
    Episode,
    decision_calibration,
    outcomes,
    proposal_latency_ms,
    run_episodes,
    spill_scenarios,
)
from pouring_env.params import PARAM_NAMES
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.task import RetryEpisode

CONTEXT = Context(models_dir=MODELS_DIR, train_data="data/train")

OUT = RESULTS / "agent_v2"
VAL = Path("data/val")
"""resolved from the package from any directory (``pouring_env.paths.dataset_dir``)"""
DESIGN_SPILLS = 200
"""the first 200 spill trials of data/val: the design split; the rest: the confirm split"""
MAX_RETRIES = 5


def _split(split: Literal["design", "confirm"], n_trials: int | None) -> tuple[int, int]:
    n_spills = int(load_dataset(VAL)["spilled"].sum())
    if split == "design":
        return 0, min(n_trials or DESIGN_SPILLS, DESIGN_SPILLS)
    available = n_spills - DESIGN_SPILLS
    return DESIGN_SPILLS, min(n_trials or available, available)


def analyse_split(
    episodes: list[Episode], names: list[str], reference: str, trials: list[int]
) -> dict[str, Any]:
    """The package's analysis (``pouring_env.analysis.analyse``, 2,000 resamples as when these
    results were published) plus each policy's decision calibration."""
    stats = analyse(outcomes(episodes), names, trials, MAX_RETRIES, reference=reference, resamples=2000)
    for n in names:
        stats[n]["predicted_vs_observed_at_retries"] = decision_calibration(
            ep for ep in episodes if ep.policy == n
        )
    return stats


def _first_params(episodes: list[Episode], name: str) -> dict[int, tuple[float, ...]]:
    return {
        ep.trial: tuple(getattr(ep.attempts[0], v) for v in PARAM_NAMES)
        for ep in episodes
        if ep.policy == name and ep.seed == 0 and ep.attempts and not ep.attempts[0].declined
    }


def split_title(result: dict[str, Any]) -> str:
    """The title line of a split's ``results.md``, from its ``results.json``."""
    skip, n = result["spill_trials"]["skip"], result["spill_trials"]["n"]
    return (
        f"Agent v2, {result['split']} split: spill trials {skip + 1}-{skip + n} "
        f"of `{VAL}`, up to {result['max_retries']} retries; command: `{result['command']}`"
    )


def markdown(result: dict[str, Any], title: str) -> str:
    stats = result["policies"]
    ref = stats["_reference"]
    names = [n for n in stats if not n.startswith("_")]
    lines = [
        title,
        "",
        f"| policy | mean return (95% CI) | paired vs {ref} (95% CI) | first-retry success (Wilson) "
        f"| within {MAX_RETRIES} | later-retry success | D of first retry | pours |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in sorted(names, key=lambda n: -stats[n]["mean_return"]):
        s = stats[n]
        pr = s["paired"].get(ref)
        fr, wk, lr = s["first_retry_success"], s[f"success_within_{MAX_RETRIES}"], s["later_retry_success"]
        lines.append(
            f"| {n} | {estimate_text(s['mean_return'], s['return_ci'])} | "
            + (estimate_text(pr["mean"], pr["ci"]) if pr else "0")
            + f" | {fr['successes']}/{fr['n']} ({100 * fr['ci'][0]:.1f}-{100 * fr['ci'][1]:.1f}%) | "
            f"{wk['successes']}/{wk['n']} | {lr['successes']}/{lr['n']} | "
            f"{s['mean_first_retry_change_D']:.3f} | {s['mean_pours']:.2f} |"
        )
    for a, b, why in result.get("pairs", []):
        if a in stats and b in stats:
            p = stats[a]["paired"][b]
            lines.append(f"\n{a} - {b} ({why}): {estimate_text(p['mean'], p['ci'])}")
    for k, v in result.get("differing_first_proposals", {}).items():
        lines.append(f"\nfirst proposals that differ, {k}: {v['differ']} of {v['trials']}")
    return "\n".join(lines) + "\n"


def episodes(
    split: Literal["design", "confirm"] = "design",
    policies: tuple[str, ...] = (
        "causal-v2",
        "greedy-v2",
        "causal-v2-static",
        "bfs-rc+fu+rd",
        "causal-joint@0.05,0.1",
    ),
    reference: str = "bfs-rc+fu+rd",
    n_trials: int | None = None,
    workers: int = 2,
    out_dir: Path = OUT,
) -> dict[str, Any]:
    """Retry episodes on a split of the validation spills (module docstring).

    Args:
        split: design (spills 1-200 of data/val) or confirm (the rest).
        policies: Policy names (``causal_agent.policies``).
        reference: Paired differences are reported against this one in the table.
        n_trials: At most this many spill trials of the split (default: all of it).
        workers: Simulation processes.
        out_dir: Results folder; records in ``<out_dir>/<split>/records.jsonl`` (resumable).
    """
    skip, n = _split(split, n_trials)
    scenarios = spill_scenarios(VAL, n, skip)
    pols = {name: make_policy(name, CONTEXT) for name in policies}
    folder = out_dir / split
    folder.mkdir(parents=True, exist_ok=True)
    eps = run_episodes(
        pols, scenarios, max_retries=MAX_RETRIES, seeds=3, records=folder / "records.jsonl", workers=workers
    )
    trials = [sc.trial for sc in scenarios]
    names = list(pols)
    pairs = [
        (a, b, why)
        for a, b, why in [
            ("causal-v2", "greedy-v2", "what the actual-causation restriction adds"),
            ("causal-v2", "causal-v2-static", "what learning from the episode adds"),
            ("causal-v2", "causal-joint@0.05,0.1", "v2 against v1"),
        ]
        if a in pols and b in pols
    ]
    differ = {}
    if "causal-v2" in pols and "greedy-v2" in pols:
        fa, fb = _first_params(eps, "causal-v2"), _first_params(eps, "greedy-v2")
        common = set(fa) & set(fb)
        differ["causal-v2 vs greedy-v2"] = {
            "differ": sum(not np.allclose(fa[t], fb[t]) for t in common),
            "trials": len(common),
        }
    firsts = [ep.first_trial for ep in eps if ep.seed == 0][:20]
    latency = {name: proposal_latency_ms(p, firsts) for name, p in pols.items()}
    result = {
        "command": command_line(),
        "machine": machine(),
        "dataset": str(VAL),
        "split": split,
        "spill_trials": {"skip": skip, "n": n},
        "max_retries": MAX_RETRIES,
        "policies": analyse_split(eps, names, reference, trials),
        "pairs": pairs,
        "differing_first_proposals": differ,
        "proposal_ms": latency,
    }
    write_json(folder / "results.json", result)
    text = markdown(result, split_title(result))
    (folder / "results.md").write_text(text)
    print(text)
    return result


# ---------------------------------------------------------------------- calibration
def calibration(
    sizes: tuple[int, ...] = (1, 2, 4, 8, 16), n_mc: int = 400, out_dir: Path = OUT
) -> dict[str, Any]:
    """P(S | do(RC, FU, RD)) on every data/val pour: the shipped single model, and bootstrap
    ensembles of ``sizes`` members fitted on data/train (seed 0, member k the same in every
    size), scored against the observed spills. The shipped ensemble is the 8-member one.

    Args:
        sizes: Ensemble sizes to score.
        n_mc: Monte Carlo samples of RV per probability.
        out_dir: Results folder.
    """
    val = load_dataset(VAL)
    y = val["spilled"].to_numpy(dtype=float)
    do = {NODE[v]: val[v].to_numpy(dtype=float) for v in PARAM_NAMES}
    single = CausalRetryAgent.load().model.prob("S", do, n_mc)
    train = to_model_frame(load_dataset(Path("data/train")).sort_values("trial"))
    big = ModelEnsemble.fit(paper_dag(), POURING_VARIABLES, train, members=max(sizes), seed=0)
    members = big.prob("S", do, n_mc)
    scores = {"single model (shipped)": calibration_scores(single, y)}
    for m in sizes:
        scores[f"ensemble of {m}"] = calibration_scores(members[:m].mean(0), y)
    # the same size without resampling: every member on all rows, differing by initialization
    full = ModelEnsemble.fit(paper_dag(), POURING_VARIABLES, train, members=8, seed=0, bootstrap=False)
    full_p = full.prob("S", do, n_mc)
    scores["8 members, no bootstrap"] = calibration_scores(full_p.mean(0), y)
    # the shipped file's members are the first 8 of this fit (same seeds and resamples)
    shipped = ModelEnsemble.load(SHIPPED_ENSEMBLE_PATH, POURING_VARIABLES)
    same = len(shipped) <= len(big) and np.allclose(
        shipped.prob("S", {k: v[:50] for k, v in do.items()}, n_mc), members[: len(shipped), :50]
    )
    result = {
        "command": command_line(),
        "machine": machine(),
        "pours": len(val),
        "spill_rate": float(y.mean()),
        "shipped_ensemble_matches_first_members": bool(same),
        "scores": scores,
        "member_spread": {
            "bootstrap, 8 members": {
                "mean_sd_of_P": float(members[:8].std(0).mean()),
                "p90_sd_of_P": float(np.quantile(members[:8].std(0), 0.9)),
            },
            "no bootstrap, 8 members": {
                "mean_sd_of_P": float(full_p.std(0).mean()),
                "p90_sd_of_P": float(np.quantile(full_p.std(0), 0.9)),
            },
        },
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "calibration.json", result)
    _reliability_plot(scores, out_dir / "reliability.png")
    for k, s in scores.items():
        print(f"{k:>24}: Brier {s['brier']:.4f}  ECE {s['ece']:.4f}  log loss {s['log_loss']:.4f}")
    return result


def _reliability_plot(scores: dict[str, Any], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect calibration")
    for i, key in enumerate(k for k in scores if k in ("single model (shipped)", "ensemble of 8")):
        curve = scores[key]["reliability"]
        x = [c["predicted"] for c in curve]
        yv = [c["observed"] for c in curve]
        err = [[c["observed"] - c["ci"][0] for c in curve], [c["ci"][1] - c["observed"] for c in curve]]
        ax.errorbar(
            x,
            yv,
            yerr=err,
            marker="os"[i],
            capsize=2,
            label=f"{key}: Brier {scores[key]['brier']:.3f}, ECE {scores[key]['ece']:.3f}",
        )
    ax.set_xlabel("predicted P(S | do(RC, FU, RD))")
    ax.set_ylabel("observed spill rate (95% Wilson)")
    ax.set_title("Calibration on the 3000 data/val pours", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------- data efficiency
def data_efficiency(
    budgets: tuple[int, ...] = BUDGETS,
    n_trials: int = DESIGN_SPILLS,
    workers: int = 2,
    out_dir: Path = OUT,
) -> dict[str, Any]:
    """The agent v2 with (``causal-v2~n``) and without (``greedy-v2~n``) the actual-causation
    restriction, its ensemble fitted on the first n training pours, plus BFS on the shipped
    model, on the first ``n_trials`` design spills.

    Args:
        budgets: Training pours.
        n_trials: Design spill trials (at most 200).
        workers: Simulation processes.
        out_dir: Results folder (records in the design split's ``design/records.jsonl``,
            resumable; the full budget is the shipped agent's design run).
    """
    skip, n = _split("design", n_trials)
    scenarios = spill_scenarios(VAL, n, skip)
    all_rows = len(load_dataset(Path("data/train")))

    def name(kind: str, rows: int) -> str:
        # all of data/train is the shipped ensemble: the design run's own policy and records
        return kind if rows == all_rows else f"{kind}~{rows}"

    names = [name(kind, b) for b in budgets for kind in ("causal-v2", "greedy-v2")] + ["bfs-rc+fu+rd"]
    pols = {nm: make_policy(nm, CONTEXT) for nm in names}
    folder = out_dir / "data_efficiency"
    folder.mkdir(parents=True, exist_ok=True)
    # the design split's records file: the shipped agent's and BFS's episodes are run once
    eps = run_episodes(
        pols,
        scenarios,
        max_retries=MAX_RETRIES,
        seeds=1,
        records=out_dir / "design" / "records.jsonl",
        workers=workers,
    )
    trials = [sc.trial for sc in scenarios]
    stats = analyse_split(eps, names, "bfs-rc+fu+rd", trials)
    result = {
        "command": command_line(),
        "machine": machine(),
        "spill_trials": {"skip": skip, "n": n},
        "budgets": list(budgets),
        "policies": stats,
        "names": {str(b): [name("causal-v2", b), name("greedy-v2", b)] for b in budgets},
        "actual_causation_effect": {
            str(b): stats[name("causal-v2", b)]["paired"][name("greedy-v2", b)] for b in budgets
        },
    }
    write_json(folder / "results.json", result)
    _efficiency_plot(result, folder / "data_efficiency.png")
    title = f"Agent v2 by training pours, design spills 1-{n} of data/val; command: `{result['command']}`"
    (folder / "results.md").write_text(markdown({"policies": stats}, title))
    print(markdown({"policies": stats}, title))
    return result


def _efficiency_plot(result: dict[str, Any], path: Path) -> None:
    stats, budgets, names = result["policies"], result["budgets"], result["names"]
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for i, label in enumerate(["agent v2 (actual-causation restriction)", "agent v2 without it"]):
        keys = [names[str(b)][i] for b in budgets]
        m = [stats[k]["mean_return"] for k in keys]
        lo = [stats[k]["return_ci"][0] for k in keys]
        hi = [stats[k]["return_ci"][1] for k in keys]
        x = np.array(budgets) * (1.04 if i else 0.96)
        ax.errorbar(
            x, m, yerr=[np.subtract(m, lo), np.subtract(hi, m)], marker="os"[i], capsize=3, label=label
        )
    bfs = stats["bfs-rc+fu+rd"]
    ax.axhline(bfs["mean_return"], color="0.4", ls="--", lw=1, label="BFS, shipped model (6000 pours)")
    ax.set_xscale("log")
    ax.set_xlabel("training pours (first n of data/train)")
    ax.set_ylabel("mean episode return (95% CI)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------- speed
def speed(trials: int = 50, members: int = 8, out_dir: Path = OUT) -> dict[str, Any]:
    """Median proposal latency (one core, one torch thread) of the shipped agent v2 and its
    ablations on the first design spills, side by side with the v1 agents; fit time of the
    ensemble on all 6,000 training pours.

    Args:
        trials: Distinct spill trials timed.
        members: Ensemble size of the fit timing.
        out_dir: Results folder.
    """
    torch.set_num_threads(1)
    scenarios = spill_scenarios(VAL, trials)
    firsts = [
        RetryEpisode(sc.params, rv=sc.rv, spilled=True, spilled_fraction=sc.spilled_fraction).failed_trial()
        for sc in scenarios
    ]
    names = ("causal-v2", "greedy-v2", "causal-v2-static", "causal-joint@0.05,0.1", "bfs-rc+fu+rd")
    latency = {n: proposal_latency_ms(make_policy(n, CONTEXT), firsts, n=trials) for n in names}
    train = to_model_frame(load_dataset(Path("data/train")))
    t0 = time.perf_counter()
    ensemble = ModelEnsemble.fit(paper_dag(), POURING_VARIABLES, train, members=members, seed=0)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ExpectedReturnAgent(ensemble)
    table_s = time.perf_counter() - t0
    result = {
        "command": command_line(),
        "machine": machine(),
        "torch_threads": 1,
        "proposal_ms_median": latency,
        "target_ms": 20.0,
        "fit": {"rows": len(train), "members": members, "seconds": fit_s, "spill_table_seconds": table_s},
        "target_fit_s": 60.0,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "speed.json", result)
    print(result)
    return result
