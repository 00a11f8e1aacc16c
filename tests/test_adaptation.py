"""The ``observe`` hook and sequences of episodes (``pouring_env.adaptation``), on a toy policy."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import pouring_env  # noqa: F401  (registers the envs)
from pouring_env.adaptation import (
    Adaptive,
    PourObservation,
    draw_sequence,
    observe,
    read_history,
    read_sequence,
    run_sequence,
    run_sequences,
    sequence_path,
)
from pouring_env.baselines import RepeatUnchanged
from pouring_env.dataset import load_dataset
from pouring_env.params import PourParams
from pouring_env.paths import data_root
from pouring_env.sim.pour import SimConfig
from pouring_env.suites import Scenario
from pouring_env.task import FailedTrial, Proposal

FAST = SimConfig(max_sim_time_s=0.4)  # pours cut short: nothing leaves the source, nothing spills
POOL = [Scenario(t, PourParams(0.8, 0.9, 0.7), 0.3, 0.2) for t in range(5)]


class Counting:
    """A toy adaptive policy: repeats the pour and keeps what it observed."""

    name = "counting"

    def __init__(self) -> None:
        self.seen: list[PourObservation] = []
        self.history: list[int] = []  # pours seen at each episode's start: written with a sequence

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.change(trial, reason=f"after {len(self.seen)} pours")

    def observe(self, pour: PourObservation) -> None:
        if pour.selected:
            self.history.append(len(self.seen))
        self.seen.append(pour)


def test_the_hook_sees_every_pour_in_order_first_pours_marked_selected() -> None:
    policy = Counting()
    assert isinstance(policy, Adaptive) and not isinstance(RepeatUnchanged(), Adaptive)
    scenarios = draw_sequence(POOL, 0, 3)
    episodes = run_sequence(policy, scenarios, FAST, max_retries=2)
    assert [ep.trial for ep in episodes] == [sc.trial for sc in scenarios]
    # nothing spills in the cut-short pours: each episode is its first pour and one clean retry
    assert [(o.episode, o.attempt, o.selected, o.spilled) for o in policy.seen] == [
        (k, a, a == 0, a == 0) for k in range(3) for a in (0, 1)
    ]
    assert episodes[2].attempts[0].reason == "after 5 pours"  # it proposed after seeing 5
    assert not observe(RepeatUnchanged(), policy.seen[0])  # a frozen policy has no hook


def test_sequences_share_scenarios_and_resume(tmp_path: Path) -> None:
    a, b = draw_sequence(POOL, 1, 4), draw_sequence(POOL, 1, 4, tag=1)
    assert a == draw_sequence(POOL, 1, 4) and len({s.trial for s in a}) == 4 and a != b
    with pytest.raises(ValueError, match=r"n_episodes must be in \[1, 5\]"):
        draw_sequence(POOL, 0, 6)
    factories = {"counting": Counting, "repeat": RepeatUnchanged}
    out = run_sequences(factories, POOL, [0, 1], FAST, tmp_path, n_episodes=2, max_retries=1, progress=False)
    assert {k: len(v) for k, v in out.items()} == {"counting": 2, "repeat": 2}
    assert out["counting"] == out["repeat"]  # the same pours: both repeat them (common random numbers)
    written = sequence_path(tmp_path, "repeat", 1).stat().st_mtime_ns
    again = run_sequences(
        factories, POOL, [0, 1], FAST, tmp_path, n_episodes=2, max_retries=1, progress=False
    )
    assert again == out and sequence_path(tmp_path, "repeat", 1).stat().st_mtime_ns == written
    assert read_history(sequence_path(tmp_path, "counting", 1)) == [0, 2]
    assert read_history(sequence_path(tmp_path, "repeat", 1)) is None  # a frozen policy keeps none


def test_a_sequence_runs_with_its_own_harness_seed_and_refuses_another(tmp_path: Path) -> None:
    """Another study's sequences get other retry marbles (``seed``); a finished sequence is never
    taken for one of another seed."""
    from pouring_env.evaluation import retry_seed

    factories = {"counting": Counting, "repeat": RepeatUnchanged}
    run_sequences(factories, POOL, [0], FAST, tmp_path / "a", n_episodes=2, max_retries=1, progress=False)
    run_sequences(
        factories, POOL, [0], FAST, tmp_path / "b", n_episodes=2, max_retries=1, progress=False, seed=7
    )
    for name in factories:
        a, b = (json.loads(sequence_path(tmp_path / d, name, 0).read_text()) for d in ("a", "b"))
        assert (a["seed"], b["seed"]) == (0, 7)
        for ea, eb in zip(a["episodes"], b["episodes"], strict=True):
            assert ea["trial"] == eb["trial"]  # the same scenarios, other marbles
            assert [r["seed"] for r in ea["attempts"]] == [0] and [r["seed"] for r in eb["attempts"]] == [7]
            assert retry_seed(ea["trial"], 0, 1) != retry_seed(eb["trial"], 7, 1)
    with pytest.raises(ValueError, match="another harness seed than 7"):
        run_sequences(
            factories, POOL, [0], FAST, tmp_path / "a", n_episodes=2, max_retries=1, progress=False, seed=7
        )


class Widen:
    """A toy frozen policy: widens the rim by 0.1 on every retry."""

    name = "widen"

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.change(trial, rd=trial.rd + 0.1)


class Decline:
    """A toy policy that never retries (as ``give-up``)."""

    name = "decline"

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.none("declines")


def test_the_return_decomposes_into_the_rewards_terms(tmp_path: Path) -> None:
    from benchmarks.adaptation.summary import decomposition_markdown, return_decomposition
    from pouring_env.params import PARAM_RANGES

    run_sequences({"widen": Widen}, POOL, [0, 1], FAST, tmp_path, n_episodes=3, max_retries=2, progress=False)
    originals = {sc.trial: sc.params for sc in POOL}
    d = return_decomposition(tmp_path, "widen", [0, 1], originals, first=1)
    step = 0.1 / (PARAM_RANGES["rd"][1] - PARAM_RANGES["rd"][0])
    # nothing spills in the cut-short pours: one clean retry per episode, D = its rim's change
    assert d["clean"] == 1.0 and abs(d["pour_cost"] - 0.1) < 1e-12
    assert abs(d["change_cost"] - 0.5 * step) < 1e-9
    assert abs(d["return"] - (1.0 - 0.5 * step - 0.1)) < 1e-9
    assert abs(d["return"] - (d["clean"] - d["change_cost"] - d["pour_cost"])) < 1e-12
    moves = d["first_retry_change"]
    assert abs(moves["rd"] - step) < 1e-9 and moves["rc"] == moves["fu"] == 0.0
    # a policy that pays 0.05 more change cost: its regret's share is the change cost's, +0.050
    costly = {**d, "change_cost": d["change_cost"] + 0.05, "return": d["return"] - 0.05}
    table = decomposition_markdown({"w": {"upper": "u", "decomposition": {"u": d, "costly": costly}}})
    row = next(line for line in table.splitlines() if "| costly |" in line).split(" | ")
    assert row[2].endswith("(+0.050)") and row[3].endswith("(+0.000)") and row[4].endswith("(+0.050)")
    # a policy that never pours pulls no lever: None (valid JSON, equal to itself), "-" in the table
    run_sequences(
        {"decline": Decline}, POOL, [0], FAST, tmp_path, n_episodes=2, max_retries=2, progress=False
    )
    none = return_decomposition(tmp_path, "decline", [0], originals, first=0)
    assert none["return"] == none["clean"] == none["pour_cost"] == 0.0
    assert none["first_retry_change"] == {"rc": None, "fu": None, "rd": None}
    assert json.loads(json.dumps(none, allow_nan=False)) == none
    table = decomposition_markdown({"w": {"upper": None, "decomposition": {"decline": none}}})
    assert table.rstrip().endswith("| - | - | - |")


def test_sequences_run_side_by_side_in_spawned_workers(tmp_path: Path) -> None:
    serial = run_sequences(
        {"counting": Counting}, POOL, [0, 1], FAST, tmp_path / "a", 2, 0, 1, progress=False
    )
    parallel = run_sequences(
        {"counting": Counting}, POOL, [0, 1], FAST, tmp_path / "b", 2, 0, 1, workers=2, progress=False
    )
    assert parallel == serial
    assert read_history(sequence_path(tmp_path / "b", "counting", 1)) == [0, 2]


def test_a_frozen_policy_pours_each_distinct_scenario_once(tmp_path: Path) -> None:
    indices = list(range(4))
    trials = [[sc.trial for sc in draw_sequence(POOL, i, 3)] for i in indices]
    distinct = {t for seq in trials for t in seq}
    assert len(distinct) < sum(map(len, trials))  # the sequences share scenarios
    factories = {"counting": Counting, "repeat": RepeatUnchanged}
    out = run_sequences(factories, POOL, indices, FAST, tmp_path, n_episodes=3, max_retries=1, progress=False)
    poured = (tmp_path / "repeat" / "episodes.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["trial"] for line in poured) == sorted(distinct)
    episodes = {i: read_sequence(sequence_path(tmp_path, "repeat", i)) for i in indices}
    assert [[e["trial"] for e in episodes[i]] for i in indices] == trials
    adaptive = {i: read_sequence(sequence_path(tmp_path, "counting", i)) for i in indices}
    for i in indices:  # the adaptive policy poured its own, with the same marbles
        for mine, frozen in zip(adaptive[i], episodes[i], strict=True):
            assert mine["attempts"][0]["rv"] == frozen["attempts"][0]["rv"]
    assert out["counting"] == out["repeat"]
    # another run sharing the frozen policy's records pours nothing new, and gets the same episodes
    shared = tmp_path / "repeat" / "episodes.jsonl"
    again = run_sequences(
        {"repeat": RepeatUnchanged},
        POOL,
        indices,
        FAST,
        tmp_path / "other",
        3,
        0,
        1,
        progress=False,
        records=shared,
    )
    assert again["repeat"] == out["repeat"] and len(shared.read_text().splitlines()) == len(poured)


def test_env_users_call_the_same_hook() -> None:
    env = gym.make("PouringSpill-v1", sim_config=FAST, simulated_resets=True, only_spill=False)
    policy = Counting()
    _, info = env.reset(seed=0, options={"params": {"rc": 1.0, "fu": 0.5, "rd": 1.0}})
    observe(policy, PourObservation.from_info(info))
    _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    observe(policy, PourObservation.from_info(info))
    first, retry = policy.seen
    assert first.selected and first.params == PourParams(1.0, 0.5, 1.0)
    assert not retry.selected and np.allclose(retry.params.as_array(), [1.25, 0.65, 1.0])


def test_the_summary_splits_phases_pairs_and_measures_regret() -> None:
    from benchmarks.adaptation.summary import adaptation_markdown, adaptation_summary

    rng = np.random.default_rng(0)
    n_seq, n_ep = 20, 30
    noise = rng.normal(0, 0.05, (n_seq, n_ep))
    ramp = np.clip(0.3 + 0.04 * np.arange(n_ep), 0, 0.7)
    returns = {"frozen": 0.3 + noise, "upper": 0.7 + noise, "adaptive": ramp + noise}
    out = adaptation_summary(returns, "frozen", "upper", resamples=1000)
    assert out["early"] == 10 and out["episodes"] == n_ep
    late = out["policies"]["adaptive"]["episodes 11-30"]
    early = out["policies"]["adaptive"]["episodes 1-10"]
    assert late["minus_frozen"]["ci"][0] > 0.3 and abs(late["regret"]["mean"]) < 0.02
    assert early["regret"]["mean"] > 0.15 and early["regret"]["ci"][0] > 0  # it learned, later
    assert out["policies"]["upper"]["episodes 11-30"]["regret"]["ci"] == [0.0, 0.0]  # itself
    rows = {
        line.split(" | ")[1]: line.split(" | ") for line in adaptation_markdown({"w": out}).splitlines()[2:]
    }
    assert rows["frozen"][4] == "-" and rows["upper"][5] == "-"  # no zero-width interval shown
    assert rows["adaptive"][4].startswith("+0.") and rows["adaptive"][5] != "-"
    with pytest.raises(ValueError, match="same sequences"):
        adaptation_summary({**returns, "short": returns["frozen"][:5]}, "frozen", "upper")
    with pytest.raises(ValueError, match="must be among"):
        adaptation_summary(returns, "frozen", "oracle")
    with pytest.raises(ValueError, match=">= 2 sequences"):
        adaptation_summary({k: v[:1] for k, v in returns.items()}, "frozen", "upper")


def test_the_target_needs_every_world_close_to_the_upper_bound_and_above_the_frozen() -> None:
    from benchmarks.adaptation.summary import (
        adaptation_summary,
        adaptation_target,
        pairs_markdown,
        target_markdown,
    )

    rng = np.random.default_rng(1)
    noise = rng.normal(0, 0.05, (20, 30))

    def world(adaptive: float) -> dict[str, Any]:
        returns = {"frozen": 0.3 + noise, "upper": 0.7 + noise, "adaptive": adaptive + noise}
        return adaptation_summary(returns, "frozen", "upper", resamples=1000)

    close, short, useless = world(0.68), world(0.6), world(0.3)
    # a pair is the same paired difference as the one against the frozen policy, from the same resamples
    returns = {"frozen": 0.3 + noise, "upper": 0.7 + noise, "adaptive": 0.5 + noise[::-1]}
    paired = adaptation_summary(returns, "frozen", "upper", resamples=1000, pairs=[("adaptive", "frozen")])
    late = paired["pairs"]["adaptive - frozen"]["episodes 11-30"]
    assert (
        late == paired["policies"]["adaptive"]["episodes 11-30"]["minus_frozen"]
        and late["ci"][0] < 0.2 < late["ci"][1]
    )
    with pytest.raises(ValueError, match="pair"):
        adaptation_summary(returns, "frozen", "upper", pairs=[("adaptive", "oracle")])
    assert (
        "| w | adaptive - frozen | " in pairs_markdown({"w": paired}) and pairs_markdown({"w": close}) == ""
    )
    assert adaptation_target({"a": close, "b": close}, "adaptive")["met"]
    missed = adaptation_target({"a": close, "b": short}, "adaptive")
    assert not missed["met"] and missed["worlds"]["a"]["met"]
    b = missed["worlds"]["b"]
    assert not b["within"] and b["above_frozen"] and abs(b["regret"] - 0.1) < 1e-9
    assert not adaptation_target({"a": useless}, "adaptive", width=1.0)["worlds"]["a"]["above_frozen"]
    text = target_markdown(missed, "frozen", "upper")
    assert "not met" in text and "| b | +0.100" in text
    # a stage still running: a world met so far is not the target met
    partial = adaptation_target({"a": close}, "adaptive", worlds=["a", "b"])
    assert partial["met"] is None and partial["pending"] == ["b"] and partial["worlds"]["a"]["met"]
    assert "undecided until b finishes" in target_markdown(partial, "frozen", "upper")
    with pytest.raises(ValueError, match="upper bound"):
        adaptation_target({"a": close}, "oracle")


def test_the_v2_targets_read_each_world_by_its_kind() -> None:
    """Designed worlds: regret at most 0.02; held-out: 0.05; no-harm: the paired interval against
    the frozen agent no lower than -0.01 (a loss within noise passes, a clear one fails)."""
    from benchmarks.adaptation.summary import adaptation_summary, v2_target, v2_target_markdown

    rng = np.random.default_rng(2)
    noise = rng.normal(0, 0.05, (20, 30))
    jitter = rng.normal(0, 0.002, (20, 30))

    def world(adaptive: float, frozen: float = 0.3, own: np.ndarray = jitter) -> dict[str, Any]:
        returns = {"frozen": frozen + noise, "upper": 0.7 + noise, "adaptive": adaptive + noise + own}
        return adaptation_summary(returns, "frozen", "upper", resamples=1000)

    summaries = {
        "lip-back": world(0.69),  # regret 0.01: met
        "sticky": world(0.67),  # 0.03: not met at 0.02
        "bouncy": world(0.67),  # 0.03: met at 0.05
        "shipped": world(0.695, frozen=0.7),  # a loss of 0.005, tight interval: met
        "fast-tilt": world(0.65, frozen=0.7),  # a loss of 0.05: not met
    }
    t = v2_target(summaries, "adaptive", worlds=[*summaries, "lip-high"])
    met = {w: r["met"] for w, r in t["worlds"].items()}
    assert met == {"lip-back": True, "sticky": False, "bouncy": True, "shipped": True, "fast-tilt": False}
    assert t["pending"] == ["lip-high"] and t["met"] is None
    assert not v2_target(summaries, "adaptive")["met"]
    text = v2_target_markdown(t, "frozen", "upper")
    assert (
        "| sticky | designed | regret <= 0.02 | **not met** |" in text and "| lip-high | | | pending" in text
    )
    with pytest.raises(ValueError, match="no v2 target"):
        v2_target({"mars": summaries["sticky"]}, "adaptive")


def test_the_v2_stages_keep_design_and_final_apart() -> None:
    from benchmarks.adaptation import STAGES, Adaptation, run_adaptation
    from pouring_env.worlds import HELD_OUT

    design, final = STAGES["design-v2"], STAGES["final-v2"]
    assert design.seed == 0 and final.seed != 0 and final.own_records and not design.own_records
    assert final.split == "final" and design.split == "val"
    assert len({spec.tag for spec in STAGES.values()}) == len(STAGES)  # every stage its own draws
    with pytest.raises(ValueError, match="design worlds only"):
        run_adaptation(Adaptation(stage="design-v2", worlds=(HELD_OUT[0],)))
    with pytest.raises(ValueError, match="stage must be one of"):
        run_adaptation(Adaptation(stage="test"))  # type: ignore[arg-type]


def test_pools_only_simulates_the_pools_and_runs_no_sequence(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """final-v2's pools run ahead of the design's choice and the RL run (neither is needed)."""
    import benchmarks.adaptation as adaptation
    from benchmarks.adaptation import UPPER, Adaptation, run_adaptation

    simulated, fitted = [], []
    monkeypatch.setattr(
        adaptation, "simulate_world", lambda root, w, split, workers: simulated.append((w, split))
    )
    monkeypatch.setattr(adaptation, "make_policy", lambda name, context: fitted.append(name))

    def no_sequences(*args: object, **kwargs: object) -> None:
        raise AssertionError("pools_only ran a sequence")

    monkeypatch.setattr(adaptation, "run_sequences", no_sequences)
    monkeypatch.setattr(adaptation, "final_v2_rl_rows", no_sequences)  # the RL run is not asked for
    args = Adaptation(
        stage="final-v2", worlds=("lip-high", "sticky"), pools_only=True, root=tmp_path, out=tmp_path
    )
    assert run_adaptation(args) == {}
    assert simulated == [
        ("lip-high", "final"),
        ("lip-high", "train"),
        ("sticky", "final"),
        ("sticky", "train"),
    ]
    assert fitted == [UPPER, UPPER]
    assert not (tmp_path / "final-v2.json").exists()
    with pytest.raises(ValueError, match="--pools-only is for the v2 stages"):
        run_adaptation(Adaptation(stage="final", pools_only=True))


def test_a_post_hoc_final_v2_run_can_leave_the_rl_rows_out(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """``--no-rl``: final-v2's pools and seeds for other policies only; the RL run is not asked for."""
    import benchmarks.adaptation as adaptation
    from benchmarks.adaptation import Adaptation, run_adaptation

    ran: list[list[str]] = []

    class Stop(Exception):
        pass

    def first_world(factories: dict[str, object], *args: object, **kwargs: object) -> None:
        ran.append(list(factories))
        raise Stop

    def no_rl() -> None:
        raise AssertionError("--no-rl asked for the RL rows")

    monkeypatch.setattr(adaptation, "simulate_world", lambda root, w, split, workers: None)
    monkeypatch.setattr(adaptation, "make_policy", lambda name, context: name)
    monkeypatch.setattr(adaptation, "stage_pool", lambda root, w, split: [])
    monkeypatch.setattr(adaptation, "run_sequences", first_world)
    monkeypatch.setattr(adaptation, "final_v2_rl_rows", no_rl)
    policies = ("greedy-v2", "adaptive-v2-d6", "give-up", "greedy-v2~2000")
    args = Adaptation(
        stage="final-v2", worlds=("lip-back-2cm",), policies=policies, no_rl=True, root=tmp_path, out=tmp_path
    )
    with pytest.raises(Stop):
        run_adaptation(args)
    assert ran == [list(policies)]


