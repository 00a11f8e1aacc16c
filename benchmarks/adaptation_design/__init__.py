"""The measurements behind issue 28's design choices, made without simulating a pour: how well a
correction fitted on an adaptive agent's own retries (from its design sequences) predicts the
world, and how well the planner on it retries.

* ``brier_after_correction``: Brier of P(S | do(RC, FU, RD)) on the world's 1,000 val-like pours
  (unselected, so every pour counts) of the shipped ensemble corrected on the first n retries of
  a sequence, for each correction setting.
* ``planning_surrogate``: the planner's first retry on the world's first val-like spills, scored
  by the world's fitted ensemble (the upper bound's model, 2,000 train-like pours): its P(S) and
  its expected reward under the task's reward (reward if clean, minus P(S)). A surrogate, not a return: the
  design results that count are the design sequences' returns.

Both use design data only (the worlds/<world>/val and train datasets, design sequences of tag 0).
``run_design_diagnostics`` runs both per world (``benchmarks/adaptation_design.py`` is its command
line) and ``diagnostics_markdown`` renders ``design-diagnostics.md`` from its JSON.

* ``run_retry_data_diagnostic`` (post hoc, after the final sequences were read; on their retries,
  ``benchmarks/adaptation_design/why.py``): the planning surrogate of the agent's own correction fitted
  on a sequence's retries against the same correction fitted on as many random pours of the
  world: is the agent limited by the data it learns from or by its correction?
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import torch

from benchmarks import RESULTS, WORLD_STORE
from benchmarks.world_shift import TRAIN_POURS, world_dir
from causal_agent.agents.adaptive import L2, corrected_ensemble, pour_rows
from causal_agent.agents.expected_return import ExpectedReturnAgent, SpillTable, load_shipped_ensemble
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.policies import Context, budget_ensemble
from pouring_env.adaptation import poured, read_history, read_sequence
from pouring_env.analysis import bootstrap_mean_ci, calibration_scores, estimate_text
from pouring_env.dataset import load_dataset
from pouring_env.evaluation import start_episode
from pouring_env.paths import data_root
from pouring_env.provenance import command_line, machine, write_json
from pouring_env.suites import spill_scenarios
from pouring_env.task import DEFAULT_MAX_RETRIES

Correction = Mapping[str, Any]
"""``{"correction": "offset", "l2": x}`` or ``{"correction": "finetune", "l2sp": x}``"""

_D3: Final[dict[str, float | str]] = {"l2": 0.1, "schedule": "episode", "correction": "finetune", "l2sp": 3.0}
ADAPTIVE_DESIGNS: Final[dict[str, dict[str, float | str]]] = {
    "d0": {"l2": 1.0, "schedule": "episode"},
    "d1": {"l2": 0.1, "schedule": "episode"},
    "d2": {"l2": 0.1, "schedule": "retry"},
    "d3": _D3,
    "d4": {"l2": 0.1, "schedule": "retry", "correction": "finetune", "l2sp": 3.0},
    # adaptation v2's tries (design pools only, stage design-v2): d3 with one change each
    "d5": {**_D3, "test": "ensemble"},
    "d6": {**_D3, "stop": True},
    "d7": {**_D3, "thompson": True},
    "d8": {**_D3, "first_pours": "conditional"},
}
"""The adaptive agents' design tries (``AdaptiveAgent`` settings), kept so that the design
results re-run by name: d0-d4 on issue 28's design sequences (d0 the pre-registered agent, d3
frozen as ``adaptive-v2``); d5-d7 for adaptation v2, each d3 with one change: the shift test
against the ensemble's own spread (``test``), stopping as an action (``stop``), Thompson
sampling over the corrected ensemble's members (``thompson``), the first pours modelled
(``first_pours``: RV also learns from them, conditioned on their spill)."""
FROZEN_DESIGN: Final = "d3"
"""The try frozen for the final stage (benchmarks/PROTOCOL.md): ``adaptive-v2`` without a
suffix, ``AdaptiveAgent``'s defaults."""

CORRECTIONS: Final = {
    "offset l2=1": {"correction": "offset", "l2": 1.0},
    "offset l2=0.1": {"correction": "offset", "l2": 0.1},
    "offset l2=0.01": {"correction": "offset", "l2": 0.01},
    "finetune l2sp=3": {"correction": "finetune", "l2sp": 3.0},
    "finetune l2sp=10": {"correction": "finetune", "l2sp": 10.0},
}
"""The correction settings tried at design (`benchmarks/PROTOCOL.md`, second amendment of 2026-12-18)."""


