"""The protocol's rule for choosing RL hyperparameters on data/val."""

from pathlib import Path

import pytest

from benchmarks.rl_select import choose
from benchmarks.rl_select.__main__ import Args, main
from causal_agent.rl import policy_name


def test_default_kept_on_a_tie_and_replaced_only_by_a_clear_win() -> None:
    assert choose({"default": 0.10, "explore": 0.105}, tie=0.01) == "default"
    assert choose({"default": 0.10, "explore": 0.111}, tie=0.01) == "explore"
    assert choose({"default": 0.30, "explore": 0.10}, tie=0.01) == "default"


def test_the_default_candidate_is_required() -> None:
    with pytest.raises(ValueError, match="default"):
        choose({"explore": 0.2}, tie=0.01)


def test_policy_names_match_the_training_runs() -> None:
    assert policy_name("ppo", 0) == "rl-ppo-s0"
    assert policy_name("sac", 2, "steady") == "rl-sac-steady-s2"


def test_missing_snapshots_name_the_commands_that_train_them(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="--algo sac --config steady --seed 0 --budget 3000"):
        main(Args(rl_dir=tmp_path))


def test_a_stage_reads_a_runs_cost_at_its_own_mark(tmp_path: Path) -> None:
    """RL v4's 1-update set continues the offline stage's run: the offline stage's cost is the
    state saved with the 0-pour snapshot, not the run's state after the later stage trained it."""
    import json

    from benchmarks.rl_search import cost
    from causal_agent.rl.training import Run

    run = Run("sac", "relabel-history", 0, 1000, out_dir=tmp_path)
    run.dir.mkdir(parents=True)
    (run.dir / "state.json").write_text(json.dumps({"pours": 1000, "wall_s": 4044.0, "cpu_s": 1400.0}))
    (run.dir / "model-0p.json").write_text(
        json.dumps({"pours": 0, "wall_s": 1004.0, "cpu_s": 263.0, "offline": {"cpu_ms_per_update": 26.3}})
    )
    at0 = cost(run, 0)
    assert (at0["online_pours"], at0["wall_s"], at0["offline_cpu_ms_per_update"]) == (0, 1004.0, 26.3)
    assert cost(run)["online_pours"] == cost(run, 3000)["online_pours"] == 1000  # no such snapshot: so far
