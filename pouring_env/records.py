"""Typed records and the one resumable record store every long loop writes through.

A long job (an evaluation, a convergence check, replications) appends one JSON line per finished
unit of work to a ``RecordStore`` and, when killed, resumes by reading them back: work already
recorded is not redone. The store tells a kill from corruption:

* a last line cut by a kill (no newline, or not JSON) is dropped, and the file is cut back to
  its last full line before anything is appended, so no new record is glued onto it;
* a line that does not parse anywhere else is corruption: ``RecordsCorrupt`` names the file and
  the line, and nothing is overwritten.

``AttemptRecord`` is the evaluation harness's record: one proposal of one policy in one episode,
and the pour it led to. Records written before version 0.3 said ``"success"`` for "did not
spill"; they are read as ``spilled = not success``.

Written by hand (no library): JSON lines with cut-tail repair is a few lines, and the formats a
library would bring (sqlite, parquet) cannot be appended to by a killed process and read by a
person with ``head``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final, TextIO

SEED_SCHEME: Final = 2
"""Version of the retry-seed derivation written into every attempt record (1: before
``pouring_env.seeding``, sha256 of "trial/seed/attempt"); records of another scheme are refused."""


class RecordsCorrupt(ValueError):
    """A records file holds a line that is not a record (and is not a tail cut by a kill)."""


class RecordStore:
    """An append-only JSON-lines file of records, resumable after a kill.

    Args:
        path: The file (created, with its folder, on the first append).

    Use as a context manager to append (``with store: store.append(row)``); every append is
    flushed, so a SIGKILL loses at most the line being written.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._sink: TextIO | None = None

    def read(self) -> list[dict[str, Any]]:
        """Every complete record, in file order (none when the file does not exist).

        Raises:
            RecordsCorrupt: a line other than a cut last one does not parse as a JSON object.
        """
        if not self.path.exists():
            return []
        lines = self.path.read_text().split("\n")
        complete, tail = lines[:-1], lines[-1]  # tail: text after the last newline ("" if none)
        out = []
        for number, line in enumerate(complete, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as err:
                if number == len(complete) and not tail:
                    break  # the last line, cut by a kill while its newline was being written
                raise RecordsCorrupt(f"{self.path} line {number} is not a record: {err}") from None
            if not isinstance(row, dict):
                raise RecordsCorrupt(f"{self.path} line {number} is not a JSON object")
            out.append(row)
        return out

    def _repair(self) -> None:
        """Cut the file back to its last full, parseable line (a kill's partial tail)."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        keep = data.rfind(b"\n") + 1
        head = data[:keep]
        if head:
            last = head[:-1].rsplit(b"\n", 1)[-1]
            try:
                json.loads(last)
            except json.JSONDecodeError:
                keep -= len(last) + 1
        if keep != len(data):
            with self.path.open("r+b") as f:
                f.truncate(keep)

    def __enter__(self) -> RecordStore:
        self.read()  # refuse a corrupt file before appending to it
        self._repair()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._sink = self.path.open("a")
        return self

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one record and flush it."""
        if self._sink is None:
            raise RuntimeError("append inside `with store:`")
        self._sink.write(json.dumps(row) + "\n")
        self._sink.flush()

    def __exit__(self, *exc: object) -> None:
        if self._sink is not None:
            self._sink.close()
            self._sink = None


@dataclass(frozen=True, slots=True, kw_only=True)
class AttemptRecord:
    """One attempt of one policy's episode: its proposal, and the pour when there was one."""

    policy: str
    seed: int
    trial: int
    attempt: int
    """1 for the first retry"""
    declined: bool
    """the policy proposed nothing: the episode ends there"""
    invalid: bool = False
    """the pour could not be simulated (``SimulationError``): the episode ends, reward 0"""
    spilled: bool = False
    """the retry pour spilled (False for a declined or invalid attempt)"""
    rc: float = float("nan")
    fu: float = float("nan")
    rd: float = float("nan")
    rv: float = float("nan")
    spilled_fraction: float = float("nan")
    wall_s: float = float("nan")
    """the pour's simulation wall time (one core)"""
    changed: tuple[str, ...] = ()
    change: float = 0.0
    """D of the retry against the episode's original (``pouring_env.task.Reward.change``)"""
    reward: float = 0.0
    predicted_spill: float | None = None
    reason: str = ""
    seed_scheme: int = SEED_SCHEME
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def poured(self) -> bool:
        return not self.declined

    @property
    def clean(self) -> bool:
        """A pour that was simulated and did not spill: what ends an episode as fixed."""
        return not self.declined and not self.invalid and not self.spilled

    def to_json(self) -> dict[str, Any]:
        row = asdict(self)
        row["changed"] = list(self.changed)
        extra = row.pop("extra")
        return {**row, **extra}

    @classmethod
    def from_json(cls, row: Mapping[str, Any]) -> AttemptRecord:
        """From a stored line (either schema: ``spilled``, or before 0.3 ``success``)."""
        known = set(cls.__dataclass_fields__)
        values = {k: v for k, v in row.items() if k in known and k != "extra"}
        if "spilled" not in row and "success" in row:
            values["spilled"] = not row["success"] and not row["declined"] and not row.get("invalid", False)
        values["changed"] = tuple(row.get("changed", ()))
        for name in ("rc", "fu", "rd", "rv", "spilled_fraction", "wall_s"):
            if values.get(name) is None:
                values[name] = float("nan")
        values.setdefault("seed_scheme", 1)
        extra = {k: v for k, v in row.items() if k not in known and k != "success"}
        return cls(**values, extra=extra)


def read_attempts(store: RecordStore) -> Iterator[AttemptRecord]:
    """The attempt records of a store, refusing another seed scheme's (other marble arrangements).

    Raises:
        ValueError: a record of another seed scheme.
    """
    for row in store.read():
        rec = AttemptRecord.from_json(row)
        if rec.seed_scheme != SEED_SCHEME:
            raise ValueError(
                f"{store.path} holds records of seed scheme {rec.seed_scheme}, this version writes "
                f"{SEED_SCHEME}: the marble arrangements differ, so they cannot be resumed; use "
                "another records file (or out_dir)"
            )
        yield rec