def sequence_retries(path: Path) -> dict[str, np.ndarray]:
    """The retries of one adaptation sequence file, in the order poured, as model rows."""
    att = [a for ep in read_sequence(path) for a in poured(ep)]
    return pour_rows(
        [a["rc"] for a in att],
        [a["fu"] for a in att],
        [a["rd"] for a in att],
        [a["rv"] for a in att],
        [a["spilled"] for a in att],
    )


def corrected(
    ensemble: ModelEnsemble, nodes: Sequence[str], rows: Mapping[str, np.ndarray], c: Correction
) -> ModelEnsemble:
    """``ensemble`` with ``nodes`` corrected on ``rows`` as ``c`` says
    (``adaptive.corrected_ensemble``, the agent's own correction)."""
    l2, l2sp = float(c.get("l2", L2)), float(c.get("l2sp", 3.0))
    return corrected_ensemble(ensemble, nodes, rows, c["correction"], l2, l2sp)


def _val(world_dir: Path) -> tuple[dict[str, np.ndarray], np.ndarray]:
    val = load_dataset(world_dir / "val")
    do = {k.upper(): val[k].to_numpy() for k in ("rc", "fu", "rd")}
    return do, val["spilled"].to_numpy(dtype=float)


def brier(
    ensemble: ModelEnsemble, do: Mapping[str, np.ndarray], spilled: np.ndarray, n_mc: int = 100
) -> float:
    """Brier score (``pouring_env.analysis.calibration_scores``) of the ensemble's mean P(S | do)
    against the pours' outcomes."""
    p = np.mean(ensemble.prob("S", dict(do), n_mc=n_mc), 0)
    return float(calibration_scores(p, spilled)["brier"])


def brier_after_correction(
    ensemble: ModelEnsemble,
    world_dir: Path,
    nodes: Sequence[str],
    sequences: Sequence[Path],
    counts: Sequence[int],
    corrections: Mapping[str, Correction],
) -> dict[str, Any]:
    """Per sequence, retry count (its first n retries; past its end, all) and correction, the
    Brier on the world's val-like pours; and the uncorrected ensemble's."""
    do, spilled = _val(world_dir)
    out: dict[str, Any] = {"uncorrected": brier(ensemble, do, spilled), "sequences": {}}
    for path in sequences:
        rows = sequence_retries(path)
        per: dict[str, dict[str, float]] = {}
        for n in counts:
            head = {k: v[:n] for k, v in rows.items()}
            per[str(min(n, len(rows["S"])))] = {
                name: brier(corrected(ensemble, nodes, head, c), do, spilled)
                for name, c in corrections.items()
            }
        out["sequences"][path.name] = per
    return out


def planning_surrogate(
    candidates: Mapping[str, ModelEnsemble], world_dir: Path, surrogate: ModelEnsemble, spills: int = 100
) -> dict[str, dict[str, float]]:
    """Each candidate ensemble's planner (greedy-v2's settings) on the world's first ``spills``
    val-like spills, its first retry scored by ``surrogate`` (module docstring; P(S) over the
    retries it pours, expected reward over all spills, a declined one earning 0)."""
    truth = SpillTable.cached(surrogate, 25)
    scenarios = spill_scenarios(world_dir / "val", spills)
    out: dict[str, dict[str, float]] = {}
    for name, ens in candidates.items():
        table = truth if ens is surrogate else SpillTable.compute(ens, 25, 100)
        agent = ExpectedReturnAgent(ens, table=table, actual_causation=False)
        p_spill, value = [], []
        for sc in scenarios:
            trial = start_episode(name, 0, sc, DEFAULT_MAX_RETRIES).first_trial  # as the harness shows it
            prop = agent.propose(trial, np.random.default_rng(0))
            if prop.params is None:  # it gives up: no pour, no reward
                value.append(0.0)
                continue
            at = {k: np.array([prop.params[k]]) for k in ("rc", "fu", "rd")}
            p = float(truth.at(at).mean())  # type: ignore[arg-type]
            change = agent.reward.change(at, {k: float(getattr(sc.params, k)) for k in ("rc", "fu", "rd")})
            ok = float(np.asarray(agent.reward.if_clean(change)).ravel()[0])
            p_spill.append(p)
            value.append(ok - p)  # a spill earns 1 less than the clean pour (``Reward``)
        out[name] = {
            "p_spill": float(np.mean(p_spill)) if p_spill else float("nan"),
            "declined": len(value) - len(p_spill),
            "expected_reward": float(np.mean(value)),
        }
    return out


