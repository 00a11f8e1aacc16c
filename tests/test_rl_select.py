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
