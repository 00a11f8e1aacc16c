"""Quick modes of the benchmarks: the same code as the committed runs, on a few trials."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import benchmarks.calibration.__main__ as calibration
import benchmarks.oracle_ablation.__main__ as oracle_ablation
from benchmarks import sim_speed


@pytest.mark.slow
def test_oracle_ablation_tiny(tmp_path: Path) -> None:
    args = oracle_ablation.Args(n_trials=1, grid=2, grid_reps=1, eval_reps=1, out=tmp_path / "oa.json")
    res = oracle_ablation.main(args)
    assert set(res["choices"]) == {
        "model-closest",
        "model-lowest",
        "simulator-closest",
        "simulator-lowest",
        "agent-auto",
    }
    assert res["model_vs_simulator"]["points"] == 6  # 3 variables x 2 grid points
    # 6 grid pours plus one judging pour per distinct choice
    assert 6 < res["simulator_calls"] <= 11
    lines = (tmp_path / "oa.jsonl").read_text().splitlines()
    assert oracle_ablation.main(args)["choices"] == res["choices"]  # resumed: no new pour
    assert (tmp_path / "oa.jsonl").read_text().splitlines() == lines


@pytest.mark.slow
def test_calibration_on_fresh_trials(tmp_path: Path) -> None:
    res = calibration.main(calibration.Args(simulate=6, out=tmp_path / "cal.json"))
    assert res["trials"] == 6 and 0 <= res["spill_rate"]["p"] <= 1
    assert json.loads((tmp_path / "cal.json").read_text())["trials"] == 6
    assert (tmp_path / "cal.png").exists()


@pytest.mark.slow
def test_sim_convergence_pairs_resumes_and_compares(tmp_path: Path) -> None:
    import benchmarks.sim_convergence.__main__ as sim_convergence

    args = sim_convergence.Args(configs=("shipped", "trapped"), n=3, workers=1, out_dir=tmp_path)
    first = sim_convergence.main(args)
    stores = sorted(tmp_path.glob("*.jsonl"))
    lines = [p.read_text() for p in stores]
    assert len(stores) == 2 and all(len(text.splitlines()) == 3 for text in lines)
    again = sim_convergence.main(args)  # resumed from the stores: nothing simulated again
    assert [p.read_text() for p in stores] == lines
    c = again["candidates"]["trapped"]
    assert c == first["candidates"]["trapped"] and c["trials"] == 3
    # the trapped exit only stops earlier: the same outcomes as the reference here
    assert c["spill_rate_diff_pp"] == 0 and c["per_trial_agreement"] == 1.0
    assert all(b["inside_each_other"] for rows in c["binned"].values() for b in rows)
    assert (tmp_path / "curve.png").exists()  # speed axis from benchmarks/results/sim_levers.json


@pytest.mark.slow
def test_sim_levers_pairs_on_one_core(tmp_path: Path) -> None:
    import benchmarks.sim_levers.__main__ as sim_levers

    out = sim_levers.main(sim_levers.Args(levers=("shipped", "trapped"), n=1, out=tmp_path / "l.json"))
    assert out["levers"]["shipped"]["median_ratio_to_shipped"] == 1.0
    assert out["levers"]["trapped"]["median_ratio_to_shipped"] > 0


@pytest.mark.slow
def test_sim_speed_quick(tmp_path: Path) -> None:
    res = sim_speed.main(sim_speed.Args(quick=True, out=tmp_path / "speed.json"))
    assert res["speed_one_core"]["trials"] == 2 and res["speed_one_core"]["pours_per_s"] > 0
    assert res["naive_vs_shipped"]["median_wall_ratio"] > 0
    assert "convergence" not in res  # one convergence check: benchmarks/sim_convergence.py


@pytest.mark.slow
def test_ppo_trains_on_the_env_a_few_steps() -> None:
    import gymnasium as gym
    from stable_baselines3 import PPO

    import pouring_env  # noqa: F401
    from pouring_env.sim.pour import SimConfig

    # pours cut short (nothing pours, so no first pour spills: only_spill=False): the API, fast
    env = gym.make(
        "PouringSpill-v0",
        correct=("rd",),
        max_retries=2,
        only_spill=False,
        sim_config=SimConfig(max_sim_time_s=0.4),
    )
    env = gym.wrappers.RescaleAction(env, np.float32(-1), np.float32(1))
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=4, n_epochs=1, seed=0)
    model.learn(total_timesteps=8)
    action, _ = model.predict(env.observation_space.sample(), deterministic=True)
    assert env.action_space.contains(action)


def test_actual_cause_counts_script(tmp_path: Path) -> None:
    """The README's actual-cause counts come from this script (model only, no pour)."""
    from benchmarks import actual_causes

    out = actual_causes.main(actual_causes.Args(n_trials=3, out=tmp_path / "ac.json"))
    assert out["spill_trials"] == 3 and json.loads((tmp_path / "ac.json").read_text())["spill_trials"] == 3
    for v in ("rc", "fu", "rd"):
        assert 0 <= out["actual_cause"][v]["trials"] <= 3
        lo, hi = out["actual_cause"][v]["wilson_95"]
        assert lo < hi  # never a zero-width interval
        assert 0.0 <= out["mean_share_of_range_in_region"][v] <= 1.0


