"""The sync loop's owner check (``benchmarks/sync_worktree.sh --once``): a worktree carries what
its job wrote into main, but never a stale copy over a file another worktree's job wrote since,
nor over an uncommitted edit on main."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "sync_worktree.sh"
ENV = {
    **os.environ,
    "GIT_AUTHOR_NAME": "t",
    "GIT_AUTHOR_EMAIL": "t@t",
    "GIT_COMMITTER_NAME": "t",
    "GIT_COMMITTER_EMAIL": "t@t",
}

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=cwd, env=ENV, check=True, capture_output=True, text=True).stdout


def sync(main: Path, tree: Path) -> str:
    done = subprocess.run(
        ["bash", "benchmarks/sync_worktree.sh", "--once", str(tree), "results"],
        cwd=main, env=ENV, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return done.stdout


@pytest.fixture()
def repo(tmp_path: Path) -> tuple[Path, Path, Path]:
    """main with results/a.txt and results/b.txt; worktree one at its first commit, two at its second."""
    main = tmp_path / "main"
    (main / "benchmarks").mkdir(parents=True)
    shutil.copy(SCRIPT, main / "benchmarks" / "sync_worktree.sh")
    (main / "results").mkdir()
    (main / "results" / "a.txt").write_text("start\n")
    (main / "results" / "b.txt").write_text("start\n")
    git(main, "init", "-q", "-b", "main")
    git(main, "add", ".")
    git(main, "commit", "-qm", "first")
    one = tmp_path / "one"
    git(main, "worktree", "add", "-q", "--detach", str(one), "HEAD")
    (main / "notes.txt").write_text("x\n")
    git(main, "add", "notes.txt")
    git(main, "commit", "-qm", "second")
    two = tmp_path / "two"
    git(main, "worktree", "add", "-q", "--detach", str(two), "HEAD")
    return main, one, two


def test_a_job_s_files_travel_and_a_stale_copy_from_another_worktree_does_not(
    repo: tuple[Path, Path, Path],
) -> None:
    main, one, two = repo
    (one / "results" / "a.txt").write_text("start\none\n")  # one's job appends
    (one / "results" / "new.txt").write_text("new\n")
    sync(main, one)
    assert (main / "results" / "a.txt").read_text() == "start\none\n"
    assert (main / "results" / "new.txt").read_text() == "new\n"
    assert git(main, "status", "--porcelain", "results") == ""  # committed
    # two's job rewrites a.txt, which one wrote into main since two's commit: left as main has it
    (two / "results" / "a.txt").write_text("stale\n")
    out = sync(main, two)
    assert "not carried" in out and "results/a.txt" in out
    assert (main / "results" / "a.txt").read_text() == "start\none\n"
    # one keeps carrying its own file
    (one / "results" / "a.txt").write_text("start\none\nmore\n")
    sync(main, one)
    assert (main / "results" / "a.txt").read_text() == "start\none\nmore\n"


def test_an_uncommitted_edit_on_main_is_never_overwritten(repo: tuple[Path, Path, Path]) -> None:
    main, one, _ = repo
    (main / "results" / "b.txt").write_text("edited by hand\n")
    (one / "results" / "b.txt").write_text("the job's\n")
    out = sync(main, one)
    assert "results/b.txt" in out
    assert (main / "results" / "b.txt").read_text() == "edited by hand\n"


def test_a_file_written_after_the_list_was_made_waits_for_the_next_round(
    repo: tuple[Path, Path, Path],
) -> None:
    """A summary the job writes while the loop runs may count records the loop's list lacks; it
    is carried the next round, so main never holds a summary ahead of its records."""
    main, one, _ = repo
    late = one / "results" / "summary.json"
    late.write_text("{}\n")
    os.utime(late, (time.time() + 3600, time.time() + 3600))  # as if written after the listing
    sync(main, one)
    assert not (main / "results" / "summary.json").exists()
    os.utime(late, (time.time() - 60, time.time() - 60))
    sync(main, one)
    assert (main / "results" / "summary.json").read_text() == "{}\n"
