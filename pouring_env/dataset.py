"""Trial datasets: parallel, deterministic, resumable generation in checksummed Parquet shards.

Layout of a dataset directory::

    manifest.json              n, seed, shard size, simulator config and its hash, package version
    shard-00000.parquet        rows of trials [0, shard_size)
    shard-00000.json           sha256 of the parquet file, row count, invalid trials
    ...

Trial ``i`` depends only on ``(seed, i)``: its parameters and then its marble arrangement's seed
come from ``pouring_env.seeding.stream(seed, i)``, whatever the number of workers or
the order of completion. Shards are written by the parent process only, each atomically (write to
a temporary file, fsync, rename), the parquet file before its sidecar; a shard without a sidecar
or whose checksum disagrees is regenerated. Invalid (unstable) trials are listed in the sidecar
and never written as rows.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import mujoco
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm.auto import tqdm

from pouring_env.params import PourParams, sample_params
from pouring_env.paths import MANIFEST, dataset_dir
from pouring_env.provenance import atomic_write
from pouring_env.seeding import stream
from pouring_env.sim.pour import SimConfig, SimulationError, result_record, simulate_pour
from pouring_env.worlds import world_of

Backend = Literal["process", "ray"]
DEFAULT_SHARD_SIZE = 100
# Version of the outcome columns. 2: ``poured_count`` counts marbles that left the source and RV
# follows from it (the paper's RV); ``in_target_count`` added. 1 counted marbles in the target.
OUTCOME_SCHEMA = 2


class DatasetError(RuntimeError):
    """A dataset directory that cannot be resumed or loaded as it is."""


def trial_params(seed: int, index: int) -> tuple[PourParams, int]:
    """The parameters and the simulator seed of trial ``index`` of a dataset with ``seed``."""
    rng = stream(seed, index)
    params = sample_params(rng)
    sim_seed = int(rng.integers(0, 2**31 - 1))
    return params, sim_seed


@dataclass(frozen=True, slots=True)
class TrialTask:
    index: int
    params: PourParams
    sim_seed: int
    config: SimConfig


def run_trial(task: TrialTask) -> dict[str, Any]:
    """Simulate one trial; an unstable one comes back with ``invalid_reason`` and no outcome."""
    try:
        result = simulate_pour(task.params, task.sim_seed, task.config)
    except SimulationError as err:
        return {"trial": task.index, "invalid_reason": str(err)}
    return {"trial": task.index, **result_record(result)}


def _package_version() -> str:
    from pouring_env import __version__

    return __version__


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def map_trials(
    tasks: Iterable[TrialTask],
    workers: int | None = None,
    backend: Backend = "process",
) -> Iterator[dict[str, Any]]:
    """Run trials in parallel, yielding records as they complete (in completion order)."""
    tasks = list(tasks)
    workers = workers or default_workers()
    if backend == "ray":
        yield from _map_ray(tasks)
        return
    if workers == 1 or len(tasks) <= 1:  # a pool's start-up costs more than one pour
        for task in tasks:
            yield run_trial(task)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        pending: set[Future[dict[str, Any]]] = set()
        queue = iter(tasks)
        for task in queue:  # keep a bounded number in flight so memory stays flat
            pending.add(pool.submit(run_trial, task))
            if len(pending) >= 4 * workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
                nxt = next(queue, None)
                if nxt is not None:
                    pending.add(pool.submit(run_trial, nxt))


def _map_ray(tasks: list[TrialTask]) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError as err:
        raise ImportError("the ray backend needs the ray extra: pip install 'pouring-spill[ray]'") from err
    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS"), ignore_reinit_error=True)
    remote = ray.remote(run_trial)
    refs = [remote.remote(t) for t in tasks]
    while refs:
        ready, refs = ray.wait(refs, num_returns=1)
        yield ray.get(ready[0])


# ------------------------------------------------------------------------------ shards


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_write_json(path: Path, payload: dict[str, Any]) -> None:
    atomic_write(path, lambda p: p.write_text(json.dumps(payload, indent=2, sort_keys=True)))


def shard_ranges(n: int, shard_size: int) -> list[range]:
    return [range(s, min(s + shard_size, n)) for s in range(0, n, shard_size)]


def _shard_paths(out: Path, k: int) -> tuple[Path, Path]:
    return out / f"shard-{k:05d}.parquet", out / f"shard-{k:05d}.json"


def shard_is_valid(out: Path, k: int, trials: range) -> bool:
    """Whether shard ``k`` exists complete: sidecar present, checksum and trial set agree."""
    data, meta = _shard_paths(out, k)
    if not (data.exists() and meta.exists()):
        return False
    try:
        info = json.loads(meta.read_text())
        if info.get("sha256") != _sha256(data):
            return False
        rows = pq.read_table(data, columns=["trial"]).column("trial").to_pylist()
    except (OSError, ValueError, pa.ArrowException):
        return False
    invalid = [int(x["trial"]) for x in info.get("invalid", [])]
    return sorted(rows + invalid) == list(trials)


def _write_shard(out: Path, k: int, records: list[dict[str, Any]]) -> None:
    data, meta = _shard_paths(out, k)
    valid = sorted((r for r in records if "invalid_reason" not in r), key=lambda r: r["trial"])
    invalid = sorted(
        ({"trial": r["trial"], "reason": r["invalid_reason"]} for r in records if "invalid_reason" in r),
        key=lambda r: r["trial"],
    )
    table = pa.Table.from_pylist(valid) if valid else pa.table({"trial": pa.array([], pa.int64())})
    atomic_write(data, lambda p: pq.write_table(table, p))
    _atomic_write_json(
        meta,
        {"sha256": _sha256(data), "rows": len(valid), "invalid": invalid, "outcome_schema": OUTCOME_SCHEMA},
    )


@dataclass(frozen=True, slots=True)
class GenerationSummary:
    rows: int
    invalid: int
    spill_rate: float
    shards_written: int
    shards_reused: int
    out: str


def generate(
    n: int,
    seed: int,
    out: str | Path,
    workers: int | None = None,
    backend: Backend = "process",
    config: SimConfig | None = None,
    shard_size: int = DEFAULT_SHARD_SIZE,
    progress: bool = True,
) -> GenerationSummary:
    """Generate (or resume) a dataset of ``n`` paper-distribution trials into ``out``.

    Raises:
        DatasetError: ``out`` holds a dataset with another seed, size, shard size or simulator
            configuration (resuming would mix versions).
        ValueError: ``n``, ``shard_size`` or ``workers`` out of range.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if shard_size < 1:
        raise ValueError(f"shard_size must be >= 1, got {shard_size}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    config = config or SimConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "n": n,
        "seed": seed,
        "shard_size": shard_size,
        "config_hash": config.config_hash(),
        "config": dataclasses.asdict(config),
        "world": world_of(config),
        "package_version": _package_version(),
        "mujoco_version": mujoco.__version__,
        "outcome_schema": OUTCOME_SCHEMA,
    }
    existing = out / MANIFEST
    if existing.exists():
        old = json.loads(existing.read_text())
        _check_schema(out, old)
        for key in ("n", "seed", "shard_size", "config_hash", "package_version"):
            if old.get(key) != manifest[key]:
                raise DatasetError(
                    f"{out} holds a dataset with {key}={old.get(key)!r}, this run has {manifest[key]!r}; "
                    "use another --out (or delete it) rather than mix versions"
                )
    else:
        _atomic_write_json(existing, manifest)

    ranges = shard_ranges(n, shard_size)
    todo = [k for k, r in enumerate(ranges) if not shard_is_valid(out, k, r)]
    reused = len(ranges) - len(todo)
    tasks = [TrialTask(i, *trial_params(seed, i), config) for k in todo for i in ranges[k]]
    buckets: dict[int, list[dict[str, Any]]] = {k: [] for k in todo}
    bar = tqdm(total=len(tasks), disable=not progress, unit="pour", desc=f"generate {out.name}")
    for record in map_trials(tasks, workers, backend):
        k = record["trial"] // shard_size
        buckets[k].append(record)
        if len(buckets[k]) == len(ranges[k]):
            _write_shard(out, k, buckets.pop(k))
        bar.update(1)
    bar.close()
    df = load_dataset(out)
    invalid = sum(len(json.loads(_shard_paths(out, k)[1].read_text())["invalid"]) for k in range(len(ranges)))
    summary = GenerationSummary(
        rows=len(df),
        invalid=invalid,
        spill_rate=float(df["spilled"].mean()) if len(df) else float("nan"),
        shards_written=len(todo),
        shards_reused=reused,
        out=str(out),
    )
    if progress:
        tqdm.write(
            f"{summary.rows} rows, spill rate {summary.spill_rate:.3f}, {summary.invalid} invalid trials, "
            f"{summary.shards_written} shards written, {summary.shards_reused} reused"
        )
    return summary


