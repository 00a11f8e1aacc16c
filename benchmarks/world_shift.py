"""Issue 28, section 1: per world, 1,000 val-like pours (data/val's trials in that world), the
spill curves beside the shipped world's, and the frozen agent against one fitted on 2,000 of the
world's train-like pours, on 100 of its spills (``causal_agent.world_shift``). Measured before any
adaptation run; decides which worlds are kept.

Resumable: datasets and episodes are appended as they are simulated; the same command continues.
``--stage val`` simulates only the val-like pours (the curves), ``--stage all`` the rest too.

Run: ``python -m benchmarks.world_shift --workers 2`` (about 3,300 pours per world).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from causal_agent.world_shift import KEEP_GAP, agent_gap, mechanism_reference, shift, simulate_world
from pouring_env.analysis import SPILL_CURVE_BINS
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.worlds import SHIPPED, WORLDS


@dataclass
class Args:
    worlds: tuple[str, ...] = tuple(w for w in WORLDS if w != SHIPPED)
    stage: Literal["val", "all"] = "all"
    workers: int = 2
    root: Path = Path("data/worlds")
    """the worlds' datasets and episodes"""
    out: Path = Path("benchmarks/results/worlds")


def plot(result: dict[str, Any], path: Path) -> None:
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


def markdown(result: dict[str, Any]) -> str:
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
            f"{s0['p']:.3f} | {d['mean']:+.3f} ({d['ci'][0]:+.3f} to {d['ci'][1]:+.3f}) |"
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
                f"{gap['mean']:+.3f} ({gap['ci'][0]:+.3f} to {gap['ci'][1]:+.3f}) | "
                f"{'yes' if g['kept'] else 'no'} |"
            )
        else:
            row += " | | | not run |"
        lines.append(row)
    return "\n".join(lines) + "\n"


def main(args: Args) -> dict[str, Any]:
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
        (args.out / "shift.md").write_text(markdown(result))
        plot(result, args.out / "shift.png")
    print((args.out / "shift.md").read_text())
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