@dataclass
class DesignDiagnostics:
    """The diagnostics' settings (the design sequences are the pre-registered agent's)."""

    worlds: tuple[str, ...] = ("lip-back", "sticky")
    moved: tuple[str, ...] = ("S", "RV+S")
    """the nodes corrected per world (the reference's verdict: benchmarks/results/worlds/shift.json)"""
    design: Path = RESULTS / "adaptation" / "design"
    policy: str = "adaptive-v2-d0"
    """whose retries (the pre-registered agent's, run before any design change)"""
    sequences: int = 5
    counts: tuple[int, ...] = (12, 27, 1000)
    root: Path = data_root() / "worlds"
    out: Path = RESULTS / "adaptation" / "design-diagnostics"
    """``.json`` and ``.md`` are written beside it"""


def diagnostics_markdown(result: dict[str, Any]) -> str:
    """``run_design_diagnostics``' result as the published tables."""
    lines = [
        "# Adaptation design diagnostics (issue 28, design data only, no pour simulated)",
        "",
        f"Command: `{result['command']}`. Corrections fitted on the first n retries of "
        f"{result['policy']}'s design sequences; Brier of P(S | do) on the world's 1,000 val-like pours.",
        "",
    ]
    names = list(CORRECTIONS)
    for world, w in result["worlds"].items():
        b = w["brier"]
        lines += [
            f"## {world} (corrected: {w['nodes']}; uncorrected Brier {b['uncorrected']:.3f})",
            "",
            "| sequence | retries | " + " | ".join(names) + " |",
            "|---|---|" + "---|" * len(names),
        ]
        for seq, per in b["sequences"].items():
            for n, row in per.items():
                lines.append(f"| {seq} | {n} | " + " | ".join(f"{row[c]:.3f}" for c in names) + " |")
        lines += [
            "",
            "The planner's first retry on the world's first 100 val-like spills, scored by the world's "
            f"fitted "
            f"ensemble (corrections fitted on all retries of {w['surrogate_sequence']}):",
            "",
            "| model | P(S) of the first retry | expected reward of the first retry |",
            "|---|---|---|",
        ]
        for name, row in w["surrogate"].items():
            lines.append(f"| {name} | {row['p_spill']:.3f} | {row['expected_reward']:+.3f} |")
        lines.append("")
    return "\n".join(lines)


UPPER_LABEL: Final = f"fitted on {TRAIN_POURS:,} world pours (upper bound)"


def upper_bound(root: Path, world: str) -> ModelEnsemble:
    """The world's upper-bound model: the adaptation benchmark's ``greedy-v2~2000`` ensemble,
    fitted on the world's first ``TRAIN_POURS`` train-like pours (cached by ``budget_ensemble``)."""
    context = Context(models_dir=WORLD_STORE / world / "models", train_data=world_dir(root, world, "train"))
    return budget_ensemble(TRAIN_POURS, context)


def run_design_diagnostics(args: DesignDiagnostics) -> dict[str, Any]:
    """Both diagnostics per world (written after each world), printed at the end; returns the result."""
    torch.set_num_threads(1)
    ship = load_shipped_ensemble()
    result: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "policy": args.policy,
        "worlds": {},
    }
    for world, moved in zip(args.worlds, args.moved, strict=True):
        nodes = moved.split("+")
        wdir = args.root / world
        paths = sorted((args.design / world / args.policy).glob("sequence-*.json"))[: args.sequences]
        brier = brier_after_correction(ship, wdir, nodes, paths, args.counts, CORRECTIONS)
        upper = upper_bound(args.root, world)
        rows = sequence_retries(paths[0])
        candidates = {
            "shipped": ship,
            **{name: corrected(ship, nodes, rows, c) for name, c in CORRECTIONS.items()},
            UPPER_LABEL: upper,
        }
        result["worlds"][world] = {
            "nodes": moved,
            "brier": brier,
            "surrogate_sequence": paths[0].name,
            "surrogate": planning_surrogate(candidates, wdir, upper),
        }
        write_json(args.out.with_suffix(".json"), result)
        args.out.with_suffix(".md").write_text(diagnostics_markdown(result))
    print(args.out.with_suffix(".md").read_text())
    return result


AGENT_CORRECTION: Final = CORRECTIONS["finetune l2sp=3"]
"""``adaptive-v2``'s correction (``AdaptiveAgent``'s defaults, design try d3)."""


