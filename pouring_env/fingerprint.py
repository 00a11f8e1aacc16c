"""What made a policy's records: its fingerprint, stored beside the records it wrote.

The harness resumes and reuses records by policy name (a killed run continues; a finished one
pours nothing again). A policy whose rule changed but whose name did not would silently get its
old numbers, so every records file has a sidecar (``records.policies.json``) holding, per policy
name, the fingerprint of the policy that wrote them, and a run refuses to mix records of a
different policy under the same name (``PolicyChanged``, with how to start fresh).

A fingerprint is the policy's class, a hash of its state (its attributes, down to model weights
and arrays), and either its ``version`` attribute or, without one, a hash of the class's source
(its AST without docstrings: a comment, a docstring or formatting does not count, a changed rule
does). The package's agents carry a ``version`` (a refactor that keeps their behaviour keeps
their records); a user's class is judged by its source. A policy may define
``fingerprint() -> dict`` to say itself what identifies it. What the source hash cannot see: a
helper function outside the class that the rule calls; give such a policy a ``version`` and
change it when the helper changes.

Records written before fingerprints (no sidecar, or no entry for a name that has records) are
adopted: the first run that uses them records its policy's fingerprint, with ``"adopted": true``.

Written by hand: no library fingerprints arbitrary Python objects; pickling is not stable across
runs (it embeds memory layout of caches and generators).
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import json
import os
import textwrap
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Final

SIDECAR_SUFFIX: Final = ".policies.json"
_DEPTH: Final = 6
_ITEMS: Final = 256


class PolicyChanged(ValueError):
    """A policy's records were written by another policy of the same name."""


def _replace(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then move it onto ``path``: a killed
    job leaves the old file or the new one (``pouring_env.provenance.atomic_write``'s way; that
    module is a sibling layer, so not imported here)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def sidecar_path(records: str | Path) -> Path:
    """The fingerprints file beside a records file (``records.jsonl`` -> ``records.policies.json``)."""
    path = Path(records)
    return path.with_name(path.stem + SIDECAR_SUFFIX)


def _source_hash(cls: type) -> str:
    try:
        source = textwrap.dedent(inspect.getsource(cls))
        tree = ast.parse(source)
    except (OSError, TypeError, SyntaxError, IndentationError):
        return "unknown"
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef | ast.Module)
            and isinstance(body, list)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return hashlib.sha256(ast.dump(tree).encode()).hexdigest()[:16]


def _feed(h: Any, value: Any, depth: int, seen: dict[int, Any]) -> None:
    """Feed a stable description of ``value`` to the hash ``h`` (bounded in depth and size).
    ``seen`` keeps every visited object alive, so that no id is reused by a temporary."""
    if value is None or isinstance(value, bool | int | float | str | bytes):
        h.update(repr(value).encode())
        return
    if id(value) in seen or depth <= 0:
        h.update(type(value).__qualname__.encode())
        return
    seen[id(value)] = value
    if isinstance(value, Mapping):
        h.update(b"{")
        for k in sorted(value, key=repr)[:_ITEMS]:
            h.update(repr(k).encode())
            _feed(h, value[k], depth - 1, seen)
        h.update(b"}")
        return
    if isinstance(value, list | tuple | set | frozenset):
        items = sorted(value, key=repr) if isinstance(value, set | frozenset) else value
        h.update(b"[")
        for v in list(items)[:_ITEMS]:
            _feed(h, v, depth - 1, seen)
        h.update(b"]")
        return
    if hasattr(value, "detach") and hasattr(value, "cpu"):  # a torch tensor (no torch import here)
        array = value.detach().cpu().numpy()
        h.update(str(array.dtype).encode() + str(array.shape).encode() + array.tobytes())
        return
    if hasattr(value, "tobytes") and hasattr(value, "dtype"):  # a numpy array or scalar
        h.update(str(value.dtype).encode() + str(getattr(value, "shape", ())).encode() + value.tobytes())
        return
    state_dict = getattr(value, "state_dict", None)
    if callable(state_dict) and not isinstance(value, type):  # a torch module or optimizer
        try:
            _feed(h, dict(state_dict()), depth - 1, seen)
            return
        except Exception:  # a state_dict that needs arguments: fall back to the attributes
            pass
    policy = getattr(value, "policy", None)
    if hasattr(value, "predict") and hasattr(policy, "state_dict"):  # an SB3 model: its networks
        _feed(h, policy, depth - 1, seen)
        return
    h.update(f"{type(value).__module__}.{type(value).__qualname__}".encode())
    attrs = getattr(value, "__dict__", None)
    if attrs is None and hasattr(type(value), "__slots__"):
        attrs = {s: getattr(value, s) for s in type(value).__slots__ if hasattr(value, s)}
    if isinstance(attrs, dict):
        _feed(h, attrs, depth - 1, seen)


