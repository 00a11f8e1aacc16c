"""Issue 28's adaptation benchmark (pre-registered in ``benchmarks/PROTOCOL.md``): in each kept
world, sequences of 30 spill episodes (5 retries each, the task's reward) retried by one policy
instance that may learn through the ``observe`` hook (``pouring_env.adaptation``); common random
numbers across policies; bootstrap over sequences.

Policies: the frozen shipped agent (greedy-v2), the adaptive agent (adaptive-v2) and its ablation
(adaptive-v2-dense), BFS on the shipped model, the best RL policy of issue 27 frozen and
fine-tuned online (the final stage adds them by the pre-registered rule), and the upper bound:
greedy-v2 fitted on 2,000 of the world's own pours.

Resumable: a finished sequence is a file; the same command continues. ``--stage design`` runs
the design sequences (tag 0), ``--stage final`` the final ones (tag 1), on the same pools (issue
28). Adaptation v2 (``PROTOCOL.md``, amendment of 2026-12-22): ``--stage design-v2`` draws new
design sequences (tag 2) from the same design pools, in the design worlds only; ``--stage
final-v2`` runs once on fresh pools (``world_shift.FINAL_SEED``) in every world, the held-out
ones included, with its own retry seed (``FINAL_SEQUENCE_SEED``) and its own records.

Run: ``python -m benchmarks.adaptation --stage final --workers 2`` (``Adaptation``'s fields as
flags; after issue 27's search; the design stage: ``--stage design --sequences 5 --policies ...``,
benchmarks/PROTOCOL.md), or ``run_adaptation(Adaptation(...))`` from any directory.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any, Final, Literal

from benchmarks import RESULTS, RL_V3, WORLD_STORE
from benchmarks.adaptation.summary import (
    adaptation_markdown,
    adaptation_summary,
    adaptation_target,
    decomposition_markdown,
    moved_markdown,
    moved_shares,
    pairs_markdown,
    return_decomposition,
    sequence_calibration,
    target_markdown,
    v2_target,
    v2_target_markdown,
)
from benchmarks.adaptation_design import ADAPTIVE_DESIGNS
from benchmarks.rl_dr import FINAL_ROWS, RL_DR
from benchmarks.world_shift import TRAIN_POURS, simulate_world, world_dir, world_pours
from causal_agent.policies import DEFAULT_AGENT, Context, make_policy
from pouring_env.adaptation import (
    EARLY,
    read_history,
    read_sequence,
    run_sequences,
    sequence_path,
    sequence_pours,
)
from pouring_env.paths import data_root
from pouring_env.provenance import command_line, machine, write_json, write_result
from pouring_env.suites import Scenario, spills_of
from pouring_env.worlds import DESIGN_WORLDS, SHIPPED, WORLDS, get_world

UPPER = f"{DEFAULT_AGENT}~{TRAIN_POURS}"
ADAPTIVE = "adaptive-v2"
"""the policy the pre-registered target is about"""
FINAL_SEQUENCE_SEED: Final = 1
"""The harness seed of every final-v2 episode: its retries' marbles are none of the design's (0)."""

Stage = Literal["design", "final", "design-v2", "final-v2"]
POUR_CACHE: Final = "pours.jsonl"
"""A v2 stage's pours per world, shared by its policies (``pouring_env.pour_cache``)."""


@dataclass(frozen=True)
class StageSpec:
    """Where a stage's sequences come from: the draw's ``tag``, the harness ``seed``, the worlds'
    ``split`` they are drawn from, and whether its frozen episodes have ``own_records`` (else
    the world's shared records, ``WORLD_STORE/<w>/records.jsonl``)."""

    tag: int
    seed: int
    split: str
    own_records: bool


STAGES: Final = {
    "design": StageSpec(0, 0, "val", False),
    "final": StageSpec(1, 0, "val", False),
    "design-v2": StageSpec(2, 0, "val", False),
    "final-v2": StageSpec(3, FINAL_SEQUENCE_SEED, "final", True),
}
V2_POLICIES: Final = (
    DEFAULT_AGENT,
    ADAPTIVE,
    "adaptive-v2-dense",
    "bfs-rc+fu+rd",
    "corner-rc+fu+rd",
    "give-up",
    UPPER,
)
"""The v2 stages' policies fixed by the amendment (the design-v2 agent and the RL rows are added
by name, ``--policies`` / ``--rl``, once the later amendment has fixed them)."""


