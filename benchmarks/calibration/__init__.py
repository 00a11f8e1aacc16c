"""Calibration against the paper: does the simulator show the paper's causal structure?

Reads a generated dataset (default ``data/train``) or, with ``--simulate N``, simulates N fresh
paper-distribution trials. RC, FU and RD are sampled independently (root nodes), so the binned
observational spill rates are the interventional P(S | do(X)) under Table 1's distributions.

Writes ``benchmarks/results/calibration.json`` and ``calibration.png``. Intervals are 95% Wilson.
Run: ``python -m benchmarks.calibration`` (uses data/train) or ``--simulate 200``.

The script ``benchmarks/calibration.py`` is its command line (PaperCalibration's fields as flags).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from causal_agent.core.discovery import DegenerateGaussianLRT
from pouring_env.analysis import binned_rates, spill_rate
from pouring_env.dataset import TrialTask, load_dataset, map_trials, trial_params
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.sim.pour import SimConfig

PAPER = {
    "spill_rate": 1216 / 3000,
    "rd_below_0.8": 0.9,
    "fu_low": 0.2,
    "fu_high": 0.6,
}
RD_BINS = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.5]
FU_BINS = [0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
RV_BINS = [0.0, 0.25, 0.5, 0.75, 0.9, 1.0, 1.1, 1.3, 2.0]


@dataclass
class PaperCalibration:
    """The study's settings (the script's flags)."""

    dataset: Path = Path("data/train")
    simulate: int = 0
    """simulate this many fresh trials instead of reading the dataset"""
    seed: int = 2000
    workers: int = 2
    out: Path = Path("benchmarks/results/calibration.json")


def _rate(s: pd.Series) -> dict:
    return spill_rate(s.to_numpy(dtype=bool))


def analyse(df: pd.DataFrame) -> dict:
    fits = df[df["rv"] <= 1.0]
    rc_big = df[df["rc"] > 1.0]
    return {
        "trials": len(df),
        "spill_rate": _rate(df["spilled"]),
        "p_s_given_rd": binned_rates(df, "rd", RD_BINS),
        "p_s_given_rd_rv_le_1": binned_rates(fits, "rd", RD_BINS),
        "p_s_given_fu": binned_rates(df, "fu", FU_BINS),
        "p_s_given_rv": binned_rates(df, "rv", RV_BINS),
        "rd_below_0.8": _rate(df.loc[df["rd"] < 0.8, "spilled"]),
        "rd_0.8_to_1.1": _rate(df.loc[(df["rd"] >= 0.8) & (df["rd"] <= 1.1), "spilled"]),
        "rd_above_1.1": _rate(df.loc[df["rd"] > 1.1, "spilled"]),
        "fu_below_0.4": _rate(df.loc[df["fu"] < 0.4, "spilled"]),
        "fu_above_0.9": _rate(df.loc[df["fu"] > 0.9, "spilled"]),
        "overflow_rv_above_1": _rate(df.loc[df["rv"] > 1.0, "spilled"]),
        "rc_above_1": _rate(rc_big["spilled"]),
        # "with RC > 1 spillage depends on FU and RD only": S _||_ RC | FU, RD within RC > 1
        "rc_above_1_p_value_s_indep_rc_given_fu_rd": _independence_p(rc_big),
    }


def _independence_p(df: pd.DataFrame) -> float:
    """p-value of the DG-LRT for S _||_ RC | FU, RD (high: RC adds nothing)."""
    if len(df) < 10:
        return float("nan")
    arr = df[["spilled", "rc", "fu", "rd"]].to_numpy(dtype=float)
    return float(DegenerateGaussianLRT(arr, discrete=[0])(0, 1, [2, 3]))


def plot(result: dict, path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    panels = [
        ("p_s_given_rd", "RD", axes[0]),
        ("p_s_given_fu", "FU", axes[1]),
        ("p_s_given_rv", "RV", axes[2]),
    ]
    for key, label, ax in panels:
        rows = [r for r in result[key] if r["n"] > 0]
        x = [(r["bin"][0] + r["bin"][1]) / 2 for r in rows]
        p = [r["p"] for r in rows]
        err = np.clip(np.array([[r["p"] - r["ci"][0], r["ci"][1] - r["p"]] for r in rows]).T, 0, None)
        ax.errorbar(x, p, yerr=err, fmt="o-", capsize=3, label="this simulator")
        ax.set_xlabel(label)
        ax.set_ylabel(f"P(S | do({label}))" if label != "RV" else "P(S | RV)")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.9, xmax=0.3, color="C3", ls="--", label="paper: ~0.9 for RD<0.8")
    axes[0].axvspan(0.8, 1.1, color="C3", alpha=0.08, label="paper: sharp drop")
    axes[1].plot([0.3, 1.0], [0.2, 0.6], "C3--", label="paper: ~0.2 to ~0.6")
    axes[2].axvline(1.0, color="C3", ls=":", label="RV = 1 (overflow)")
    for ax in axes:
        ax.legend(fontsize=7, loc="best")
    rate = result["spill_rate"]
    fig.suptitle(
        f"Spill rate {100 * rate['p']:.1f}% (95% CI {100 * rate['ci'][0]:.1f}-{100 * rate['ci'][1]:.1f}) "
        f"on {result['trials']} trials; paper 40.5%"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_paper_calibration(args: PaperCalibration) -> dict:
    if args.simulate:
        tasks = [TrialTask(i, *trial_params(args.seed, i), SimConfig()) for i in range(args.simulate)]
        recs = [r for r in map_trials(tasks, args.workers) if "invalid_reason" not in r]
        df = pd.DataFrame(recs)
        source = f"{args.simulate} fresh trials, seed {args.seed}"
    else:
        df = load_dataset(args.dataset)
        source = str(args.dataset)
    result = {
        "command": command_line(),
        "machine": machine(),
        "source": source,
        "paper": PAPER,
        **analyse(df),
    }
    write_json(args.out, result)
    plot(result, args.out.with_suffix(".png"))
    print(
        f"spill rate {result['spill_rate']['p']:.3f}; RD<0.8 {result['rd_below_0.8']['p']:.2f}; "
        f"RD 0.8-1.1 {result['rd_0.8_to_1.1']['p']:.2f}; RD>1.1 {result['rd_above_1.1']['p']:.2f}; "
        f"FU<0.4 {result['fu_below_0.4']['p']:.2f}; FU>0.9 {result['fu_above_0.9']['p']:.2f}; "
        f"RV>1 {result['overflow_rv_above_1']['p']:.2f}"
    )
    return result
