"""What the causal model buys: greedy-v2's planning on a model that ignores the DAG, at the
causal agent's training budgets (``benchmarks/PROTOCOL.md``, amendment of 2026-12-22).

Stages (each resumable; the episodes go to ``<out>/records.jsonl``):

* ``choose``: both families at 6,000 pours on val-design; ``gbm`` unless ``mlp`` is higher by
  more than ``TIE``;
* ``budgets``: the chosen family at every budget, paired with greedy-v2 at the same budget (its
  committed val-design episodes);
* ``calibration``: Brier and ECE of each planner's spill table on the pours of ``data/val``;
* ``sealed``: the chosen family at the smallest and largest budget on ``sealed-v2``, with the
  sealed benchmark's runner and statistics (``benchmarks.sealed``), its records in
  ``<out>/sealed/`` seeded with the committed sealed episodes of causal-v2 and greedy-v2.
* ``sealed-small``: greedy-v2 at the smallest budget on ``sealed-v2`` (addendum of 2026-12-25),
  paired with the black-box row at that budget: its records in ``<out>/sealed-small/``, seeded
  with ``sealed``'s episodes of causal-v2, greedy-v2 and the small black-box row.
* ``refit``: how far a model refitted on this machine (or loaded from ``--models``) is from the
  one that made the val-design records: its first retry on every val-design spill against the
  recorded one (no pour). The fit is the same code and data, but a different CPU rounds
  otherwise, so the weights (and the records' fingerprint) differ; this says by how much the
  decisions do.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np

from benchmarks import RESULTS, write_stage
from causal_agent.policies import Context, blackbox_model, budget_ensemble, make_policy
from pouring_env.analysis import analyse, decide, estimate_text
from pouring_env.dataset import load_dataset
from pouring_env.evaluation import episodes_from_records, outcomes, run_episodes
from pouring_env.params import PARAM_NAMES
from pouring_env.suites import SUITES

Stage = Literal["choose", "budgets", "calibration", "sealed", "sealed-small", "refit"]
SUITE: Final = SUITES["val-design"]
BUDGETS: Final = (100, 300, 1000, 3000, 6000)
FULL: Final = 6000
TIE: Final = 0.01
OUT: Final = RESULTS / "blackbox"
MODELS: Final = RESULTS / "models"
CAUSAL_RECORDS: Final = RESULTS / "agent_v2" / "design" / "records.jsonl"
"""greedy-v2's val-design episodes at every budget (the agent v2's design stage)."""
SEALED_RECORDS: Final = RESULTS / "sealed" / "records.jsonl"
"""The sealed benchmark's episodes (causal-v2's and greedy-v2's are paired against)."""
SEALED_BUDGETS: Final = (BUDGETS[0], FULL)


def name(family: str, rows: int) -> str:
    return f"blackbox-{family}" if rows == FULL else f"blackbox-{family}~{rows}"


def greedy_name(rows: int) -> str:
    return "greedy-v2" if rows == FULL else f"greedy-v2~{rows}"


@dataclass
class BlackBox:
    """The study's settings (its command line's flags)."""

    stage: Stage = "choose"
    out: Path = OUT
    workers: int = 1
    models: Path = MODELS
    choice: Path | None = None
    """the folder whose ``choose.json`` names the family (None: ``out``); e.g. ``--out
    benchmarks/results/blackbox/refit --choice benchmarks/results/blackbox`` re-runs the budgets
    with the committed models beside the original rows"""

    @property
    def family(self) -> str:
        return chosen_family(self.choice or self.out)


def _run(names: list[str], args: BlackBox) -> dict[str, Any]:
    context = Context(models_dir=args.models)
    policies = {n: make_policy(n, context) for n in names}
    scenarios = SUITE.scenarios()
    episodes = run_episodes(
        policies, scenarios, max_retries=SUITE.max_retries, seeds=1, records=args.out / "records.jsonl",
        workers=args.workers,
    )  # fmt: skip
    return {"episodes": episodes, "trials": [sc.trial for sc in scenarios]}


def choose(args: BlackBox) -> dict[str, Any]:
    """Both families at 6,000 pours, and the pre-registered choice between them."""
    names = [name("gbm", FULL), name("mlp", FULL)]
    ran = _run(names, args)
    stats = analyse(outcomes(ran["episodes"]), names, ran["trials"], SUITE.max_retries)
    gbm, mlp = (stats[n]["mean_return"] for n in names)
    chosen = "mlp" if mlp > gbm + TIE else "gbm"
    return {"stage": "choose", "suite": SUITE.name, "rule": f"gbm unless mlp is higher by more than {TIE}",
            "rows": {n: _row(stats[n]) for n in names}, "chosen": chosen}  # fmt: skip


