"""What the causal model buys, in one picture: return on val-design against the simulator pours
each learner used, every family on one axis, and the verdict in two sentences (issue 41,
section 4). Nothing is simulated: every point is read from committed val-design records.

- The causal agent (greedy-v2, and causal-v2 with the actual-causation restriction) at the
  training budgets of its learning curve: x = the training pours of its model.
- The black-box planner (greedy-v2's planner on P(S | RC, FU, RD) fitted directly) at the same
  budgets (``benchmarks.blackbox``): x = the same pours.
- RL v3 (``benchmarks.rl_search``): the chosen sets' seeds at every evaluated snapshot; x = the
  retry steps it poured (it learns from none of the training pours its resets draw from).
- RL with the training pours (``benchmarks.rl_relabel``): x = the 6,000 relabelled pours plus
  its online steps.

The verdict pairs on the same 200 spills (common random numbers): greedy-v2 minus the black-box
planner at each budget, and greedy-v2 (6,000 pours) minus each RL-with-the-pours snapshot.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path
from typing import Any, Final

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from benchmarks import RESULTS, RL_V3, RL_V4
from benchmarks.learning_curves import curve_points
from benchmarks.rl_relabel import chosen_set
from benchmarks.rl_search import evaluated_snapshots
from pouring_env.analysis import analyse, estimate_text, paired_against
from pouring_env.evaluation import episodes_from_records, outcomes
from pouring_env.suites import SUITES

SUITE: Final = SUITES["val-design"]
BUDGETS: Final = (100, 300, 1000, 3000, 6000)
FULL: Final = 6000
AGENT_RECORDS: Final = RESULTS / "agent_v2" / "design" / "records.jsonl"
BLACKBOX_RECORDS: Final = RESULTS / "blackbox" / "refit" / "records.jsonl"
"""The black-box rows made by the committed MLPs (``benchmarks/results/models``), so that they
re-run bit for bit; the first rows' MLPs were lost (``benchmarks.blackbox --stage refit``)."""
OUT: Final = RESULTS / "what_it_buys"
REFERENCE: Final = "greedy-v2"
RESAMPLES: Final = 2000
RL_V3_SETS: Final = ("ppo-sb3", "sac-pendulum")
"""The v3 sets the pre-registered search chose (``rl-v3/search.json``): their seeds' curves."""


def at_budget(kind: str, n: int) -> str:
    return kind if n == FULL else f"{kind}~{n}"


def _blackbox_family() -> str:
    return str(json.loads((RESULTS / "blackbox" / "choose.json").read_text())["chosen"])


def _rl_run(name: str) -> str:
    """``rl-sac-pendulum-s0-2000p`` -> ``sac-pendulum``."""
    return name.removeprefix("rl-").rsplit("-s", 1)[0]


def _rl_chosen_set(rl_v4: Path) -> str | None:
    """The set RL v4's ``utd`` stage chose, ``sac-relabel-history-utd5``; None before that stage ran."""
    try:
        algo, config = chosen_set(rl_v4)
    except FileNotFoundError:
        return None
    return f"{algo}-{config}"


def points(
    agent_records: Path = AGENT_RECORDS,
    blackbox_records: Path = BLACKBOX_RECORDS,
    rl_v3: Path = RL_V3,
    rl_v4: Path = RL_V4,
) -> dict[str, Any]:
    """Every family's points (``curves``: label -> [{pours, policy, mean_return, ci}]) and the
    paired differences the verdict reads (``paired``: greedy-v2 at the same pours minus it)."""
    scenarios = SUITE.scenarios()
    trials = [sc.trial for sc in scenarios]
    k = SUITE.max_retries
    family = _blackbox_family()
    agents = {f"{kind}": [(n, at_budget(kind, n)) for n in BUDGETS] for kind in (REFERENCE, "causal-v2")}
    boxes = [(n, at_budget(f"blackbox-{family}", n)) for n in BUDGETS]
    episodes = episodes_from_records(
        agent_records, scenarios, k, [name for pts in agents.values() for _, name in pts]
    )
    episodes += episodes_from_records(blackbox_records, scenarios, k, [name for _, name in boxes])
    curves: dict[str, list[tuple[int, str]]] = {**agents, f"blackbox-{family}": boxes}
    for label, out_dir, offset, keep in (("rl-v3", rl_v3, 0, RL_V3_SETS), ("rl-relabel", rl_v4, FULL, None)):
        if not out_dir.exists():
            continue
        names, records = evaluated_snapshots(out_dir)
        names = {n: v for n, v in names.items() if keep is None or _rl_run(n) in keep}
        if not names:
            continue
        episodes += episodes_from_records(records, scenarios, k, list(names))
        for name, (run, steps) in names.items():
            curves.setdefault(f"{label} {run}", []).append((steps + offset, name))
    every = [name for pts in curves.values() for _, name in pts]
    table = outcomes(episodes)
    # Each interval from its own generator, seeded by the names it reads (analyse() draws every
    # bootstrap from one stream, so a snapshot added to the records would move every later
    # interval): a new RL point leaves the others as they were.
    stats = {
        n: analyse(table, [n], trials, k, seed=zlib.crc32(n.encode()), resamples=RESAMPLES)[n] for n in every
    }

    paired: dict[str, Any] = {}
    for n, b in boxes:  # each budget against greedy-v2 fitted on the same pours
        ref = at_budget(REFERENCE, n)
        paired[b] = {
            "pours": n,
            "reference": ref,
            **paired_against(table, ref, table, [b], trials, resamples=RESAMPLES)[b],
        }
    rl = {
        name: pours for label, pts in curves.items() if label.startswith("rl-relabel") for pours, name in pts
    }
    chosen = _rl_chosen_set(rl_v4)
    for name, diff in paired_against(table, REFERENCE, table, list(rl), trials, resamples=RESAMPLES).items():
        paired[name] = {
            "pours": rl[name],
            "reference": REFERENCE,
            "policy": name,
            "chosen_set": _rl_run(name) == chosen,
            **diff,
        }
    return {
        "suite": SUITE.name,
        "spill_trials": len(trials),
        "blackbox_family": family,
        "rl_chosen_set": chosen,
        "curves": curve_points(curves, stats, pours_key="pours"),
        "paired": paired,
    }