def test_every_design_world_has_its_design_pool() -> None:
    """The design pool of each design world: the spills of its val-like pours, trials 0-999 (the
    shipped world's are data/val's own, nothing simulated)."""
    from benchmarks.adaptation import stage_pool
    from benchmarks.world_shift import VAL_POURS
    from pouring_env.worlds import DESIGN_WORLDS, SHIPPED

    root = data_root() / "worlds"
    for w in DESIGN_WORLDS:
        pool = stage_pool(root, w, "val")
        assert 100 < len(pool) < VAL_POURS and max(sc.trial for sc in pool) < VAL_POURS, w
    shipped = {sc.trial: sc for sc in stage_pool(root, SHIPPED, "val")}
    val = load_dataset("val")
    first = val[(val["trial"] < VAL_POURS) & val["spilled"]]
    assert sorted(shipped) == sorted(first["trial"].tolist())
    with pytest.raises(ValueError, match="'val' or 'final'"):
        stage_pool(root, SHIPPED, "train")


def test_an_rl_agent_fine_tunes_online_on_its_sequence() -> None:
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO, SAC

    from causal_agent.rl import OnlineRL
    from pouring_env.adapters import RLRetryPolicy
    from pouring_env.envs import ScenarioBank

    bank = ScenarioBank(ScenarioBank.from_dataset("train").rows, FAST.config_hash())
    env = gym.make("PouringSpill-v1", sim_config=FAST, scenarios=bank)
    sac = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, batch_size=4, seed=0)
    online = OnlineRL(RLRetryPolicy(sac, name="tiny-sac"), learning_starts=2)
    before = {k: v.clone() for k, v in sac.policy.state_dict().items()}
    episodes = run_sequence(online, draw_sequence(POOL, 0, 4), FAST, max_retries=1)
    # nothing spills in cut-short pours: one retry per episode, each a transition
    assert online.name == "tiny-sac-online" and sac.replay_buffer.size() == len(episodes) == 4
    assert online.updates == 3  # from the second transition on
    after = sac.policy.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)  # it learned
    with pytest.raises(TypeError, match="replay buffer"):
        OnlineRL(RLRetryPolicy(PPO("MlpPolicy", env, n_steps=8, batch_size=4)))