def _row(s: dict[str, Any]) -> dict[str, Any]:
    k = SUITE.max_retries
    return {
        "mean_return": s["mean_return"],
        "return_ci": s["return_ci"],
        "first_retry_success": s["first_retry_success"],
        f"success_within_{k}": s[f"success_within_{k}"],
        "mean_first_retry_change_D": s["mean_first_retry_change_D"],
        "mean_pours": s["mean_pours"],
    }


def chosen_family(out: Path = OUT) -> str:
    """The family the ``choose`` stage picked.

    Raises:
        FileNotFoundError: that stage has not run.
    """
    path = out / "choose.json"
    if not path.exists():
        raise FileNotFoundError(
            f"run the stage 'choose' first: python -m benchmarks.blackbox --stage choose ({path})"
        )
    return str(json.loads(path.read_text())["chosen"])


def budgets(args: BlackBox) -> dict[str, Any]:
    """The chosen family at every budget, each paired with greedy-v2 at that budget."""
    family = args.family
    names = [name(family, n) for n in BUDGETS]
    ran = _run(names, args)
    greedy = [greedy_name(n) for n in BUDGETS]
    theirs = episodes_from_records(CAUSAL_RECORDS, SUITE.scenarios(), SUITE.max_retries, greedy)
    table = outcomes([*ran["episodes"], *theirs])
    stats = analyse(table, [*greedy, *names], ran["trials"], SUITE.max_retries)
    rows = []
    for n, g, b in zip(BUDGETS, greedy, names, strict=True):
        rows.append(
            {
                "pours": n,
                "causal": g,
                "blackbox": b,
                "causal_row": _row(stats[g]),
                "blackbox_row": _row(stats[b]),
                "causal_minus_blackbox": stats[g]["paired"][b],
            }
        )
    return {"stage": "budgets", "suite": SUITE.name, "family": family, "rows": rows}


def _table_at(table: Any, pours: Any) -> np.ndarray:
    """Each member's P(S) from a spill table at the given pours: (members, n)."""
    probs = []
    for r in pours.itertuples():
        one = {v: np.array([getattr(r, v)]) for v in PARAM_NAMES}
        probs.append(table.at(one).reshape(-1))
    return np.stack(probs, axis=1)


def calibration_stage(args: BlackBox) -> dict[str, Any]:
    """Brier and ECE of each planner's own spill table (its members' mean) on data/val's pours."""
    from causal_agent.agents.blackbox import calibration
    from causal_agent.agents.expected_return import SpillTable

    family = args.family
    val = load_dataset("val").sort_values("trial")
    context = Context(models_dir=args.models)
    rows = []
    for n in BUDGETS:
        box = blackbox_model(family, n, context).table()
        causal = SpillTable.cached(budget_ensemble(n, context) if n != FULL else _shipped())
        rows.append({
            "pours": n,
            "causal": calibration(_table_at(causal, val).mean(0), val["spilled"].to_numpy()),
            "blackbox": calibration(_table_at(box, val).mean(0), val["spilled"].to_numpy()),
        })  # fmt: skip
    return {"stage": "calibration", "dataset": "data/val", "pours": len(val), "family": family, "rows": rows}


def seed_records(source: Path, dest: Path, policies: tuple[str, ...]) -> int:
    """Copy ``policies``' episodes from one records file into a new one (the same episodes, so
    the new rows pair with them on common random numbers); a ``dest`` that exists is kept (a
    killed run resumes). Returns the number of records ``dest`` holds of those policies."""
    if not dest.exists():
        dest.parent.mkdir(parents=True, exist_ok=True)
        keep = [ln for ln in source.read_text().splitlines() if json.loads(ln)["policy"] in policies]
        tmp = dest.with_suffix(".tmp")
        tmp.write_text("".join(ln + "\n" for ln in keep))
        tmp.replace(dest)
    return sum(json.loads(ln)["policy"] in policies for ln in dest.read_text().splitlines())


