"""The black-box planner: greedy-v2's planning on a model of P(S | RC, FU, RD) without the DAG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from causal_agent.agents.blackbox import BlackBoxEnsemble, BlackBoxPlanner, calibration
from causal_agent.policies import parse_policy_name
from pouring_env.params import PARAM_RANGES
from pouring_env.task import FailedTrial, PastPour


def _pours(n: int = 400, seed: int = 0) -> pd.DataFrame:
    """Synthetic pours whose spill depends on FU only: full sources spill."""
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({v: rng.uniform(*PARAM_RANGES[v], n) for v in ("rc", "fu", "rd")})
    df["spilled"] = rng.random(n) < np.where(df["fu"] > 0.7, 0.9, 0.05)
    return df


@pytest.mark.parametrize("family", ["gbm", "mlp"])
def test_the_members_learn_the_spill_probability(family: str) -> None:
    model = BlackBoxEnsemble(family, members=2, seed=0).fit(_pours())  # type: ignore[arg-type]
    p = model.predict([1.0, 1.0], [0.4, 0.95], [1.0, 1.0])
    assert p.shape == (2, 2) and ((0 < p) & (p < 1)).all()
    assert (p[:, 1] > p[:, 0] + 0.4).all()  # full sources spill, in every member
    table = model.table(points=5)
    assert table.probs.shape == (2, 5, 5, 5)
    assert model.extra["rows"] == 400


def test_the_planner_moves_away_from_spills_and_learns_from_them(tmp_path) -> None:  # type: ignore[no-untyped-def]
    model = BlackBoxEnsemble("gbm", members=3, seed=0).fit(_pours())
    path = tmp_path / "bb.pt"
    model.save(path)
    again = BlackBoxEnsemble.load(path)
    assert np.allclose(again.predict([1.0], [0.9], [1.0]), model.predict([1.0], [0.9], [1.0]))
    agent = BlackBoxPlanner(again, points=9, name="bb")
    trial = FailedTrial(rc=1.0, fu=0.95, rd=1.0, rv=0.9, spilled=True)
    prop = agent.propose(trial, np.random.default_rng(0))
    at_first = float(again.predict([1.0], [0.95], [1.0]).mean())
    assert prop.params is not None and prop.changed  # it changes something
    assert prop.predicted_spill is not None and prop.predicted_spill < at_first - 0.3  # to a safer pour
    w0 = agent.weights(trial)
    spilled_again = FailedTrial(
        rc=1.0,
        fu=0.5,
        rd=1.0,
        rv=0.6,
        spilled=True,
        original=(1.0, 0.95, 1.0),
        history=(PastPour(1.0, 0.95, 1.0, 0.9, True),),
    )
    assert not np.allclose(agent.weights(spilled_again), w0)  # a spill where members disagree moves them
    with pytest.raises(ValueError, match="actual_causation must be False"):
        BlackBoxPlanner(model, actual_causation=True)


def test_calibration_scores() -> None:
    y = np.array([1, 0, 1, 0], dtype=bool)
    assert calibration(y.astype(float), y) == {"brier": 0.0, "ece": 0.0, "n": 4}
    half = calibration(np.full(4, 0.5), y)
    assert half["brier"] == pytest.approx(0.25) and half["ece"] == pytest.approx(0.0)
    assert calibration(np.full(4, 0.9), y)["ece"] == pytest.approx(0.4)
    with pytest.raises(ValueError, match="of one shape"):
        calibration([0.1], [True, False])


def test_names_parse_with_their_budget() -> None:
    spec = parse_policy_name("blackbox-gbm~300")
    assert (spec.kind, spec.rows) == ("blackbox-gbm", 300)
    assert parse_policy_name("blackbox-mlp").rows is None
    with pytest.raises(ValueError, match="did you mean blackbox-gbm"):
        parse_policy_name("blackbox-gmb")
    with pytest.raises(ValueError, match="family must be one of"):
        BlackBoxEnsemble("forest")  # type: ignore[arg-type]


def test_a_cached_model_is_refused_for_other_training_pours(tmp_path: Path) -> None:
    """The cache's file name holds the budget, not the data: a model cached from one training
    set is handed out again for the same pours by any name, and refused for other pours."""
    from causal_agent.policies import Context, blackbox_model, pours_id
    from pouring_env.paths import data_root

    shipped = Context(models_dir=tmp_path)
    model = blackbox_model("gbm", 30, shipped)
    assert (
        model.extra["pours"] == pours_id("train") == {"config_hash": "4fa8789008b4d727", "seed": 1, "n": 6000}
    )
    cache = tmp_path / "blackbox_gbm_30rows.pt"
    written = cache.stat().st_mtime_ns
    again = blackbox_model("gbm", 30, Context(models_dir=tmp_path, train_data=data_root() / "train"))
    assert again.extra == model.extra and cache.stat().st_mtime_ns == written  # read, not refitted
    with pytest.raises(ValueError, match=r"fitted on other pours .* train_data=val"):
        blackbox_model("gbm", 30, Context(models_dir=tmp_path, train_data="val"))
