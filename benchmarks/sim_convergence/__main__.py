"""Does a faster simulator configuration keep the physics? Paired trials against a reference.

The trials are paper-distribution trials (``trial_params(seed, i)``, i = 0 .. n-1). Each
configuration's outcomes are stored once per configuration hash in
``out_dir/<name>-<hash>.jsonl`` and appended to as each pour finishes: a killed run resumes
with the same command, a longer ``--n`` extends, and the reference (half the shipped timestep,
3x the iterations, a 100x tighter tolerance) is simulated once and reused by every candidate.

Reported per candidate, on the trials both have: the paired spill-rate difference (95% bootstrap
interval over trials), binned P(S | do(RC)), P(S | do(FU)), P(S | do(RD)) (RC, FU, RD are
independent roots, so bins of them are interventional) and P(S | RV) with Wilson intervals, and
whether each bin of one lies inside the other's interval; the mean spilled fraction difference;
the per-trial agreement; and the median wall time per pour as recorded (pours ran side by side on
all cores, so this is a guide; speed targets are measured by ``benchmarks.sim_speed``).

Run: ``python -m benchmarks.sim_convergence --configs reference shipped fast`` (see CONFIGS).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from benchmarks.sim_convergence import compare, simulate, store_path
from benchmarks.sim_levers import LEVERS
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.records import RecordStore
from pouring_env.sim.pour import SimConfig, reference_config

CONFIGS: dict[str, SimConfig] = {"reference": reference_config(SimConfig()), **LEVERS}
"""The reference (of the shipped configuration) and every lever of ``benchmarks.sim_levers``."""


@dataclass
class Args:
    configs: tuple[str, ...] = ("reference", "shipped")
    """configurations to simulate (names in CONFIGS); the first is the reference of the report"""
    n: int = 1500
    """trials 0 .. n-1"""
    seed: int = 1000
    """trial seed (the speed benchmark's, disjoint from the datasets' 1, 2, 3)"""
    workers: int = 2
    out_dir: Path = Path("benchmarks/results/convergence")
    report_only: bool = False
    """only report on what is stored"""
    levers: Path = Path("benchmarks/results/sim_levers.json")
    """same-process wall-time ratios (benchmarks.sim_levers) for the speed axis of the curve"""
    target_wall_s: float = 0.5
    shipped_median_wall_s: float = 0.91
    """the shipped configuration's median wall per pour on one core (benchmarks.sim_speed)"""


def main(args: Args) -> dict[str, Any]:
    unknown = [c for c in args.configs if c not in CONFIGS]
    if unknown or not args.configs:
        raise SystemExit(f"configs must be names in {sorted(CONFIGS)}, got {unknown or args.configs}")
    outcomes = {}
    for name in args.configs:
        cfg = CONFIGS[name]
        outcomes[name] = (
            {int(r["trial"]): r for r in RecordStore(store_path(args.out_dir, name, cfg)).read()}
            if args.report_only
            else simulate(name, cfg, args.n, args.seed, args.out_dir, args.workers)
        )
    ref_name = args.configs[0]
    report: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "reference": ref_name,
        "configs": {
            n: {"hash": CONFIGS[n].config_hash(), **dataclasses.asdict(CONFIGS[n])} for n in args.configs
        },
        "stored": {n: len(o) for n, o in outcomes.items()},
        "invalid": {n: sum("invalid_reason" in r for r in o.values()) for n, o in outcomes.items()},
        "candidates": {n: compare(outcomes[ref_name], outcomes[n], args.seed) for n in args.configs[1:]},
    }
    write_json(args.out_dir / "report.json", report)
    if not args.report_only or report["candidates"]:
        curve(report, args)
    for name, c in report["candidates"].items():
        if c["trials"]:
            print(
                f"{name}: {c['trials']} trials, spill rate {c['spill_rate_candidate']:.3f} vs "
                f"{c['spill_rate_reference']:.3f}, diff {c['spill_rate_diff_pp']:+.2f} pp "
                f"[{c['spill_rate_diff_ci_pp'][0]:+.2f}, {c['spill_rate_diff_ci_pp'][1]:+.2f}], "
                f"fraction {c['mean_spilled_fraction_diff_pp']:+.3f} pp, bins inside "
                f"{c['all_bins_inside_each_other']}, median wall {c['median_wall_s_recorded']:.2f} s"
            )
    return report


def curve(report: dict[str, Any], args: Args) -> Path | None:
    """Speed against accuracy: each candidate's paired spill-rate difference (95% CI) against
    its same-process wall-time ratio to the shipped configuration."""
    if not args.levers.exists():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ratios = {
        k: v["median_ratio_to_shipped"] for k, v in json.loads(args.levers.read_text())["levers"].items()
    }
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.axhspan(-2, 2, color="C2", alpha=0.12, label="target: 95% CI inside +-2 pp")
    ax.axvline(
        args.target_wall_s / args.shipped_median_wall_s,
        color="C3",
        ls="--",
        lw=1,
        label="target: 0.5 s per pour",
    )
    for name, c in report["candidates"].items():
        if not c.get("trials") or name not in ratios:
            continue
        lo, hi = c["spill_rate_diff_ci_pp"]
        y = c["spill_rate_diff_pp"]
        ax.errorbar([ratios[name]], [y], yerr=[[y - lo], [hi - y]], fmt="o", capsize=4)
        ax.annotate(
            f"{name} (n={c['trials']})",
            (ratios[name], y),
            textcoords="offset points",
            xytext=(6, 4),
            fontsize=8,
        )
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("median wall time per pour / shipped, same trials, one core")
    ax.set_ylabel("spill rate - reference's (pp)")
    ax.set_title("Simulator speed against accuracy (paired trials)")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = args.out_dir / "curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main(tyro.cli(Args))
