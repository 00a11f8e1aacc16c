"""Every code block of README.md and docs/ runs (python, in small-n variants) or parses (shell
commands of the CLI and the benchmark scripts), so the docs cannot drift from the code."""

from __future__ import annotations

import functools
import importlib
import json
import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import tyro

from causal_agent import cli
from pouring_env.analysis import estimate_text

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```(\w*)\n(.*?)^```", re.M | re.S)

# Small-n variants: the same calls on one trial, one retry, a few steps.
SMALL = [
    (r"n_trials=\d+", "n_trials=1"),
    (r"n_eval_episodes=\d+", "n_eval_episodes=1"),
    (r"total_timesteps=\d+", "total_timesteps=4"),
    (r"n_steps=64", "n_steps=4"),
    (r"n_steps=32", "n_steps=4"),
    (r"batch_size=32", "batch_size=4"),
    (r'Path\("runs/mine"\)', "OUT"),
    (r"indices=\[0, 1\]", "indices=[0]"),
    (r"n_episodes=30", "n_episodes=2, max_retries=1"),
    # no trained SAC file in a test: an untrained SAC on the same env stands in
    (
        r'SAC\.load\("my_sac\.zip"\)',
        'SAC("MlpPolicy", gym.make("PouringSpill-v1"))',
    ),
]


def blocks(path: Path, lang: str) -> list[str]:
    return [body for kind, body in BLOCK.findall(path.read_text()) if kind == lang]


def small(code: str) -> str:
    for pattern, repl in SMALL:
        code = re.sub(pattern, repl, code)
    return code


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in DOCS if blocks(p, "python")], ids=lambda p: p.name)
def test_python_blocks_run(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # every documented block works from any directory
    namespace: dict[str, Any] = {"OUT": tmp_path / "out", "__name__": "__docs__"}
    for code in blocks(path, "python"):  # one namespace per file, as a reader runs them in order
        exec(compile(small(code), f"{path.name} block", "exec"), namespace)


def shell_commands(path: Path) -> list[list[str]]:
    out = []
    for body in blocks(path, "bash"):
        for line in body.splitlines():
            for part in line.split("&&"):
                words = shlex.split(part, comments=True)
                while words and "=" in words[0]:  # MUJOCO_GL=osmesa ...
                    words = words[1:]
                if words[:1] == ["pouring-spill"] or words[:3] in (["python", "-m", "benchmarks"],):
                    out.append(words)
                elif words[:2] == ["python", "-m"] and words[2].startswith("benchmarks."):
                    out.append(words)
    return out


COMMANDS = [
    (p.name, c) for p in [*DOCS, ROOT / "pouring_env" / "data" / "README.md"] for c in shell_commands(p)
]


@pytest.mark.parametrize(("doc", "words"), COMMANDS, ids=[" ".join(c[:3]) for _, c in COMMANDS])
def test_shell_commands_parse(doc: str, words: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """Each documented command's arguments parse with the CLI it names (nothing is run)."""
    if words[0] == "pouring-spill":
        called: list[str] = []

        def stub(name: str, f: Any) -> Any:
            @functools.wraps(f)
            def record(*args: Any, **kwargs: Any) -> None:
                called.append(name)

            return record

        monkeypatch.setattr(cli, "COMMANDS", {k: stub(k, f) for k, f in cli.COMMANDS.items()})
        cli.main(words[1:])
        assert called == [words[1]], f"{doc}: {' '.join(words)}"
        return
    module = importlib.import_module(words[2])
    if not hasattr(module, "Args"):  # a study's package: its command line is its __main__
        module = importlib.import_module(f"{words[2]}.__main__")
    parsed = tyro.cli(module.Args, args=words[3:])
    assert isinstance(parsed, module.Args), f"{doc}: {' '.join(words)}"


def test_the_docs_have_commands_to_check() -> None:
    names = {" ".join(c[:3]) for _, c in COMMANDS}
    assert "pouring-spill explain --rc" in names and "pouring-spill evaluate mypolicy:Widen" in names
    assert "python -m benchmarks.sealed" in names


def test_parallel_examples_use_the_id_that_works_in_fresh_workers() -> None:
    """Spawned and forkserver workers import only what the id names (tests/test_env_conventions)."""
    for path in DOCS:
        for line in path.read_text().splitlines():
            match = re.search(r"PouringSpill-v\d", line)
            if re.search(r"make_vec(_env)?\(", line) and match:
                assert f"pouring_env:{match.group(0)}" in line, f"{path.name}: {line.strip()}"


def _table(text: str, header: str) -> list[list[str]]:
    """The cells of the rows of the markdown table whose header line starts with ``header``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_the_readmes_result_tables_are_the_committed_results() -> None:
    """The README's two result tables are copied from the committed results, not typed: the
    sealed rows are lines of the sealed stage's table (an RL row, from its study's sealed.json),
    and every finished world's target row is final-v2's (a world still running may lag)."""
    readme = (ROOT / "README.md").read_text()
    results = ROOT / "benchmarks" / "results"
    header = "| policy | mean return (95% CI) | causal-v2 minus it"
    sealed = {r[0]: r for r in _table((results / "sealed" / "results.md").read_text(), header)}
    sealed_rows = _table(readme, header)
    assert len(sealed_rows) >= 5
    for cells in sealed_rows:
        study = re.fullmatch(r"(\S+) \(RL (v\d+)\)", cells[0])
        if study is None:  # the sealed table's first columns
            assert sealed[cells[0]][: len(cells)] == cells, cells[0]
            continue
        rows = json.loads((results / f"rl-{study[2]}" / "sealed.json").read_text())["rows"]
        row = rows[f"rl-{study[1].removeprefix('rl-')}"]
        diff = row["causal-v2_minus_it"]
        assert cells[1] == estimate_text(row["mean_return"], row["return_ci"]), cells[0]
        assert cells[2] == f"{estimate_text(diff['mean'], diff['ci'])}, {diff['verdict']}", cells[0]

    final = {
        r[0]: r for r in _table((results / "adaptation" / "final-v2.md").read_text(), "| world | kind |")
    }
    shown = _table(readme, "| world (`gym.make")
    assert {w for cells in shown for w in re.sub(r" \(.*?\)", "", cells[0]).split(", ")} == set(final)
    for cells in shown:
        if cells[2] == "running":
            continue  # filled in by hand when the world finishes (the sync may bring it first)
        world = cells[0].split(" ")[0]
        _, _, _, met, regret, minus_frozen = final[world]
        assert (cells[2], cells[3]) == (met, regret), world
        if cells[4].endswith("(played as it)"):  # the adaptive agent never refitted: no interval
            assert minus_frozen == "+0.000 (+0.000 to +0.000)", world
        else:
            assert cells[4] == minus_frozen, world
