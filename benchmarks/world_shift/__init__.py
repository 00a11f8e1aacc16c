"""How far each world moves the pour, and what the move costs the frozen agent (issue 28, section
1), measured before any adaptation run.

Per world (``pouring_env.worlds``):

* ``val`` pours: the first 1,000 trials of ``data/val``'s draw (seed 3: the same parameters and
  marble seeds, trial by trial), simulated in the world. Against the shipped world's own pours
  of those trials: the spill rate, paired (the same trials), and P(S | do(RC)), P(S | do(FU)),
  P(S | do(RD)) binned (RC, FU, RD are drawn independently of everything, so conditioning on
  them is intervening) and P(S | RV) binned, each with Wilson intervals.
* ``train`` pours: the first 2,000 trials of ``data/train``'s draw (seed 1) in the world: the data
  of the model fitted in that world (the adaptation benchmark's upper bound).
* Which mechanisms moved, on plenty of unselected data (``mechanism_reference``): the two-sample
  test of the world's 1,000 val pours against the shipped world's, with the paired change of RV
  on the same trials; the reference the adaptive agent's verdicts, made from a few dozen
  retries, are checked against. The agent's own one-sample test on both samples is kept beside
  it: on 1,000 pours it rejects RV even in the shipped world (a misfit of the shipped model), so
  it cannot be the reference.
* The frozen agent (the shipped ensemble) and the agent fitted on the world's ``train`` pours,
  both ``DEFAULT_AGENT``'s kind (greedy-v2), on the world's first 100 ``val`` spills, paired.
  A world is kept when the fitted agent's mean return exceeds the frozen one's by at least
  ``KEEP_GAP`` (0.05): there the frozen model is wrong enough to matter.

Datasets go to ``<root>/<world>/{val,train}`` (checksummed shards, resumable); episodes to
``<root>/<world>/records.jsonl`` (resumable).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import pandas as pd

from benchmarks import RESULTS, WORLD_STORE
from causal_agent.policies import DEFAULT_AGENT, Context, make_policy
from pouring_env.analysis import (
    RESAMPLES,
    SPILL_CURVE_BINS,
    analyse,
    binned_rates,
    bootstrap_mean_ci,
    estimate_text,
    spill_rate,
)
from pouring_env.dataset import generate, load_dataset
from pouring_env.evaluation import outcomes, run_episodes
from pouring_env.paths import data_root
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.suites import spill_scenarios
from pouring_env.task import DEFAULT_MAX_RETRIES
from pouring_env.worlds import DESIGN_WORLDS, SHIPPED, WORLDS, get_world

VAL_SEED: Final = 3
"""data/val's seed: a world's val pours are data/val's trials, simulated in that world."""
TRAIN_SEED: Final = 1
"""data/train's seed."""
FINAL_SEED: Final = 4
"""The final pools' dataset draw (the adaptation study's ``final-v2``: fresh pours in every world,
disjoint from the design's; train is 1, test 2, val 3)."""
VAL_POURS: Final = 1000
TRAIN_POURS: Final = 2000
FINAL_POURS: Final = 1000
AGENT_SPILLS: Final = 100
KEEP_GAP: Final = 0.05


def world_dir(root: Path, world: str, split: str) -> Path:
    return root / world / split


SIZES: Final = {
    "val": (VAL_POURS, VAL_SEED),
    "train": (TRAIN_POURS, TRAIN_SEED),
    "final": (FINAL_POURS, FINAL_SEED),
}
"""Each split's pours and dataset seed."""


def world_pours(root: Path, world: str, split: str) -> pd.DataFrame:
    """The world's ``val``, ``train`` or ``final`` pours as they are on disk (nothing simulated):
    the shipped world's ``val`` and ``train`` are the shipped datasets' first trials, every other
    set is ``<root>/<world>/<split>``."""
    if split not in SIZES:
        raise ValueError(f"split must be one of {sorted(SIZES)}, got {split!r}")
    if world == SHIPPED and split != "final":
        df = load_dataset(split).sort_values("trial")
        return df[df["trial"] < SIZES[split][0]].reset_index(drop=True)
    return load_dataset(world_dir(root, world, split)).sort_values("trial").reset_index(drop=True)


def simulate_world(root: Path, world: str, split: str, workers: int = 2) -> pd.DataFrame:
    """``world_pours``, generated (or resumed) into ``root`` first where they are simulated (all
    but the shipped world's ``val`` and ``train``)."""
    if split not in SIZES:
        raise ValueError(f"split must be one of {sorted(SIZES)}, got {split!r}")
    if world != SHIPPED or split == "final":
        n, seed = SIZES[split]
        generate(n, seed, world_dir(root, world, split), workers=workers, config=get_world(world).config())
    return world_pours(root, world, split)