def test_policy_names_for_adaptation_parse() -> None:
    from causal_agent.policies import parse_policy_name

    spec = parse_policy_name("rl-sac-sb3-s1-online@2000")
    assert spec.rl is not None and (spec.rl.algo, spec.rl.config, spec.rl.seed) == ("sac", "sb3", 1)
    assert spec.rl.online and not spec.rl.stochastic and spec.rl.snapshot == 2000
    both = parse_policy_name("rl-sac-s0-stochastic-online")
    assert both.rl is not None and both.rl.online and both.rl.stochastic and both.rl.config == "default"
    assert parse_policy_name("adaptive-v2~2000").rows == 2000
    assert parse_policy_name("adaptive-v2-dense").kind == "adaptive-v2-dense"
    tried = parse_policy_name("adaptive-v2-dense-d2~100")
    assert (tried.kind, tried.design, tried.rows) == ("adaptive-v2-dense", "d2", 100)
    assert parse_policy_name("adaptive-v2").design is None
    from causal_agent.policies import make_policy

    with pytest.raises(ValueError, match="unknown design 'd9'"):
        make_policy("adaptive-v2-d9")  # no context names it


def test_a_design_try_builds_with_its_settings() -> None:
    from benchmarks.adaptation_design import ADAPTIVE_DESIGNS
    from causal_agent.agents.adaptive import AdaptiveAgent
    from causal_agent.policies import Context, make_policy

    agent = make_policy("adaptive-v2-dense-d0", Context(designs=ADAPTIVE_DESIGNS))
    assert isinstance(agent, AdaptiveAgent) and agent.mode == "dense"
    assert (agent.l2, agent.schedule) == (ADAPTIVE_DESIGNS["d0"]["l2"], ADAPTIVE_DESIGNS["d0"]["schedule"])


