"""The agent v2: bootstrap ensemble, spill table, expected-return selection, learning from the
episode's failed pours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from causal_agent.agents.expected_return import ExpectedReturnAgent, SpillTable, stationary_values
from causal_agent.core.ensemble import ModelEnsemble
from causal_agent.core.mechanisms import TrainConfig
from causal_agent.core.model import ModelFileError
from causal_agent.pouring import NODE, POURING_VARIABLES, paper_dag
from pouring_env.params import PARAM_NAMES, PARAM_RANGES, PourParams
from pouring_env.task import FailedTrial, RetryEpisode

FAST = TrainConfig(max_epochs=15, patience=5)


def _frame(n: int = 400, seed: int = 0) -> pd.DataFrame:
    """Synthetic pours where a narrow target (small RD) spills."""
    rng = np.random.default_rng(seed)
    rc, fu, rd = (rng.uniform(*PARAM_RANGES[v], n) for v in PARAM_NAMES)
    rv = np.clip(fu / rc + rng.normal(0, 0.02, n), 0, 2)
    s = (rng.uniform(size=n) < 1 / (1 + np.exp(12 * (rd - 0.9)))).astype(float)
    return pd.DataFrame({"RC": rc, "FU": fu, "RD": rd, "RV": rv, "S": s})


@pytest.fixture(scope="module")
def ensemble() -> ModelEnsemble:
    return ModelEnsemble.fit(paper_dag(), POURING_VARIABLES, _frame(), members=3, seed=0, config=FAST)


def test_ensemble_members_differ_and_answer_per_member(ensemble: ModelEnsemble) -> None:
    p = ensemble.prob("S", {"RC": 1.0, "FU": 0.6, "RD": np.array([0.6, 1.3])}, n_mc=100)
    assert p.shape == (3, 2)
    assert (p[:, 0] > p[:, 1]).all()  # every member learned that a narrow target spills more
    assert np.ptp(p[:, 0]) > 0  # bootstrap resamples: the members are not copies
    ll = ensemble.log_likelihood({"FU": [0.6], "RD": [0.6], "RV": [0.6], "S": [1.0]}, ["S"])
    assert ll.shape == (3, 1) and (ll < 0).all()


def test_ensemble_round_trips_and_detects_corruption(ensemble: ModelEnsemble, tmp_path: Path) -> None:
    path = ensemble.save(tmp_path / "e.pt", extra={"note": "x"})
    back = ModelEnsemble.load(path, POURING_VARIABLES)
    do = {"RC": 1.2, "FU": 0.5, "RD": np.linspace(0.5, 1.5, 4)}
    np.testing.assert_allclose(back.prob("S", do, n_mc=50), ensemble.prob("S", do, n_mc=50))
    assert back.extra["note"] == "x" and back.extra["members"] == 3
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_path / "bad.pt").write_bytes(bytes(raw))
    with pytest.raises(ModelFileError):
        ModelEnsemble.load(tmp_path / "bad.pt", POURING_VARIABLES)
    with pytest.raises(ModelFileError, match="not a"):
        ensemble.members[0].save(tmp_path / "single.pt")
        ModelEnsemble.load(tmp_path / "single.pt")
    with pytest.raises(ValueError, match="members must be >= 1"):
        ModelEnsemble.fit(paper_dag(), POURING_VARIABLES, _frame(), members=0)


def test_spill_table_matches_the_model_on_the_grid_and_interpolates(ensemble: ModelEnsemble) -> None:
    table = SpillTable.compute(ensemble, points=5, n_mc=200)
    assert table.probs.shape == (3, 5, 5, 5)
    rc, fu, rd = (table.axes[v] for v in PARAM_NAMES)
    direct = ensemble.prob("S", {"RC": rc[2], "FU": fu[1], "RD": rd}, n_mc=200)
    np.testing.assert_allclose(
        table.at({"rc": rc[2:3], "fu": fu[1:2], "rd": rd})[:, 0, 0, :], direct, atol=1e-6
    )
    mid = (rd[1] + rd[2]) / 2
    half = table.at({"rc": rc[2:3], "fu": fu[1:2], "rd": np.array([mid])})[:, 0, 0, 0]
    np.testing.assert_allclose(half, (direct[:, 1] + direct[:, 2]) / 2, atol=1e-6)


def test_stationary_values_follow_the_recursion() -> None:
    p, r = np.array([0.3]), np.array([0.8])
    v = stationary_values(p, r, 3)
    assert v[0] == 0
    assert v[1] == pytest.approx(0.8 - 0.3)
    assert v[2] == pytest.approx(0.8 - 0.3 * (1 - v[1]))
    assert v[3] == pytest.approx(0.8 - 0.3 * (1 - v[2]))


class TableEnsemble:
    """A stand-in ensemble whose members' spill likelihood is read from a hand-made table, so a
    test can set what each member believes."""

    def __init__(self, real: ModelEnsemble, table: SpillTable) -> None:
        self.members = real.members[: len(table.probs)]
        self.extra: dict = {}
        self.table = table

    def __len__(self) -> int:
        return len(self.table.probs)

    def log_likelihood(self, values: dict, nodes: list[str]) -> np.ndarray:
        raise AssertionError("replaced in the test")


def _two_member_table() -> SpillTable:
    """Member 0: any RD >= 0.75 is safe. Member 1: RD must reach 1.25."""
    axes = {v: np.linspace(*PARAM_RANGES[v], 5) for v in PARAM_NAMES}  # rd: 0.5, 0.75, ..., 1.5
    probs = np.ones((2, 5, 5, 5))
    probs[0, :, :, 1:] = 0.0
    probs[1, :, :, 3:] = 0.0
    return SpillTable(axes, probs)


def test_expected_return_picks_the_least_change_worth_it(ensemble: ModelEnsemble) -> None:
    axes = {v: np.linspace(*PARAM_RANGES[v], 5) for v in PARAM_NAMES}
    probs = np.ones((1, 5, 5, 5))
    probs[0, :, :, 2:] = 0.0  # rd >= 1.0 never spills
    agent = ExpectedReturnAgent(ensemble, table=SpillTable(axes, probs), actual_causation=False, learn=False)
    agent.ensemble = TableEnsemble(ensemble, agent.table)  # type: ignore[assignment]
    trial = FailedTrial(rc=1.0, fu=0.6, rd=0.55, rv=0.6, spilled=True, retries_left=5)
    prop = agent.propose(trial, np.random.default_rng(0))
    assert prop.params == {"rc": 1.0, "fu": 0.6, "rd": 1.0}
    assert prop.predicted_spill == 0.0
    d = (1.0 - 0.55) / (PARAM_RANGES["rd"][1] - PARAM_RANGES["rd"][0])
    assert prop.details["expected_return"] == pytest.approx(1 - 0.5 * d - 0.1)
    # a coin-flip repeat (P 0.5) against a sure but costly fix (rd 1.5, D 0.95): with retries
    # left the repeat is worth more (a spill still leaves the fix), on the last retry the fix
    coin = np.full((1, 5, 5, 5), 0.5)
    coin[0, :, :, 4] = 0.0
    agent.table = SpillTable(axes, coin)
    assert agent.propose(trial, np.random.default_rng(0)).params == trial.params()
    last = FailedTrial(rc=1.0, fu=0.6, rd=0.55, rv=0.6, spilled=True, retries_left=1)
    assert agent.propose(last, np.random.default_rng(0)).params == {"rc": 1.0, "fu": 0.6, "rd": 1.5}


def test_stopping_is_an_action_where_every_retry_is_worth_less_than_nothing(ensemble: ModelEnsemble) -> None:
    axes = {v: np.linspace(*PARAM_RANGES[v], 5) for v in PARAM_NAMES}
    hopeless = SpillTable(axes, np.ones((1, 5, 5, 5)))  # every retry spills
    trial = FailedTrial(rc=1.0, fu=0.6, rd=0.55, rv=0.6, spilled=True, retries_left=5)
    always = ExpectedReturnAgent(ensemble, table=hopeless, actual_causation=False, learn=False)
    stopper = ExpectedReturnAgent(ensemble, table=hopeless, actual_causation=False, learn=False, stop=True)
    for agent in (always, stopper):
        agent.ensemble = TableEnsemble(ensemble, hopeless)  # type: ignore[assignment]
    assert always.propose(trial).params is not None  # the default keeps paying for spills
    declined = stopper.propose(trial)
    assert declined.params is None and declined.reason.startswith("stop")
    assert "stop" not in always.__dict__ and stopper.__dict__["stop"] is True  # the default's fingerprint
    # where a retry is worth its cost, both retry, to the same parameters
    safe = np.ones((1, 5, 5, 5))
    safe[0, :, :, 2:] = 0.0
    for agent in (always, stopper):
        agent.table = SpillTable(axes, safe)
    assert stopper.propose(trial).params == always.propose(trial).params == {"rc": 1.0, "fu": 0.6, "rd": 1.0}
    # a retry that spills with P 0.95 and earns 0.9 if clean is worth less than nothing: the
    # values without stopping go negative, with stopping they are floored at 0
    v = stationary_values(np.array([0.95]), np.array([0.9]), 3, stop=True)
    assert (v >= 0).all() and (stationary_values(np.array([0.95]), np.array([0.9]), 3)[1:] < 0).all()


def test_thompson_sampling_tries_the_members_that_disagree(ensemble: ModelEnsemble) -> None:
    table = _two_member_table()  # member 0: RD >= 0.75 is safe; member 1: RD must reach 1.25
    trial = FailedTrial(rc=1.0, fu=0.6, rd=0.55, rv=0.6, spilled=True, retries_left=5)
    mean = ExpectedReturnAgent(ensemble, table=table, actual_causation=False, learn=False)
    ts = ExpectedReturnAgent(ensemble, table=table, actual_causation=False, learn=False, thompson=True)
    for agent in (mean, ts):
        agent.ensemble = TableEnsemble(ensemble, table)  # type: ignore[assignment]
    drawn = [ts.propose(trial, np.random.default_rng(s)) for s in range(20)]
    assert {p.params["rd"] for p in drawn if p.params} == {0.75, 1.25}  # each member's own fix
    for p in drawn:  # the prediction is the belief's, whichever member planned
        assert p.predicted_spill == pytest.approx(0.5 if p.params and p.params["rd"] == 0.75 else 0.0)
        assert p.params and p.params["rd"] == (0.75, 1.25)[p.details["drawn_member"]]
    again = [ts.propose(trial, np.random.default_rng(s)).params for s in range(20)]
    assert again == [p.params for p in drawn]  # reproducible from the rng
    assert len({str(mean.propose(trial, np.random.default_rng(s)).params) for s in range(5)}) == 1
    assert "thompson" not in mean.__dict__


def test_a_failed_retry_moves_the_next_proposal(ensemble: ModelEnsemble) -> None:
    table = _two_member_table()
    fake = TableEnsemble(ensemble, table)

    def loglik(values: dict, nodes: list[str]) -> np.ndarray:
        rd = np.asarray(values["RD"])
        s = np.asarray(values["S"])
        p = np.stack([np.where(rd >= 0.74, 0.01, 0.99), np.where(rd >= 1.24, 0.01, 0.99)])
        return np.log(np.where(s > 0, p, 1 - p))

    fake.log_likelihood = loglik  # type: ignore[method-assign]
    first = FailedTrial(rc=1.0, fu=0.6, rd=0.5, rv=0.6, spilled=True, retries_left=5)
    learning = ExpectedReturnAgent(ensemble, table=table, actual_causation=False, learn=True)
    static = ExpectedReturnAgent(ensemble, table=table, actual_causation=False, learn=False)
    for a in (learning, static):
        a.ensemble = fake  # type: ignore[assignment]
    # both members agree the first pour should spill: equal weights, and the cheap fix first
    assert learning.weights(first) == pytest.approx([0.5, 0.5])
    assert learning.propose(first).params["rd"] == pytest.approx(0.75)
    # the cheap fix spilled: member 1 (who predicted it) now dominates, the agent widens further
    rules = RetryEpisode(PourParams(1.0, 0.6, 0.5), rv=0.6, spilled=True, spilled_fraction=0.1)
    rules.record(PourParams(1.0, 0.6, 0.75), spilled=True, spilled_fraction=0.1, rv=0.6)
    second = rules.failed_trial()
    assert len(second.history) == 1 and second.history[0].rd == 0.5 and len(second.pours()) == 2
    w = learning.weights(second)
    assert w[1] > 0.95
    assert learning.propose(second).params["rd"] == pytest.approx(1.25)
    # without learning it repeats the cheap fix (nothing in its belief changed)
    assert static.propose(second).params["rd"] == pytest.approx(0.75)


def test_shipped_agent_v2_proposes_within_ranges_and_restricts_to_actual_causes() -> None:
    agent = ExpectedReturnAgent.load()
    assert len(agent.ensemble) == 8 and agent.ensemble.extra["rows"] == 6000
    trial = FailedTrial(rc=1.0, fu=0.7, rd=0.6, rv=0.7, spilled=True, retries_left=5)
    prop = agent.propose(trial, np.random.default_rng(0))
    assert prop.params is not None and prop.params["rd"] > 0.6  # a narrow target gets wider
    for v in PARAM_NAMES:
        lo, hi = PARAM_RANGES[v]
        assert lo <= prop.params[v] <= hi
    axes, causes = agent.candidate_axes(trial)
    assert "rd" in causes
    for v in PARAM_NAMES:
        if v not in causes:
            assert set(axes[v]) == {getattr(trial, v)}
    free = ExpectedReturnAgent(agent.ensemble, table=agent.table, actual_causation=False)
    free_axes, none = free.candidate_axes(trial)
    assert none == [] and all(len(free_axes[v]) >= len(axes[v]) for v in PARAM_NAMES)
    with pytest.raises(ValueError, match="pessimism"):
        ExpectedReturnAgent(agent.ensemble, table=agent.table, pessimism=-1)
    assert NODE["rd"] == "RD"


def test_episode_history_accumulates() -> None:
    rules = RetryEpisode(PourParams(1.0, 0.6, 0.6), rv=0.6, spilled=True, spilled_fraction=0.1)
    assert rules.failed_trial().history == ()
    for rd in (0.7, 0.8):
        rules.record(PourParams(1.0, 0.6, rd), spilled=True, spilled_fraction=0.1, rv=0.61)
    t = rules.failed_trial()
    assert [p.rd for p in t.history] == [0.6, 0.7] and t.rd == 0.8
    assert [p.rd for p in t.pours()] == [0.6, 0.7, 0.8]


def test_pruned_continuation_matches_the_full_search() -> None:
    shipped = ExpectedReturnAgent.load()
    full = ExpectedReturnAgent(shipped.ensemble, table=shipped.table, continuation_top=None)
    pruned = ExpectedReturnAgent(shipped.ensemble, table=shipped.table, continuation_top=8)
    rng = np.random.default_rng(3)
    for _ in range(6):
        rc, fu, rd = (float(rng.uniform(*PARAM_RANGES[v])) for v in PARAM_NAMES)
        rules = RetryEpisode(PourParams(rc, fu, min(rd, 0.8)), rv=fu / rc, spilled=True, spilled_fraction=0.1)
        for _attempt in range(2):  # the first retry, then the second after the first spilled
            trial = rules.failed_trial()
            a, b = pruned.propose(trial), full.propose(trial)
            assert a.params == b.params
            rules.record(PourParams.from_mapping(a.params), spilled=True, spilled_fraction=0.1, rv=trial.rv)


def test_fit_ensemble_cli_writes_a_loadable_agent(tmp_path: Path) -> None:
    from causal_agent import cli

    out = tmp_path / "ens.pt"
    cli.main(["fit-ensemble", "--rows", "150", "--members", "2", "--points", "5", "--out", str(out)])
    ensemble = ModelEnsemble.load(out, POURING_VARIABLES)
    assert len(ensemble) == 2 and ensemble.extra["rows"] == 150
    agent = ExpectedReturnAgent(ensemble, points=5)  # the stored table, not recomputed
    assert agent.table.probs.shape == (2, 5, 5, 5)
    assert agent.propose(FailedTrial(rc=1.0, fu=0.7, rd=0.6, rv=0.7)).params is not None
    with pytest.raises(SystemExit):
        cli.main(["fit-ensemble", "--rows", "1", "--out", str(out)])


def test_policy_names_build_the_agent_v2_variants() -> None:
    from causal_agent.policies import make_policy

    made = {n: make_policy(n) for n in ("causal-v2", "greedy-v2@0.5", "causal-v2-static")}
    v2, greedy, static = made["causal-v2"], made["greedy-v2@0.5"], made["causal-v2-static"]
    assert isinstance(v2, ExpectedReturnAgent) and isinstance(greedy, ExpectedReturnAgent)
    assert isinstance(static, ExpectedReturnAgent)
    assert v2.actual_causation and v2.learn and v2.name == "causal-v2"
    assert not greedy.actual_causation and greedy.pessimism == 0.5
    assert not static.learn
    with pytest.raises(
        ValueError, match=r"unknown policy 'causal-v3': 'v3' is not a variable list.*did you mean causal-v2"
    ):
        make_policy("causal-v3")
