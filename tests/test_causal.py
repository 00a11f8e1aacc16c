"""Causal discovery, estimators, interventional queries and actual causation on a known SCM.

The SCM (probit link so interventional probabilities are analytic):
    A ~ N(0.5, 0.15), D ~ N(0.5, 0.15), M = A + N(0, 0.1), Y ~ Bernoulli(Phi((M + D - 1) / s))
so P(Y | do(D = d)) = Phi((0.5 + d - 1) / sqrt(s^2 + 0.15^2 + 0.1^2)), and likewise for A.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from causal_agent.core.actual_causation import (
    analyse_path,
    available_values_selector,
    directed_paths,
    select_alternative,
)
from causal_agent.core.discovery import DegenerateGaussianLRT, bootstrap_edges, dag_from_frequencies, run_pc
from causal_agent.core.mechanisms import TrainConfig
from causal_agent.core.model import CausalModel, ModelFileError
from causal_agent.core.variables import Variable

S_NOISE = 0.15
VARS = {
    "A": Variable("A", "continuous", -0.5, 1.5),
    "D": Variable("D", "continuous", -0.5, 1.5),
    "M": Variable("M", "continuous", -1.0, 2.0),
    "Y": Variable("Y", "binary", 0.0, 1.0),
}


def scm_sample(n: int, rng: np.random.Generator) -> pd.DataFrame:
    a = rng.normal(0.5, 0.15, n)
    d = rng.normal(0.5, 0.15, n)
    m = a + rng.normal(0, 0.1, n)
    y = (rng.random(n) < norm.cdf((m + d - 1) / S_NOISE)).astype(float)
    return pd.DataFrame({"A": a, "D": d, "M": m, "Y": y})


def scm_dag() -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_edges_from([("A", "M"), ("M", "Y"), ("D", "Y")])
    return g


@pytest.fixture(scope="module")
def data() -> pd.DataFrame:
    return scm_sample(6000, np.random.default_rng(0))


@pytest.fixture(scope="module")
def model(data: pd.DataFrame) -> CausalModel:
    return CausalModel(scm_dag(), VARS).fit(data, seed=0)


def test_dg_lrt_is_partial_correlation_lrt_for_single_columns(data: pd.DataFrame) -> None:
    arr = data[["A", "D", "M", "Y"]].to_numpy()
    test = DegenerateGaussianLRT(arr, discrete=[3])
    # A and D are independent; A and Y are dependent; A _||_ Y | M holds in the SCM
    assert test(0, 1, []) > 0.01
    assert test(0, 3, []) < 1e-6
    r = np.corrcoef(arr[:, 0], arr[:, 2])[0, 1]
    from scipy.stats import chi2

    assert test(0, 2, []) == pytest.approx(chi2.sf(-len(arr) * np.log(1 - r**2), 1))


def test_pc_recovers_collider_structure() -> None:
    rng = np.random.default_rng(1)
    n = 4000
    a, b = rng.normal(size=n), rng.normal(size=n)
    c = a + b + 0.5 * rng.normal(size=n)  # collider: orientable without background knowledge
    y = (c + 0.5 * rng.normal(size=n) > 0).astype(float)
    df = pd.DataFrame({"A": a, "B": b, "C": c, "Y": y})
    edges = run_pc(df, discrete=["Y"])
    assert edges[("A", "C")] == "->" and edges[("B", "C")] == "->"
    assert edges[("C", "Y")] == "->"
    assert edges[("A", "B")] == "none" and edges[("A", "Y")] == "none"
    freqs = bootstrap_edges(df, resamples=8, discrete=["Y"], workers=1, progress=False, seed=3)
    np.testing.assert_allclose(freqs.sum(axis=1), 1.0)
    dag = dag_from_frequencies(freqs)
    assert set(dag.edges) == {("A", "C"), ("B", "C"), ("C", "Y")}


def test_tiers_forbid_edges_against_time(data: pd.DataFrame) -> None:
    edges = run_pc(data, discrete=["Y"], tiers=(("A", "D"), ("M",), ("Y",)))
    assert edges[("A", "M")] == "->"
    assert edges[("M", "Y")] == "->" and edges[("D", "Y")] == "->"


def test_interventional_probabilities_match_analytic(model: CausalModel) -> None:
    grid = np.linspace(0.3, 0.7, 7)  # well inside the data: the tails are sparse, the networks extrapolate
    scale_d = np.sqrt(S_NOISE**2 + 0.15**2 + 0.1**2)
    scale_a = np.sqrt(S_NOISE**2 + 0.1**2 + 0.15**2)
    np.testing.assert_allclose(
        model.prob("Y", {"D": grid}, n_mc=4000), norm.cdf((grid - 0.5) / scale_d), atol=0.05
    )
    np.testing.assert_allclose(
        model.prob("Y", {"A": grid}, n_mc=4000), norm.cdf((grid - 0.5) / scale_a), atol=0.05
    )
    # do(M, D): no sampling, the mechanism itself
    exact = norm.cdf((0.6 + grid - 1) / S_NOISE)
    np.testing.assert_allclose(model.prob("Y", {"M": 0.6, "D": grid}), exact, atol=0.06)


def test_queries_are_vectorized_and_reproducible(model: CausalModel) -> None:
    grid = np.linspace(0.0, 1.0, 50)
    batch = model.prob("Y", {"A": grid}, n_mc=500, seed=4)
    single = np.array([model.prob("Y", {"A": g}, n_mc=500, seed=4)[0] for g in grid[:3]])
    assert batch.shape == (50,)
    np.testing.assert_allclose(batch[:3], single, atol=1e-6)
    np.testing.assert_array_equal(batch, model.prob("Y", {"A": grid}, n_mc=500, seed=4))


def test_bad_queries_raise(model: CausalModel) -> None:
    with pytest.raises(ValueError, match="unknown variable"):
        model.prob("Y", {"Q": 1.0})
    with pytest.raises(ValueError, match="NaN"):
        model.prob("Y", {"A": np.nan})
    with pytest.raises(ValueError, match=r"outside its valid range \[-0.5, 1.5\]"):
        model.prob("Y", {"A": 3.0})
    with pytest.raises(ValueError, match="common length"):
        model.prob("Y", {"A": [0.1, 0.2], "D": [0.1, 0.2, 0.3]})
    assert model.extrapolation({"A": 1.45}) == {"A": True}
    assert model.extrapolation({"A": 0.5}) == {"A": False}


def test_actual_causation_region_matches_the_scm(model: CausalModel) -> None:
    actual = {"A": 0.7, "M": 0.75, "D": 0.6}  # Y = 1 observed
    paths = directed_paths(model.dag, "D", "Y")
    assert paths == [("D", "Y")]
    analysis = analyse_path(model, actual, "D", "Y", ("D", "Y"), n_mc=4000)
    assert analysis.w == ("A", "M") and analysis.z == ()
    # P(Y | m, d') increases in d', so raising holds exactly for d' < d
    below = analysis.grid < actual["D"] - 0.02
    above = analysis.grid > actual["D"] + 0.02
    assert analysis.raising[below].all() and not analysis.raising[above].any()
    alt = select_alternative(analysis, threshold=0.2)
    # analytic: Phi((0.75 + d' - 1) / s) < 0.2  <=>  d' < 0.25 + s * Phi^-1(0.2)
    expected = 0.25 + S_NOISE * norm.ppf(0.2)
    assert alt.value is not None and alt.value == pytest.approx(expected, abs=0.05)
    assert alt.probability is not None and alt.probability < 0.2


def test_mediated_path_tests_every_subset(model: CausalModel) -> None:
    actual = {"A": 0.7, "M": 0.75, "D": 0.6}
    analysis = analyse_path(model, actual, "A", "Y", ("A", "M", "Y"), n_mc=4000)
    assert set(analysis.references) == {(), ("M",)}
    assert analysis.reference == min(analysis.references.values())
    none = select_alternative(analysis, threshold=0.001)
    assert none.value is None and "no value" in none.reason
    pick = select_alternative(analysis, threshold=0.5, selector=available_values_selector([0.0, 0.3]))
    assert pick.value is not None and pick.value == pytest.approx(0.3, abs=0.02)


def test_no_raising_gives_reason(model: CausalModel) -> None:
    actual = {"A": 0.5, "M": 0.5, "D": -0.4}  # already as low as D goes
    analysis = analyse_path(model, actual, "D", "Y", ("D", "Y"))
    alt = select_alternative(analysis, threshold=0.5)
    assert alt.value is None and ("already below" in alt.reason or "no raising" in alt.reason)


def test_mixture_family_fits_two_modes_better(data: pd.DataFrame) -> None:
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 1, 4000)
    # given x, y sits near 0 or near 1 (probability x): two modes no single Gaussian can fit
    y = (rng.uniform(0, 1, 4000) < x).astype(float) + rng.normal(0, 0.03, 4000)
    df = pd.DataFrame({"X": x, "Y2": y})
    g = nx.DiGraph([("X", "Y2")])
    v = {"X": Variable("X", "continuous", 0, 1), "Y2": Variable("Y2", "continuous", -0.5, 1.5)}
    gauss = CausalModel(g, v).fit(df.iloc[:3000], seed=0)
    mix = CausalModel(g, v, {"Y2": "mixture"}).fit(df.iloc[:3000], seed=0)
    held = df.iloc[3000:]
    assert mix.log_likelihood(held)["Y2"] > gauss.log_likelihood(held)["Y2"] + 0.5


def test_save_load_roundtrip_and_corruption(model: CausalModel, tmp_path) -> None:
    path = model.save(tmp_path / "m.pt")
    loaded = CausalModel.load(path, expect_variables=VARS)
    grid = np.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(loaded.prob("Y", {"D": grid}, seed=1), model.prob("Y", {"D": grid}, seed=1))
    with pytest.raises(ModelFileError, match="fitted for variables"):
        CausalModel.load(path, expect_variables={**VARS, "A": Variable("A", "continuous", 0, 9)})
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2 : len(raw) // 2 + 64] = b"\x00" * 64
    bad = tmp_path / "bad.pt"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError):
        CausalModel.load(bad)
    with pytest.raises(ModelFileError, match="no model file"):
        CausalModel.load(tmp_path / "missing.pt")


def test_training_is_seeded(data: pd.DataFrame) -> None:
    cfg = TrainConfig(max_epochs=5)
    a = CausalModel(scm_dag(), VARS, config=cfg).fit(data.iloc[:1000], seed=3)
    b = CausalModel(scm_dag(), VARS, config=cfg).fit(data.iloc[:1000], seed=3)
    np.testing.assert_array_equal(a.prob("Y", {"D": [0.3, 0.6]}), b.prob("Y", {"D": [0.3, 0.6]}))
