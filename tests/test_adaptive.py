"""Sparse mechanism shift (``causal_agent.core.shift``) and the adaptive agent on it: a moved
mechanism is found and corrected, an unmoved one is left alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.adaptation.summary import moved_shares
from causal_agent.agents.adaptive import AdaptiveAgent, mechanism_tests, pour_rows
from causal_agent.agents.expected_return import load_shipped_ensemble
from causal_agent.core.shift import (
    ensemble_shift_test,
    score_statistics,
    shift_test,
    shifted_model,
    two_sample_shift_test,
)
from pouring_env.adaptation import PourObservation
from pouring_env.dataset import load_dataset
from pouring_env.params import PourParams
from pouring_env.task import FailedTrial


@pytest.fixture(scope="module")
def val_rows() -> dict[str, np.ndarray]:
    df = load_dataset("val").sort_values("trial").head(60)  # random pours of the shipped world
    return {
        "RC": df["rc"].to_numpy(),
        "FU": df["fu"].to_numpy(),
        "RD": df["rd"].to_numpy(),
        "RV": df["rv"].clip(0, 2).to_numpy(),
        "S": df["spilled"].to_numpy(dtype=float),
    }


def test_the_test_finds_the_mechanism_that_moved(val_rows: dict[str, np.ndarray]) -> None:
    model = load_shipped_ensemble().members[0]
    same = {n: shift_test(model, n, val_rows).p_value for n in ("RV", "S")}
    assert min(same.values()) > 0.01  # the shipped world's own pours: nothing moved
    spills_more = {**val_rows, "S": np.maximum(val_rows["S"], (val_rows["RD"] < 1.1).astype(float))}
    assert shift_test(model, "S", spills_more).p_value < 1e-4
    assert shift_test(model, "RV", spills_more).p_value > 0.01  # RV's mechanism did not move
    pours_less = {**val_rows, "RV": val_rows["RV"] * 0.8}
    assert shift_test(model, "RV", pours_less).p_value < 1e-4
    # the correction moves only the shifted node; the others are the same objects
    shifted = shifted_model(model, ["S"], spills_more)
    assert (
        shifted.mechanisms["RV"] is model.mechanisms["RV"]
        and shifted.mechanisms["S"] is not model.mechanisms["S"]
    )
    do = {"RC": np.array([1.0]), "FU": np.array([0.6]), "RD": np.array([1.0])}
    assert shifted.prob("S", do, n_mc=200)[0] > model.prob("S", do, n_mc=200)[0] + 0.1


def test_the_two_sample_test_ignores_the_models_own_misfit(val_rows: dict[str, np.ndarray]) -> None:
    model = load_shipped_ensemble().members[0]
    # a misfit of the model, the same in both samples: shift_test sees it, the two-sample test not
    off = {**val_rows, "RV": val_rows["RV"] * 0.8}
    again = {k: np.concatenate([v[30:], v[:30]]) for k, v in off.items()}  # the same pours, reordered
    assert shift_test(model, "RV", off).p_value < 1e-4
    assert two_sample_shift_test(model, "RV", off, again).p_value > 0.5
    assert two_sample_shift_test(model, "RV", off, val_rows).p_value < 1e-4  # a real difference


def test_the_score_statistic_is_the_likelihood_ratio_to_first_order(val_rows: dict[str, np.ndarray]) -> None:
    import torch

    model = load_shipped_ensemble().members[0]

    def both(node: str, rows: dict[str, np.ndarray]) -> tuple[float, float]:
        y = torch.as_tensor(rows[node], dtype=torch.float32)
        x = torch.as_tensor(np.stack([rows[p] for p in model.parents[node]], 1), dtype=torch.float32)
        score = float(score_statistics(model.mechanisms[node], y[None], x, l2=0.1)[0])
        return score, shift_test(model, node, rows, l2=0.1).statistic

    for node in ("RV", "S"):  # near the null, where the two agree
        score, lr = both(node, val_rows)
        assert abs(score - lr) <= 0.25 * max(lr, 1.0), (node, score, lr)
    score, lr = both("S", {**val_rows, "S": (val_rows["RD"] < 1.1).astype(float)})
    assert score > 50 and lr > 50  # far from it both reject, the first-order form by more


def test_the_ensemble_test_alarms_on_a_shift_but_not_on_the_members_shared_misfit(
    val_rows: dict[str, np.ndarray],
) -> None:
    """On the shipped world's own 1,000 val pours the likelihood-ratio test rejects RV (a misfit
    of the members); the ensemble test, which refers it to the members' spread, does not, and
    still finds a real move in a few dozen pours."""
    ensemble = load_shipped_ensemble()
    df = load_dataset("val").sort_values("trial").head(1000)
    rows = pour_rows(df["rc"], df["fu"], df["rd"], df["rv"], df["spilled"])
    lr = mechanism_tests(ensemble, rows, l2=0.1)
    ens = mechanism_tests(ensemble, rows, l2=0.1, test="ensemble")
    assert lr["RV"] < 0.01 and ens["RV"] > 0.1 and ens["S"] > 0.1
    spills_more = {**val_rows, "S": np.maximum(val_rows["S"], (val_rows["RD"] < 1.1).astype(float))}
    moved = mechanism_tests(ensemble, spills_more, l2=0.1, test="ensemble")
    assert moved["S"] < 0.01 and moved["RV"] > 0.1
    again = ensemble_shift_test(ensemble.members, "S", spills_more, l2=0.1)
    assert again == ensemble_shift_test(ensemble.members, "S", spills_more, l2=0.1)  # reproducible
    with pytest.raises(ValueError, match="test must be"):
        mechanism_tests(ensemble, rows, test="chi2")  # type: ignore[arg-type]
    agent = AdaptiveAgent(ensemble, test="ensemble")
    assert agent.test == "ensemble" and "test" not in AdaptiveAgent(ensemble).__dict__


def test_moved_shares_count_each_sequences_last_verdict() -> None:
    histories = [
        [{"p_values": {"RV": 0.001, "S": 0.5}}, {"p_values": {"RV": 0.2, "S": 1e-5}}],
        [{"p_values": {"RV": 0.009, "S": 0.0}}],
        [],
    ]
    shares = moved_shares(histories)
    assert shares["S"]["moved"] == 2 and shares["RV"]["moved"] == 1 and shares["S"]["sequences"] == 3
    assert 0 < shares["RV"]["ci"][0] < shares["RV"]["share"] < shares["RV"]["ci"][1] < 1
    rows = pour_rows([1.0], [0.5], [1.0], [2.7], [True])
    assert rows["RV"][0] == 2.0 and rows["S"][0] == 1.0  # clipped to the model's range


def test_the_adaptive_agent_learns_from_retries_only(val_rows: dict[str, np.ndarray]) -> None:
    agent = AdaptiveAgent(load_shipped_ensemble(), points=5, n_mc=50, min_rows=10)
    s = np.maximum(val_rows["S"], (val_rows["RD"] < 1.1).astype(float))  # a world that spills more
    for k in range(len(s)):
        params = PourParams(val_rows["RC"][k], val_rows["FU"][k], val_rows["RD"][k])
        # first pours (selected on their spill) carry every spill of the world: ignored
        agent.observe(PourObservation(params, True, float(val_rows["RV"][k]), 0.3, selected=True, episode=k))
    assert agent.rows["S"] == [] and agent.moved == ()
    for k in range(len(s)):
        params = PourParams(val_rows["RC"][k], val_rows["FU"][k], val_rows["RD"][k])
        agent.observe(
            PourObservation(params, bool(s[k]), float(val_rows["RV"][k]), 0.0, selected=False, episode=k)
        )
    trial = FailedTrial(rc=1.0, fu=0.6, rd=1.0, rv=0.6, spilled=True, retries_left=5)
    before = agent.propose(trial, np.random.default_rng(0))
    agent.observe(PourObservation(PourParams(1.0, 0.6, 1.0), True, 0.6, 0.3, selected=True, episode=60))
    assert agent.moved == ("S",) and agent.history[-1]["retries"] == len(s)
    after = agent.propose(trial, np.random.default_rng(0))
    assert "moved: S" in after.reason and "moved: none" in before.reason
    dense = AdaptiveAgent(load_shipped_ensemble(), mode="dense", points=5, n_mc=50)
    with pytest.raises(ValueError, match="mode must be"):
        AdaptiveAgent(load_shipped_ensemble(), mode="refit")  # type: ignore[arg-type]
    assert dense.name == "adaptive-dense"


def test_the_retry_schedule_corrects_within_the_episode(val_rows: dict[str, np.ndarray]) -> None:
    s = np.maximum(val_rows["S"], (val_rows["RD"] < 1.1).astype(float))  # a world that spills more
    agents = {
        sched: AdaptiveAgent(load_shipped_ensemble(), points=5, n_mc=50, min_rows=40, schedule=sched)  # type: ignore[arg-type]
        for sched in ("episode", "retry")
    }
    for agent in agents.values():
        for k in range(len(s)):  # one long episode of retries, no first pour in between
            params = PourParams(val_rows["RC"][k], val_rows["FU"][k], val_rows["RD"][k])
            agent.observe(
                PourObservation(
                    params, bool(s[k]), float(val_rows["RV"][k]), 0.0, False, episode=0, attempt=k + 1
                )
            )
    assert agents["episode"].history == [] and agents["episode"].moved == ()
    retry = agents["retry"]
    assert retry.moved == ("S",) and [h["retries"] for h in retry.history] == [40, 60]  # growth 1.5
    with pytest.raises(ValueError, match="schedule must be"):
        AdaptiveAgent(load_shipped_ensemble(), schedule="always")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="l2 and l2sp must be"):
        AdaptiveAgent(load_shipped_ensemble(), l2=-1.0)


def test_fine_tuning_corrects_the_moved_node_only(val_rows: dict[str, np.ndarray]) -> None:
    from causal_agent.core.shift import fine_tuned_model

    model = load_shipped_ensemble().members[0]
    spills_more = {**val_rows, "S": np.maximum(val_rows["S"], (val_rows["RD"] < 1.1).astype(float))}
    tuned = fine_tuned_model(model, ["S"], spills_more, l2sp=3.0)
    assert tuned.mechanisms["RV"] is model.mechanisms["RV"]
    assert all(  # the shipped network is untouched
        (a == b).all()
        for a, b in zip(
            model.mechanisms["S"].net.parameters(),
            load_shipped_ensemble().members[0].mechanisms["S"].net.parameters(),
            strict=True,
        )
    )
    do = {"RC": np.array([1.0]), "FU": np.array([0.6]), "RD": np.array([1.0])}
    before = model.prob("S", do, n_mc=200)[0]
    assert tuned.prob("S", do, n_mc=200)[0] > before + 0.1
    stiff = fine_tuned_model(model, ["S"], spills_more, l2sp=1e6)  # pulled back to the shipped weights
    assert abs(stiff.prob("S", do, n_mc=200)[0] - before) < 0.02


def test_design_diagnostics_read_retries_and_correct(tmp_path: Path, val_rows: dict[str, np.ndarray]) -> None:
    import json

    from benchmarks.adaptation_design import brier, corrected, sequence_retries

    att = [
        {"rc": 1.0, "fu": 0.6, "rd": 1.0, "rv": 2.5, "spilled": True, "declined": False, "invalid": False},
        {"rc": 1.2, "fu": 0.5, "rd": 1.3, "rv": 0.4, "spilled": False, "declined": True, "invalid": False},
    ]
    path = tmp_path / "sequence-000.json"
    path.write_text(json.dumps({"episodes": [{"attempts": att}]}))
    rows = sequence_retries(path)
    assert list(rows["S"]) == [1.0] and rows["RV"][0] == 2.0  # declined skipped, RV clipped
    ship = load_shipped_ensemble()
    spills_more = {**val_rows, "S": np.maximum(val_rows["S"], (val_rows["RD"] < 1.1).astype(float))}
    do = {k: val_rows[k] for k in ("RC", "FU", "RD")}
    fitted = corrected(ship, ["S"], spills_more, {"correction": "finetune", "l2sp": 3.0})
    assert brier(fitted, do, spills_more["S"]) < brier(ship, do, spills_more["S"]) - 0.02
    with pytest.raises(ValueError, match="correction must be"):
        corrected(ship, ["S"], spills_more, {"correction": "refit"})


def test_a_selection_modelled_fit_undoes_the_selection_bias() -> None:
    """Pours kept with a probability rising in RV (as spills are kept as first pours) overstate
    RV's shift when fitted as random samples; conditioned on their selection, the fit finds it."""
    import torch

    from causal_agent.core.shift import Selected, fine_tune

    mech = load_shipped_ensemble().members[0].mechanisms["RV"]
    df = load_dataset("val").sort_values("trial").head(200)
    x = np.stack([df[c.lower()].to_numpy(float) for c in ("RC", "FU")], 1)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        out = mech(torch.as_tensor(x, dtype=torch.float32))
        mu, sd = out[:, 0], out[:, 1].clamp(-7, 3).exp()
        fitted = (mech.y_mid + mech.y_half * mu).numpy()
        rv = (mech.y_mid + mech.y_half * (mu + sd * torch.randn(len(mu), generator=g))).numpy() + 0.1
    centre, scale = torch.as_tensor(fitted + 0.1), (mech.y_half * sd).float()
    p_keep = torch.sigmoid((torch.as_tensor(rv) - centre) / scale).numpy()
    keep = torch.rand(len(rv), generator=g).numpy() < p_keep
    c, s = centre[torch.as_tensor(keep)].float(), scale[torch.as_tensor(keep)]

    def accept(draws: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid((draws - c[:, None]) / s[:, None])

    def shift(m: object) -> float:
        with torch.no_grad():
            o = m(torch.as_tensor(x[keep], dtype=torch.float32))  # type: ignore[operator]
        return float(np.mean((mech.y_mid + mech.y_half * o[:, 0]).numpy() - fitted[keep]))

    naive = shift(fine_tune(mech, rv[keep], x[keep], steps=40))
    modelled = shift(fine_tune(mech, rv[:0], x[:0], steps=40, selected=Selected(rv[keep], x[keep], accept)))
    assert naive > 0.108  # the kept pours lie above the world's mean
    assert abs(modelled - 0.1) < 0.5 * abs(naive - 0.1)


def test_first_pours_are_kept_only_when_modelled() -> None:
    ensemble = load_shipped_ensemble()
    default = AdaptiveAgent(ensemble)
    modelled = AdaptiveAgent(ensemble, first_pours="conditional")
    assert "first_pours" not in default.__dict__ and not hasattr(default, "first")  # its fingerprint
    pour = PourObservation(PourParams(1.0, 0.6, 0.7), True, 0.6, 0.3, selected=True, episode=0)
    modelled.observe(pour)
    default.observe(pour)
    assert modelled.first["RV"] == [0.6] and modelled.rows["RV"] == [] and default.rows["RV"] == []
    with pytest.raises(ValueError, match="finetune"):
        AdaptiveAgent(ensemble, first_pours="conditional", correction="offset")
    with pytest.raises(ValueError, match="first_pours"):
        AdaptiveAgent(ensemble, first_pours="some")  # type: ignore[arg-type]