def sealed_stage(args: BlackBox) -> dict[str, Any]:
    """The chosen family at the smallest and largest budget on the sealed set, read with the
    protocol's decision rule against causal-v2 and greedy-v2."""
    from benchmarks.sealed import AGENT, DEFAULT_AGENT, Sealed, run_sealed

    family = args.family
    out = args.out / "sealed"
    seed_records(SEALED_RECORDS, out / "records.jsonl", (AGENT, DEFAULT_AGENT))
    names = [name(family, n) for n in SEALED_BUDGETS]
    result = run_sealed(
        Sealed(policies=(AGENT, DEFAULT_AGENT, *names), rl=False, out_dir=out, workers=args.workers)
    )
    stats = result["policies"]
    decisions = {AGENT: result["decision"], DEFAULT_AGENT: result["default_agent"]["decision"]}
    rows = [
        {
            "pours": n,
            "blackbox": b,
            "blackbox_row": _row(stats[b]),
            **{f"{ref}_minus_blackbox": stats[ref]["paired"][b] for ref in (AGENT, DEFAULT_AGENT)},
        }
        for n, b in zip(SEALED_BUDGETS, names, strict=True)
    ]
    return {
        "stage": "sealed", "suite": result["suite"], "family": family, "spill_trials": result["spill_trials"],
        "references": {ref: _row(stats[ref]) for ref in (AGENT, DEFAULT_AGENT)},
        "decisions": {ref: d["against"] for ref, d in decisions.items()},
        "rows": rows,
    }  # fmt: skip


def sealed_small_stage(args: BlackBox) -> dict[str, Any]:
    """greedy-v2 and the black-box planner, both at the smallest budget, on the sealed set: only
    greedy-v2's episodes are new (the others are ``sealed``'s), read with the decision rule."""
    from benchmarks.sealed import AGENT, DEFAULT_AGENT, Sealed, run_sealed

    n = SEALED_BUDGETS[0]
    box, causal = name(args.family, n), greedy_name(n)
    out, sealed = args.out / "sealed-small", args.out / "sealed" / "records.jsonl"
    seeded = (AGENT, DEFAULT_AGENT, box)
    if not sealed.exists():
        raise FileNotFoundError(f"no {sealed}: run --stage sealed first")
    seed_records(sealed, out / "records.jsonl", seeded)
    result = run_sealed(Sealed(policies=(*seeded, causal), rl=False, out_dir=out, workers=args.workers))
    stats = result["policies"]
    return {
        "stage": "sealed-small", "suite": result["suite"], "family": args.family,
        "spill_trials": result["spill_trials"], "pours": n,
        "causal": causal, "causal_row": _row(stats[causal]),
        "blackbox": box, "blackbox_row": _row(stats[box]),
        "causal_minus_blackbox": stats[causal]["paired"][box],
        "verdict": decide(stats, causal)["against"][box],
    }  # fmt: skip


def refit_stage(args: BlackBox) -> dict[str, Any]:
    """Each sealed budget's model as ``args.models`` has it (refitted there if absent): its first
    retry on the val-design spills against the one its val-design records hold."""
    from pouring_env.evaluation import start_episode
    from pouring_env.fingerprint import fingerprint
    from pouring_env.records import RecordStore
    from pouring_env.seeding import stream

    family = args.family
    recorded = json.loads((args.out / "records.policies.json").read_text())
    scenarios = {sc.trial: sc for sc in SUITE.scenarios()}
    first: dict[str, dict[int, dict[str, Any]]] = {}
    for r in RecordStore(args.out / "records.jsonl").read():
        if r["attempt"] == 1:
            first.setdefault(r["policy"], {})[r["trial"]] = r
    rows = []
    for n in SEALED_BUDGETS:
        policy = make_policy(name(family, n), Context(models_dir=args.models))
        same, gaps = 0, []
        for trial, r in sorted(first[policy.name].items()):
            ep = start_episode(policy.name, r["seed"], scenarios[trial], SUITE.max_retries)
            prop = policy.propose(ep.rules.failed_trial(), stream(r["seed"], trial, 1))
            assert prop.params is not None and prop.predicted_spill is not None
            same += all(prop.params[v] == r[v] for v in PARAM_NAMES)
            gaps.append(abs(prop.predicted_spill - r["predicted_spill"]))
        rows.append({
            "policy": policy.name, "spills": len(gaps), "same_first_retry": same,
            "predicted_spill_gap": {"median": float(np.median(gaps)), "max": float(np.max(gaps))},
            "fingerprint": {"recorded": recorded[policy.name]["state"], "here": fingerprint(policy)["state"]},
        })  # fmt: skip
    return {"stage": "refit", "models": str(args.models), "rows": rows}


def _shipped() -> Any:
    from causal_agent.agents.expected_return import load_shipped_ensemble

    return load_shipped_ensemble()