@dataclass
class Adaptation:
    """The benchmark's settings (the script's flags)."""

    stage: Stage = "design"
    worlds: tuple[str, ...] = ()
    """default: the worlds kept by benchmarks/results/worlds/shift.json (design, final); the
    design worlds (design-v2); every world, the held-out ones included (final-v2)"""
    policies: tuple[str, ...] = (DEFAULT_AGENT, ADAPTIVE, "adaptive-v2-dense", "bfs-rc+fu+rd", UPPER)
    """default: these (design, final); ``V2_POLICIES`` (design-v2, final-v2)"""
    rl: tuple[str, ...] = ()
    """RL policy names to add, loaded from --rl-dir (e.g. rl-sac-sb3-s0@2000
    rl-sac-sb3-s0-online@2000); the final stage without them adds the pre-registered two
    (``benchmarks.rl_search.adaptation_rl_rows``), and refuses to start before issue 27's
    search has finished; final-v2 without them adds the domain-randomized run's two
    (``benchmarks.rl_dr.FINAL_ROWS``, from its folder), and refuses to start before it has
    trained"""
    rl_dir: Path = RL_V3
    no_rl: bool = False
    """final-v2: add no RL row (a post hoc run of other policies on the final's pools and seeds)"""
    target_policy: str = ADAPTIVE
    """the policy the targets are read on (v2: the design-v2 agent, once named)"""
    sequences: int = 20
    episodes: int = 30
    workers: int = 2
    root: Path = data_root() / "worlds"
    """the worlds' datasets, models and frozen episodes"""
    shift: Path = RESULTS / "worlds" / "shift.json"
    out: Path = RESULTS / "adaptation"
    pools_only: bool = False
    """v2 stages: simulate every world's pool and the upper bound's train-like pours, fit the upper
    bound's model, and stop before any sequence (nothing of a pool is read but its validity; it
    needs neither the design's choice nor the RL run, so it can run ahead of them)"""


def stage_pool(root: Path, world: str, split: str) -> list[Scenario]:
    """The spill scenarios a stage's sequences are drawn from: the spills of the world's ``val``
    or ``final`` pours (``world_shift.world_pours``: the shipped world's val-like pours are
    data/val's first ``VAL_POURS`` trials themselves)."""
    if split not in ("val", "final"):
        raise ValueError(f"a stage's pools are its worlds' 'val' or 'final' pours, got {split!r}")
    return spills_of(world_pours(root, world, split))


def kept_worlds(shift: Path) -> tuple[str, ...]:
    result = json.loads(shift.read_text())
    return tuple(w for w, r in result["worlds"].items() if r.get("agents", {}).get("kept"))


def plot(summaries: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(summaries), figsize=(4.5 * len(summaries), 3.8), squeeze=False)
    for ax, (world, s) in zip(axes[0], summaries.items(), strict=True):
        for name, row in s["policies"].items():
            style = (
                {"ls": "--"}
                if name == s["frozen"]
                else {"ls": ":", "color": "black"}
                if name == s["upper"]
                else {}
            )
            ax.plot(range(1, len(row["per_episode"]) + 1), row["per_episode"], label=name, **style)
        ax.axvline(s["early"] + 0.5, color="grey", lw=0.8)  # the phases' boundary
        ax.set_title(world)
        ax.set_xlabel("episode in the sequence")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"mean return over {next(iter(summaries.values()))['sequences']} sequences")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def final_rl_rows(args: Adaptation) -> tuple[str, ...]:
    """The final stage's RL rows: chosen by the pre-registered rule when the stage first starts
    (``benchmarks.rl_search.adaptation_rl_rows``) and kept in ``<out>/final-rl-rows.json``, so a
    resumed or re-reported stage keeps them when issue 27's seeds stage has finished since."""
    from benchmarks.rl_search import adaptation_rl_rows

    path = args.out / "final-rl-rows.json"
    if path.exists():
        return tuple(json.loads(path.read_text())["rows"])
    rows = adaptation_rl_rows(args.rl_dir)
    write_json(path, {"rows": list(rows), "chosen_by": "benchmarks.rl_search.adaptation_rl_rows"})
    return rows


def final_v2_rl_rows(out: Path = RL_DR) -> tuple[str, ...]:
    """The final-v2 stage's RL rows (``benchmarks.rl_dr.FINAL_ROWS``), once their run has trained.

    Raises:
        FileNotFoundError: the domain-randomized run has not finished (no ``train.json``).
    """
    if not (out / "train.json").exists():
        raise FileNotFoundError(
            f"the final's RL baseline has not trained yet ({out / 'train.json'}): python -m benchmarks.rl_dr"
        )
    return FINAL_ROWS


