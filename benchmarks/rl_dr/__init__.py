"""RL trained across the design worlds, the adaptation v2 final's RL baseline
(``benchmarks/PROTOCOL.md``, amendment of 2026-12-22, "the RL baseline of the final"): the set
``sac:relabel-history-dr`` (``causal_agent.rl.CONFIGS``): the causal agent's 6,000 training
pours relabelled and learned offline first, then online on one ``PouringSpill-v2`` env per
design world at once (domain randomization), 5 updates per pour, to ``STEPS`` pours in all.

Stage ``train`` (resumable: the same command continues): the run, its snapshots at ``MARKS``
on val-design (the shipped world: a check that the shipped task was not forgotten, no choice
is made on it), its cost (``train.json``). The final-v2 stage then runs it by name, frozen
(``rl-sac-relabel-history-dr-s0@10000``) and fine-tuned with its buffer kept
(``...-kept@10000``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from benchmarks import RESULTS, write_stage
from benchmarks.rl_search import Job, cost, run_jobs
from causal_agent.rl import CONFIGS, policy_name, updates_per_pour
from causal_agent.rl.training import Run

RL_DR: Final = RESULTS / "rl-dr"
"""The domain-randomized run and its stage file."""
ALGO: Final = "sac"
CONFIG: Final = "relabel-history-dr"
STEPS: Final = 10_000
"""Online pours in all (2,000 per design world)."""
MARKS: Final = (0, STEPS)
FINAL_ROWS: Final = tuple(f"{policy_name(ALGO, 0, CONFIG)}{kind}@{STEPS}" for kind in ("", "-kept"))
"""The final's RL rows: the run frozen, and fine-tuned with its buffer kept."""


@dataclass
class DomainRandomized:
    """The study's settings (its command line's flags)."""

    out: Path = RL_DR


def run(out: Path = RL_DR) -> Run:
    return Run(ALGO, CONFIG, 0, STEPS, snapshots=MARKS, out_dir=out)


def train_stage(args: DomainRandomized) -> dict[str, Any]:
    """Train (or continue) the run and evaluate its marks; writes ``train.json`` / ``.md``."""
    r = run(args.out)
    (result,) = run_jobs([Job(r, MARKS)], parallel=1)
    returns = dict(zip((str(m) for m in MARKS), result["returns"], strict=True))
    payload = {
        "stage": "train",
        "run": r.dir.name,
        "worlds": list(r.worlds or ()),
        "updates_per_pour": updates_per_pour(CONFIGS[ALGO][CONFIG]),
        "val_design_returns": returns,
        "cost": cost(r),
        "final_rows": list(FINAL_ROWS),
    }
    return write_stage(args.out, "train", payload, markdown)


def markdown(result: dict[str, Any]) -> str:
    c = result["cost"]
    lines = [
        f"Run `{result['run']}`: worlds {', '.join(result['worlds'])}; "
        f"{result['updates_per_pour']} updates per pour.",
        "",
        "| online pours | val-design mean return (shipped world) |",
        "|---|---|",
        *(f"| {m} | {v:+.3f} |" for m, v in result["val_design_returns"].items()),
        "",
        f"Cost: {c['online_pours']:,} online pours, {c['wall_s'] / 3600:.2f} h wall, "
        f"{(c['cpu_s'] or 0) / 3600:.2f} h CPU. Final rows: {', '.join(result['final_rows'])}.",
    ]
    return "\n".join(lines) + "\n"
