"""The task layer: episode rules shared by the env and the harness, the seed scheme, and the
one definition of an actual cause."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from causal_agent.core.actual_causation import PathAnalysis, select_alternative
from pouring_env.evaluation import retry_seed
from pouring_env.params import PourParams
from pouring_env.records import SEED_SCHEME, AttemptRecord, RecordsCorrupt, RecordStore, read_attempts
from pouring_env.seeding import derive_seed, stream
from pouring_env.task import TASK_REWARD, FailedTrial, PolicyInfo, Proposal, RetryEpisode, Reward, policy_info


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
    free = RetryEpisode(original, rv=1.2, spilled=True, spilled_fraction=0.1, reward=Reward(0.0, 0.0))
    assert free.record(PourParams(2.0, 0.3, 1.5), spilled=True, spilled_fraction=0.0, rv=0.1).reward == 0.0
    for bad in ({"change_cost": -1.0}, {"pour_cost": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            Reward(**bad)
    with pytest.raises(TypeError, match="Reward"):
        RetryEpisode(original, rv=1.2, spilled=True, spilled_fraction=0.1, reward=0.5)  # type: ignore[arg-type]


def test_one_reward_and_one_d_for_the_env_the_harness_and_the_agents() -> None:
    """The episode rules, the planning agent's vectorised reward and Proposal's D are one formula,
    and D is always against the episode's original pour."""
    original = PourParams(0.7, 0.9, 0.6)
    ep = RetryEpisode(original, rv=1.2, spilled=True, spilled_fraction=0.1)
    first = PourParams(0.7, 0.9, 1.0)
    ep.record(first, spilled=True, spilled_fraction=0.1, rv=1.1)
    trial = ep.failed_trial()  # a second retry, from the failed first one
    prop = Proposal.change(trial, rd=1.2)
    # D against the original (0.6 / 1.0), not against the last pour (0.2 / 1.0)
    assert prop.normalized_change(trial) == pytest.approx(0.6) and prop.step_change(trial) == pytest.approx(
        0.2
    )
    t = ep.record(PourParams.from_mapping(prop.params or {}), spilled=False, spilled_fraction=0.0, rv=1.0)
    assert t.change == pytest.approx(prop.normalized_change(trial))
    assert (
        t.reward
        == pytest.approx(TASK_REWARD.if_clean(t.change))
        == pytest.approx(TASK_REWARD(False, t.change))
    )
    grid = {"rc": np.array([0.7, 2.0]), "fu": np.array([0.9, 0.3]), "rd": np.array([0.6, 1.5])}
    np.testing.assert_allclose(
        TASK_REWARD.change(grid, original.as_dict()), [0.0, 1.3 / 1.5 + 0.6 / 0.7 + 0.9]
    )


def test_policy_info_is_declared_in_one_typed_place() -> None:
    class Plain:
        name = "plain"

    class Sampling:
        name = "sampling"
        info = PolicyInfo(stochastic=True, training_pours=10)

    class Wrong:
        info = ("stochastic", True)

    assert policy_info(Plain()) == PolicyInfo() and policy_info(Sampling()).training_pours == 10
    with pytest.raises(TypeError, match="PolicyInfo"):
        policy_info(Wrong())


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


def _attempt(**kw: object) -> dict[str, object]:
    return AttemptRecord(policy="p", seed=0, trial=1, attempt=1, declined=False, **kw).to_json()  # type: ignore[arg-type]


def test_records_of_another_seed_scheme_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "records.jsonl"
    path.write_text(json.dumps({"policy": "p", "seed": 0, "trial": 1, "attempt": 1, "declined": True}) + "\n")
    with pytest.raises(ValueError, match="seed scheme 1"):
        list(read_attempts(RecordStore(path)))
    path.write_text(json.dumps(_attempt(seed_scheme=SEED_SCHEME)) + "\n{cut by a kill")
    assert len(list(read_attempts(RecordStore(path)))) == 1


def test_record_store_repairs_a_cut_tail_and_refuses_corruption(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    store = RecordStore(path)
    with store:
        store.append({"a": 1})
    path.write_text(path.read_text() + '{"a": 2, "cut')  # a kill in the middle of a line
    assert store.read() == [{"a": 1}]
    with store:  # the cut line is removed before appending, not glued to the new record
        store.append({"a": 3})
    assert store.read() == [{"a": 1}, {"a": 3}] and path.read_text().count("\n") == 2
    path.write_text('{"a": 1}\nnot json\n{"a": 3}\n')
    with pytest.raises(RecordsCorrupt, match="line 2"):
        store.read()
    with pytest.raises(RecordsCorrupt), store:  # nothing is appended to a corrupt file
        store.append({"a": 4})
    assert 'a": 4' not in path.read_text()


def test_attempt_records_read_the_old_success_field() -> None:
    old = {"policy": "p", "seed": 0, "trial": 1, "attempt": 1, "declined": False, "success": True, "rc": 1.0}
    rec = AttemptRecord.from_json({**old, "seed_scheme": SEED_SCHEME})
    assert not rec.spilled and rec.clean
    assert AttemptRecord.from_json({**old, "success": False}).spilled
    declined = AttemptRecord.from_json({**old, "declined": True, "success": False})
    assert not declined.spilled and not declined.clean
    assert AttemptRecord.from_json(rec.to_json()) == rec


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