@pytest.mark.slow
def test_agent_v2_episodes_quick_and_resumed(tmp_path: Path) -> None:
    import benchmarks.agent_v2 as agent_v2

    kwargs = {"split": "design", "n_trials": 2, "policies": ("causal-v2", "bfs-rc+fu+rd"), "workers": 1}
    res = agent_v2.episodes(**kwargs, out_dir=tmp_path)  # type: ignore[arg-type]
    stats = res["policies"]
    for name in ("causal-v2", "bfs-rc+fu+rd"):
        assert stats[name]["first_retry_success"]["n"] == 2
        lo, hi = stats[name]["first_retry_success"]["ci"]
        assert 0 <= lo < hi <= 1  # Wilson: never zero width
        assert -0.6 <= stats[name]["mean_return"] <= 1.0
    assert stats["causal-v2"]["paired"]["bfs-rc+fu+rd"]["mean"] == pytest.approx(
        stats["causal-v2"]["mean_return"] - stats["bfs-rc+fu+rd"]["mean_return"]
    )
    lines = (tmp_path / "design" / "records.jsonl").read_text().splitlines()
    again = agent_v2.episodes(**kwargs, out_dir=tmp_path)  # type: ignore[arg-type]
    assert (tmp_path / "design" / "records.jsonl").read_text().splitlines() == lines  # no new pour
    assert again["policies"]["causal-v2"]["mean_return"] == stats["causal-v2"]["mean_return"]


def test_calibration_scores_of_perfect_and_biased_predictions() -> None:
    from pouring_env.analysis import calibration_scores

    rng = np.random.default_rng(0)
    p = rng.uniform(size=20000)
    y = (rng.uniform(size=p.size) < p).astype(float)
    good, biased = calibration_scores(p, y), calibration_scores(np.clip(p + 0.2, 0, 1), y)
    assert good["ece"] < 0.02 < 0.1 < biased["ece"]
    assert good["brier"] < biased["brier"] and good["log_loss"] < biased["log_loss"]
    assert sum(b["n"] for b in good["reliability"]) == p.size


@pytest.mark.slow
def test_proportions_of_seeded_episodes_are_not_narrower_than_one_seed() -> None:
    from pouring_env.analysis import EpisodeOutcome, outcomes_frame, policy_row, wilson_interval

    def table(outcomes: list[int], seeds: int):  # every seed of a trial agrees: no more information
        return outcomes_frame(
            EpisodeOutcome("random-rd", seed, trial, 0.0, bool(ok), bool(ok), 0.1, 1, False, True)
            for trial, ok in enumerate(outcomes)
            for seed in range(seeds)
        )

    one = [1, 0, 1, 1, 0, 1, 1, 1, 0, 1]
    p1 = policy_row(table(one, 1), 5)["first_retry_success"]
    p3 = policy_row(table(one, 3), 5)["first_retry_success"]
    assert p3["n"] == 30 and p3["trials"] == 10 and p3["successes"] == 21
    assert p3["ci"] == pytest.approx(p1["ci"]) and p1["ci"] == pytest.approx(wilson_interval(7, 10))
    assert p3["ci"][1] - p3["ci"][0] > wilson_interval(21, 30)[1] - wilson_interval(21, 30)[0]


