"""The evaluation platform: suites, the shipped reference records, the one analysis, and
``pouring-spill evaluate`` from outside the repository."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pouring_env.analysis import analyse, decide
from pouring_env.evaluation import evaluate
from pouring_env.suites import SUITES, get_suite, load_reference

ROOT = Path(__file__).resolve().parents[1]

USER_POLICY = """
import numpy as np

from pouring_env.task import FailedTrial, Proposal


class Widen:
    name = "widen"

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.change(trial, rd=min(1.5, trial.rd + 0.3), reason="wider target")
"""
"""The 10-line hand-written policy of the docs (docs/evaluate_your_agent.md)."""


def test_suites_have_fixed_rules() -> None:
    design, confirm, sealed = (SUITES[n] for n in ("val-design", "val-confirm", "sealed-v2"))
    assert all(s.max_retries == 5 and s.seeds == 3 for s in (design, confirm, sealed))
    assert len(design.scenarios()) == 200 and len(sealed.scenarios()) == 1062
    assert design.scenarios()[-1].trial < confirm.scenarios()[0].trial  # disjoint, in trial order
    with pytest.raises(ValueError, match="suite must be one of"):
        get_suite("sealed-v3")
    with pytest.raises(ValueError, match=r"n_trials must be in \[1, 200\]"):
        design.scenarios(201)


def test_a_suite_on_a_dataset_missing_a_shard_refuses_instead_of_shrinking(tmp_path: Path) -> None:
    """A killed or running generation leaves shards unwritten; the suite would silently be
    another set of scenarios, so it refuses, naming the dataset and how to finish it."""
    import dataclasses
    import shutil

    from pouring_env.paths import dataset_dir

    partial = tmp_path / "val"
    shutil.copytree(dataset_dir("val"), partial)
    suite = dataclasses.replace(SUITES["val-design"], dataset=str(partial))
    assert len(suite.scenarios()) == 200  # complete: the same scenarios as the shipped suite
    (partial / "shard-00004.json").unlink()  # the sidecar is written last: as if shard 4 never finished
    with pytest.raises(ValueError, match=f"needs every shard of {partial}, which is not complete"):
        suite.scenarios()


def test_the_shipped_reference_is_the_published_sealed_table() -> None:
    """The reference rows are the sealed run's results.json (the same numbers from the same
    records), and its outcomes re-derive them."""
    ref = load_reference("sealed-v2")
    assert ref is not None and len(ref.names) == 24
    published = json.loads((ROOT / "benchmarks/results/sealed/results.json").read_text())
    measured = ("proposal_ms", "training_pours", "training_wall_s", "predicted_vs_observed_at_retries")
    for name in ref.names:
        mine = {k: v for k, v in published["policies"][name].items() if k not in measured}
        assert json.loads(json.dumps(ref.summary["policies"][name])) == json.loads(json.dumps(mine))
    assert ref.summary["decisions"]["causal-v2"] == published["decision"]
    assert ref.summary["decisions"]["greedy-v2"] == published["default_agent"]["decision"]
    assert published["default_agent"]["decision"]["verdict"] == "wins"
    table, trials = ref.outcomes, ref.summary["trials"]
    for name in ref.names:
        rows = table[table["policy"] == name]
        per_trial = rows.groupby("trial")["episode_return"].mean()
        assert per_trial.loc[trials].mean() == pytest.approx(
            published["policies"][name]["mean_return"], abs=1e-12
        )
        assert (
            int(rows["first_clean"].sum()) == published["policies"][name]["first_retry_success"]["successes"]
        )
    # the analysis itself on two rows: the decision rule reads its paired interval
    two = analyse(table, ["causal-v2", "greedy-v2"], trials, 5, resamples=2000)
    assert decide(two, "causal-v2")["verdict"] == "loses to greedy-v2"


@pytest.mark.slow
def test_a_policy_pairs_exactly_with_its_published_records() -> None:
    """Re-simulated, a published policy's episodes are its published ones (common random numbers),
    so its paired difference to its own published row is exactly zero."""
    from causal_agent.policies import make_policy

    result = evaluate(
        {"greedy-v2": make_policy("greedy-v2")}, "val-design", n_trials=2, workers=1, progress=False
    )
    ref = load_reference("val-design")
    assert ref is not None
    mine = result.outcomes().set_index("trial").sort_index()
    theirs = ref.outcomes[ref.outcomes["policy"] == "greedy-v2"].set_index("trial").loc[mine.index]
    for column in ("episode_return", "first_clean", "fixed", "first_change", "pours"):
        np.testing.assert_array_equal(mine[column].to_numpy(), theirs[column].to_numpy())
    own = result.versus_published["greedy-v2"]["greedy-v2"]
    assert own["mean"] == 0.0
    assert result.published is not None and not result.published["_full_suite"]
    assert "greedy-v2 (published)" not in result.markdown()  # the evaluated row stands for it


NOT_INSTALLED = """
import sys