def test_a_policys_own_predictions_are_checked_against_its_pours(tmp_path: Path) -> None:
    import json

    from benchmarks.adaptation.summary import sequence_calibration
    from pouring_env.evaluation import predicted_against_observed

    assert predicted_against_observed([], []) is None
    with pytest.raises(ValueError, match="same length"):
        predicted_against_observed([0.1], [])

    def attempt(p: float | None, spilled: bool, declined: bool = False) -> dict[str, object]:
        return {"predicted_spill": p, "spilled": spilled, "declined": declined, "invalid": False}

    early = {"attempts": [attempt(0.9, True)] * 3}  # episodes 1-2 are not counted
    late = {
        "attempts": [attempt(0.2, True), attempt(0.2, False), attempt(None, True), attempt(0.5, False, True)]
    }
    path = sequence_path(tmp_path, "p", 0)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"episodes": [early, early, late, late]}))
    cal = sequence_calibration(tmp_path, "p", [0], first=2)
    assert cal is not None and cal["pours"] == 4 and cal["mean_predicted"] == pytest.approx(0.2)
    assert (
        cal["observed"]["rate"] == 0.5 and 0 < cal["observed"]["ci"][0] < 0.5 < cal["observed"]["ci"][1] < 1
    )


def test_the_plain_adaptive_agent_is_the_frozen_design() -> None:
    from benchmarks.adaptation_design import ADAPTIVE_DESIGNS, FROZEN_DESIGN
    from causal_agent.agents.adaptive import AdaptiveAgent
    from causal_agent.policies import Context, make_policy

    plain = make_policy("adaptive-v2")
    tried = make_policy(f"adaptive-v2-{FROZEN_DESIGN}", Context(designs=ADAPTIVE_DESIGNS))
    assert isinstance(plain, AdaptiveAgent) and isinstance(tried, AdaptiveAgent)
    for key in ADAPTIVE_DESIGNS[FROZEN_DESIGN]:
        assert getattr(plain, key) == getattr(tried, key)
    assert make_policy("adaptive-v2-dense").correction == plain.correction  # type: ignore[attr-defined]