def test_sealed_decision_rule() -> None:
    from pouring_env.analysis import FAMILIES, decide

    def paired(lo: float, hi: float) -> dict:
        return {"mean": (lo + hi) / 2, "ci": [lo, hi]}

    stats = {
        "causal-v2": {
            "paired": {"bfs-rc+fu+rd": paired(0.01, 0.04), "random-rc+fu+rd": paired(0.5, 0.7)},
        }
    }
    d = decide(stats, "causal-v2", FAMILIES)
    assert d["verdict"] == "wins" and d["against"] == {"bfs-rc+fu+rd": "wins", "random-rc+fu+rd": "wins"}
    stats["causal-v2"]["paired"]["rl-ppo-s0-10000p"] = paired(-0.02, 0.01)
    d = decide(stats, "causal-v2", FAMILIES)
    assert d["verdict"] == "ties with rl-ppo-s0-10000p" and d["by_family"]["search"] == "wins"
    stats["causal-v2"]["paired"]["greedy-v2"] = paired(-0.03, -0.01)
    d = decide(stats, "causal-v2", FAMILIES)
    assert d["verdict"] == "loses to greedy-v2" and d["by_family"]["RL"] == "ties with rl-ppo-s0-10000p"


@pytest.mark.slow
def test_sealed_benchmark_quick_mode_stays_off_the_sealed_set(tmp_path: Path) -> None:
    import benchmarks.sealed.__main__ as sealed
    from pouring_env.records import RecordStore

    res = sealed.main(sealed.Args(quick=True, out_dir=tmp_path, workers=1))
    assert res["dataset"] == "data/val" and res["spill_trials"] == 2 and res["suite"] == "val-design"
    against = set(res["decision"]["against"])
    (rl,) = against - {"greedy-v2", "random-rc+fu+rd"}  # named with its snapshot's pours
    assert (
        res["default_agent"]["name"] == "greedy-v2"
        and "causal-v2" in res["default_agent"]["decision"]["against"]
    )
    assert rl.startswith("rl-ppo-explore-s0-") and rl.endswith("p-stochastic")
    # random runs `seeds` (2) episodes per scenario, RL with sampled actions `rl_sample_seeds` (1)
    episodes = {
        (r["policy"], r["seed"], r["trial"]) for r in RecordStore(tmp_path / "quick" / "records.jsonl").read()
    }
    assert {s for p, s, _ in episodes if p == "random-rc+fu+rd"} == {0, 1}
    assert {s for p, s, _ in episodes if p == rl} == {0}
    assert len({t for p, _, t in episodes if p == rl}) == 2
    assert (tmp_path / "quick" / "results.md").read_text().count("| ") > 10
    assert (tmp_path / "quick" / "pareto.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="must include"):
        sealed.main(sealed.Args(policies=("bfs-rc+fu+rd",), out_dir=tmp_path, rl=False))


def test_sealed_run_adds_the_chosen_rl_runs_only_when_they_are_finished(tmp_path: Path) -> None:
    import json

    import benchmarks.sealed.__main__ as sealed
    from benchmarks.sealed import rl_policies

    with pytest.raises(FileNotFoundError, match="rl_select"):
        rl_policies(tmp_path, 10_000)
    (tmp_path / "selection.json").write_text(json.dumps({"chosen": {"ppo": "explore", "sac": "default"}}))
    with pytest.raises(
        FileNotFoundError,
        match=r"benchmarks\.rl_train --algo sac --config default --seed 2 --budget 10000",
    ):
        rl_policies(tmp_path, 10_000)
    with pytest.raises(SystemExit, match="not finished"):  # the script says it without a traceback
        sealed.main(sealed.Args(rl_dir=tmp_path, out_dir=tmp_path))
    for run in ("ppo-explore-s0", "ppo-explore-s1", "ppo-explore-s2", "sac-s0", "sac-s1", "sac-s2"):
        (tmp_path / run).mkdir()
        (tmp_path / run / "model-10000p.zip").write_bytes(b"")
    names = rl_policies(tmp_path, 10_000)
    assert len(names) == 12
    assert names[:2] == ("rl-ppo-explore-s0@10000", "rl-ppo-explore-s0-stochastic@10000")
    assert "rl-sac-s2-stochastic@10000" in names


def test_paper_table_uses_the_papers_definitions() -> None:
    from benchmarks.sealed.paper import paper_table
    from causal_agent.agents.causal import CausalRetryAgent
    from pouring_env.evaluation import Episode, spill_scenarios
    from pouring_env.records import AttemptRecord
    from pouring_env.task import RetryEpisode

    scenarios = spill_scenarios("data/val", 4)
    episodes = []
    for k, sc in enumerate(scenarios):
        for v in ("rc", "fu", "rd"):
            ep = Episode(
                f"causal-{v}",
                0,
                sc.trial,
                RetryEpisode(sc.params, rv=sc.rv, spilled=True, spilled_fraction=0.1),
            )
            # trial 0: a repeat (not an alternative); the others change the variable, odd ones succeed
            changed = () if k == 0 else (v,)
            ep.attempts.append(
                AttemptRecord(
                    policy=ep.policy,
                    seed=0,
                    trial=sc.trial,
                    attempt=1,
                    declined=False,
                    spilled=k % 2 == 0,
                    changed=changed,
                )
            )
            episodes.append(ep)
    table = paper_table(episodes, CausalRetryAgent.load(), scenarios)
    for v in ("rc", "fu", "rd"):
        r = table["retry_success"][v]
        assert r["n"] == 3 and r["rate"] == pytest.approx(2 / 3)  # the repeat is left out
        f = table["alternative_found"][v]
        assert f["n"] == 4 and 0 <= f["ci"][0] <= f["rate"] <= f["ci"][1] <= 1
    assert table["alternative_found"]["rd"]["rate"] >= table["alternative_found"]["rc"]["rate"]


def test_learning_curves_plot_has_one_legend_entry_per_family(tmp_path: Path) -> None:
    from benchmarks.learning_curves import plot_learning_curves

    def points(*xs: int) -> list[dict[str, object]]:
        return [{"pours_of_data": x, "policy": f"p{x}", "mean_return": 0.5, "ci": [0.4, 0.6]} for x in xs]

    curves = {
        "greedy-v2": points(100, 6000),
        "rl-v1-sac-pendulum-s0": points(7000, 16000),
        "rl-v1-sac-pendulum-s1": points(7000, 16000),
        "rl-v1-sac-utd4-s0": points(8000),  # a design set at its one budget
        "rl-v1-sac-prev-s0": points(8000),
    }
    result = {"curves": curves, "spill_trials": {"n": 200}}
    labels = plot_learning_curves(result, tmp_path / "lc.png")
    assert labels == ["agent v2 without actual causation", "SAC on v1", "SAC on v1, design sets (one budget)"]
    assert (tmp_path / "lc.png").stat().st_size > 1000


@pytest.mark.slow
def test_learning_curves_quick(tmp_path: Path) -> None:
    import benchmarks.learning_curves.__main__ as learning_curves
    from benchmarks.learning_curves import family, rl_snapshots

    (tmp_path / "rl" / "ppo-s3").mkdir(parents=True)
    for name in ("model-1000p.zip", "model-c4.zip", "model-3000p.json"):
        (tmp_path / "rl" / "ppo-s3" / name).write_text("")
    assert rl_snapshots(tmp_path / "rl") == {"rl-ppo-s3@1000": ("ppo-s3", 1000)}
    # v0's SAC and v1's SAC are told apart (a colour each), a run's set never taken for a family
    assert family("rl-sac-steady-s0") == "rl-sac" and family("rl-v1-sac-pendulum-s0") == "rl-v1-sac"
    assert family("greedy-v2") == "greedy-v2" != family("causal-v2")
    res = learning_curves.main(
        learning_curves.Args(quick=True, out_dir=tmp_path, rl_dir=tmp_path / "none", workers=1)
    )
    assert set(res["curves"]) == {"causal-v2", "greedy-v2", "bfs-rc+fu+rd"}
    point = res["curves"]["causal-v2"][0]
    assert point["pours_of_data"] == 6000 and point["ci"][0] <= point["mean_return"] <= point["ci"][1]
    assert (tmp_path / "quick" / "learning_curves.png").stat().st_size > 1000


def test_pareto_plot_legend_ranks_policies_by_return(tmp_path: Path) -> None:
    from benchmarks.sealed import pareto_plot

    def stats(ret: float, rate: float, d: float) -> dict[str, Any]:
        ci = [rate - 0.05, min(rate + 0.05, 1.0)]
        return {
            "mean_return": ret,
            "mean_first_retry_change_D": d,
            "first_retry_success": {"rate": rate, "ci": ci},
        }

    result = {
        "policies": {
            "give-up": stats(0.0, 0.0, 0.0),
            "causal-v2": stats(0.73, 0.82, 0.25),
            "corner": stats(-0.09, 1.0, 1.97),
            "_meta": {},
        }
    }
    labels = pareto_plot(result, tmp_path / "p.png")
    assert labels == ["causal-v2 (+0.730)", "give-up (+0.000)", "corner (-0.090)"]
    assert (tmp_path / "p.png").stat().st_size > 1000


@pytest.mark.slow
def test_rl_throughput_counts_pours_per_env_step(tmp_path: Path) -> None:
    from benchmarks import rl_throughput

    configs = ("v0, 1 worker", "v1, 1 worker")  # SubprocVecEnv on v1: test_env_conventions
    args = rl_throughput.Args(rounds=1, steps_per_round=2, configs=configs, out=tmp_path / "t.json")
    rows = rl_throughput.main(args)["rows"]
    assert rows["v0, 1 worker"]["pours_per_env_step"] >= 1.0  # its autoresets pour too
    assert rows["v1, 1 worker"]["pours_per_env_step"] == 1.0  # resets from the bank cost no pour
    assert rows["v1, 1 worker"]["env_steps"] == 2
    assert json.loads((tmp_path / "t.json").read_text())["rows"].keys() == set(configs)
    with pytest.raises(ValueError, match="configs must be among"):
        rl_throughput.main(rl_throughput.Args(configs=("v2",), out=tmp_path / "x.json"))


def test_adaptation_benchmark_checks_its_arguments_before_simulating(tmp_path: Path) -> None:
    import benchmarks.adaptation.__main__ as adaptation

    with pytest.raises(ValueError, match="--episodes must be > 10"):
        adaptation.main(adaptation.Args(episodes=10, out=tmp_path))
    # the final stage waits for issue 27's search, whose choice it needs
    with pytest.raises(FileNotFoundError, match="wait for issue 27's search"):
        adaptation.main(adaptation.Args(stage="final", rl_dir=tmp_path, out=tmp_path))
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_provenance_names_the_command_and_writes_atomically(tmp_path: Path) -> None:
    from pouring_env.provenance import command_line, machine, write_json

    script = tmp_path / "benchmarks" / "sim_speed.py"
    typed = command_line([str(script), "--pours", "3"], cwd=tmp_path)
    assert typed == "python -m benchmarks.sim_speed --pours 3"
    study = tmp_path / "benchmarks" / "sealed" / "__main__.py"  # a study's folder: its package
    assert command_line([str(study), "--quick"], cwd=tmp_path) == "python -m benchmarks.sealed --quick"
    assert command_line([str(script)], cwd=tmp_path / "elsewhere") == f"python {script.as_posix()}"
    console = command_line(["/venv/bin/pouring-spill", "evaluate", "m:P"], cwd=tmp_path)
    assert console == "pouring-spill evaluate m:P" and command_line(["-c"]) == "python -c ..."
    out = tmp_path / "r" / "result.json"
    write_json(out, {"x": np.float32(0.5), "machine": machine()})
    write_json(out, {"x": np.float64(0.25)})
    assert json.loads(out.read_text()) == {"x": 0.25}
    assert [p.name for p in out.parent.iterdir()] == ["result.json"]  # no temporary file left


def test_a_result_rerendered_elsewhere_keeps_the_machine_that_measured_it(tmp_path: Path) -> None:
    from pouring_env.provenance import write_result

    out = tmp_path / "final.json"
    rows = {"a": np.float64(0.5)}
    first = {"command": "python -m benchmarks.x", "machine": {"platform": "A"}, "rows": rows}
    assert write_result(out, first)["machine"] == {"platform": "A"}
    text = out.read_text()
    again = {**first, "machine": {"platform": "B"}}
    assert write_result(out, again)["machine"] == {"platform": "A"}  # same result: file untouched
    assert out.read_text() == text
    changed = {**again, "rows": {"a": 0.75}}  # a new measurement: new provenance with it
    assert write_result(out, changed) == {**changed, "rows": {"a": 0.75}}
    assert json.loads(out.read_text())["machine"] == {"platform": "B"}
    # a result rewritten part by part (one world at a time) ends as it began when nothing changed
    before = json.loads(out.read_text())
    write_result(out, {"machine": {"platform": "C"}, "rows": {}}, before)  # the first part
    assert json.loads(out.read_text())["rows"] == {}
    assert write_result(out, {**changed, "machine": {"platform": "C"}}, before) == before
    assert json.loads(out.read_text()) == before


def test_the_adaptation_final_stage_keeps_the_rl_rows_it_started_with(tmp_path: Path) -> None:
    import benchmarks.adaptation.__main__ as adaptation
    from benchmarks.adaptation import final_rl_rows

    rl_dir = tmp_path / "rl"
    rl_dir.mkdir()
    search = {
        "chosen": {"ppo": "sb3", "sac": "pendulum"},
        "candidates": {"ppo": {"sb3": {"mean_return": 0.26}}, "sac": {"pendulum": {"mean_return": 0.63}}},
    }
    (rl_dir / "search.json").write_text(json.dumps(search))
    args = adaptation.Args(stage="final", rl_dir=rl_dir, out=tmp_path / "out")
    first = final_rl_rows(args)
    assert first == ("rl-sac-pendulum-s0@2000", "rl-sac-pendulum-s0-online@2000")
    (rl_dir / "seeds.json").write_text(json.dumps({"better": "sac"}))  # issue 27 moved on since
    assert final_rl_rows(args) == first  # a resumed stage keeps its rows


def test_the_published_tables_are_the_packages_rendering_of_the_committed_results() -> None:
    """The sealed headline, the RL search and selection tables, the reward check, the agent v2
    validation splits and the adaptation stages and diagnostics, re-rendered by the package from
    their committed JSON, are the committed markdown: a change to the rendering or the results
    that does not update the other fails here."""
    import benchmarks.agent_v2 as validation
    import benchmarks.reward_check as reward_check
    import benchmarks.rl_select as rl_select
    from benchmarks import RESULTS
    from benchmarks.adaptation import markdown as adaptation_markdown
    from benchmarks.adaptation.constants import markdown as constants_markdown
    from benchmarks.adaptation.costs import markdown as costs_markdown
    from benchmarks.adaptation.reference import markdown as reference_markdown
    from benchmarks.adaptation_design import diagnostics_markdown, retry_data_markdown
    from benchmarks.blackbox import markdown as blackbox_markdown
    from benchmarks.rl_relabel import markdown as relabel_markdown
    from benchmarks.rl_search import search_markdown
    from benchmarks.sealed import markdown as sealed_markdown

    def split(result: dict[str, Any]) -> str:
        return validation.markdown(result, validation.split_title(result))

    results = RESULTS
    for render, folder, stem in (
        (sealed_markdown, results / "sealed", "results"),
        (search_markdown, results / "rl-v3", "search"),
        (rl_select.render, results / "rl-v2", "selection"),
        (reward_check.markdown, results / "reward_check", "results"),
        (split, results / "agent_v2" / "design", "results"),
        (split, results / "agent_v2" / "confirm", "results"),
        (diagnostics_markdown, results / "adaptation", "design-diagnostics"),
        (retry_data_markdown, results / "adaptation", "final-diagnostics"),
        (retry_data_markdown, results / "adaptation", "final-v2-diagnostics"),
        (constants_markdown, results / "adaptation", "final-v2-constants"),
        (costs_markdown, results / "adaptation", "final-v2-costs"),
        (reference_markdown, results / "adaptation", "final-v2-reference"),
        *((relabel_markdown, results / "rl-v4", s) for s in ("offline", "utd", "seeds", "sealed")),
        (partial(adaptation_markdown, stage="design"), results / "adaptation", "design"),
        (partial(adaptation_markdown, stage="final"), results / "adaptation", "final"),
        *(
            (blackbox_markdown, results / "blackbox", s)
            for s in ("choose", "budgets", "calibration", "sealed", "sealed-small")
        ),
        (blackbox_markdown, results / "blackbox", "refit"),
    ):
        payload = json.loads((folder / f"{stem}.json").read_text())
        assert render(payload) == (folder / f"{stem}.md").read_text(), folder / stem


@pytest.mark.slow
def test_reward_check_rescores_the_same_pours_under_other_costs(tmp_path: Path) -> None:
    import benchmarks.reward_check.__main__ as reward_check

    args = reward_check.Args(
        n_trials=2,
        seeds=1,
        policies=("repeat", "give-up"),
        reference="repeat",
        costs=((0.5, 0.0), (0.5, 0.2)),
        workers=1,
        out_dir=tmp_path,
    )
    res = reward_check.main(args)
    repeat = res["policies"]["repeat"]
    free, dear = (repeat["returns"][k]["mean"] for k in res["rankings"])
    # repeat changes nothing (D = 0): each of its pours costs exactly the pour cost more
    assert free - dear == pytest.approx(0.2 * repeat["mean_pours"])
    assert res["policies"]["give-up"]["returns"]["change_cost=0.5,pour_cost=0.2"]["mean"] == 0.0
    lines = (tmp_path / "records.jsonl").read_text().splitlines()
    assert reward_check.main(args)["policies"] == res["policies"]  # resumed: no new pour
    assert (tmp_path / "records.jsonl").read_text().splitlines() == lines
