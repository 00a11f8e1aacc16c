"""Only the model snapshots that a published row or a resumable run needs are committed: every
tracked RL snapshot is named by some committed table or record (its run's own progress, state
and sidecar files do not count)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tracked(*patterns: str) -> list[Path]:
    out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=True)
    return [ROOT / line for line in out.stdout.splitlines()]


def _names(snapshot: Path) -> set[str]:
    """The policy names a snapshot is published under: ``rl-<run>-<n>p`` by its file's budget
    and by the pours its sidecar records (v0 runs counted resets as pours), ``rl-<run>@<n>``."""
    run = snapshot.parent.name
    match = re.fullmatch(r"model-(\d+)p", snapshot.stem)
    sidecar = snapshot.with_suffix(".json") if match else snapshot.parent / "state.json"
    names = {f"rl-{run}-{match[1]}p", f"rl-{run}@{match[1]}"} if match else set()
    if sidecar.exists() and "pours" in (info := json.loads(sidecar.read_text())):
        names.add(f"rl-{run}-{info['pours']}p")
    return names


def _bookkeeping(f: Path, snapshot: Path) -> bool:
    """A file of the snapshot's own run that names it without publishing a row of it."""
    own = f.parent == snapshot.parent
    return own and (
        f.name in ("progress.jsonl", "state.json") or re.fullmatch(r"model-\d+p\.json", f.name) is not None
    )


@pytest.mark.skipif(
    shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs the git checkout"
)
def test_every_committed_snapshot_is_named_by_a_published_table_or_record() -> None:
    snapshots = _tracked("*.zip")
    assert snapshots, "no tracked snapshot: the check would pass vacuously"
    wanted = {s: _names(s) for s in snapshots}
    # whole names only: rl-x@100 is not named by rl-x@1000 (no digit may follow a name)
    pattern = re.compile(
        "(?:"
        + "|".join(sorted({re.escape(n) for ns in wanted.values() for n in ns}, key=len, reverse=True))
        + r")(?!\d)"
    )
    seen: dict[str, set[Path]] = {}
    for f in _tracked("*.md", "*.json", "*.jsonl"):
        for name in set(pattern.findall(f.read_text(errors="ignore"))):
            seen.setdefault(name, set()).add(f)
    unnamed = [
        str(s.relative_to(ROOT))
        for s, names in wanted.items()
        if not any(not _bookkeeping(f, s) for n in names for f in seen.get(n, ()))
    ]
    assert not unnamed, (
        f"snapshots no published table or record names (untrack them or publish their rows): {unnamed}"
    )
