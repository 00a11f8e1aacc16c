"""RL training on ``PouringSpill-v1`` (``causal_agent.rl.training``) and the pre-registered
search's rules (``benchmarks.rl_search``): budgets in retry steps, resumption, snapshots."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from benchmarks.rl_search import choose_config, evaluate_snapshot, plateaued, search_jobs
from causal_agent.policies import Context, make_policy
from causal_agent.rl import CONFIGS, SEARCH_SETS, load_policy, updates_per_pour
from causal_agent.rl import training as rl_training
from causal_agent.rl.replay import ReplayDiverged, chunk_path, read_chunk, write_chunk
from causal_agent.rl.training import Run, train
from pouring_env.fingerprint import fingerprint
from pouring_env.suites import Suite
from pouring_env.task import policy_info
from pouring_env.worlds import DESIGN_WORLDS

TINY = {"learning_starts": 1, "batch_size": 2, "policy_kwargs": {"net_arch": [8]}}
"""A SAC that updates from its second step on, on tiny networks: the loop, not learning."""


def _run(out: Path, steps: int, **kw: object) -> Run:
    return Run("sac", "sb3", 0, steps, chunk=2, out_dir=out, hyperparameters=TINY, **kw)  # type: ignore[arg-type]


@pytest.mark.slow
def test_a_run_counts_retry_steps_as_pours_continues_and_loads(tmp_path: Path) -> None:
    import torch

    threads = torch.get_num_threads()
    state = train(_run(tmp_path, 2, snapshots=(2,)), progress=False)
    assert torch.get_num_threads() == threads  # one thread while training, then given back
    # v1's resets draw recorded spills: every pour is a retry step
    assert state["steps"] == state["pours"] == 2 and state["chunks"] == 1
    assert state["bank"] == {"dataset": "train", "spills": 2574, "pours": 6000}
    assert state["reward"] == {"change_cost": 0.5, "pour_cost": 0.1}
    assert 0 < state["cpu_s"] and state["wall_s"] > 0  # both clocks recorded
    more = train(_run(tmp_path, 4), progress=False)  # continues, its replay buffer with it
    assert more["steps"] == more["pours"] == 4 and more["chunks"] == 2
    lines = (tmp_path / "sac-sb3-s0" / "progress.jsonl").read_text().splitlines()
    assert [json.loads(x)["steps"] for x in lines] == [2, 4]
    with pytest.raises(ValueError, match="n_envs must stay 1"):
        train(_run(tmp_path, 6, n_envs=2), progress=False)
    with pytest.raises(ValueError, match="other hyperparameters"):
        train(replace(_run(tmp_path, 6), hyperparameters={**TINY, "batch_size": 4}), progress=False)
    snap = load_policy("sac", 0, tmp_path, config="sb3", snapshot=2)
    assert snap.name == "rl-sac-sb3-s0-2p" and policy_info(snap).training_pours == 2
    one = Suite("one-retry", "val", 0, 1, max_retries=1)  # one scenario, one retry: one pour
    run = _run(tmp_path, 4)
    first = evaluate_snapshot(run, 2, suite=one)
    records = (run.dir / "val-design.jsonl").read_text()
    assert len(records.splitlines()) == 1 and -1.6 <= first <= 0.9
    assert evaluate_snapshot(run, 2, suite=one) == first  # from the records: no pour
    assert (run.dir / "val-design.jsonl").read_text() == records


@pytest.mark.slow
def test_a_run_is_the_same_whether_interrupted_or_not(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch
    from stable_baselines3 import SAC

    once = train(_run(tmp_path / "once", 6), progress=False)
    train(_run(tmp_path / "twice", 2), progress=False)  # stops after a chunk
    # killed while checkpointing the next chunk: its model and buffer are written, the state is not
    write_state = rl_training._write_state

    def killed(algo_dir: Path, state: dict) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(rl_training, "_write_state", killed)
    with pytest.raises(KeyboardInterrupt):
        train(_run(tmp_path / "twice", 6), progress=False)
    monkeypatch.setattr(rl_training, "_write_state", write_state)
    twice = train(_run(tmp_path / "twice", 6), progress=False)
    assert once["chunks"] == twice["chunks"] == 3 and once["steps"] == twice["steps"] == 6
    a, b = (
        SAC.load(tmp_path / d / "sac-sb3-s0" / s["model_file"]).policy.state_dict()
        for d, s in (("once", once), ("twice", twice))
    )
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert sorted(p.name for p in (tmp_path / "twice" / "sac-sb3-s0").glob("*-c*.*")) == [
        "model-c3.zip",
        "replay-c3.pkl",
    ]  # the earlier chunks' files are gone
    read = [
        (tmp_path / d / "sac-sb3-s0" / "progress.jsonl").read_text().splitlines() for d in ("once", "twice")
    ]
    strip = [
        [{k: v for k, v in json.loads(x).items() if k not in ("wall_s", "cpu_s")} for x in r] for r in read
    ]
    assert strip[0] == strip[1]  # the same episodes, chunk by chunk


def test_a_run_refuses_bad_settings_by_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="config must be one of"):
        Run("sac", "steady")
    with pytest.raises(ValueError, match="algo must be one of"):
        Run("a2c", "sb3")
    with pytest.raises(ValueError, match="steps must be >= 1"):
        Run("sac", "sb3", steps=0)
    with pytest.raises(ValueError, match="multiple of n_steps"):
        Run("ppo", "sb3", chunk=300)  # a chunk must end on a rollout boundary


def _clone(src: Path, dst: Path) -> None:
    """What a clone of the repository holds of a run: no checkpoints, no replay buffers."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("model-c*.zip", "*.pkl"))