def _check_schema(path: Path, manifest: dict[str, Any]) -> None:
    found = manifest.get("outcome_schema", 1)
    if found != OUTCOME_SCHEMA:
        raise DatasetError(
            f"{path} has outcome schema {found}, this version reads {OUTCOME_SCHEMA}: "
            f"run `pouring-spill migrate --path {path}` (recomputes the derived columns, no simulation)"
        )


def migrate_dataset(path: str | Path, n_full: int | None = None) -> int:
    """Bring a dataset's outcome columns to ``OUTCOME_SCHEMA`` without re-simulating.

    Schema 1 -> 2: ``in_target_count`` = old ``poured_count``; ``poured_count`` = marbles out of
    the source (``marble_count - remaining_in_source``); ``rv`` = poured_count / N_full / rc.
    Each shard is rewritten atomically and marked in its sidecar, so a killed migration resumes.
    Returns the number of shards rewritten.
    """
    from pouring_env.sim.geometry import N_FULL

    path = Path(path)
    manifest_path = path / MANIFEST
    manifest = json.loads(manifest_path.read_text())
    n_full = n_full or N_FULL
    rewritten = 0
    for meta in sorted(path.glob("shard-*.json")):
        info = json.loads(meta.read_text())
        if info.get("outcome_schema", 1) == OUTCOME_SCHEMA:
            continue
        data = meta.with_suffix(".parquet")
        if info.get("sha256") != _sha256(data):
            raise DatasetError(f"{data} is corrupt: its checksum does not match {meta.name}")
        df = pd.read_parquet(data)
        if len(df):
            pos = list(df.columns).index("poured_count")
            df.insert(pos + 1, "in_target_count", df["poured_count"].astype("int64"))
            df["poured_count"] = (df["marble_count"] - df["remaining_in_source"]).astype("int64")
            df["rv"] = df["poured_count"] / n_full / df["rc"]
        table = pa.Table.from_pandas(df, preserve_index=False)

        def write(p: Path, t: pa.Table = table) -> None:
            pq.write_table(t, p)

        atomic_write(data, write)
        _atomic_write_json(meta, {**info, "sha256": _sha256(data), "outcome_schema": OUTCOME_SCHEMA})
        rewritten += 1
    _atomic_write_json(manifest_path, {**manifest, "outcome_schema": OUTCOME_SCHEMA})
    return rewritten