def verdict(result: dict[str, Any]) -> list[str]:
    """The two sentences: what the causal model buys over the black-box planner and at which
    data size; whether RL given the same pours matches greedy-v2, and at what online budget."""
    box = [v for name, v in result["paired"].items() if name.startswith("blackbox-")]
    buys = [v for v in box if v["ci"][0] > 0]
    costs = [v for v in box if v["ci"][1] < 0]
    ties = [v for v in box if v["ci"][0] <= 0 <= v["ci"][1]]

    def at(vs: list[dict[str, Any]]) -> str:
        return ", ".join(
            f"{v['pours']:,} ({estimate_text(v['mean'], v['ci'])})"
            for v in sorted(vs, key=lambda v: v["pours"])
        )

    first = (
        f"On {result['spill_trials']} val-design spills, greedy-v2's causal model buys "
        + (
            f"return over the black-box planner at {at(buys)} training pours"
            if buys
            else "no return over the black-box planner"
        )
        + (f"; it ties at {at(ties)}" if ties else "")
        + (f"; the black-box planner is better at {at(costs)}" if costs else "")
        + " (greedy-v2 minus black-box, paired 95% interval)."
    )
    # The chosen set's seeds only: the offline and utd stages' runs (seed 0 of each candidate) were
    # the selection, and the first of many to cover 0 would be read off a search.
    rl = sorted(
        (v for n, v in result["paired"].items() if not n.startswith("blackbox-") and v.get("chosen_set")),
        key=lambda v: v["pours"],
    )
    online = sorted({v["pours"] - FULL for v in rl})
    seeds = "; seeds of the chosen set whose interval covers 0, by online pours: " + ", ".join(
        f"{sum(v['ci'][0] <= 0 for v in rl if v['pours'] - FULL == n)} of "
        f"{sum(v['pours'] - FULL == n for v in rl)} at {n:,}"
        for n in online
    )
    if not rl:
        second = "RL given the same pours has no evaluated snapshot of its chosen set yet."
    elif match := [v for v in rl if v["ci"][0] <= 0]:
        v = match[0]
        second = (
            f"RL given the same {FULL:,} pours ties greedy-v2 first at {v['pours'] - FULL:,} online "
            f"pours ({v['policy']}: greedy-v2 minus it {estimate_text(v['mean'], v['ci'])}){seeds}."
        )
    else:
        v = min(rl, key=lambda v: v["mean"])
        second = (
            f"RL given the same {FULL:,} pours does not tie greedy-v2 up to {online[-1]:,} online pours; "
            f"the closest, {v['policy']}, is {estimate_text(v['mean'], v['ci'])} behind{seeds}."
        )
    return [first, second]


COLOURS: Final = {
    "greedy-v2": "tab:cyan",
    "causal-v2": "tab:blue",
    "blackbox": "black",
    "rl-v3 ppo": "tab:orange",
    "rl-v3 sac": "tab:red",
    "rl-relabel": "tab:purple",
}
LEGENDS: Final = {
    "rl-v3 ppo": "RL v3, PPO (learns from none of the training pours)",
    "rl-v3 sac": "RL v3, SAC (learns from none of the training pours)",
    "rl-relabel": f"RL with the {FULL:,} training pours, then online",
}


def plot(result: dict[str, Any], path: Path) -> Path:
    """Return against pours of data, log x, one colour per family (RL runs thin, one line each)."""
    fig, ax = plt.subplots(figsize=(8.5, 5.2))
    seen: set[str] = set()
    for label, pts in result["curves"].items():
        fam = max((f for f in COLOURS if label.startswith(f)), key=len)
        rl = label.startswith("rl-")
        x = [p["pours"] for p in pts]
        m = [p["mean_return"] for p in pts]
        err = [[p["mean_return"] - p["ci"][0] for p in pts], [p["ci"][1] - p["mean_return"] for p in pts]]
        legend = LEGENDS.get(
            fam, f"black-box planner ({result['blackbox_family']})" if fam == "blackbox" else fam
        )
        ax.errorbar(x, m, yerr=None if rl else err, marker="o", ms=3 if rl else 5, lw=0.8 if rl else 1.8,
                    ls="--" if rl else "-", color=COLOURS[fam], capsize=3, alpha=0.7 if rl else 1.0,
                    label=None if fam in seen else legend)  # fmt: skip
        seen.add(fam)
    ax.set_xscale("log")
    ax.axhline(0, color="0.6", lw=0.7)
    ax.set_xlabel("simulator pours of data the learner used (training pours; RL: + its online pours)")
    ax.set_ylabel(f"mean return on {result['spill_trials']} val-design spills (95% CI)")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def markdown(result: dict[str, Any]) -> str:
    lines = [*result["verdict"], "", "| curve | pours | policy | mean return (95% CI) |", "|---|---|---|---|"]
    for label, pts in result["curves"].items():
        lines += [
            f"| {label} | {p['pours']:,} | {p['policy']} | {estimate_text(p['mean_return'], p['ci'])} |"
            for p in pts
        ]
    return "\n".join(lines) + "\n"