@pytest.mark.slow
@pytest.mark.parametrize(
    "run",
    [
        Run("sac", "sb3", 0, 4, chunk=2, hyperparameters=TINY),
        Run("ppo", "sb3", 0, 4, chunk=2, hyperparameters={"n_steps": 2, "batch_size": 2, "n_epochs": 2,
                                                           "policy_kwargs": {"net_arch": [8]}}),
    ],
    ids=["sac", "ppo"],
)  # fmt: skip
def test_a_clone_rebuilds_the_run_from_its_pour_records(tmp_path: Path, run: Run) -> None:
    import torch
    from stable_baselines3 import PPO, SAC

    algo = {"sac": SAC, "ppo": PPO}[run.algo]
    whole = replace(run, out_dir=tmp_path / "whole", steps=6)
    part = replace(run, out_dir=tmp_path / "part")
    train(whole, progress=False)
    train(part, progress=False)  # two chunks of two steps
    _clone(part.dir, tmp_path / "clone" / part.dir.name)
    clone = replace(part, out_dir=tmp_path / "clone", steps=6)
    records = sorted(p.name for p in (clone.dir / "pours").iterdir())
    assert records == ["c0000.jsonl.gz", "c0001.jsonl.gz"] and not list(clone.dir.glob("*-c*.*"))
    state = train(clone, progress=False)  # rebuilt from the records, then one chunk poured
    assert state["steps"] == state["pours"] == 6 and state["chunks"] == 3
    a, b = (
        algo.load(r.dir / json.loads((r.dir / "state.json").read_text())["model_file"])
        for r in (whole, clone)
    )
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)  # the same agent, bit for bit
    for c in range(3):  # and the same pours
        assert chunk_path(whole.dir, c).read_bytes() == chunk_path(clone.dir, c).read_bytes()


@pytest.mark.slow
def test_a_run_without_records_is_poured_again_and_checked_against_its_snapshots(tmp_path: Path) -> None:
    """Runs trained before records were kept: each chunk is poured again (a function of its seed)
    and the rebuilt agent must equal every snapshot the run kept."""
    whole = _run(tmp_path / "whole", 4, snapshots=(2, 4))
    train(whole, progress=False)
    old = tmp_path / "old" / whole.dir.name
    _clone(whole.dir, old)
    shutil.rmtree(old / "pours")  # what a run from before the records has
    bad = tmp_path / "bad" / whole.dir.name
    _clone(old, bad)
    shutil.copyfile(bad / "model-2p.zip", bad / "model-4p.zip")  # a snapshot that is not this run's
    restored = rl_training.restore(replace(whole, out_dir=tmp_path / "old"), progress=False)
    assert restored["repoured"] == 4 and (old / restored["model_file"]).exists()  # done ahead
    state = train(replace(whole, out_dir=tmp_path / "old", steps=6), progress=False)
    assert state["repoured"] == 4 and state["steps"] == state["pours"] == 6  # repours are not data
    for c in range(2):  # the same pours as the first time
        assert chunk_path(old, c).read_bytes() == chunk_path(whole.dir, c).read_bytes()
    with pytest.raises(rl_training.RebuildMismatch, match=r"is not its snapshot model-4p\.zip"):
        train(replace(whole, out_dir=tmp_path / "bad", steps=6), progress=False)


