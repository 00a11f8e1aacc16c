"""The package as a user gets it: a built wheel in a fresh venv, no clone, run from a folder of
the user's own. The venv borrows this environment's third-party libraries (a path, not its
``.pth`` files, so the editable install of the clone is not seen) and installs only the wheel.

Each point of trust is checked there, outside the clone: a changed policy under the same name
is refused and ``--fresh`` starts over; a small sample gets no verdict; a published RL agent
loads by the name the tables use; a user's SB3 ``.zip`` evaluates; a world's shipped bank and
datasets resolve by name; unclear inputs get errors that name the parameter.
"""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import textwrap
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# one worker builds the wheel and runs them all (pyproject: --dist loadgroup)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wheel")]

POLICY = """
import numpy as np
from pouring_env.task import FailedTrial, Proposal


class Widen:
    name = "widen"

    def propose(self, trial: FailedTrial, rng: np.random.Generator) -> Proposal:
        return Proposal.change(trial, rd=min(1.5, trial.rd + {step}), reason="wider target")


class Dict:
    name = "dict"

    def propose(self, trial, rng):
        return {{"rd": 1.2}}
"""


@pytest.fixture(scope="module")
def user(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A fresh venv holding the built wheel, and an empty working folder outside the clone."""
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)]
    # this environment's setuptools when it is new enough (no download), else an isolated build
    done = subprocess.run([*build, "--no-build-isolation"], capture_output=True, timeout=600)
    if done.returncode != 0:
        subprocess.run(build, check=True, capture_output=True, timeout=600)
    wheel = next(dist.glob("pouring_spill-*.whl"))
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    purelib = Path(
        subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                       capture_output=True, text=True, check=True).stdout.strip()
    )  # fmt: skip
    # this environment's libraries as a plain path entry: its .pth files (the editable install)
    # are not read from there
    (purelib / "borrowed.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(purelib), str(wheel)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    work = base / "work"
    work.mkdir()
    (work / "mypolicy.py").write_text(POLICY.format(step=0.3))
    return {"py": py, "work": work, "cli": env_dir / "bin" / "pouring-spill"}


def _run(user: dict[str, Path], *args: str, code: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "POURING_SPILL_DATA")}
    env.update(MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    cmd = (
        [str(user["py"]), "-c", code]
        if code is not None
        else [str(user["py"]), "-m", "causal_agent.cli", *args]
    )
    return subprocess.run(cmd, cwd=user["work"], env=env, capture_output=True, text=True, timeout=900)


def test_the_wheel_holds_the_library_and_no_study(user: dict[str, Path]) -> None:
    out = _run(user, code=(
        "import causal_agent, pouring_env, importlib.util as u\n"
        "from pouring_env.paths import shipped_names\n"
        "print(causal_agent.__file__); print(u.find_spec('benchmarks')); print(shipped_names())"
    ))  # fmt: skip
    assert out.returncode == 0, out.stderr
    where, studies, names = out.stdout.strip().splitlines()
    assert str(ROOT) not in where and "site-packages" in where
    assert studies == "None"
    assert {"train", "val", "test", "worlds/lip-back/train", "worlds/sticky/val"} <= set(eval(names))


def test_a_hand_written_policy_evaluates_on_val_design_and_a_change_is_refused(user: dict[str, Path]) -> None:
    first = _run(user, "evaluate", "mypolicy:Widen", "--n-trials", "2", "--workers", "1")
    assert first.returncode == 0, first.stderr
    assert "| widen |" in first.stdout and "(published)" in first.stdout
    # a small sample: intervals, no verdict
    assert "no wins/loses verdict" in first.stdout and ", wins |" not in first.stdout
    assert ", loses |" not in first.stdout and "no verdict" in first.stdout
    rows = first.stdout.count("(published) |")
    assert 3 <= rows <= 8  # the best of each family, not all 40
    result = json.loads((user["work"] / "runs" / "val-design" / "results.json").read_text())
    assert result["verdicts"] is False and result["trials"] == 2
    # the same rule again: nothing poured, the same row
    again = _run(user, "evaluate", "mypolicy:Widen", "--n-trials", "2", "--workers", "1")
    assert again.returncode == 0 and again.stdout.split("\n")[:8] == first.stdout.split("\n")[:8]
    # the rule changed, the name kept: refused, with how to start fresh
    (user["work"] / "mypolicy.py").write_text(POLICY.format(step=0.2))
    changed = _run(user, "evaluate", "mypolicy:Widen", "--n-trials", "2", "--workers", "1")
    assert changed.returncode == 2
    assert "another policy under the name 'widen'" in changed.stderr and "--fresh" in changed.stderr
    fresh = _run(user, "evaluate", "mypolicy:Widen", "--n-trials", "2", "--workers", "1", "--fresh")
    assert fresh.returncode == 0, fresh.stderr
    assert "dropped" in fresh.stdout
    (user["work"] / "mypolicy.py").write_text(POLICY.format(step=0.3))


def test_unclear_inputs_get_errors_that_name_the_parameter(user: dict[str, Path]) -> None:
    zero = _run(user, "evaluate", "mypolicy:Widen", "--workers", "0")
    assert zero.returncode == 2 and "workers must be >= 1" in zero.stderr
    typo = _run(user, "evaluate", "greedy-v3", "--n-trials", "1")
    assert typo.returncode == 2 and "did you mean greedy-v2" in typo.stderr
    wrong = _run(user, "evaluate", "mypolicy:Dict", "--n-trials", "1", "--workers", "1")
    assert wrong.returncode != 0 and "must return a Proposal" in wrong.stderr
    env = _run(user, code=(
        "import gymnasium as gym, pouring_env\n"
        "for kw in ({'correct': 'rd'},):\n"
        "    try: gym.make('PouringSpill-v1', **kw)\n"
        "    except ValueError as e: print(e)\n"
        "e = gym.make('PouringSpill-v1')\n"
        "try: e.reset(options=[1, 2])\n"
        "except TypeError as err: print(err)\n"
    ))  # fmt: skip
    assert env.returncode == 0, env.stderr
    assert "got the string 'rd'" in env.stdout and "options must be a dict" in env.stdout


def test_worlds_and_datasets_resolve_by_name_outside_the_clone(user: dict[str, Path]) -> None:
    out = _run(user, code=(
        "import warnings, gymnasium as gym, numpy as np, pouring_env\n"
        "from pouring_env.adaptation import PourObservation\n"
        "from pouring_env.dataset import load_dataset\n"
        "warnings.simplefilter('error', UserWarning)\n"
        "env = gym.make('PouringSpill-v2', world='lip-back')\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, r, term, trunc, step = env.step(np.zeros(3, dtype=np.float32))\n"
        "print(info['reset_pours'], info['world'], info['config_hash'] == step['config_hash'])\n"
        "print(PourObservation.from_info(info).attempt, PourObservation.from_info(step).attempt)\n"
        "print(len(load_dataset('worlds/lip-back/train')), len(load_dataset('data/val')))\n"
    ))  # fmt: skip
    assert out.returncode == 0, out.stderr
    first, second, third = out.stdout.strip().splitlines()
    assert first == "0 lip-back True"
    assert second == "0 1"
    assert int(third.split()[0]) > 0 and int(third.split()[1]) == 3000
    world = _run(
        user, "evaluate", "mypolicy:Widen", "--world", "lip-back", "--n-trials", "2", "--workers", "1"
    )
    assert world.returncode == 0, world.stderr
    assert "val-design@lip-back" in world.stdout and "(published)" not in world.stdout


def test_published_and_user_rl_agents_load_outside_the_clone(user: dict[str, Path]) -> None:
    pytest.importorskip("stable_baselines3")
    name = "rl-sac-pendulum-s0@2000"
    code = (
        "from causal_agent.policies import make_policy\n"
        f"p = make_policy({name!r}); print(p.name)\n"
        "p.predictor.save('mine.zip')\n"
    )
    out = _run(user, code=code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "rl-sac-pendulum-s0-2000p"
    zipped = _run(user, "evaluate", "mine.zip", "--n-trials", "1", "--workers", "1")
    assert zipped.returncode == 0, zipped.stderr
    assert "| rl-zip-mine |" in zipped.stdout
    missing = _run(user, "evaluate", "rl-sac-pendulum-s0@12345", "--n-trials", "1")
    assert missing.returncode == 2 and "it keeps [2000]" in missing.stderr


def test_a_suggested_training_command_works_where_the_user_is(user: dict[str, Path]) -> None:
    out = _run(user, "evaluate", "rl-sac-sb3-s4", "--n-trials", "1")
    assert out.returncode == 2
    suggested = out.stderr.split("train it: ", 1)[1].split(", then", 1)[0]
    assert suggested.startswith("pouring-spill train-rl --algo sac --config sb3 --seed 4")
    assert suggested.endswith("--out-dir runs/rl")  # under the user's folder, not the package
    help_ = _run(user, *suggested.split()[1:], "--help")
    assert help_.returncode == 0 and "``" not in help_.stdout
    assert "``" not in _run(user, "evaluate", "--help").stdout


def test_the_cli_help_is_plain_text(user: dict[str, Path]) -> None:
    assert "``" not in _run(user, "--help").stdout
    for command in ("evaluate", "explain", "train-rl", "worlds"):
        out = _run(user, command, "--help")
        assert out.returncode == 0, out.stderr
        assert "``" not in out.stdout, command


_ = textwrap  # the module's snippets are written inline
