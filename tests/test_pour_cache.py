"""Pours read back instead of simulated again (``pouring_env.pour_cache``): the same outcomes,
fewer simulations, a wrong cache caught."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import pouring_env.dataset as dataset
from pouring_env.adaptation import (
    PourObservation,
    prefill_pour_cache,
    read_sequence,
    run_sequences,
    sequence_path,
)
from pouring_env.dataset import TrialTask
from pouring_env.params import PourParams
from pouring_env.pour_cache import PourCache, PourCacheMismatch
from pouring_env.sim.pour import SimConfig
from pouring_env.suites import Scenario
from pouring_env.task import FailedTrial, Proposal

FAST = SimConfig(max_sim_time_s=0.4)  # pours cut short: a fraction of a second each
POOL = [Scenario(t, PourParams(0.8, 0.9, 0.7), 0.3, 0.2) for t in range(4)]


def counted(monkeypatch: pytest.MonkeyPatch) -> list[TrialTask]:
    """Record every pour simulated in this process (``map_trials`` runs them here, one worker)."""
    simulated: list[TrialTask] = []
    run = dataset.run_trial

    def run_trial(task: TrialTask) -> dict[str, Any]:
        simulated.append(task)
        return run(task)

    monkeypatch.setattr(dataset, "run_trial", run_trial)
    return simulated


def test_a_known_pour_is_read_back_and_a_new_one_simulated(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    simulated = counted(monkeypatch)
    a, b = (TrialTask(i, PourParams(0.8, 0.9, rd), 7, FAST) for i, rd in enumerate((0.7, 0.9)))
    cache = PourCache(tmp_path / "pours.jsonl", verify_every=0)
    first = {out["trial"]: out for out in cache.map([a], workers=1)}
    assert len(simulated) == 1 and (cache.hits, cache.misses) == (0, 1)
    # a fresh reader (another process) knows the pour from the file
    again = PourCache(tmp_path / "pours.jsonl", verify_every=0)
    outs = {out["trial"]: out for out in again.map([a, b], workers=1)}
    assert len(simulated) == 2 and simulated[-1] is b and (again.hits, again.misses) == (1, 1)
    for k in ("spilled", "rv", "spilled_fraction", "wall_time_s"):
        assert outs[0][k] == first[0][k]
    # other marbles or another world is another pour
    other = [TrialTask(0, a.params, 8, FAST), TrialTask(1, a.params, 7, SimConfig(max_sim_time_s=0.5))]
    list(again.map(other, workers=1))
    assert again.misses == 3 and len(again) == 4


def test_every_nth_hit_is_simulated_again_and_a_wrong_cache_raises(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "pours.jsonl"
    task = TrialTask(0, PourParams(0.8, 0.9, 0.7), 7, FAST)
    list(PourCache(path).map([task], workers=1))
    simulated = counted(monkeypatch)
    checked = PourCache(path, verify_every=2)
    list(checked.map([task], workers=1))
    list(checked.map([task], workers=1))  # the second hit: simulated again, the same outcome
    assert len(simulated) == 1 and (checked.hits, checked.verified) == (2, 1)
    row = json.loads(path.read_text())
    path.write_text(json.dumps({**row, "rv": row["rv"] + 0.01}) + "\n")  # a cache that lies
    with pytest.raises(PourCacheMismatch, match="not deterministic"):
        list(PourCache(path, verify_every=1).map([task], workers=1))
    with pytest.raises(ValueError, match="verify_every must be >= 0"):
        PourCache(path, verify_every=-1)


def test_a_line_cut_short_is_skipped_with_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "pours.jsonl"
    task = TrialTask(0, PourParams(0.8, 0.9, 0.7), 7, FAST)
    list(PourCache(path).map([task], workers=1))
    with path.open("a") as f:
        f.write('{"key": "abc|0.1", "spil')  # killed mid-write
    with pytest.warns(UserWarning, match="skipped 1 unreadable line"):
        cache = PourCache(path)
    assert len(cache) == 1


class Widen:
    """A toy adaptive policy: widens the rim by 0.1 on every retry, and observes (so it runs as
    adaptive sequences, one pour at a time)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.change(trial, rd=trial.rd + 0.1)

    def observe(self, pour: PourObservation) -> None:
        pass


def test_sequences_with_the_cache_equal_those_without_and_pour_each_retry_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    simulated = counted(monkeypatch)
    factories = {"widen-a": lambda: Widen("widen-a"), "widen-b": lambda: Widen("widen-b")}
    plain = run_sequences(factories, POOL, [0, 1], FAST, tmp_path / "plain", 3, max_retries=2, progress=False)
    n_plain = len(simulated)
    cached = run_sequences(
        factories, POOL, [0, 1], FAST, tmp_path / "cached", 3, max_retries=2, progress=False,
        pour_cache=tmp_path / "cached" / "pours.jsonl",
    )  # fmt: skip
    assert cached == plain
    for name in factories:
        for i in (0, 1):
            a = read_sequence(sequence_path(tmp_path / "plain", name, i))
            b = read_sequence(sequence_path(tmp_path / "cached", name, i))
            strip = [[{k: v for k, v in r.items() if k != "wall_s"} for r in e["attempts"]] for e in a]
            assert strip == [
                [{k: v for k, v in r.items() if k != "wall_s"} for r in e["attempts"]] for e in b
            ]
    # the two policies pour the same retries, and sequences 0 and 1 share scenarios: each
    # distinct retry is simulated once (the plain run simulates every one)
    distinct = {(t.params, t.sim_seed) for t in simulated[:n_plain]}
    assert len(simulated) - n_plain == len(distinct) < n_plain
    assert len(PourCache(tmp_path / "cached" / "pours.jsonl")) == len(distinct)


def test_a_lost_cache_is_made_again_from_the_finished_sequences(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    factories = {"widen-a": lambda: Widen("widen-a")}
    out, cache = tmp_path / "seq", tmp_path / "seq" / "pours.jsonl"
    first = run_sequences(factories, POOL, [0], FAST, out, 3, max_retries=2, progress=False, pour_cache=cache)
    kept = cache.read_text()
    cache.unlink()  # the machine lost the ignored file; the sequence files were committed
    simulated = counted(monkeypatch)
    both = {"widen-a": factories["widen-a"], "widen-b": lambda: Widen("widen-b")}
    again = run_sequences(both, POOL, [0], FAST, out, 3, max_retries=2, progress=False, pour_cache=cache)
    # widen-b pours exactly widen-a's retries: every one read back from the refilled cache
    assert simulated == [] and again["widen-b"] == again["widen-a"] == first["widen-a"]
    refilled = {json.loads(line)["key"]: json.loads(line) for line in cache.read_text().splitlines()}
    original = {json.loads(line)["key"]: json.loads(line) for line in kept.splitlines()}
    assert refilled.keys() == original.keys()
    for key, row in original.items():  # the outcome the simulator gave, read from the records
        assert {k: refilled[key][k] for k in ("spilled", "rv", "spilled_fraction")} == {
            k: row[k] for k in ("spilled", "rv", "spilled_fraction")
        }
    # records of another seed scheme are refused: their marbles are not this version's
    path = sequence_path(out, "widen-a", 0)
    payload = json.loads(path.read_text())
    payload["episodes"][0]["attempts"][0]["seed_scheme"] = 1
    path.write_text(json.dumps(payload))
    with pytest.raises(ValueError, match="seed scheme 1"):
        prefill_pour_cache(PourCache(tmp_path / "other.jsonl"), [path], FAST)