def shift(world_val: pd.DataFrame, shipped_val: pd.DataFrame, resamples: int = RESAMPLES) -> dict[str, Any]:
    """The world's spill curves beside the shipped world's, and the paired change of the spill
    rate on the same trials (bootstrap over trials of the per-trial difference)."""
    both = world_val.merge(shipped_val, on="trial", suffixes=("", "_shipped"))
    s_w, s_0 = both["spilled"].to_numpy(bool), both["spilled_shipped"].to_numpy(bool)
    d = s_w.astype(float) - s_0.astype(float)
    curves = {
        v: {
            "world": binned_rates(world_val, v, SPILL_CURVE_BINS[v]),
            SHIPPED: binned_rates(shipped_val, v, SPILL_CURVE_BINS[v]),
        }
        for v in SPILL_CURVE_BINS
    }
    return {
        "trials": len(both),
        "spill_rate": spill_rate(s_w),
        "shipped_spill_rate": spill_rate(s_0),
        "paired_difference": {
            "mean": float(d.mean()),
            "ci": bootstrap_mean_ci(d, np.random.default_rng(0), resamples),
            "became_spill": int((d > 0).sum()),
            "became_clean": int((d < 0).sum()),
        },
        "curves": curves,
    }


def mechanism_reference(
    world_val: pd.DataFrame, shipped_val: pd.DataFrame, alpha: float | None = None
) -> dict[str, Any]:
    """Which of RV and S moved, on 1,000 unselected pours per world: the two-sample test of the
    world's val pours against the shipped world's (``mechanism_tests`` with ``reference``; moved
    when p < ``alpha``, default the agent's ``ALPHA``), the agent's own one-sample test of the
    shipped ensemble on each (the shipped world's is the control), and the paired change of RV
    on the same trials. The two samples share their trials (parameters and marble seeds), so
    where the physics did not change they are nearly the same pours and the test is
    conservative."""
    from causal_agent.agents.adaptive import ALPHA, NODES, mechanism_tests, pour_rows
    from causal_agent.agents.expected_return import load_shipped_ensemble

    alpha = ALPHA if alpha is None else alpha
    ensemble = load_shipped_ensemble()

    def rows(df: pd.DataFrame) -> dict[str, np.ndarray]:
        return pour_rows(df["rc"], df["fu"], df["rd"], df["rv"], df["spilled"])

    world, shipped = rows(world_val), rows(shipped_val)
    two_sample = mechanism_tests(ensemble, world, reference=shipped)
    both = world_val.merge(shipped_val, on="trial", suffixes=("", "_shipped"))
    d_rv = (both["rv"] - both["rv_shipped"]).to_numpy(float)
    return {
        "alpha": alpha,
        "agent_test": {
            "world": mechanism_tests(ensemble, world),
            SHIPPED: mechanism_tests(ensemble, shipped),
        },
        "two_sample": two_sample,
        "moved": [n for n in NODES if two_sample[n] < alpha],
        "rv_paired_change": {
            "mean": float(d_rv.mean()),
            "ci": bootstrap_mean_ci(d_rv, np.random.default_rng(0), RESAMPLES),
        },
    }


def agent_gap(root: Path, world: str, workers: int = 2, spills: int = AGENT_SPILLS) -> dict[str, Any]:
    """The frozen agent and the agent fitted on the world's train pours, on its first ``spills``
    val spills (common random numbers), and whether the world is kept (``KEEP_GAP``)."""
    config = get_world(world).config()
    frozen = make_policy(DEFAULT_AGENT)  # the shipped ensemble
    context = Context(models_dir=WORLD_STORE / world / "models", train_data=world_dir(root, world, "train"))
    fitted = make_policy(f"{DEFAULT_AGENT}~{TRAIN_POURS}", context)  # fitted on the world's pours
    scenarios = spill_scenarios(world_dir(root, world, "val"), spills)
    policies = {p.name: p for p in (frozen, fitted)}
    episodes = run_episodes(
        policies,
        scenarios,
        seeds=1,
        records=WORLD_STORE / world / "records.jsonl",
        workers=workers,
        config=config,
    )
    trials = [sc.trial for sc in scenarios]
    stats = analyse(outcomes(episodes), list(policies), trials, DEFAULT_MAX_RETRIES)
    gap = stats[fitted.name]["paired"][frozen.name]
    return {
        "spills": len(scenarios),
        "policies": {"frozen": frozen.name, "fitted": fitted.name},
        "frozen": {k: stats[frozen.name][k] for k in ("mean_return", "return_ci", "first_retry_success")},
        "fitted": {k: stats[fitted.name][k] for k in ("mean_return", "return_ci", "first_retry_success")},
        "fitted_minus_frozen": gap,
        "kept": bool(gap["mean"] >= KEEP_GAP),
    }


@dataclass
class WorldShift:
    """``run_world_shift``'s settings (the script's flags)."""

    worlds: tuple[str, ...] = tuple(w for w in DESIGN_WORLDS if w != SHIPPED)  # never the held-out ones
    stage: Literal["val", "all"] = "all"
    workers: int = 2
    root: Path = data_root() / "worlds"
    """the worlds' datasets and episodes"""
    out: Path = RESULTS / "worlds"


