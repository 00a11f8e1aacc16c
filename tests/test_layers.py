"""The architecture, checked: one-way layers (import-linter contracts in pyproject.toml), a light
``import pouring_env``, and a causal core that runs without the pouring task at all."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))


def _run(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, env=env, timeout=300)


def test_layer_contracts_hold() -> None:
    result = _run([LINT, "--no-cache"], ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "3 kept, 0 broken" in result.stdout


def test_a_lower_layer_importing_an_upper_one_breaks_the_contract(tmp_path: Path) -> None:
    """The same kind of contract on two toy packages: the check can fail."""
    for name, body in {"low": "import high\n", "high": ""}.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(body)
    (tmp_path / ".importlinter").write_text(
        textwrap.dedent(
            """
            [importlinter]
            root_packages =
                low
                high

            [importlinter:contract:1]
            name = low is below high
            type = layers
            layers =
                high
                low
            """
        )
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    result = _run([LINT, "--no-cache", "--config", str(tmp_path / ".importlinter")], tmp_path, env)
    assert result.returncode != 0 and "BROKEN" in result.stdout


@pytest.mark.parametrize("module", ["pouring_env", "pouring_env.evaluation", "causal_agent.cli"])
def test_import_stays_light(module: str) -> None:
    heavy = ["torch", "causallearn", "stable_baselines3", "matplotlib"]
    code = f"import sys, {module}; print([m for m in {heavy!r} if m in sys.modules])"
    result = _run([sys.executable, "-c", code], ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_causal_core_runs_without_the_pouring_task() -> None:
    """Fit and query a non-pouring SCM through the core with pouring_env made unimportable."""
    code = textwrap.dedent(
        """
        import sys
        sys.modules["pouring_env"] = None  # any import of the task layer now fails
        import networkx as nx
        import numpy as np
        import pandas as pd
        from causal_agent.core import CausalModel, Variable, analyse_path

        rng = np.random.default_rng(0)
        x = rng.uniform(0, 1, 3000)
        truth = 1 / (1 + np.exp(-(6 * x - 3)))  # P(Y | do(X = x)), logistic
        y = (rng.random(3000) < truth).astype(float)
        dag = nx.DiGraph([("X", "Y")])
        variables = {"X": Variable("X", "continuous", 0, 1), "Y": Variable("Y", "binary", 0, 1)}
        model = CausalModel(dag, variables).fit(
            pd.DataFrame({"X": x, "Y": y}), seed=0
        )
        p = model.prob("Y", {"X": np.array([0.1, 0.9])})
        expected = 1 / (1 + np.exp(-(6 * np.array([0.1, 0.9]) - 3)))  # 0.083, 0.917
        assert np.abs(p - expected).max() < 0.05, p
        a = analyse_path(model, {"X": 0.9}, "X", "Y", ("X", "Y"), n_grid=11)
        assert a.is_actual_cause and a.raising_intervals()[0][0] == 0.0
        print("ok", "pouring_env" in sys.modules and sys.modules["pouring_env"] is not None)
        """
    )
    result = _run([sys.executable, "-c", code], ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok False"