@dataclass
class RetryDataDiagnostic:
    """Post hoc, on the final sequences: the agent's own correction, fitted on one sequence's
    retries (the nodes it found moved) or on as many random pours of the world, each planned
    with and scored by the world's fitted ensemble (``planning_surrogate``). Asks whether the
    data an adaptive agent learns from, its own retries, or the correction limits it."""

    worlds: tuple[str, ...] = ("lip-back", "sticky")
    final: Path = RESULTS / "adaptation" / "final"
    policy: str = "adaptive-v2"
    sequences: int = 5
    random_pours: tuple[int, ...] = (60, 200, 1000)
    """random train-like pours of the world, the first n by trial (unselected)"""
    root: Path = data_root() / "worlds"
    out: Path = RESULTS / "adaptation" / "final-diagnostics"
    """``.json`` and ``.md`` are written beside it"""


def run_retry_data_diagnostic(args: RetryDataDiagnostic) -> dict[str, Any]:
    """``RetryDataDiagnostic`` per world (written after each world); returns the result."""
    torch.set_num_threads(1)
    ship = load_shipped_ensemble()
    result: dict[str, Any] = {
        "command": command_line(),
        "machine": machine(),
        "policy": args.policy,
        "worlds": {},
    }
    for world in args.worlds:
        wdir = args.root / world
        upper = upper_bound(args.root, world)
        train = load_dataset(wdir / "train").sort_values("trial")
        random_rows = pour_rows(*(train[k].tolist() for k in ("rc", "fu", "rd", "rv", "spilled")))
        paths = sorted((args.final / world / args.policy).glob("sequence-*.json"))[: args.sequences]
        candidates: dict[str, ModelEnsemble] = {"shipped": ship}
        kinds: dict[str, dict[str, Any]] = {"shipped": {"data": "none"}}
        found: list[list[str]] = []
        for path in paths:
            rows = sequence_retries(path)
            nodes = (read_history(path) or [{"moved": []}])[-1]["moved"]
            found.append(nodes)
            name = f"{path.stem}: {'+'.join(nodes) or 'nothing'} on its {len(rows['S'])} retries"
            candidates[name] = corrected(ship, nodes, rows, AGENT_CORRECTION) if nodes else ship
            kinds[name] = {"data": "retries", "n": len(rows["S"]), "nodes": nodes}
        nodes = max(found, key=found.count)  # the nodes most sequences found moved
        for n in args.random_pours:  # the same correction, on as many random pours of the world
            name = f"{'+'.join(nodes) or 'nothing'} on {n} random world pours"
            head = {k: v[:n] for k, v in random_rows.items()}
            candidates[name] = corrected(ship, nodes, head, AGENT_CORRECTION) if nodes else ship
            kinds[name] = {"data": "random", "n": n, "nodes": nodes}
        candidates[UPPER_LABEL] = upper
        kinds[UPPER_LABEL] = {"data": "upper"}
        scored = planning_surrogate(candidates, wdir, upper)
        result["worlds"][world] = {name: {**kinds[name], **row} for name, row in scored.items()}
        write_json(args.out.with_suffix(".json"), result)
        args.out.with_suffix(".md").write_text(retry_data_markdown(result))
    print(args.out.with_suffix(".md").read_text())
    return result


def retry_data_markdown(result: dict[str, Any]) -> str:
    """``run_retry_data_diagnostic``'s result as the published table."""
    lines = [
        "# Adaptation: is the agent limited by its retries or by its correction? (issue 28, post hoc)",
        "",
        f"Command: `{result['command']}`. Run after the final sequences were read, on their retries: "
        f"{result['policy']}'s correction (fine-tuning with an L2-SP pull of 3) of the nodes it found "
        "moved, fitted on one sequence's retries or on as many random train-like pours of the world; "
        "the planner's first retry on the world's first 100 val-like spills, scored by the world's "
        "fitted ensemble (a surrogate: first retries only, scored by the upper bound's own model).",
        "",
        "| world | model | P(S) of the first retry | expected reward of the first retry |",
        "|---|---|---|---|",
    ]
    for world, rows in result["worlds"].items():
        for name, row in rows.items():
            lines.append(f"| {world} | {name} | {row['p_spill']:.3f} | {row['expected_reward']:+.3f} |")
        own = [row for row in rows.values() if row["data"] == "retries"]
        if len(own) >= 2:  # the sequences' mean, with a 95% bootstrap interval over sequences
            p, reward = (np.array([r[k] for r in own]) for k in ("p_spill", "expected_reward"))
            lo, hi = bootstrap_mean_ci(p, np.random.default_rng(0), 10_000)
            reward_text = estimate_text(
                float(reward.mean()), bootstrap_mean_ci(reward, np.random.default_rng(0), 10_000)
            )
            lines.append(
                f"| {world} | mean of the {len(own)} sequences' corrections | "
                f"{p.mean():.3f} ({lo:.3f} to {hi:.3f}) | {reward_text} |"
            )
    return "\n".join(lines) + "\n"