def world_summary(
    out: Path, names: Sequence[str], indices: Sequence[int], pool: Sequence[Scenario], reference: Any = None
) -> dict[str, Any]:
    """One world's summary, from its sequence files alone (``out/<policy>/sequence-<i>.json``):
    the phases, pairs and regret (``adaptation_summary``: the adaptive agent paired with every
    other policy but the frozen agent and the upper bound), pours, calibration, the return's
    terms, the mechanisms each policy found moved, and the ``reference`` verdict beside them. A
    committed stage file is this, world by world (a test recomputes it)."""
    returns = {
        n: [[e["return"] for e in read_sequence(sequence_path(out, n, i))] for i in indices] for n in names
    }
    others = [n for n in names if n not in (ADAPTIVE, DEFAULT_AGENT, UPPER)] if ADAPTIVE in names else []
    summary = adaptation_summary(
        returns, DEFAULT_AGENT, UPPER if UPPER in names else None, pairs=[(ADAPTIVE, n) for n in others]
    )
    summary["pours"] = {n: sequence_pours(out, n, indices) for n in names}
    summary["calibration"] = {n: sequence_calibration(out, n, indices) for n in names}
    originals = {sc.trial: sc.params for sc in pool}
    summary["decomposition"] = {n: return_decomposition(out, n, indices, originals) for n in names}
    histories = {n: [read_history(sequence_path(out, n, i)) for i in indices] for n in names}
    summary["moved"] = {
        n: moved_shares([h or [] for h in hs])
        for n, hs in histories.items()
        if any(h is not None for h in hs)
    }
    summary["reference"] = reference
    return summary


def run_adaptation(args: Adaptation) -> dict[str, Any]:
    """Every policy through every sequence of every world (resumable), then the summaries, the
    pre-registered target, the tables and the plot (``<out>/<stage>.json`` / ``.md`` / ``.png``);
    returns the summaries per world.

    Raises:
        ValueError: too few episodes or sequences for the phases and intervals.
        FileNotFoundError: the final stage before issue 27's search has finished, or final-v2
            before its RL baseline has trained (``benchmarks.rl_dr``).
    """
    if args.episodes <= EARLY or args.sequences < 2:
        raise ValueError(
            f"--episodes must be > {EARLY} (the first phase is episodes 1-{EARLY}) and --sequences >= 2 "
            "(the intervals are over sequences), "
            f"got {args.episodes} and {args.sequences}"
        )
    if args.stage not in STAGES:
        raise ValueError(f"stage must be one of {list(STAGES)}, got {args.stage!r}")
    spec = STAGES[args.stage]
    v2 = args.stage.endswith("-v2")
    default_worlds = {"design-v2": DESIGN_WORLDS, "final-v2": tuple(WORLDS)}
    worlds = args.worlds or default_worlds.get(args.stage) or kept_worlds(args.shift)
    if args.stage == "design-v2" and not set(worlds) <= set(DESIGN_WORLDS):
        raise ValueError(f"design-v2 runs in the design worlds only {DESIGN_WORLDS}, got {worlds}")
    if v2 and args.policies == Adaptation.policies:
        args = replace(args, policies=V2_POLICIES)
    reference = json.loads(args.shift.read_text())["worlds"] if args.shift.exists() else {}
    tag = spec.tag
    if args.stage == "final" and not args.rl:
        args = replace(args, rl=final_rl_rows(args))
        print(f"RL rows (pre-registered): {', '.join(args.rl)}")
    if args.pools_only and not v2:
        raise ValueError(f"--pools-only is for the v2 stages (design-v2, final-v2), got {args.stage!r}")
    if args.stage == "final-v2" and not args.rl and not args.pools_only and not args.no_rl:
        args = replace(args, rl=final_v2_rl_rows(), rl_dir=RL_DR)
        print(f"RL rows (pre-registered): {', '.join(args.rl)}")
    result = args.out / f"{args.stage}.json"
    before = json.loads(result.read_text()) if result.exists() else None  # kept if nothing changes
    summaries: dict[str, Any] = {}
    for w in worlds:
        world = get_world(w)
        if v2:  # the pools and the upper bound's pours (resumable; nothing simulated twice)
            simulate_world(args.root, w, spec.split, args.workers)
            if UPPER in args.policies:
                simulate_world(args.root, w, "train", args.workers)
        context = world_context(args.root, w, args.rl_dir)
        if args.pools_only:
            if UPPER in args.policies:
                make_policy(UPPER, context)  # fits and caches the world's upper-bound model
            print(f"{w}: pools simulated" + (f", {UPPER} fitted" if UPPER in args.policies else ""))
            continue
        names = [*args.policies, *args.rl]
        for n in names:  # fit and cache the upper bound's model once, before the workers need it
            make_policy(n, context)
        factories = {n: partial(make_policy, n, context) for n in names}
        pool = stage_pool(args.root, w, spec.split)
        out = args.out / args.stage / w
        indices = list(range(args.sequences))
        run_sequences(
            factories,
            pool,
            indices,
            world.config(),
            out,
            n_episodes=args.episodes,
            tag=tag,
            workers=args.workers,
            # frozen episodes: shared with world_shift's, or the stage's own (other pools, seeds)
            records=out / "frozen.jsonl" if spec.own_records else WORLD_STORE / w / "records.jsonl",
            seed=spec.seed,
            # v2: a retry another policy already poured is read back (pouring_env.pour_cache; not
            # committed, a cache: the sequence files are the records)
            pour_cache=out / POUR_CACHE if v2 else None,
        )
        summaries[w] = world_summary(
            out, names, indices, pool, reference.get(w, {}).get("mechanisms", {}).get("moved")
        )
        has_target = {args.target_policy, UPPER} <= set(names)
        if not has_target:
            target = None
        elif v2:
            target = v2_target(summaries, args.target_policy, worlds=worlds)
        else:
            target = adaptation_target(summaries, ADAPTIVE, worlds=worlds)
        payload = {
            "command": command_line(),
            "machine": machine(),
            "worlds": summaries,
            "changes": {x: WORLDS[x].changes for x in summaries},
            "target": target,
        }
        payload = write_result(result, payload, before)
        (args.out / f"{args.stage}.md").write_text(markdown(payload, args.stage))
        plot(summaries, args.out / f"{args.stage}.png")
    if not args.pools_only:
        print((args.out / f"{args.stage}.md").read_text())
    return summaries