def is_dataset(path: str | Path) -> bool:
    """Whether ``path`` (a directory, or a shipped dataset by name: ``dataset_dir``) holds a
    dataset, i.e. its manifest."""
    return (dataset_dir(path) / MANIFEST).exists()


def shard_progress(path: str | Path) -> tuple[int, int, int] | None:
    """A dataset's (shards written, shards planned, trials planned) by its manifest, a written
    shard being one with its sidecar (``load_dataset`` checks their checksums); None where
    ``path`` (as ``is_dataset``) holds no dataset."""
    folder = dataset_dir(path)
    if not is_dataset(folder):
        return None
    manifest = json.loads((folder / MANIFEST).read_text())
    shards = shard_ranges(int(manifest["n"]), int(manifest["shard_size"]))
    written = sum(_shard_paths(folder, k)[1].exists() for k in range(len(shards)))
    return written, len(shards), int(manifest["n"])


def is_complete_dataset(path: str | Path) -> bool:
    """Whether ``path`` (as ``is_dataset``) holds a dataset with every shard its manifest plans
    written (``shard_progress``). A generation still running, or killed, leaves one that is not."""
    progress = shard_progress(path)
    return progress is not None and progress[0] == progress[1]


def load_dataset(path: str | Path, verify: bool = True) -> pd.DataFrame:
    """Load every complete shard of a dataset into one DataFrame sorted by trial.

    Args:
        path: A dataset directory, or a shipped split by name (``"val"``, or ``"data/val"`` from
            any directory: ``pouring_env.paths.dataset_dir``).
        verify: Check every shard's checksum.

    Raises:
        DatasetError: a shard's checksum disagrees with its sidecar (corrupt file).
    """
    path = dataset_dir(path)
    if not (path / MANIFEST).exists():
        raise DatasetError(f"{path} is not a dataset directory (no {MANIFEST})")
    _check_schema(path, json.loads((path / MANIFEST).read_text()))
    frames = []
    for meta in sorted(path.glob("shard-*.json")):
        data = meta.with_suffix(".parquet")
        if verify and json.loads(meta.read_text()).get("sha256") != _sha256(data):
            raise DatasetError(f"{data} is corrupt: its checksum does not match {meta.name}")
        frames.append(pd.read_parquet(data))
    if not frames:
        return pd.DataFrame()
    df = pd.concat([f for f in frames if len(f)], ignore_index=True)
    return df.sort_values("trial").reset_index(drop=True)
