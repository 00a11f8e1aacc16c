"""The causal agent on the shipped weights (fitted on data/train)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from causal_agent.agents.baselines import (
    BreadthFirstSearch,
    JointGreedy,
    PredictiveGreedy,
    RandomRetry,
    SafeCorner,
)
from causal_agent.agents.causal import AutoCausal, CausalRetryAgent, JointCausal
from pouring_env.adapters import RetryPolicyPredictor, RLRetryPolicy
from pouring_env.envs import PouringSpillEnv
from pouring_env.task import FailedTrial, Proposal, RetryPolicy, is_stochastic

EXAMPLE_1 = FailedTrial(rc=0.70, fu=0.51, rd=0.70, rv=0.72)  # the paper's example 1


@pytest.fixture(scope="module")
def agent() -> CausalRetryAgent:
    return CausalRetryAgent.load()


def test_shipped_weights_load_with_metadata(agent: CausalRetryAgent) -> None:
    assert set(agent.model.variables) == {"RC", "FU", "RD", "RV", "S"}
    assert agent.model.extra["rows"] >= 1000
    assert {("RD", "S"), ("RV", "S")} <= set(agent.model.dag.edges)


def test_narrow_target_is_the_actual_cause_and_a_wider_one_is_proposed(agent: CausalRetryAgent) -> None:
    exp = agent.explain(EXAMPLE_1, variables=("rd",))["rd"]
    assert exp.analysis.is_actual_cause
    assert exp.alternative.value is not None
    assert EXAMPLE_1.rd < exp.alternative.value <= 1.2
    assert exp.alternative.probability is not None and exp.alternative.probability < 0.1
    proposal = agent.propose(EXAMPLE_1, variables=("rd",))
    assert proposal.params == {"rc": 0.70, "fu": 0.51, "rd": exp.alternative.value}
    assert proposal.changed == ("rd",)


def test_overflow_cannot_be_fixed_by_the_rim(agent: CausalRetryAgent) -> None:
    overflow = FailedTrial(rc=0.5, fu=1.0, rd=1.0, rv=1.3)
    proposal = agent.propose(overflow, variables=("rd",))
    assert proposal.params is None and proposal.reason
    fu = agent.propose(overflow, variables=("fu",))
    assert fu.params is not None and fu.params["fu"] < 0.6  # pour less instead


def test_fu_path_tests_both_subsets_of_the_mediator(agent: CausalRetryAgent) -> None:
    exp = agent.explain(EXAMPLE_1, variables=("fu",))["fu"]
    assert exp.analysis.path == ("FU", "RV", "S")
    assert set(exp.analysis.references) == {(), ("RV",)}
    assert exp.analysis.w == ("RC", "RD")


@pytest.mark.parametrize(
    ("trial", "match"),
    [
        (FailedTrial(rc=0.7, fu=math.nan, rd=0.7, rv=0.7), "FU"),
        (FailedTrial(rc=0.7, fu=0.5, rd=1.9, rv=0.7), r"RD.*\[0.5, 1.5\]"),
    ],
)
def test_bad_trials_raise(agent: CausalRetryAgent, trial: FailedTrial, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        agent.explain(trial)


def test_bad_agent_arguments(agent: CausalRetryAgent) -> None:
    with pytest.raises(ValueError, match="variables"):
        agent.explain(EXAMPLE_1, variables=("xx",))
    with pytest.raises(ValueError, match="threshold"):
        CausalRetryAgent(agent.model, threshold=0.0)


def test_extrapolation_is_flagged(agent: CausalRetryAgent) -> None:
    lo = agent.model.support["RD"][0]
    inside = agent.explain(EXAMPLE_1, variables=("rd",))["rd"].analysis
    assert not inside.extrapolated
    if lo > 0.5:  # the training data never reached RD = 0.5 exactly
        edge = FailedTrial(rc=0.7, fu=0.5, rd=0.5, rv=0.7)
        assert agent.explain(edge, variables=("rd",))["rd"].analysis.extrapolated


def test_every_policy_implements_the_interface(agent: CausalRetryAgent) -> None:
    rng = np.random.default_rng(0)
    policies = [
        agent,
        RandomRetry(("rd",)),
        PredictiveGreedy(agent, ("rd",)),
        BreadthFirstSearch(agent),
        AutoCausal(agent),
        AutoCausal(agent, thresholds=(0.05, 0.1)),
        JointCausal(agent, thresholds=(0.05, 0.1), per_variable=4),
        SafeCorner(),
    ]
    for policy in policies:
        assert isinstance(policy, RetryPolicy)
        proposal = policy.propose(EXAMPLE_1, rng)
        assert isinstance(proposal, Proposal)
        if proposal.params is not None:
            assert 0.5 <= proposal.params["rd"] <= 1.5 and proposal.normalized_change(EXAMPLE_1) > 0


def test_agent_acts_in_the_env(agent: CausalRetryAgent) -> None:
    env = PouringSpillEnv(correct=("rd",))
    predictor = RetryPolicyPredictor(CausalRetryAgent(agent.model, variables=("rd",)), correct=("rd",))
    obs, _ = env.reset(seed=0, options={"params": {"rc": 0.7, "fu": 0.51, "rd": 0.7}})
    action, _ = predictor.predict(obs)
    assert action.shape == (1,) and env.action_space.contains(action)
    assert action[0] > 0.7
    obs2, *_ = env.step(action)
    assert obs2[5] == pytest.approx(action[0])
    batch, _ = predictor.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 1)
    # the observation round trip the RL adapter relies on
    back = FailedTrial.from_observation(obs2).to_observation(env.max_retries)
    np.testing.assert_allclose(back, obs2, atol=1e-6)
    assert env.pour_count == 2  # reset + one retry


class _FixedAction:
    """Stands in for a trained SB3 model: always the same scaled action."""

    def __init__(self, action: list[float]) -> None:
        self.action = np.asarray(action, dtype=np.float32)
        self.seen: list[np.ndarray] = []

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        self.seen.append(obs)
        return self.action, None


def test_predictor_policy_maps_scaled_actions_to_ranges() -> None:
    rl = _FixedAction([-1.0, 0.0, 1.0])
    policy = RLRetryPolicy(rl, max_retries=5, training_pours=123)
    assert isinstance(policy, RetryPolicy)
    retry = FailedTrial(
        rc=0.9,
        fu=0.6,
        rd=0.8,
        rv=0.7,
        spilled=True,
        spilled_fraction=0.2,
        original=(1.0, 0.7, 0.9),
        retries_left=3,
    )
    prop = policy.propose(retry, np.random.default_rng(0))
    assert prop.params == pytest.approx({"rc": 0.5, "fu": 0.65, "rd": 1.5})
    obs = rl.seen[-1]
    np.testing.assert_allclose(obs[:3], [1.0, 0.7, 0.9])  # the episode's original, as the env shows
    assert obs[7] == pytest.approx(0.2) and obs[9] == 3
    # an agent trained on RD only keeps RC and FU at the episode's original values
    only_rd = RLRetryPolicy(_FixedAction([0.0]), correct=("rd",))
    prop = only_rd.propose(retry, np.random.default_rng(0))
    assert prop.params == pytest.approx({"rc": 1.0, "fu": 0.7, "rd": 1.0})
    with pytest.raises(TypeError, match="predict"):
        RLRetryPolicy(object())
    # stochasticity is declared by the policy, not guessed from its name
    assert not is_stochastic(policy) and is_stochastic(RLRetryPolicy(rl, deterministic=False))
    assert is_stochastic(RandomRetry(("rd",), name="not-random-by-name"))


def test_auto_threshold_chain_prefers_the_margin(agent: CausalRetryAgent) -> None:
    rng = np.random.default_rng(0)
    chain = AutoCausal(agent, thresholds=(0.03, 0.1))
    plain = AutoCausal(agent)
    for trial in (
        EXAMPLE_1,
        FailedTrial(rc=0.9, fu=0.8, rd=0.8, rv=0.85),
        FailedTrial(rc=1.2, fu=0.95, rd=0.6, rv=0.8),
    ):
        margin = agent.propose(trial, threshold=0.03)
        got = chain.propose(trial, rng)
        assert got.params is not None and got.predicted_spill is not None
        if margin.params is not None:  # a single variable clears the margin: the chain takes it
            assert got == margin
        else:
            assert got.predicted_spill < 0.1
        if got.predicted_spill >= 0.03:  # relaxed only when no 1- or 2-variable retry clears 0.03
            assert got == plain.propose(trial, rng)
    with pytest.raises(ValueError, match="thresholds"):
        AutoCausal(agent, thresholds=(0.0, 0.1))


def test_joint_causal_changes_only_actual_causes_and_least(agent: CausalRetryAgent) -> None:
    rng = np.random.default_rng(0)
    trial = FailedTrial(rc=0.9, fu=0.8, rd=0.8, rv=0.85)
    joint = JointCausal(agent, thresholds=(0.05,), per_variable=6)
    got = joint.propose(trial, rng)
    assert got.params is not None and got.predicted_spill is not None and got.predicted_spill < 0.05
    explained = agent.explain(trial, variables=("rc", "fu", "rd"))
    for v in got.changed:  # each changed value lies in that variable's actual-cause region
        analysis = explained[v].analysis
        assert analysis.is_actual_cause
        assert min(abs(analysis.grid[analysis.actual_cause_mask] - got.params[v])) < 1e-9
    # no candidate combination with a smaller change is predicted under the threshold
    cands = joint._candidates(trial)
    axes = [np.append(cands[v], getattr(trial, v)) for v in cands]
    mesh = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], 1)
    params = {k: np.full(len(mesh), getattr(trial, k)) for k in ("rc", "fu", "rd")}
    for j, v in enumerate(cands):
        params[v] = mesh[:, j]
    p = agent.predict_spill(params)
    change = sum(
        np.abs(params[v] - getattr(trial, v)) / (hi - lo)
        for v, (lo, hi) in {"rc": (0.5, 2.0), "fu": (0.3, 1.0), "rd": (0.5, 1.5)}.items()
    )
    better = (change < got.normalized_change(trial) - 1e-9) & (change > 0)
    assert not np.any(p[better] < 0.05)
    # the ablation searches every variable over its whole range
    assert set(JointGreedy(agent, per_variable=3)._candidates(trial)) == {"rc", "fu", "rd"}
    with pytest.raises(ValueError, match="per_variable"):
        JointCausal(agent, per_variable=1)


def test_stochastic_rl_actions_depend_only_on_the_harness_generator() -> None:
    class Sampler:
        """Samples its action from its own generator, reseeded by set_random_seed (as SB3's)."""

        def __init__(self) -> None:
            self.gen = np.random.default_rng(12345)

        def set_random_seed(self, seed: int) -> None:
            self.gen = np.random.default_rng(seed)

        def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
            return (np.zeros(3) if deterministic else self.gen.uniform(-1, 1, 3)), None

    trial = FailedTrial(rc=1.0, fu=0.6, rd=0.7, rv=0.6)
    policy = RLRetryPolicy(Sampler(), deterministic=False)
    a = policy.propose(trial, np.random.default_rng(7)).params
    policy.propose(trial, np.random.default_rng(8))  # other draws in between change nothing
    b = policy.propose(trial, np.random.default_rng(7)).params
    c = policy.propose(trial, np.random.default_rng(9)).params
    assert a == b and a != c
    mean = RLRetryPolicy(Sampler()).propose(trial, np.random.default_rng(7)).params
    assert mean == pytest.approx({"rc": 1.25, "fu": 0.65, "rd": 1.0})  # deterministic: range middles