@pytest.mark.parametrize("stage", ["final", "design-v2", "final-v2"])
def test_a_committed_final_recomputes_from_its_sequence_files(stage: str) -> None:
    """Every number of a committed final (its summaries world by world, and the target read on
    them) is what its sequence files give again, bootstrap intervals included; so is design-v2,
    the stage the final's design was chosen on."""
    from benchmarks import RESULTS
    from benchmarks.adaptation import ADAPTIVE, STAGES, stage_pool, world_summary
    from benchmarks.adaptation.summary import adaptation_target, v2_target

    path = RESULTS / "adaptation" / f"{stage}.json"
    if not path.exists():
        pytest.skip(f"stage {stage} has not run yet")
    # design-v2's code wrote NaN where today's writes None (a change where no first retry was poured)
    committed = json.loads(path.read_text(), parse_constant=lambda c: None if c == "NaN" else float(c))
    shift = json.loads((RESULTS / "worlds" / "shift.json").read_text())["worlds"]
    again = {}
    for w, summary in committed["worlds"].items():
        pool = stage_pool(data_root() / "worlds", w, STAGES[stage].split)
        reference = shift.get(w, {}).get("mechanisms", {}).get("moved")
        names = list(summary["policies"])
        again[w] = world_summary(
            RESULTS / "adaptation" / stage / w, names, range(summary["sequences"]), pool, reference
        )
        assert json.loads(json.dumps(again[w])) == summary, w  # as written: JSON's floats
    # a stage still running: its target names the worlds still to come (they run in order)
    worlds = (*committed["worlds"], *(committed["target"] or {}).get("pending", []))
    if stage == "final":
        target = adaptation_target(again, ADAPTIVE, worlds=worlds)
    else:
        target = v2_target(again, committed["target"]["policy"], worlds=worlds)
    assert json.loads(json.dumps(target)) == committed["target"]