def shift_plot(result: dict[str, Any], path: Path) -> None:
    """The spill curves of every world beside the shipped world's (95% Wilson intervals)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8), sharey=True)
    colours = plt.get_cmap("tab10")
    for ax, var in zip(axes, SPILL_CURVE_BINS, strict=True):
        first = next(iter(result["worlds"].values()))["shift"]["curves"][var][SHIPPED]
        series = [(SHIPPED, first, "black")] + [
            (w, r["shift"]["curves"][var]["world"], colours(i))
            for i, (w, r) in enumerate(result["worlds"].items())
        ]
        for k, (name, all_rows, colour) in enumerate(series):
            rows = [b for b in all_rows if b["n"] > 0]  # an empty bin has no rate
            x = [(b["bin"][0] + b["bin"][1]) / 2 + 0.01 * (k - len(series) / 2) for b in rows]
            y = [b["p"] for b in rows]
            # clipped at 0: at p = 1 the Wilson bound is 1 - 1e-16 in floating point
            err = [
                [max(0.0, b["p"] - b["ci"][0]) for b in rows],
                [max(0.0, b["ci"][1] - b["p"]) for b in rows],
            ]
            ax.errorbar(x, y, yerr=err, marker="o", ms=3, capsize=2, color=colour, label=name)
        ax.set_xlabel(var.upper() + (" (observed)" if var == "rv" else " (intervened: drawn at random)"))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("P(spill), 95% Wilson")
    axes[0].set_ylim(0, 1)
    axes[-1].legend(fontsize=8)
    fig.suptitle("Spill curves per world (the same 1,000 val trials in each)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def shift_markdown(result: dict[str, Any]) -> str:
    """``run_world_shift``'s result as the published table."""
    lines = [
        "# Worlds: how far each moves the pour (issue 28, before any adaptation run)",
        "",
        f"Command: `{result['command']}` ({result['machine']['cores']} cores, "
        f"MuJoCo {result['machine']['mujoco']})",
        "",
        f"Kept: the fitted agent beats the frozen one by >= {KEEP_GAP} on the world's first 100 val spills.",
        "",
        "Moved: the two-sample shift test of each mechanism, the world's 1,000 val pours against the "
        "shipped world's (`causal_agent.core.shift.two_sample_shift_test`, median p over the shipped "
        "ensemble's members; moved at p < 0.01).",
        "",
        "| world | mechanism | spill rate (95% CI) | shipped, same trials | paired change (95% CI) "
        "| moved: two-sample p of RV, S | frozen agent return | fitted agent return "
        "| fitted - frozen (95% CI) | kept |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for w, r in result["worlds"].items():
        s = r["shift"]
        d = s["paired_difference"]
        sr, s0 = s["spill_rate"], s["shipped_spill_rate"]
        row = (
            f"| {w} | {WORLDS[w].mechanism} | {sr['p']:.3f} ({sr['ci'][0]:.3f}-{sr['ci'][1]:.3f}) | "
            f"{s0['p']:.3f} | {estimate_text(d['mean'], d['ci'])} |"
        )
        m = r.get("mechanisms")
        if m:
            p = m["two_sample"]
            row += f" {'+'.join(m['moved']) or 'none'} ({p['RV']:.2g}, {p['S']:.2g}) |"
        else:
            row += " |"
        g = r.get("agents")
        if g:
            gap = g["fitted_minus_frozen"]
            row += (
                f" {g['frozen']['mean_return']:+.3f} | {g['fitted']['mean_return']:+.3f} | "
                f"{estimate_text(gap['mean'], gap['ci'])} | "
                f"{'yes' if g['kept'] else 'no'} |"
            )
        else:
            row += " | | | not run |"
        lines.append(row)
    return "\n".join(lines) + "\n"


def run_world_shift(args: WorldShift) -> dict[str, Any]:
    """Per world: its val-like pours, spill curves and mechanism test against the shipped world's,
    and (``stage="all"``) its train-like pours and the agents' gap; ``<out>/shift.json`` / ``.md``
    / ``.png`` rewritten after every world. Resumable (datasets and episodes are appended)."""
    shipped_val = simulate_world(args.root, SHIPPED, "val")
    result: dict[str, Any] = {"command": command_line(), "machine": machine(), "worlds": {}}
    for w in args.worlds:
        entry: dict[str, Any] = {"changes": WORLDS[w].changes, "mechanism": WORLDS[w].mechanism}
        world_val = simulate_world(args.root, w, "val", args.workers)
        entry["shift"] = shift(world_val, shipped_val)
        entry["mechanisms"] = mechanism_reference(world_val, shipped_val)
        if args.stage == "all":
            simulate_world(args.root, w, "train", args.workers)
            entry["agents"] = agent_gap(args.root, w, args.workers)
        result["worlds"][w] = entry
        args.out.mkdir(parents=True, exist_ok=True)
        write_json(args.out / "shift.json", result)  # after every world: what finished is kept
        (args.out / "shift.md").write_text(shift_markdown(result))
        shift_plot(result, args.out / "shift.png")
    print((args.out / "shift.md").read_text())
    return result
