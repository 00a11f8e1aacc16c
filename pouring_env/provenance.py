"""Where a result came from: the machine, the command, and an atomic JSON writer.

Every committed result records the command that produced it, as a user
would type it from the repository root, and the machine it ran on: outcomes are bitwise
reproducible only within one MuJoCo version and CPU architecture, and timings only compare on one
machine.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import mujoco

NUMERICS_ENV: tuple[str, ...] = ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "NPY_ENABLE_CPU_FEATURES")
"""The settings that pin the CPU arithmetic to one code path: torch's (MKL's conditional numerical
reproducibility, ATen's vectorized kernels) and numpy's (its runtime SIMD dispatch); unset, a fit,
an RL update or a planner's sum rounds otherwise on a CPU with other instructions (AVX-512 against
AVX2), so its bits differ. Set ``MKL_CBWR=AVX2 ATEN_CPU_CAPABILITY=avx2
NPY_ENABLE_CPU_FEATURES=X86_V3`` before Python starts for the same bits on every AVX2 machine
(measured: torch's two no slower than unset on the 2-core development machine; without numpy's,
an adaptive sequence run on an AVX-512 machine predicted one spill probability 1 ulp away from
the same sequence's record made on an earlier machine, and with it the record came back bit for
bit)."""


def cpu_model() -> str | None:
    """The CPU's model name (``/proc/cpuinfo``; None where there is none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        return None
    return None


def machine() -> dict[str, Any]:
    """Python, platform, processor, usable cores, the MuJoCo and torch versions, the CPU model
    and the numerics settings (``NUMERICS_ENV``)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cores": cores,
        # outcomes are bitwise reproducible only within one MuJoCo version and architecture
        "mujoco": mujoco.__version__,
        "torch": _version("torch"),  # read from the metadata: the task layer never imports torch
        "cpu": cpu_model(),
        "numerics": {k: os.environ.get(k) for k in NUMERICS_ENV},
    }


def _version(dist: str) -> str | None:
    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, synced, then moved onto ``path``: a
    killed job leaves the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    write(tmp)
    with tmp.open("rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` as indented JSON, atomically (``atomic_write``); numpy scalars are
    written as floats."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload, indent=2, sort_keys=False, default=float) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text))


PROVENANCE: tuple[str, ...] = ("command", "machine")


def write_result(path: Path, payload: dict[str, Any], before: dict[str, Any] | None = None) -> dict[str, Any]:
    """``write_json`` a result, unless it is the result ``path`` held already, with other
    provenance (``PROVENANCE``): a re-render on another machine that measured nothing new keeps
    the command and machine that measured it, and the committed file's bytes.

    Args:
        before: What ``path`` held when the job began, for a result rewritten as each of its
            parts finishes (default: what it holds now).

    Returns:
        What ``path`` holds now: the old payload when it was kept, else ``payload`` as written.
    """
    new = json.loads(json.dumps(payload, default=float))  # as it would read back
    if before is None and path.exists():
        before = json.loads(path.read_text())
    if before is not None and _results(before) == _results(new):
        if not path.exists() or json.loads(path.read_text()) != before:
            write_json(path, before)  # a part written meanwhile: the whole, as it was, back
        return dict(before)
    write_json(path, payload)
    return new


def _results(payload: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in payload.items() if k not in PROVENANCE}


def command_line(argv: list[str] | None = None, cwd: Path | None = None) -> str:
    """The command that produced a result, as a user would type it from the repository root
    (``python -m <package>.<module> --flag`` for a script under ``cwd``, its path for one elsewhere,
    ``pouring-spill evaluate ...`` for a console script).

    Args:
        argv: The arguments (default ``sys.argv``).
        cwd: The directory the command was typed in (default the current one).
    """
    argv = sys.argv if argv is None else argv
    script = Path(argv[0])
    if argv[0] == "-c":  # ``python -c``: the code is not in argv
        return " ".join(["python -c ...", *argv[1:]])
    if script.suffix != ".py":  # an installed console script (``pouring-spill``): its name
        return " ".join([script.name, *argv[1:]])
    try:
        rel = script.resolve().relative_to((cwd or Path.cwd()).resolve())
        parts = rel.with_suffix("").parts
        parts = parts[:-1] if parts[-1] == "__main__" else parts  # python -m <package>
        head = "python -m " + ".".join(parts)
    except ValueError:
        head = f"python {script.as_posix()}"
    return " ".join([head, *argv[1:]])
