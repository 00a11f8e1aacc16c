"""Return against the simulator pours of data each learner used, on the design split of data/val:
the data-efficiency picture an RL researcher looks for first (issue 13; issue 27 put RL on v1 on
the same axis).

- Model-based: the agent v2 with and without the actual-causation restriction and BFS, each with
  its model fitted on the first n training pours (``~n``; all of them is the shipped model).
- RL on ``PouringSpill-v0`` (``rl_dir``): every snapshot kept, deterministic actions, at the
  pours its training spent (resets included).
- RL on ``PouringSpill-v1`` (``rl_v1_dir``, issue 27's runs): every snapshot whose val-design
  episodes its stage has recorded (``benchmarks.rl_search``; read from those records).

The x axis is the pours of data used: for the agents, their training pours; for RL, its training
pours plus every pour of ``data/train``, whose spills its episodes start from.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from benchmarks import RESULTS
from benchmarks.rl_search import evaluated_snapshots
from causal_agent.policies import Context, make_policy
from causal_agent.rl import snapshot_pours
from pouring_env.analysis import analyse
from pouring_env.dataset import load_dataset
from pouring_env.evaluation import episodes_from_records, evaluate, outcomes
from pouring_env.suites import SUITES
from pouring_env.task import RetryPolicy, policy_info

SUITE: Final = SUITES["val-design"]

MODELS_DIR: Final = RESULTS / "models"
"""The committed models fitted on training budgets (``causal_agent.policies``' ``~n`` names), in
the clone an editable install points at (from any directory)."""
BUDGETS: Final = (100, 300, 1000, 3000, 6000)
"""Training pours of the data-efficiency and learning-curve points."""

MODEL_BASED: Final = ("causal-v2", "greedy-v2", "bfs-rc+fu+rd")

FAMILY_COLOURS: Final = {
    "causal-v2": "tab:blue",
    "greedy-v2": "tab:cyan",
    "bfs-rc+fu+rd": "tab:green",
    "rl-ppo": "tab:brown",  # PouringSpill-v0 runs
    "rl-sac": "tab:gray",
    "rl-v1-ppo": "tab:orange",  # PouringSpill-v1 runs
    "rl-v1-sac": "tab:red",
}
"""One colour per family (an algorithm's runs share it, told apart by their markers)."""

LABELS: Final = {
    "causal-v2": "agent v2",
    "greedy-v2": "agent v2 without actual causation",
    "bfs-rc+fu+rd": "BFS (same model)",
}


def rl_snapshots(rl_dir: Path) -> dict[str, tuple[str, int]]:
    """Policy name (``rl-ppo-s0@3000``) -> (run, snapshot pours) for every kept snapshot."""
    out = {}
    for snap in sorted(rl_dir.glob("*/model-*p.zip")):
        pours = snapshot_pours(snap)
        if pours is not None:
            out[f"rl-{snap.parent.name}@{pours}"] = (snap.parent.name, pours)
    return out


def learning_curves(
    context: Context,
    budgets: Sequence[int],
    records: Path,
    n_trials: int = 200,
    workers: int = 2,
    rl_dir: Path | None = None,
    rl_v1_dir: Path | None = None,
) -> dict[str, Any]:
    """Every learner's val-design return at each amount of data; returns ``spill_trials`` and
    ``curves`` (label -> points of ``pours_of_data``, ``policy``, ``mean_return``, ``ci``).

    Args:
        context: Where the models and training data are (``context.train_data``'s size is the
            shipped model's budget and the bank RL's episodes start from).
        budgets: Training pours of the model-based agents' models.
        records: The episodes' records (shared with other val-design runs: nothing runs twice).
        n_trials: The first n scenarios of val-design.
        workers: Processes for the pours.
        rl_dir, rl_v1_dir: Runs on v0 and on v1 (None: none).
    """
    all_rows = len(load_dataset(context.train_data))
    curves: dict[str, list[tuple[int, str]]] = {}
    policies: dict[str, RetryPolicy] = {}
    for kind in MODEL_BASED:
        for b in budgets:
            name = kind if b == all_rows else f"{kind}~{b}"
            policies[name] = make_policy(name, context)
            curves.setdefault(kind, []).append((b, name))
    for name, (run_name, _) in (rl_snapshots(rl_dir) if rl_dir is not None else {}).items():
        policy = make_policy(name, context)
        policies[policy.name] = policy
        pours = (policy_info(policy).training_pours or 0) + all_rows  # x: its pours plus the bank's
        curves.setdefault(f"rl-{run_name}", []).append((pours, policy.name))
    # every policy here is deterministic (one episode per scenario); 2,000 resamples, as when
    # these curves were first published
    evaluation = evaluate(
        policies, SUITE, n_trials=n_trials, records=records, workers=workers, compare=False, resamples=2000
    )
    stats = dict(evaluation.stats)
    v1_names, v1_records = evaluated_snapshots(rl_v1_dir) if rl_v1_dir is not None else ({}, [])
    if v1_names:
        scenarios = SUITE.scenarios(n_trials)
        episodes = episodes_from_records(v1_records, scenarios, SUITE.max_retries, list(v1_names))
        trials = [sc.trial for sc in scenarios]
        stats.update(analyse(outcomes(episodes), list(v1_names), trials, SUITE.max_retries, resamples=2000))
        for name, (run_name, steps) in v1_names.items():
            curves.setdefault(f"rl-v1-{run_name}", []).append((steps + all_rows, name))
    return {
        "spill_trials": {"dataset": "data/val", "suite": SUITE.name, "n": len(evaluation.trials)},
        "curves": curve_points(curves, stats),
    }


def curve_points(
    curves: dict[str, list[tuple[int, str]]], stats: dict[str, Any], pours_key: str = "pours_of_data"
) -> dict[str, list[dict[str, Any]]]:
    """Each curve's (pours, policy) points, in order of pours, with the policy's mean return and
    its interval from ``stats`` (``pouring_env.analysis.analyse``)."""
    return {
        label: [
            {
                pours_key: pours,
                "policy": name,
                "mean_return": stats[name]["mean_return"],
                "ci": stats[name]["return_ci"],
            }
            for pours, name in sorted(points)
        ]
        for label, points in curves.items()
    }


def family(label: str) -> str:
    """A curve's family (``rl-v1-sac-pendulum-s0`` -> ``rl-v1-sac``): its colour."""
    for key in sorted(FAMILY_COLOURS, key=len, reverse=True):
        if label.startswith(key):
            return key
    return label


FAMILY_LABELS: Final = {
    "rl-ppo": "PPO on v0",
    "rl-sac": "SAC on v0",
    "rl-v1-ppo": "PPO on v1",
    "rl-v1-sac": "SAC on v1",
}


def plot_learning_curves(result: dict[str, Any], path: Path, bank_pours: int = 6000) -> list[str]:
    """Return against pours of data, one colour per family, a marker per run (log x); returns the
    legend's entries.

    The legend has one entry per family: a run with several snapshots is a dashed curve; a run
    with one (a design stage's set at its one budget) is a faint point, so the seeds' curves stay
    readable among some twenty design runs.
    """
    fig, ax = plt.subplots(figsize=(8, 5.2))
    markers: dict[str, int] = {}
    labelled: set[str] = set()
    for label, points in result["curves"].items():
        fam = family(label)
        k = markers[fam] = markers.get(fam, -1) + 1
        x = np.array([p["pours_of_data"] for p in points], dtype=float)
        m = np.array([p["mean_return"] for p in points])
        lo, hi = np.array([p["ci"][0] for p in points]), np.array([p["ci"][1] for p in points])
        single = label.startswith("rl-") and len(points) == 1
        if single:
            legend = f"{FAMILY_LABELS.get(fam, fam)}, design sets (one budget)"
        else:
            legend = LABELS.get(label) or FAMILY_LABELS.get(fam, label)
        ax.errorbar(
            x,
            m,
            yerr=None if single else [m - lo, hi - m],
            marker="osD^vPX*"[k % 8],
            ms=4 if single else 6,
            alpha=0.35 if single else 1.0,
            ls="none" if single else ("--" if label.startswith("rl-") else "-"),
            color=FAMILY_COLOURS.get(fam),
            capsize=3,
            label=None if legend in labelled else legend,
        )
        labelled.add(legend)
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(f"simulator pours of data used (RL: its training pours + the {bank_pours:,} of data/train)")
    ax.set_ylabel(f"mean episode return on {result['spill_trials']['n']} val spills (95% CI)")
    box = ax.legend(fontsize=7, ncol=2, loc="lower left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [t.get_text() for t in box.get_texts()]
