"""Pours already simulated, read back instead of simulated again.

A pour's outcome is a function of its parameters, its marble seed and the simulator's settings:
MuJoCo is deterministic on one machine, and a retry's marbles are the harness's
``retry_seed(trial, seed, attempt)``, the same for every policy. Policies run side by side on
the same scenarios (common random numbers) therefore often pour the very same retry: an
adaptive agent acts as the frozen one until its first refit, and in a world where nothing moved
it never refits. Measured on the adaptation study's design sequences (shipped world and
lip-back, 8,226 retries of 11 policies): 3,962 retries repeated one poured before with the same
parameters and marbles, every one with the same outcome; a cache would have skipped 81% and 60%
of the adaptive policies' pours.

``PourCache`` keys a pour by the simulator's settings (``SimConfig.config_hash``: every setting,
the geometry and the MuJoCo version), the package version, the exact parameters and the marble
seed; it keeps the outcome the harness records (spilled, RV, the spilled fraction, an unstable
simulation's reason) and the pour's wall time. Every ``verify_every``-th hit is simulated again
and compared: a difference raises ``PourCacheMismatch`` (the simulator is not deterministic
here), so a wrong outcome is never recorded. The file is JSON lines, appended under a lock so
that processes running sequences side by side can share it; a line cut short by a kill is
skipped with a warning.

Written here rather than with a general memoizer (``joblib.Memory``, ``functools.cache``): the
key must be exact floats across processes and runs, the file must be appendable by several
processes at once, and hits must be audited by re-simulation.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, Final

from pouring_env.dataset import Backend, TrialTask, _package_version, map_trials
from pouring_env.sim.config import SimConfig

try:  # POSIX: appends from processes side by side are serialized; elsewhere one process at a time
    import fcntl
except ImportError:  # pragma: no cover (Windows)
    fcntl = None  # type: ignore[assignment]

KEPT: Final[tuple[str, ...]] = ("spilled", "rv", "spilled_fraction", "invalid_reason", "wall_time_s")
"""What a cached pour keeps of ``run_trial``'s record: what ``run_attempts`` reads."""
OUTCOME: Final[tuple[str, ...]] = ("spilled", "rv", "spilled_fraction", "invalid_reason")
"""What a re-simulated hit must reproduce exactly (its wall time may differ)."""


class PourCacheMismatch(RuntimeError):
    """A cached pour simulated again came out otherwise: the cache cannot stand in for the
    simulator on this machine."""


def _outcome(out: dict[str, Any]) -> str:
    # JSON text: NaN (an unstable pour's missing fraction) compares equal to itself
    return json.dumps([out.get(k) for k in OUTCOME])


class PourCache:
    """The pours simulated so far into ``path`` (created on the first pour).

    Args:
        path: The JSON-lines file (one per study and world is natural; pours of other settings
            may share it, their keys differ).
        verify_every: Simulate every n-th hit again and compare (0: never).

    Attributes:
        hits, misses, verified: Pours read back, simulated, and read back after a check.
    """

    def __init__(self, path: str | Path, verify_every: int = 20) -> None:
        if verify_every < 0:
            raise ValueError(f"verify_every must be >= 0 (0: never), got {verify_every}")
        self.path = Path(path)
        self.verify_every = verify_every
        self.hits = self.misses = self.verified = 0
        self._known: dict[str, dict[str, Any]] = {}
        self._hashes: dict[SimConfig, str] = {}
        self._read()

    def _read(self) -> None:
        if not self.path.exists():
            return
        bad = 0
        for line in self.path.read_text().splitlines():
            try:
                row = json.loads(line)
                self._known[row.pop("key")] = row
            except (json.JSONDecodeError, KeyError, AttributeError):
                bad += 1
        if bad:
            warnings.warn(f"{self.path}: skipped {bad} unreadable line(s) (a write cut short)", stacklevel=3)

    def __len__(self) -> int:
        return len(self._known)

    def key(self, task: TrialTask) -> str:
        """The pour's key: settings, package version, exact parameters, marble seed."""
        config = self._hashes.get(task.config)  # SimConfig is frozen: hashed by its settings
        if config is None:
            config = self._hashes[task.config] = task.config.config_hash()
        exact = "|".join(float(v).hex() for v in (task.params.rc, task.params.fu, task.params.rd))
        return f"{config}|{_package_version()}|{exact}|{task.sim_seed}"

    def add(self, task: TrialTask, out: Mapping[str, Any]) -> bool:
        """Keep ``out`` (``run_trial``'s record of ``task``'s pour, or the same fields read from a
        record of it) unless ``task``'s pour is known; True when it was new. What is added is
        audited like every pour: the ``verify_every``-th hit on it is simulated again."""
        key = self.key(task)
        if key in self._known:
            return False
        self._add(key, out)
        return True

    def _add(self, key: str, out: Mapping[str, Any]) -> None:
        row: dict[str, Any] = {k: out[k] for k in KEPT if k in out}
        self._known[key] = row
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps({"key": key, **row}) + "\n"
        with self.path.open("a") as f:
            if fcntl is not None:
                fcntl.flock(f, fcntl.LOCK_EX)
            f.write(line)
            f.flush()

    def map(
        self, tasks: Iterable[TrialTask], workers: int | None = None, backend: Backend = "process"
    ) -> Iterator[dict[str, Any]]:
        """``map_trials`` for ``tasks``, the known pours read back (first), the others simulated
        and kept.

        Raises:
            PourCacheMismatch: a re-simulated hit's outcome differs from the kept one.
        """
        simulate: list[TrialTask] = []
        checks: dict[int, tuple[str, dict[str, Any]]] = {}
        keys: dict[int, str] = {}
        for task in tasks:
            key = keys[task.index] = self.key(task)
            known = self._known.get(key)
            if known is None:
                simulate.append(task)
                continue
            self.hits += 1
            if self.verify_every and self.hits % self.verify_every == 0:
                simulate.append(task)
                checks[task.index] = (key, known)
            else:
                yield {"trial": task.index, **known}
        for out in map_trials(simulate, workers, backend):
            index = out["trial"]
            if index in checks:
                key, known = checks[index]
                if _outcome(out) != _outcome(known):
                    raise PourCacheMismatch(
                        f"{self.path}: pour {key} simulated again gave {_outcome(out)}, the cache holds "
                        f"{_outcome(known)}: the simulator is not deterministic here; run without the "
                        "cache (delete the file) and say so"
                    )
                self.verified += 1
                yield {"trial": index, **known}
                continue
            self.misses += 1
            self._add(keys[index], out)
            yield out
