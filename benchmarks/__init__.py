"""The studies of the repository (not installed): one folder per study, its logic, its tables
and its ``__main__`` (``python -m benchmarks.<study>``), on top of the installed packages.

Their results live in ``benchmarks/results``; the protocol they were run under is
``benchmarks/PROTOCOL.md``.
"""

from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

from pouring_env.provenance import command_line, machine, write_json

ROOT: Final = Path(__file__).resolve().parents[1]
"""The repository's root."""
RESULTS: Final = ROOT / "benchmarks" / "results"
"""Every study's committed results."""
WORLD_STORE: Final = RESULTS / "worlds"
"""Per shifted world: its fitted models (``<world>/models``) and episode records
(``<world>/records.jsonl``); the world's pours themselves ship with ``pouring_env``."""
RL_V2: Final = RESULTS / "rl-v2"
"""The first RL runs (``PouringSpill-v0``), behind the sealed benchmark v2's RL rows."""
RL_V3: Final = RESULTS / "rl-v3"
"""The RL runs on ``PouringSpill-v1``: the search, the seeds and the long run."""
RL_V4: Final = RESULTS / "rl-v4"
"""RL given the causal agent's information (``benchmarks.rl_relabel``)."""


def v0_train_command(
    algo: str, seed: int, config: str, budget: int, out_dir: Path, checkout: bool = True
) -> str:
    """The command that trained (or continues) a first-benchmark run on ``PouringSpill-v0``: its
    training code is at commit 38d0bdf, not in the package (``causal_agent.rl.HYPERPARAMETERS``);
    ``checkout=False``: the command alone, as the published tables give it."""
    command = (
        f"python -m benchmarks.rl_train --algo {algo} --config {config} "
        f"--seed {seed} --budget {budget} --out-dir {out_dir}"
    )
    return f"git checkout 38d0bdf && {command}" if checkout else command


def write_stage(
    out: Path, stage: str, result: dict[str, Any], markdown: Callable[[dict[str, Any]], str]
) -> dict[str, Any]:
    """A study stage's ``result`` with the command and machine that made it, written to
    ``<out>/<stage>.json`` and its table (``markdown``) to ``.md``; returns what was written."""
    payload = {"command": command_line(), "machine": machine(), **result}
    write_json(out / f"{stage}.json", payload)
    (out / f"{stage}.md").write_text(markdown(result))
    return payload
