"""The task layer: episode rules shared by the env and the harness, the seed scheme, and the
one definition of an actual cause."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from causal_agent.core.actual_causation import PathAnalysis, select_alternative
from pouring_env.evaluation import SEED_SCHEME, _load_records, retry_seed
from pouring_env.params import PourParams
from pouring_env.seeding import derive_seed, stream
from pouring_env.task import FailedTrial, RetryEpisode


def test_retry_episode_rules() -> None:
    ep = RetryEpisode(PourParams(1.0, 0.7, 1.0), rv=0.9, spilled=True, spilled_fraction=0.1, max_retries=2)
    params = ep.retry_params({"rc": 1.3, "fu": 0.7, "rd": 1.0})
    t = ep.record(params, spilled=True, spilled_fraction=0.05, rv=0.7)
    # D summed over rc, fu, rd: 0.3 / 1.5; a spilling pour: -0.5 D - 0.1
    assert t.change == pytest.approx(0.2) and t.reward == pytest.approx(-0.5 * 0.2 - 0.1)
    assert not t.terminated and not t.truncated and ep.retries_left == 1
    trial = ep.failed_trial()
    assert (trial.rc, trial.rv, trial.original, trial.retries_left) == (1.3, 0.7, (1.0, 0.7, 1.0), 1)
    np.testing.assert_allclose(ep.observation(), trial.to_observation(2), atol=1e-6)
    t = ep.record(params, spilled=True, spilled_fraction=0.05, rv=0.7)
    assert t.truncated and ep.done
    with pytest.raises(RuntimeError, match="over"):
        ep.record(params, spilled=False, spilled_fraction=0.0, rv=0.7)
    # uncorrected variables keep their original values
    rd_only = RetryEpisode(
        PourParams(1.0, 0.7, 1.0), rv=0.9, spilled=True, spilled_fraction=0.1, correct=("rd",)
    )
    assert rd_only.retry_params({"rc": 2.0, "fu": 0.3, "rd": 1.4}) == PourParams(1.0, 0.7, 1.4)
    t = rd_only.record(PourParams(1.0, 0.7, 1.4), spilled=False, spilled_fraction=0, rv=0.5)
    assert t.terminated and t.reward == pytest.approx(1 - 0.5 * 0.4 - 0.1)
    with pytest.raises(ValueError, match="correct"):
        RetryEpisode(PourParams(1.0, 0.7, 1.0), rv=0.9, spilled=True, spilled_fraction=0.1, correct=("xx",))


def test_reward_is_the_task_and_costs_are_validated() -> None:
    """The safe corner (D about 2) earns about -0.1 even when it works; a clean repeat 0.9."""
    original = PourParams(0.7, 0.9, 0.6)
    corner = RetryEpisode(original, rv=1.2, spilled=True, spilled_fraction=0.1)
    t = corner.record(PourParams(2.0, 0.3, 1.5), spilled=False, spilled_fraction=0.0, rv=0.1)
    assert t.change == pytest.approx(1.3 / 1.5 + 0.6 / 0.7 + 0.9 / 1.0)
    assert t.reward == pytest.approx(1 - 0.5 * t.change - 0.1) and t.reward < 0
    repeat = RetryEpisode(original, rv=1.2, spilled=True, spilled_fraction=0.1)
    assert repeat.record(original, spilled=False, spilled_fraction=0.0, rv=1.2).reward == pytest.approx(0.9)
    free = RetryEpisode(original, rv=1.2, spilled=True, spilled_fraction=0.1, change_cost=0.0, pour_cost=0.0)
    assert free.record(PourParams(2.0, 0.3, 1.5), spilled=True, spilled_fraction=0.0, rv=0.1).reward == 0.0
    for bad in ({"change_cost": -1.0}, {"pour_cost": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RetryEpisode(original, rv=1.2, spilled=True, spilled_fraction=0.1, **bad)


def test_abort_truncates_with_zero_reward() -> None:
    ep = RetryEpisode(PourParams(1.0, 0.7, 1.0), rv=0.9, spilled=True, spilled_fraction=0.1)
    t = ep.abort(PourParams(1.0, 0.7, 1.3))
    assert (t.reward, t.terminated, t.truncated) == (0.0, False, True) and ep.done
    assert ep.failed_trial().rd == 1.0  # the last observed pour is kept


def test_failed_trial_is_built_by_keyword() -> None:
    with pytest.raises(TypeError):
        FailedTrial(0.9, 0.6, 0.8, 0.7)  # type: ignore[misc]


def test_one_seed_scheme() -> None:
    assert derive_seed(3, 1, 2, 31) == retry_seed(3, 1, 2) < 2**31
    assert derive_seed(3, 1, 2, 31) != derive_seed(3, 1, 2, 29)  # tags keep streams apart
    assert stream(2, 5).random() == np.random.default_rng([2, 5]).random()  # the datasets' streams


def test_records_of_another_seed_scheme_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "records.jsonl"
    path.write_text(json.dumps({"policy": "p", "seed": 0, "trial": 1, "attempt": 1}) + "\n")
    with pytest.raises(ValueError, match="seed scheme 1"):
        _load_records(path)
    path.write_text(json.dumps({"policy": "p", "seed_scheme": SEED_SCHEME}) + "\n{cut by a kill")
    assert len(_load_records(path)) == 1


def _analysis(raising: np.ndarray, actual: float) -> PathAnalysis:
    grid = np.linspace(0.5, 1.5, raising.size)
    return PathAnalysis(
        cause="RD",
        outcome="S",
        path=("RD", "S"),
        w=(),
        z=(),
        actual=actual,
        references={(): 0.5},
        grid=grid,
        contrast=np.where(raising, 0.05, 0.9),
        raising=raising,
        extrapolated=False,
    )


def test_actual_cause_mask_is_the_one_definition() -> None:
    # raising only at the actual value itself (the walkthrough's example 3 before the fix)
    raising = np.zeros(11, dtype=bool)
    raising[5] = True
    a = _analysis(raising, actual=1.0)
    assert not a.is_actual_cause and a.raising_intervals() == []
    assert "not an actual cause" in select_alternative(a, 0.1).reason
    raising[8:] = True
    b = _analysis(raising, actual=1.0)
    assert b.is_actual_cause and b.raising_intervals() == [(1.3, 1.5)]
    assert select_alternative(b, 0.1).value == pytest.approx(1.3)
