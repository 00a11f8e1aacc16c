"""Does this checkout's code make the decisions a finished stage recorded? Before the final runs a
design frozen on earlier code, each of its policies is run again here through finished sequences
of the stage, its pours read back from the sequence files (``prefill_pour_cache``; a retry no
record holds is simulated), and every attempt is compared with the record: the parameters, the
outcome, whether it declined, and the reason the policy gave. Any difference is a changed decision,
and the check fails naming the first one; a predicted spill probability that differs alone is
rounding (other CPU instructions: ``pouring_env.provenance.NUMERICS_ENV``), counted apart.

Run: ``python -m benchmarks.adaptation.same_decisions --world sticky --policies adaptive-v2
adaptive-v2-d8 --sequences 0`` (writes nothing; exits 1 on a changed decision). A sequence costs what
the policy's own thinking costs (its refits: about 25 s each for the adaptive agent).
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import tyro

from benchmarks import RESULTS
from benchmarks.adaptation import STAGES, Stage, stage_pool, world_context
from causal_agent.policies import make_policy
from pouring_env.adaptation import (
    draw_sequence,
    prefill_pour_cache,
    read_sequence,
    run_sequence,
    sequence_path,
)
from pouring_env.paths import data_root
from pouring_env.pour_cache import PourCache
from pouring_env.worlds import get_world

DECISION: Final = ("attempt", "declined", "invalid", "spilled", "rc", "fu", "rd", "rv", "reason")
"""What an attempt must repeat exactly: what the policy chose, what came of it, and why (the
reason prints its predicted return and P(S) to three decimals)."""
ROUNDING: Final = "predicted_spill"
"""Compared exactly too, but a difference here alone is rounding (arithmetic on other CPU
instructions), reported apart from a changed decision."""


@dataclass
class Comparison:
    """Two runs of a sequence compared: the first changed decision (None: none), and how many
    attempts' predicted spill differed, at most by how much."""

    decision: str | None
    rounded: int
    max_rounding: float


def compare(recorded: Sequence[dict[str, Any]], now: Sequence[dict[str, Any]]) -> Comparison:
    """Two runs of a sequence (episodes as ``read_sequence`` gives them) compared attempt by
    attempt, in order; the first changed decision stops the comparison."""
    rounded, worst = 0, 0.0
    for k, (a, b) in enumerate(zip(recorded, now, strict=True)):
        where = f"episode {k + 1} (trial {a['trial']})"
        if a["trial"] != b["trial"]:
            return Comparison(
                f"episode {k + 1}: trial {a['trial']} recorded, {b['trial']} now", rounded, worst
            )
        for x, y in zip(a["attempts"], b["attempts"], strict=False):
            for key in DECISION:
                if x.get(key) != y.get(key):
                    return Comparison(
                        f"{where}, attempt {x['attempt']}: {key} {x.get(key)!r} recorded, {y.get(key)!r} now",
                        rounded,
                        worst,
                    )
            px, py = x.get(ROUNDING), y.get(ROUNDING)
            if px != py:
                rounded += 1
                if px is not None and py is not None:
                    worst = max(worst, abs(float(px) - float(py)))
        if len(a["attempts"]) != len(b["attempts"]):
            return Comparison(
                f"{where}: {len(a['attempts'])} attempts recorded, {len(b['attempts'])} now", rounded, worst
            )
    return Comparison(None, rounded, worst)


@dataclass
class SameDecisions:
    """The check's settings."""

    world: str
    policies: tuple[str, ...]
    sequences: tuple[int, ...] = (0,)
    stage: Stage = "design-v2"
    episodes: int = 30
    out: Path = RESULTS / "adaptation"
    root: Path = data_root() / "worlds"


def check(args: SameDecisions) -> dict[str, Comparison]:
    """Each (policy, sequence)'s comparison with its record.

    Raises:
        FileNotFoundError: a sequence the check asks for has not finished.
    """
    spec = STAGES[args.stage]
    out = args.out / args.stage / args.world
    world = get_world(args.world)
    pool = stage_pool(args.root, args.world, spec.split)
    context = world_context(args.root, args.world)  # the stage's: the upper bound's own pours
    found: dict[str, Comparison] = {}
    with tempfile.TemporaryDirectory() as tmp:
        pours = PourCache(
            Path(tmp) / "pours.jsonl", verify_every=0
        )  # the decisions are checked, not the pours
        prefill_pour_cache(pours, sorted(out.glob("*/sequence-*.json")), world.config())
        for name in args.policies:
            for i in args.sequences:
                path = sequence_path(out, name, i)
                if not path.exists():
                    raise FileNotFoundError(f"{path}: {name}'s sequence {i} of {args.stage} has not finished")
                scenarios = draw_sequence(pool, i, args.episodes, spec.tag)
                episodes = run_sequence(
                    make_policy(name, context), scenarios, world.config(), seed=spec.seed, pours=pours
                )
                now = [{"trial": ep.trial, "attempts": [a.to_json() for a in ep.attempts]} for ep in episodes]
                found[f"{name} sequence {i}"] = compare(read_sequence(path), now)
    return found


def main(args: SameDecisions) -> int:
    found = check(args)
    for what, c in found.items():
        verdict = "the same decisions" if c.decision is None else f"a changed decision: {c.decision}"
        rounding = (
            f"; predicted spill rounded otherwise at {c.rounded} attempt(s), by at most {c.max_rounding:.1e}"
        )
        print(f"{args.world}, {what}: {verdict}" + (rounding if c.rounded else ", bit for bit"))
    return 0 if all(c.decision is None for c in found.values()) else 1


if __name__ == "__main__":
    sys.exit(main(tyro.cli(SameDecisions)))