class NotInstalled:  # as on the light install: torch and stable-baselines3 are not there
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "stable_baselines3"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, NotInstalled())
"""


def _cli(args: list[str], cwd: Path, block_torch: bool) -> subprocess.CompletedProcess[str]:
    """``pouring-spill`` in a fresh process run from ``cwd``; with ``block_torch``, as on the light
    install: torch and stable-baselines3 cannot be imported."""
    code = (NOT_INSTALLED if block_torch else "") + f"from causal_agent.cli import main; main({args!r})"
    env = {**os.environ, "PYTHONPATH": ""}
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, env=env, timeout=600
    )


@pytest.mark.slow
def test_a_hand_written_policy_evaluates_outside_the_clone_without_torch(tmp_path: Path) -> None:
    (tmp_path / "mypolicy.py").write_text(USER_POLICY)
    args = ["evaluate", "mypolicy:Widen", "--suite", "val-design", "--n-trials", "1", "--workers", "1"]
    run = _cli([*args, "--out", "out"], tmp_path, block_torch=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "| widen |" in run.stdout and "| causal-v2 (published) |" in run.stdout
    records = tmp_path / "out" / "val-design" / "records.jsonl"
    result = json.loads((tmp_path / "out" / "val-design" / "results.json").read_text())
    assert result["suite"] == "val-design" and result["trials"] == 1
    assert set(result["versus_published"]["widen"]) >= {"causal-v2", "greedy-v2", "bfs-rc+fu+rd"}
    lines = records.read_text()
    again = _cli([*args, "--out", "out"], tmp_path, block_torch=True)  # resumes: no new pour
    assert again.returncode == 0 and records.read_text() == lines
    bad = _cli(["evaluate", "mypolicy:Nope", "--suite", "val-design"], tmp_path, block_torch=True)
    assert bad.returncode == 2 and "has no attribute 'Nope'" in bad.stderr


@pytest.mark.slow
def test_a_hand_written_and_a_registered_policy_on_a_slice_of_the_sealed_suite(tmp_path: Path) -> None:
    """With the agent extra: the hand-written policy and a policy by name, paired in one run with
    each other and with every published row of the sealed benchmark."""
    (tmp_path / "mypolicy.py").write_text(USER_POLICY)
    args = [
        "evaluate",
        "mypolicy:Widen",
        "greedy-v2",
        "--suite",
        "sealed-v2",
        "--n-trials",
        "1",
        "--workers",
        "1",
    ]
    run = _cli(args, tmp_path, block_torch=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "sealed-v2: 1 spill scenarios" in run.stdout and "| widen |" in run.stdout
    shown = run.stdout.count("(published) |")
    assert 3 <= shown <= 6 and "| rl-sac-s0-10210p (published) |" in run.stdout  # the best RL row
    assert "| give-up (published) |" not in run.stdout  # not the best of its family
    every = _cli([*args, "--rows", "all"], tmp_path, block_torch=False)  # no pour: the records
    assert every.returncode == 0, every.stderr[-2000:]
    assert every.stdout.count("(published) |") == 23 and "| give-up (published) |" in every.stdout
    result = json.loads((tmp_path / "runs" / "sealed-v2" / "results.json").read_text())
    assert result["versus_published"]["greedy-v2"]["greedy-v2"]["mean"] == 0.0  # its own records
    assert len(result["versus_published"]["widen"]) == 24
    assert "greedy-v2" in result["policies"]["widen"]["paired"]