def world_context(root: Path, world: str, rl_dir: Path | None = None) -> Context:
    """The policies' context in ``world``: its cached models, the upper bound's pours (the
    world's train-like ones under ``root``; the shipped world's: data/train) and the design
    stage's tries (``adaptive-v2-d<k>``)."""
    return Context(
        rl_dir=rl_dir,
        models_dir=WORLD_STORE / world / "models",
        train_data=data_root() / "train" if world == SHIPPED else world_dir(root, world, "train"),
        designs=ADAPTIVE_DESIGNS,
    )


def markdown(payload: dict[str, Any], stage: str) -> str:
    """A stage's ``<stage>.md`` from its ``<stage>.json`` (``run_adaptation``'s payload)."""
    summaries = payload["worlds"]
    first = next(iter(summaries.values()))
    moved = {
        w: {"changes": payload["changes"][w], "reference": s["reference"], "moved": s["moved"]}
        for w, s in summaries.items()
    }
    target = payload.get("target")
    v2 = stage.endswith("-v2")
    pairs = any(s.get("pairs") for s in summaries.values())
    parts = any(s.get("decomposition") for s in summaries.values())
    return "\n".join(
        [
            f"# Adaptation in shifted worlds: {stage} sequences (issue 28)",
            "",
            f"Command: `{payload['command']}`; {first['sequences']} sequences of {first['episodes']} spill "
            "episodes per world and policy, 95% bootstrap intervals over sequences.",
            "",
            *(
                [(v2_target_markdown if v2 else target_markdown)(target, DEFAULT_AGENT, UPPER)]
                if target
                else []
            ),
            adaptation_markdown(summaries),
            *(
                [
                    f"{ADAPTIVE} minus each of the other policies (paired over sequences):",
                    "",
                    pairs_markdown(summaries),
                ]
                if pairs
                else []
            ),
            *([decomposition_markdown(summaries)] if parts else []),
            "Which mechanism moved: the reference is the two-sample test on 1,000 unselected pours "
            "per world (`benchmarks/results/worlds/shift.json`); the policies' verdicts are their "
            "last test of each sequence, made from its retries.",
            "",
            moved_markdown(moved),
        ]
    )