def fingerprint(policy: object) -> dict[str, Any]:
    """What identifies ``policy``'s behaviour (module docstring): its class, the hash of the
    class's source, the hash of its state, its ``version``; or what its ``fingerprint()`` says."""
    own = getattr(policy, "fingerprint", None)
    if callable(own):
        return {"custom": json.loads(json.dumps(own(), default=str))}
    cls = type(policy)
    h = hashlib.sha256()
    _feed(h, getattr(policy, "__dict__", {}) or {}, _DEPTH, {})
    out = {"class": f"{cls.__module__}.{cls.__qualname__}", "state": h.hexdigest()[:16]}
    version = getattr(policy, "version", None)
    if version is not None:  # an explicit version stands for the source (the package's agents)
        out["version"] = str(version)
    else:
        out["source"] = _source_hash(cls)
    return out


def _differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    what = {"class": "its class", "source": "its class's source", "state": "its parameters or weights"}
    keys = [k for k in ("class", "source", "state", "version", "custom") if old.get(k) != new.get(k)]
    return [what.get(k, k) for k in keys]


def check_policies(records: str | Path, policies: Mapping[str, object], recorded: Iterable[str] = ()) -> None:
    """Refuse a policy whose records in ``records`` were made by another policy of its name,
    else write the fingerprints of ``policies`` into the sidecar (adopting the names that have
    records but no fingerprint: records written before fingerprints).

    Args:
        records: The records file.
        policies: Name -> the policy about to run.
        recorded: The names that have records in the file.

    Raises:
        PolicyChanged: a policy differs from the one that wrote its records (the message says
            what changed and how to start fresh).
    """
    path = sidecar_path(records)
    stored: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    has_records = set(recorded)
    changed = []
    for name, policy in policies.items():
        new = fingerprint(policy)
        old = stored.get(name)
        if old is None:
            stored[name] = {**new, "adopted": True} if name in has_records else new
            continue
        diffs = _differences(old, new)
        if diffs:
            changed.append(f"{name!r} ({', '.join(diffs)} changed)")
    if changed:
        raise PolicyChanged(
            f"{records} holds records of another policy under the name {', '.join(changed)}: records "
            "are reused by name, so they would give the old policy's numbers. Start fresh: give the "
            "changed policy another name, write to other records (pouring-spill evaluate --out "
            "<folder>), or drop its records (pouring-spill evaluate --fresh)"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    _replace(path, json.dumps(stored, indent=1, sort_keys=True) + "\n")


def forget_policies(records: str | Path, names: Iterable[str]) -> int:
    """Drop every record of ``names`` from ``records`` and their fingerprints (a fresh start for
    a changed policy); returns how many records were dropped."""
    path, drop = Path(records), set(names)
    dropped = 0
    if path.exists():
        kept = []
        for line in path.read_text().splitlines(keepends=True):
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                kept.append(line)  # the store reports corruption itself; keep what it is
                continue
            if isinstance(row, dict) and row.get("policy") in drop:
                dropped += 1
            else:
                kept.append(line)
        _replace(path, "".join(kept))
    side = sidecar_path(path)
    if side.exists():
        stored = {k: v for k, v in json.loads(side.read_text()).items() if k not in drop}
        _replace(side, json.dumps(stored, indent=1, sort_keys=True) + "\n")
    return dropped
