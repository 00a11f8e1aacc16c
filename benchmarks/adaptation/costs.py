"""What a v2 stage's worlds cost in the simulator, read from its files (nothing simulated): per
world, its pools (the sequences' pool and the upper bound's train-like pours, which
``simulate_world`` simulates where they are missing), the retries its sequences poured, and the
pours its pour cache simulated (the rest were read back from it), with their summed simulation
wall seconds.

The pour cache is not committed (``pouring_env.pour_cache``: the sequence files are the
records), so point ``--stage-dir`` at the tree that ran the stage, e.g. a worktree:

    python -m benchmarks.adaptation.costs --stage-dir ../compute9/benchmarks/results/adaptation/final-v2 \
        --worlds-root ../compute9/pouring_env/data/worlds

Wall time per world is not in the files (the stage keeps no clock); the summed seconds are the
pours' own wall times, which a loaded machine or a paused job inflates. The nearest thing to a
clock is the files' modification times: each world's span from its first record written to its
last, and its pools' from their first shard to their last, which count any stop of the job in
between, while an appended record counts at its last write, so a span is no bound either way
(and a pool checked out from git carries the checkout's time, not its simulation's).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Final

import tyro

from benchmarks import RESULTS, write_stage
from benchmarks.adaptation import POUR_CACHE
from pouring_env.adaptation import sequence_pours
from pouring_env.dataset import is_complete_dataset, is_dataset, load_dataset
from pouring_env.paths import data_root

POOL_SPLITS: Final = ("final", "train")
"""The pools a final-v2 world simulates: its sequences' pool and the upper bound's pours."""


@dataclass
class Costs:
    """The settings (the command line's flags)."""

    stage_dir: Path = RESULTS / "adaptation" / "final-v2"
    """the stage's folder: one folder per world, one per policy in it"""
    worlds_root: Path = data_root() / "worlds"
    """the worlds' pools (``<world>/<split>``)"""
    out: Path = RESULTS / "adaptation"
    name: str = "final-v2-costs"
    worlds: tuple[str, ...] = ()
    """only these worlds (e.g. the finished ones while the stage runs; default: every world
    folder of the stage)"""


def _cache_lines(cache: Path) -> tuple[list[dict[str, Any]], int]:
    """The pour cache's lines, each one a pour simulated, and how many could not be read (a line
    the running stage is writing). Read here rather than with ``PourCache``, which keeps one pour
    per key: a pour simulated twice (two workers at once) cost twice."""
    if not cache.exists():
        return [], 0
    rows, unreadable = [], 0
    for line in cache.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            unreadable += 1
    return rows, unreadable


def _written(files: list[Path]) -> dict[str, Any] | None:
    """When the first and the last of ``files`` were written (UTC), and the hours between."""
    times = [f.stat().st_mtime for f in files]
    if not times:
        return None

    def iso(t: float) -> str:
        return datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M")

    return {"first": iso(min(times)), "last": iso(max(times)), "span_h": (max(times) - min(times)) / 3600}


def world_costs(stage_dir: Path, worlds_root: Path, world: str) -> dict[str, Any]:
    """One world's pools, retries and simulated pours (module docstring)."""
    pools = {}
    shards: list[Path] = []
    for split in POOL_SPLITS:
        folder = worlds_root / world / split
        shards += folder.glob("shard-*.parquet")
        if is_dataset(folder):
            rows = load_dataset(folder)
            pools[split] = {
                "pours": len(rows),
                "sim_wall_s": float(rows["wall_time_s"].sum()),
                "complete": is_complete_dataset(folder),  # not while it is generated
            }
    retries: dict[str, int] = {}
    sequences = 0
    for policy_dir in sorted(p for p in (stage_dir / world).iterdir() if p.is_dir()):
        indices = sorted(int(f.stem.removeprefix("sequence-")) for f in policy_dir.glob("sequence-*.json"))
        sequences += len(indices)
        retries[policy_dir.name] = sequence_pours(stage_dir / world, policy_dir.name, indices)
    cache = stage_dir / world / POUR_CACHE
    simulated, unreadable = _cache_lines(cache)
    return {
        "pools": pools,
        "sequences": sequences,
        "retries": retries,
        "retries_total": sum(retries.values()),
        "written": {
            "records": _written([f for f in (stage_dir / world).rglob("*") if f.is_file()]),
            "pools": _written(shards),
        },
        "simulated": {
            "pours": len(simulated),
            "sim_wall_s": float(sum(p["wall_time_s"] for p in simulated)),
            "cache_found": cache.exists(),
            "unreadable_lines": unreadable,
        },
    }


def stage_costs(args: Costs) -> dict[str, Any]:
    worlds = sorted(p.name for p in args.stage_dir.iterdir() if p.is_dir())
    if args.worlds:
        missing = sorted(set(args.worlds) - set(worlds))
        if missing:
            raise ValueError(f"--worlds {missing} have no folder in {args.stage_dir} (it has {worlds})")
        worlds = [w for w in worlds if w in args.worlds]
    return {
        "stage_dir": str(args.stage_dir),
        "worlds": {w: world_costs(args.stage_dir, args.worlds_root, w) for w in worlds},
    }


def markdown(result: dict[str, Any]) -> str:
    lines = [
        "# What each world of the stage cost in the simulator",
        "",
        "Retries: every poured retry (not declined, not unstable) of the world's sequences, all "
        "policies; the pour cache simulated the distinct ones and read the rest back. Seconds: the "
        "pours' own wall times summed (one pour each; inflated where the machine was loaded or the "
        "job paused; the stage keeps no clock). Pools: the world's pools on disk, simulated by the "
        "stage or ahead of it (a design world's train-like pours by ``benchmarks.world_shift``). "
        "Written: from the world's first record to its last, and from its pools' first shard to "
        "their last, by the files' modification times (UTC): stops of the job count, and an appended record "
        "counts at its last write, so a span is no bound either way (a pool checked out from git "
        "carries the checkout's time).",
        "",
        "| world | sequences | retries poured | simulated (s) | pools on disk (s) | records written "
        "| pools written |",
        "|---|---|---|---|---|---|---|",
    ]
    for world, c in result["worlds"].items():
        sim = c["simulated"]
        simulated = f"{sim['pours']:,} ({sim['sim_wall_s']:,.0f})" if sim["cache_found"] else "no cache here"
        pools = (
            ", ".join(
                f"{s} {p['pours']:,} ({p['sim_wall_s']:,.0f}){'' if p['complete'] else ', being generated'}"
                for s, p in c["pools"].items()
            )
            or "-"
        )
        spans = [
            f"{w['first']} to {w['last']} ({w['span_h']:.1f} h)" if w else "-"
            for w in (c["written"][k] for k in ("records", "pools"))
        ]
        lines.append(
            f"| {world} | {c['sequences']} | {c['retries_total']:,} | {simulated} | {pools} | "
            + " | ".join(spans)
            + " |"
        )
    return "\n".join(lines) + "\n"


def main(args: Costs) -> dict[str, Any]:
    return write_stage(args.out, args.name, stage_costs(args), markdown)


if __name__ == "__main__":
    main(tyro.cli(Costs))
