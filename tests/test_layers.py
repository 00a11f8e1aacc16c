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
    assert "0 broken" in result.stdout and " kept" in result.stdout


def _layered() -> tuple[set[str], set[str]]:
    """The modules the layers contracts name (with their descendants) and their containers."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    named, containers = set(), set()
    for contract in config["contracts"]:
        if contract["type"] != "layers":
            continue
        for container in contract.get("containers", [""]):
            containers.add(container)
            for layer in contract["layers"]:
                for part in layer.split("|"):
                    named.add(f"{container}.{part.strip()}" if container else part.strip())
    return named, containers


def test_every_module_sits_in_a_layer() -> None:
    """No module escapes the contracts: each of the three packages' modules is a layer (or inside
    one) of some layers contract, or the container of one."""
    import grimp

    graph = grimp.build_graph("pouring_env", "causal_agent", "benchmarks")
    named, containers = _layered()
    loose = sorted(
        m
        for m in graph.modules
        if m not in containers and not any(m == n or m.startswith(n + ".") for n in named)
    )
    assert not loose, loose


def test_only_causal_agent_rl_loads_stable_baselines3() -> None:
    """Importing any installed module but those of ``causal_agent.rl`` leaves SB3 unloaded."""
    import pkgutil

    import causal_agent
    import pouring_env

    modules = [
        m.name
        for pkg in (pouring_env, causal_agent)
        for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")
        if not m.name.startswith("causal_agent.rl")
    ]
    assert "causal_agent.policies" in modules and "pouring_env.sim.pour" in modules
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        "print([m for m in sys.modules if m.startswith('stable_baselines3')][:3])\n"
    )
    result = _run([sys.executable, "-c", code], ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


CONTRACTS = {
    "layers": """
        name = low is below high
        type = layers
        layers =
            high
            low
        """,
    "independence": """
        name = the scripts import only the packages, never each other
        type = independence
        modules =
            high.*
        """,
}


@pytest.mark.parametrize("kind", sorted(CONTRACTS))
def test_a_forbidden_import_breaks_the_contract(tmp_path: Path, kind: str) -> None:
    """The same kinds of contract as ours on toy packages: ``low`` imports ``high`` (breaking the
    layers) and ``high.a`` imports ``high.b`` (breaking the scripts' independence), so each check
    can fail."""
    files = {
        "low/__init__.py": "import high\n",
        "high/__init__.py": "",
        "high/a.py": "import high.b\n",
        "high/b.py": "",
    }
    for name, body in files.items():
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text(body)
    header = "[importlinter]\nroot_packages =\n    low\n    high\n\n[importlinter:contract:1]\n"
    (tmp_path / ".importlinter").write_text(header + textwrap.dedent(CONTRACTS[kind]).lstrip())
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    result = _run([LINT, "--no-cache", "--config", str(tmp_path / ".importlinter")], tmp_path, env)
    assert result.returncode != 0 and "BROKEN" in result.stdout, result.stdout + result.stderr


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


# ----------------------------------------------------------------------------- the light install
# import name -> distribution, for what pouring_env may use
_DIST_OF = {"PIL": "pillow", "glfw": "glfw", "imageio": "imageio", "ray": "ray", "yaml": "pyyaml"}
# imported inside functions only, with an error that names the extra (or the display check)
_OPTIONAL_IN_FUNCTIONS = {"ray", "PIL", "imageio", "glfw"}


def _project() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _dist(requirement: str) -> str:
    import re

    return re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].lower()


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """Top-level names of third-party imports of a module: at module level, inside functions."""
    import ast

    tree = ast.parse(path.read_text())
    module_level: set[str] = set()
    nested: set[str] = set()
    functions = (ast.FunctionDef, ast.AsyncFunctionDef)
    in_functions = {id(n) for f in ast.walk(tree) if isinstance(f, functions) for n in ast.walk(f)}

    def names(node: ast.AST) -> set[str]:
        if isinstance(node, ast.Import):
            return {a.name.split(".")[0] for a in node.names}
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            return {node.module.split(".")[0]}
        return set()

    # run at import time unless inside a function (top level, or under a top-level if/try)
    for node in ast.walk(tree):
        (nested if id(node) in in_functions else module_level).update(names(node))
    stdlib = set(sys.stdlib_module_names) | {"pouring_env"}
    return module_level - stdlib, nested - stdlib


def test_the_environment_alone_installs_light() -> None:
    """`pip install -e .` gives the env without the agent, RL or plotting stacks: every import of
    pouring_env at module level is a core dependency, and nothing heavy is one."""
    core = {_dist(r) for r in _project()["dependencies"]}
    assert not core & {
        "torch",
        "causal-learn",
        "networkx",
        "scipy",
        "stable-baselines3",
        "matplotlib",
    }
    for path in sorted((ROOT / "pouring_env").rglob("*.py")):
        module_level, nested = _imports(path)
        missing = {_DIST_OF.get(n, n).lower() for n in module_level} - core
        assert not missing, (
            f"{path.relative_to(ROOT)} imports {missing} at module level, not core dependencies"
        )
        assert nested <= core | _OPTIONAL_IN_FUNCTIONS, f"{path.relative_to(ROOT)}: {nested - core}"


def test_extras_hold_the_stacks() -> None:
    extras = {k: {_dist(r) for r in v} for k, v in _project()["optional-dependencies"].items()}
    assert {"torch", "causal-learn", "networkx", "scipy"} <= extras["agent"]
    assert "pouring-spill" in extras["agent"]  # with the bench extra: the CLI and its figures
    assert "matplotlib" in extras["bench"]
    assert "tyro" in {_dist(r) for r in _project()["dependencies"]}  # the CLI runs on the light install
    assert "stable-baselines3" in extras["rl"]
    assert "pouring-spill" in extras["dev"]


def test_cli_without_its_extra_says_what_to_install() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"  # makes `import torch` fail, as when not installed
        "from causal_agent.cli import main\n"
        "main(['explain', '--rc', '0.7', '--fu', '0.5', '--rd', '0.7', '--rv', '0.7',"
        " '--replications', '0'])\n"
    )
    result = _run([sys.executable, "-c", code], ROOT)
    assert result.returncode == 2
    assert "pip install 'pouring-spill[agent]'" in result.stderr


def test_nothing_installed_imports_the_studies() -> None:
    """The wheel holds pouring_env and causal_agent only; neither names ``benchmarks`` in an import,
    an issue number or the study protocol (the studies and their records live in the repository)."""
    import re

    bad = {}
    for path in sorted([*(ROOT / "pouring_env").rglob("*.py"), *(ROOT / "causal_agent").rglob("*.py")]):
        text = path.read_text()
        found = re.findall(r"^\s*(?:from|import) benchmarks\b|[Ii]ssue \d+|PROTOCOL", text, flags=re.M)
        if found:
            bad[str(path.relative_to(ROOT))] = sorted(set(found))
    assert not bad, bad
