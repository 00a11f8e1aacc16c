"""Write the published reference of a suite (``pouring_env/reference/<suite>.parquet`` and
``.json``, shipped with the package) from the records of a finished run: what lets a user's
policy, evaluated on the suite, be paired with every published row without re-simulating it.

Run: ``python -m benchmarks.reference --suite sealed-v2`` (see Args).
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from pouring_env.analysis import FAMILIES
from pouring_env.evaluation import build_reference

RECORDS = {
    "sealed-v2": Path("benchmarks/results/sealed/records.jsonl"),
    "val-design": Path("benchmarks/results/agent_v2/design/records.jsonl"),
    "val-confirm": Path("benchmarks/results/agent_v2/confirm/records.jsonl"),
}
"""Where each suite's published records are (the sealed run, the agent v2's design and confirm runs)."""
RESULTS = {"sealed-v2": Path("benchmarks/results/sealed/results.json")}
"""A suite's published results: its rows are re-derived in their order (the bootstrap draws
policy by policy, so the order fixes the intervals), the others in the records' order."""
DECISIONS = {"sealed-v2": ("causal-v2", "greedy-v2")}
"""The agents each suite's decision rule is applied to: the protocol's, then the default agent."""


@dataclass
class Args:
    suite: Literal["sealed-v2", "val-design", "val-confirm"] = "sealed-v2"
    records: Path | None = None
    """the run's records (default: the published run of the suite, ``RECORDS``)"""
    out_dir: Path | None = None
    """default: the package's reference folder"""


def main(args: Args) -> None:
    records = args.records or RECORDS[args.suite]
    commit = subprocess.run(
        ["git", "log", "-1", "--format=%H", "--", str(records)], capture_output=True, text=True, check=False
    ).stdout.strip()
    published = RESULTS.get(args.suite)
    names = None
    if published is not None and args.records is None:
        names = [n for n in json.loads(published.read_text())["policies"] if not n.startswith("_")]
    ref = build_reference(
        args.suite,
        records,
        names,
        out_dir=args.out_dir,
        source={"records": records.as_posix(), "commit": commit or None},
        decisions=DECISIONS.get(args.suite, ()),
        families=FAMILIES,
    )
    print(f"{args.suite}: {len(ref.names)} published policies, {len(ref.outcomes)} episodes")
    for agent, d in ref.summary["decisions"].items():
        print(f"  decision for {agent}: {d['verdict']}")


if __name__ == "__main__":
    main(tyro.cli(Args))