def test_the_committed_design_choice_is_the_rule_applied_to_the_committed_stage() -> None:
    from benchmarks import RESULTS
    from benchmarks.adaptation_design.choice import choose_design

    path = RESULTS / "adaptation" / "design-v2-choice.json"
    if not path.exists():
        pytest.skip("the design-v2 choice has not been made yet")
    committed = json.loads(path.read_text())
    design = json.loads((RESULTS / "adaptation" / "design-v2.json").read_text())
    calibration = json.loads((RESULTS / "adaptation" / "shift-calibration.json").read_text())
    adopt = bool(calibration["decision"]["adopt_ensemble_test"])
    again = json.loads(json.dumps(choose_design(design, adopt)))
    assert committed["adopt_ensemble_test"] == adopt
    assert {k: committed[k] for k in again} == again
    assert committed["chosen"] == "d3"  # the amendment of 2026-12-24 froze this choice


def test_the_design_v2_choice_follows_the_pre_registered_rule() -> None:
    from benchmarks.adaptation_design.choice import HARM_WORLDS, PHASE, SCORE_WORLDS, choose_design, markdown

    def row(score: float, low: float = 0.0) -> dict[str, Any]:
        return {
            PHASE: {"return": {"mean": score}, "minus_frozen": {"mean": low + 0.01, "ci": [low, low + 0.02]}}
        }

    def result(scores: dict[str, float], harmful: str = "adaptive-v2-d6") -> dict[str, Any]:
        worlds: dict[str, Any] = {
            w: {"policies": {n: row(s) for n, s in scores.items()}} for w in SCORE_WORLDS
        }
        for w in HARM_WORLDS:
            worlds[w] = {
                "policies": {
                    n: row(0.7, -0.02 if (n == harmful and w == "fast-tilt") else -0.005) for n in scores
                }
            }
        return {"worlds": worlds}

    scores = {
        "adaptive-v2": 0.50,
        "adaptive-v2-d5": 0.52,
        "adaptive-v2-d6": 0.60,
        "adaptive-v2-d7": 0.517,
        "adaptive-v2-d8": 0.40,
    }
    out = choose_design(result(scores), adopt_ensemble=True)
    assert out["rows"]["d6"]["barred"] and "fast-tilt" in out["rows"]["d6"]["barred"][0]  # harms a mild world
    assert (
        out["chosen"] == "d5"
        and out["won_alone"] == ["d5", "d7"]
        and out["rows"]["d5"]["changes"] == ["test"]
    )
    assert choose_design(result(scores), adopt_ensemble=False)["chosen"] == "d7"  # d5 needs the calibration
    assert (
        choose_design(result({**scores, "adaptive-v2": 0.516}), adopt_ensemble=True)["chosen"] == "d3"
    )  # a tie
    assert "**Chosen: d5**" in markdown(out)


def test_a_world_without_a_reference_reads_not_measured_not_none_moved() -> None:
    from benchmarks.adaptation.summary import moved_markdown

    shares = {"moved": 1, "sequences": 20, "ci": (0.01, 0.24)}
    moved = {"adaptive-v2": {"RV": shares, "S": shares}}
    table = moved_markdown(
        {
            "lip-back": {"changes": {"lip_dx_m": -0.01}, "reference": ["S"], "moved": moved},
            "sticky": {"changes": {"friction": 0.8}, "reference": [], "moved": moved},
            "bouncy": {"changes": {"restitution": 0.9}, "reference": None, "moved": moved},
        }
    )
    assert "| lip-back | lip_dx_m -0.01 | S | adaptive-v2 |" in table
    assert "| sticky | friction 0.8 | none | adaptive-v2 |" in table  # measured: nothing moved
    assert "| bouncy | restitution 0.9 | not measured | adaptive-v2 |" in table