def markdown(result: dict[str, Any]) -> str:
    """A stage's table."""
    if result["stage"] == "choose":
        lines = [f"Rule: {result['rule']}; chosen: **{result['chosen']}**.", "",
                 "| policy | mean return (95% CI) | pours |", "|---|---|---|"]  # fmt: skip
        lines += [f"| {n} | {estimate_text(r['mean_return'], r['return_ci'])} | {r['mean_pours']:.2f} |"
                  for n, r in result["rows"].items()]  # fmt: skip
        return "\n".join(lines) + "\n"
    if result["stage"] == "sealed":
        refs = list(result["references"])
        lines = [f"{result['spill_trials']} spill trials of {result['suite']}.", "",
                 "| policy | training pours | mean return (95% CI) | "
                 + " | ".join(f"{r} minus it (verdict of {r})" for r in refs) + " |",
                 "|---|---|---|" + "---|" * len(refs)]  # fmt: skip
        for r in result["rows"]:
            b = r["blackbox"]
            diffs = [
                f"{estimate_text(r[f'{ref}_minus_blackbox']['mean'], r[f'{ref}_minus_blackbox']['ci'])} "
                f"({result['decisions'][ref][b]})"
                for ref in refs
            ]
            row = r["blackbox_row"]
            lines.append(f"| {b} | {r['pours']:,} | {estimate_text(row['mean_return'], row['return_ci'])} | "
                         + " | ".join(diffs) + " |")  # fmt: skip
        for ref, row in result["references"].items():
            lines.append(f"| {ref} | 6,000 | {estimate_text(row['mean_return'], row['return_ci'])} |"
                         + " |" * len(refs))  # fmt: skip
        return "\n".join(lines) + "\n"
    if result["stage"] == "sealed-small":
        c, b, d = result["causal_row"], result["blackbox_row"], result["causal_minus_blackbox"]
        return "\n".join([
            f"{result['spill_trials']} spill trials of {result['suite']}, both planners fitted on the "
            f"first {result['pours']:,} pours of data/train.", "",
            f"| {result['causal']} (causal model) | {result['blackbox']} (black-box) | causal minus "
            "black-box (verdict of the causal one) |", "|---|---|---|",
            f"| {estimate_text(c['mean_return'], c['return_ci'])} "
            f"| {estimate_text(b['mean_return'], b['return_ci'])} "
            f"| {estimate_text(d['mean'], d['ci'])} ({result['verdict']}) |",
        ]) + "\n"  # fmt: skip
    if result["stage"] == "refit":
        lines = ["| policy | val-design spills | same first retry | predicted P(S) gap, median / max | "
                 "fingerprint recorded / here |", "|---|---|---|---|---|"]  # fmt: skip
        for r in result["rows"]:
            g, f = r["predicted_spill_gap"], r["fingerprint"]
            lines.append(f"| {r['policy']} | {r['spills']} | {r['same_first_retry']} | {g['median']:.4f} / "
                         f"{g['max']:.4f} | {f['recorded']} / {f['here']} |")  # fmt: skip
        return "\n".join(lines) + "\n"
    if result["stage"] == "budgets":
        lines = [
            "| training pours | greedy-v2 (causal model) | black-box planner | causal minus black-box |",
            "|---|---|---|---|",
        ]
        for r in result["rows"]:
            d = r["causal_minus_blackbox"]
            c, b = r["causal_row"], r["blackbox_row"]
            lines.append(
                f"| {r['pours']:,} | {estimate_text(c['mean_return'], c['return_ci'])} "
                f"| {estimate_text(b['mean_return'], b['return_ci'])} | {estimate_text(d['mean'], d['ci'])} |"
            )
        return "\n".join(lines) + "\n"
    lines = [
        "| training pours | causal Brier | causal ECE | black-box Brier | black-box ECE |",
        "|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        c, b = r["causal"], r["blackbox"]
        lines.append(
            f"| {r['pours']:,} | {c['brier']:.4f} | {c['ece']:.4f} | {b['brier']:.4f} | {b['ece']:.4f} |"
        )
    return "\n".join(lines) + "\n"


STAGES: Final = {
    "choose": choose,
    "budgets": budgets,
    "calibration": calibration_stage,
    "sealed": sealed_stage,
    "sealed-small": sealed_small_stage,
    "refit": refit_stage,
}


def run_stage(args: BlackBox) -> dict[str, Any]:
    """Run one stage, write ``<out>/<stage>.json`` and ``.md``."""
    return write_stage(args.out, args.stage, STAGES[args.stage](args), markdown)
