"""Helpers shared by the benchmark scripts: machine description, result files; the intervals are
the harness's (``pouring_env.evaluation``), re-exported here."""

from __future__ import annotations

import json
import os
import platform
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import mujoco

from pouring_env.evaluation import bootstrap_mean_ci, wilson_interval


def machine() -> dict[str, Any]:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cores": cores,
        # outcomes are bitwise reproducible only within one MuJoCo version and architecture
        "mujoco": mujoco.__version__,
        "torch": _version("torch"),
    }


def _version(dist: str) -> str | None:
    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def write_json(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, sort_keys=False, default=float) + "\n")


def command_line() -> str:
    """The command that produced a result, as a user would type it from the repository root."""
    script = Path(sys.argv[0])
    try:
        rel = script.resolve().relative_to(Path.cwd().resolve())
        head = "python -m " + ".".join(rel.with_suffix("").parts)
    except ValueError:
        head = f"python {script.as_posix()}"
    return " ".join([head, *sys.argv[1:]])


__all__ = ["bootstrap_mean_ci", "command_line", "machine", "wilson_interval", "write_json"]