@pytest.mark.slow
def test_a_clone_starts_from_the_latest_snapshot_with_sacs_buffer_from_the_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The snapshot is the run's weights and optimizers; the buffer is put back from the records
    (no gradient step redone for the chunks before it), and the run goes on bit for bit."""
    import numpy as np
    import torch
    from stable_baselines3 import SAC

    whole = _run(tmp_path / "whole", 6, snapshots=(4,))
    train(whole, progress=False)
    part = _run(tmp_path / "part", 4, snapshots=(4,))
    train(part, progress=False)
    kept = SAC.load(part.dir / "model-4p.zip")
    kept.load_replay_buffer(part.dir / "replay-c2.pkl")
    _clone(part.dir, tmp_path / "clone" / part.dir.name)
    clone = replace(part, out_dir=tmp_path / "clone", steps=6)

    def no_fresh_agent(run: Run, env: object) -> None:
        raise AssertionError("rebuilt from a fresh agent, not from the snapshot")

    monkeypatch.setattr(rl_training, "new_model", no_fresh_agent)
    venv = rl_training._recorded_envs(clone)
    try:
        done = rl_training.rebuild(clone, venv, progress=False)
    finally:
        venv.close()
    assert done.from_chunk == 2 and done.repoured == 0 and done.drifted == 0
    a, b = kept.replay_buffer, done.model.replay_buffer
    assert a is not None and b is not None and (a.pos, a.full) == (b.pos, b.full) == (4, False)
    for field in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        assert np.array_equal(getattr(a, field)[:4], getattr(b, field)[:4]), field
    state = train(clone, progress=False)  # from the snapshot and the refilled buffer, one chunk on
    assert state["rebuilds"] == [
        {"chunks": 2, "from_snapshot_chunk": 2, "drifted_steps": 0, "max_drift": 0.0}
    ]
    sa, sb = (SAC.load(r.dir / "model-c3.zip").policy.state_dict() for r in (whole, clone))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def _perturbed(run: Run, step: int, by: float) -> None:
    """Move one recorded action of chunk 0 by ``by`` and drop the checkpoint: what a rebuild on a
    CPU whose rounding differs sees."""
    events = read_chunk(run.dir, 0, 4, 1)
    event = [e for e in events if "action" in e][step]
    event["action"] = [[a + by if a + by <= 1 else a - by for a in event["action"][0]]]
    write_chunk(run.dir, 0, events, 1)
    (run.dir / json.loads((run.dir / "state.json").read_text())["model_file"]).unlink()


PPO_TINY = {"n_steps": 4, "batch_size": 2, "n_epochs": 2, "policy_kwargs": {"net_arch": [8]}}


@pytest.mark.slow
def test_rounding_between_cpus_is_tolerated_and_sacs_buffer_keeps_the_recorded_actions(
    tmp_path: Path,
) -> None:
    import numpy as np

    small = Run("ppo", "sb3", 0, 4, chunk=4, out_dir=tmp_path / "ppo", hyperparameters=PPO_TINY)
    train(small, progress=False)
    _perturbed(small, 2, 5e-5)  # within ACTION_ATOL: rounding
    assert train(replace(small, steps=8), progress=False)["rebuilds"][0]["drifted_steps"] == 0
    big = replace(small, out_dir=tmp_path / "ppo-big")
    train(big, progress=False)
    _perturbed(big, 2, 1e-2)  # an on-policy learner cannot learn from actions it did not take
    with pytest.raises(ReplayDiverged, match="record"):
        train(replace(big, steps=8), progress=False)
    sac = replace(_run(tmp_path / "sac", 4), chunk=4)
    train(sac, progress=False)
    _perturbed(sac, 2, 1e-2)  # SAC's rounding grows through its updates: the records are the data
    venv = rl_training._recorded_envs(sac)
    try:
        done = rl_training.rebuild(sac, venv, progress=False)
    finally:
        venv.close()
    assert done.drifted == 1 and 0.0099 < done.max_drift < 0.0101
    recorded = [e for e in read_chunk(sac.dir, 0, 4, 1) if "action" in e][2]["action"][0]
    buffer = done.model.replay_buffer
    assert buffer is not None
    assert np.array_equal(buffer.actions[2, 0], np.asarray(recorded, dtype=np.float32))
    # drift carried into the next chunk: its first action differs too, and that is rounding
    fast = Run("sac", "sb3", 0, 8, chunk=4, out_dir=tmp_path / "fast",
               hyperparameters={**TINY, "learning_rate": 0.5})  # fmt: skip
    train(fast, progress=False)
    _perturbed(fast, 1, 0.5)
    venv = rl_training._recorded_envs(fast)
    try:
        done = rl_training.rebuild(fast, venv, progress=False)
    finally:
        venv.close()
    first = next(e for e in read_chunk(fast.dir, 1, 4, 1) if "action" in e)["action"][0]
    buffer = done.model.replay_buffer
    assert buffer is not None and done.drifted >= 2
    assert np.array_equal(buffer.actions[4, 0], np.asarray(first, dtype=np.float32))


@pytest.mark.slow
def test_bad_pour_records_are_refused_with_the_reason(tmp_path: Path) -> None:
    run = _run(tmp_path / "a", 2)
    train(run, progress=False)
    path = chunk_path(run.dir, 0)
    good = path.read_bytes()
    events = read_chunk(run.dir, 0, 2, 1)
    with pytest.raises(ValueError, match="not chunk"):
        read_chunk(run.dir, 0, 4, 1)  # progress.jsonl says another size
    path.write_bytes(good[:-9])  # cut short: gzip's end check fails
    with pytest.raises(ValueError, match="corrupt"):
        read_chunk(run.dir, 0, 2, 1)
    # records of another run (an action changed): the rebuild stops where the learner disagrees
    step = next(e for e in events if "action" in e)
    step["action"] = [[0.5 * a for a in step["action"][0]]]
    write_chunk(run.dir, 0, events, 1)
    (run.dir / json.loads((run.dir / "state.json").read_text())["model_file"]).unlink()
    with pytest.raises(ReplayDiverged, match="the learner chose"):
        train(replace(run, steps=4), progress=False)


def test_the_search_space_and_its_rules() -> None:
    for algo in ("ppo", "sac"):
        sets = {c: CONFIGS[algo][c] for c in SEARCH_SETS[algo]}
        assert len(sets) == 6
        assert {c["gamma"] for c in sets.values()} >= {0.9, 0.99, 1.0}
        for config in CONFIGS[algo]:
            Run(algo, config)  # every PPO n_steps divides the chunk
    ppo = [CONFIGS["ppo"][c] for c in SEARCH_SETS["ppo"]]
    assert {c["learning_rate"] for c in ppo} >= {1e-4, 3e-4, 1e-3}
    assert len({c["clip_range"] for c in ppo}) >= 3
    assert len({c["n_steps"] for c in ppo}) >= 3
    assert len({CONFIGS["sac"][c].get("target_entropy", "auto") for c in SEARCH_SETS["sac"]}) >= 3
    from benchmarks.rl_search import long_job, seeds_jobs

    for job in [*seeds_jobs({"ppo": "fast", "sac": "sb3"}), long_job("sac", "sb3")]:
        assert set(job.marks) <= set(job.run.snapshots)  # every evaluated mark keeps its model
    jobs = search_jobs()
    assert len(jobs) == 12 and {j.run.steps for j in jobs} == {2000} and {j.run.seed for j in jobs} == {0}
    order = ["a", "b", "c"]
    assert choose_config({"a": 0.5, "b": 0.505, "c": 0.2}, order) == "a"  # within the tie: the earlier
    assert choose_config({"a": 0.5, "b": 0.52, "c": 0.525}, order) == "b"
    assert choose_config({"a": 0.5, "b": 0.52, "c": 0.535}, order) == "c"
    with pytest.raises(ValueError, match="no val-design return"):
        choose_config({"a": 0.5}, order)
    assert not plateaued([0.5, 0.5]) and plateaued([0.1, 0.50, 0.505, 0.51])
    assert not plateaued([0.50, 0.505, 0.52])


def test_evaluated_snapshots_are_those_with_every_episode_recorded(tmp_path: Path) -> None:
    from benchmarks.rl_search import RECORDS, SUITE, evaluated_snapshots
    from pouring_env.records import AttemptRecord, RecordStore

    trials = [sc.trial for sc in SUITE.scenarios()]
    (tmp_path / "sac-sb3-s0").mkdir()
    with RecordStore(tmp_path / "sac-sb3-s0" / RECORDS) as store:
        for name, n in (("rl-sac-sb3-s0-2000p", len(trials)), ("rl-sac-sb3-s0-3000p", 10)):
            for t in trials[:n]:  # a declined first retry ends an episode
                store.append(AttemptRecord(policy=name, seed=0, trial=t, attempt=1, declined=True).to_json())
    names, records = evaluated_snapshots(tmp_path)
    assert names == {"rl-sac-sb3-s0-2000p": ("sac-sb3-s0", 2000)} and len(records) == len(trials)


def test_the_sealed_rows_are_the_pre_registered_snapshots(tmp_path: Path) -> None:
    from benchmarks.rl_search import sealed_names

    with pytest.raises(FileNotFoundError, match="stage 'search'"):
        sealed_names(tmp_path)
    (tmp_path / "search.json").write_text(json.dumps({"chosen": {"ppo": "fast", "sac": "utd4"}}))
    (tmp_path / "seeds.json").write_text(json.dumps({"better": "sac"}))
    with pytest.raises(FileNotFoundError, match="stage 'long'"):
        sealed_names(tmp_path)
    seeds_rows = [
        *(f"rl-ppo-fast-s{s}@10000" for s in (0, 1, 2)),
        *(f"rl-sac-utd4-s{s}@10000" for s in (0, 1, 2)),
    ]
    assert sealed_names(tmp_path, long=False) == seeds_rows  # on the core the long run leaves idle
    (tmp_path / "long.json").write_text(json.dumps({"marks": [10000, 15000, 20000, 25000]}))
    assert sealed_names(tmp_path) == [*seeds_rows, "rl-sac-utd4-s0@25000"]


def test_the_budget_verdict_reads_the_protocols_definition_of_a_match() -> None:
    from benchmarks.rl_search import budget_verdict, sealed_markdown

    def row(steps: int, lo: float, hi: float) -> dict[str, Any]:
        delta = {"mean": (lo + hi) / 2, "ci": [lo, hi], "verdict": "-"}
        return {
            "steps": steps,
            "mean_return": 0.5,
            "return_ci": [0.4, 0.6],
            "first_retry_success": {"rate": 0.7},
            "mean_pours": 1.5,
            "causal-v2_minus_it": delta,
            "greedy-v2_minus_it": delta,
        }

    rows = {
        "a@10k": row(10_000, 0.10, 0.20),
        "b@10k": row(10_000, 0.05, 0.15),
        "a@25k": row(25_000, 0.02, 0.08),
    }
    none = budget_verdict(rows, "causal-v2", 6000)
    assert none["first_match"] is None and none["first_overtake"] is None
    assert (
        none["sentence"].startswith("No RL row matches causal-v2")
        and "31,000 pours of data" in none["sentence"]
    )
    assert "a@25k at 25,000 retry steps" in none["sentence"]  # the closest
    rows["a@25k"] = row(25_000, -0.01, 0.05)  # the interval includes 0: a match
    match = budget_verdict(rows, "causal-v2", 6000)
    assert match["first_match"] == 25_000 and match["budgets"]["25000"]["matching"] == ["a@25k"]
    assert match["sentence"].startswith("RL matches causal-v2 first at 25,000 retry steps")
    rows["b@10k"] = row(10_000, -0.08, -0.01)  # below 0: RL overtakes, and says so first
    over = budget_verdict(rows, "causal-v2", 6000)
    assert over["first_overtake"] == 10_000 and over["sentence"].startswith("RL overtakes causal-v2: b@10k")
    result = {
        "suite": "sealed-v2",
        "command": "python -m benchmarks.rl_search --stage sealed",
        "rows": rows,
        "budget": {a: budget_verdict(rows, a, 6000) for a in ("causal-v2", "greedy-v2")},
    }
    text = sealed_markdown(result)
    assert text.count("| b@10k | 10,000 |") == 1 and "RL overtakes greedy-v2" in text
    assert "Partial" not in text and "Partial" in sealed_markdown({**result, "complete": False})


def test_the_adaptation_rl_rows_follow_the_pre_registered_rule(tmp_path: Path) -> None:
    from benchmarks.rl_search import adaptation_rl_rows
    from causal_agent.policies import parse_policy_name

    with pytest.raises(FileNotFoundError, match="wait for issue 27's search"):
        adaptation_rl_rows(tmp_path)
    search = {
        "chosen": {"ppo": "sb3", "sac": "prev"},
        "candidates": {"ppo": {"sb3": {"mean_return": 0.26}}, "sac": {"prev": {"mean_return": 0.23}}},
    }
    (tmp_path / "search.json").write_text(json.dumps(search))
    frozen, online = adaptation_rl_rows(tmp_path)  # the search's best set at 2,000; online: SAC's
    assert (frozen, online) == ("rl-ppo-sb3-s0@2000", "rl-sac-prev-s0-online@2000")
    spec = parse_policy_name(online)
    assert spec.rl is not None and spec.rl.online and spec.rl.snapshot == 2000
    (tmp_path / "seeds.json").write_text(json.dumps({"better": "sac"}))  # the seeds stage decides
    assert adaptation_rl_rows(tmp_path) == ("rl-sac-prev-s0@10000", "rl-sac-prev-s0-online@10000")


def test_a_run_recorded_with_sb3s_additions_continues() -> None:
    """SB3 writes ``use_sde`` into the ``policy_kwargs`` it is given: a run's kwargs are a copy, and
    a state recorded with that addition (runs started before the copy) still matches its set."""
    run = Run("sac", "prev")
    kwargs = run.kwargs()
    kwargs["policy_kwargs"]["use_sde"] = False  # what SB3's SAC does to the dict
    assert (
        "use_sde" not in CONFIGS["sac"]["prev"]["policy_kwargs"]
        and "use_sde" not in run.kwargs()["policy_kwargs"]
    )
    assert rl_training._without_sb3_additions(kwargs) == run.kwargs()
    kwargs["policy_kwargs"]["use_sde"] = True  # not SB3's addition: another set
    assert rl_training._without_sb3_additions(kwargs) != run.kwargs()


def _fails_for_ppo_prev(job: Any, workers: int = 1) -> dict[str, Any]:
    """A stand-in for ``run_job`` (module level: the pool pickles it by name)."""
    if job.run.dir.name == "ppo-prev-s0":
        raise ValueError("trained with other hyperparameters")
    return {"run": job.run.dir.name}


@pytest.mark.parametrize("parallel", [1, 2])
def test_a_failing_job_leaves_the_others_running_and_is_named(
    parallel: int, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import benchmarks.rl_search as rl_search

    monkeypatch.setattr(rl_search, "run_job", _fails_for_ppo_prev)  # forked workers inherit it
    with pytest.raises(RuntimeError, match=r"1 of 3 jobs failed: ppo-prev-s0: ValueError"):
        rl_search.run_jobs(search_jobs()[:3], parallel=parallel)
    assert "ppo-prev-s0" in capsys.readouterr().err  # reported when it failed, not only at the end


def test_two_processes_cannot_train_one_run_and_a_finished_run_reads_without_the_lock(tmp_path: Path) -> None:
    run = _run(tmp_path, 2)
    train(run, progress=False)
    with rl_training._exclusive(run.dir):  # another open file: flock refuses it as it would another process
        assert train(run, progress=False)["steps"] == 2  # done: nothing to train, no lock needed
        with pytest.raises(rl_training.RunBusy, match=r"another process is training .*sac-sb3-s0"):
            train(replace(run, steps=4), progress=False)
    assert train(replace(run, steps=4), progress=False)["steps"] == 4  # released with its holder


def test_the_long_run_may_start_ahead_of_the_seeds_pick_but_only_the_pick_writes_long_json(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import benchmarks.rl_search as rl_search

    ran: list[str] = []

    def fake_run_job(job: Any, workers: int = 1) -> dict[str, Any]:
        ran.append(job.run.dir.name)
        return {"run": job.run.dir.name, "marks": [10000], "returns": [0.5]}

    monkeypatch.setattr(rl_search, "run_job", fake_run_job)
    (tmp_path / "search.json").write_text(json.dumps({"chosen": {"ppo": "sb3", "sac": "pendulum"}}))
    with pytest.raises(FileNotFoundError, match="stage 'seeds'"):
        rl_search.long_stage(tmp_path)
    with pytest.raises(ValueError, match=r"ahead must be one of .*'ppo', 'sac'.*'td3'"):
        rl_search.long_stage(tmp_path, ahead="td3")
    assert rl_search.long_stage(tmp_path, ahead="sac") is None  # trained, but nothing picked it yet
    (tmp_path / "seeds.json").write_text(json.dumps({"better": "sac"}))
    assert rl_search.long_stage(tmp_path, ahead="sac") == rl_search.long_stage(tmp_path)
    assert rl_search.long_stage(tmp_path)["run"] == "sac-pendulum-s0"  # type: ignore[index]
    (tmp_path / "seeds.json").write_text(json.dumps({"better": "ppo"}))
    with pytest.raises(ValueError, match="seeds stage picked 'ppo'"):
        rl_search.long_stage(tmp_path, ahead="sac")
    assert rl_search.long_stage(tmp_path)["run"] == "ppo-sb3-s0"  # type: ignore[index]
    assert ran == ["sac-pendulum-s0"] * 4 + ["ppo-sb3-s0"]


def test_a_domain_randomized_run_has_one_env_per_world() -> None:
    worlds = {**TINY, "worlds": ["shipped", "lip-back"]}
    run = Run("sac", "sb3", 0, 2, chunk=2, n_envs=2, hyperparameters=worlds)
    assert run.worlds == ("shipped", "lip-back") and "worlds" not in run.sb3_kwargs()
    bank = rl_training._bank(run)["worlds"]
    assert bank["shipped"]["dataset"] == "train" and bank["lip-back"]["dataset"] == "worlds/lip-back/train"
    assert bank["shipped"]["spills"] == 2574 and bank["lip-back"]["spills"] > bank["shipped"]["spills"] // 2
    env = rl_training.make_env("train", 5, world="lip-back")
    _, info = env.reset(seed=0)
    assert info["world"] == "lip-back"
    assert Run("sac", "sb3", 0, 2, chunk=2, hyperparameters=worlds) == run  # one env per world by default
    with pytest.raises(ValueError, match="n_envs must be the number of worlds"):
        Run("sac", "sb3", 0, 2, chunk=2, n_envs=3, hyperparameters=worlds)
    with pytest.raises(ValueError, match="mars"):
        Run("sac", "sb3", 0, 2, chunk=2, n_envs=1, hyperparameters={**TINY, "worlds": ["mars"]})


@pytest.mark.slow
def test_online_fine_tuning_can_keep_the_runs_buffer(tmp_path: Path) -> None:
    from causal_agent.rl import OnlineRL

    run = _run(tmp_path, 4, snapshots=(2, 4))
    train(run, progress=False)
    snap = load_policy("sac", 0, tmp_path, config="sb3", snapshot=2)
    empty = OnlineRL(load_policy("sac", 0, tmp_path, config="sb3", snapshot=2))
    assert empty.predictor.replay_buffer.size() == 0  # type: ignore[attr-defined]
    kept = OnlineRL(snap, gradient_steps=5, kept=run, kept_steps=2)
    buffer = kept.predictor.replay_buffer  # type: ignore[attr-defined]
    assert buffer.size() == 2 and kept.kept == "sac-sb3-s0@2"  # the first chunk's two transitions
    recorded = read_chunk(run.dir, 0, 2, 1)
    stored = kept.predictor.policy.unscale_action(buffer.actions[:2, 0])  # type: ignore[attr-defined]
    actions = [e["action"] for e in recorded if "action" in e]
    assert len(actions) == 2 and np.allclose(stored, np.asarray(actions, dtype=np.float32).reshape(2, -1))
    full = OnlineRL(load_policy("sac", 0, tmp_path, config="sb3", snapshot=4), kept=run)
    assert full.predictor.replay_buffer.size() == 4  # type: ignore[attr-defined]
    by_name = make_policy("rl-sac-sb3-s0-kept@2", Context(rl_dir=tmp_path))  # the registry's form
    assert isinstance(by_name, OnlineRL) and by_name.kept == "sac-sb3-s0@2" and by_name.gradient_steps == 1
    assert by_name.name.endswith("-kept") and by_name.predictor.replay_buffer.size() == 2  # type: ignore[attr-defined]
    assert fingerprint(by_name) != fingerprint(
        make_policy("rl-sac-sb3-s0-online@2", Context(rl_dir=tmp_path))
    )


@pytest.mark.slow
def test_a_domain_randomized_runs_buffer_is_kept_as_one_envs(tmp_path: Path) -> None:
    from causal_agent.rl import OnlineRL
    from pouring_env.adaptation import PourObservation
    from pouring_env.params import PourParams
    from pouring_env.task import FailedTrial

    worlds = {**TINY, "worlds": ["shipped", "lip-back"]}
    run = Run("sac", "sb3", 0, 4, chunk=2, out_dir=tmp_path, snapshots=(2, 4), hyperparameters=worlds)
    train(run, progress=False)
    trained = load_policy("sac", 0, tmp_path, config="sb3", snapshot=4)
    assert trained.predictor.replay_buffer is None or trained.predictor.n_envs == 2  # type: ignore[attr-defined]
    online = OnlineRL(trained, learning_starts=1, kept=run, kept_steps=4)
    buffer = online.predictor.replay_buffer  # type: ignore[attr-defined]
    assert buffer.n_envs == 1 and buffer.size() == 4  # two steps of two envs, each transition once
    recorded = [e["action"] for k in range(2) for e in read_chunk(run.dir, k, 2, 2) if "action" in e]
    stored = online.predictor.policy.unscale_action(buffer.actions[:4, 0])  # type: ignore[attr-defined]
    np.testing.assert_allclose(
        np.sort(stored.ravel()), np.sort(np.asarray(recorded, np.float32).ravel()), atol=1e-6
    )
    params = PourParams(0.7, 0.6, 0.8)
    online.observe(PourObservation(params, True, 0.9, 0.2, True, 0, 0))  # an episode's first pour
    online.propose(
        FailedTrial(rc=0.7, fu=0.6, rd=0.8, rv=0.9, spilled_fraction=0.2), np.random.default_rng(0)
    )
    online.observe(PourObservation(PourParams(1.2, 0.5, 1.0), False, 0.5, 0.0, False, 0, 1))
    assert buffer.size() == 5 and online.updates == 1  # the retry stored once, then one update


def test_the_domain_randomized_set_makes_its_updates_per_pour() -> None:
    run = Run("sac", "relabel-history-dr")
    assert run.worlds == DESIGN_WORLDS and run.n_envs == len(DESIGN_WORLDS)  # one env per world
    assert run.sb3_kwargs()["gradient_steps"] == 5 * len(DESIGN_WORLDS)  # per step of all the envs
    assert updates_per_pour(run.kwargs()) == 5 and updates_per_pour(CONFIGS["sac"]["relabel-utd20"]) == 20
    assert updates_per_pour(CONFIGS["sac"]["sb3"]) == 1 and updates_per_pour({"gradient_steps": -1}) == 1
    assert run.offline == Run("sac", "relabel-history").offline and run.observation == "history"


def test_the_adaptation_finals_rl_rows_wait_for_their_run(tmp_path: Path) -> None:
    from benchmarks.adaptation import final_v2_rl_rows
    from benchmarks.rl_dr import FINAL_ROWS, run
    from causal_agent.policies import parse_policy_name

    with pytest.raises(FileNotFoundError, match=r"python -m benchmarks\.rl_dr"):
        final_v2_rl_rows(tmp_path)
    (tmp_path / "train.json").write_text("{}")
    assert final_v2_rl_rows(tmp_path) == FINAL_ROWS
    frozen, kept = (parse_policy_name(n).rl for n in FINAL_ROWS)
    assert frozen is not None and kept is not None and kept.kept and not frozen.kept and not kept.online
    assert (kept.config, kept.snapshot) == (run().config, run().steps) and run().n_envs == len(DESIGN_WORLDS)
