import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from pouring_env.dataset import DatasetError, generate, load_dataset, shard_is_valid, trial_params
from pouring_env.sim.pour import SimConfig

# Cheap pours keep these tests fast: the dataset machinery does not depend on the physics.
FAST = SimConfig(max_sim_time_s=0.4, settle_time_s=0.1, early_exit=False)
DETERMINISTIC = ["trial", "rc", "fu", "rd", "seed", "spilled", "spilled_count", "poured_count", "rv", "steps"]


def test_trial_depends_only_on_seed_and_index() -> None:
    assert trial_params(3, 7) == trial_params(3, 7)
    assert trial_params(3, 7) != trial_params(3, 8)
    assert trial_params(3, 7) != trial_params(4, 7)


def test_same_rows_whatever_the_number_of_workers(tmp_path: Path) -> None:
    generate(6, 11, tmp_path / "w1", workers=1, config=FAST, shard_size=4, progress=False)
    generate(6, 11, tmp_path / "w2", workers=2, config=FAST, shard_size=3, progress=False)
    a, b = load_dataset(tmp_path / "w1"), load_dataset(tmp_path / "w2")
    assert list(a["trial"]) == list(range(6))
    pd.testing.assert_frame_equal(a[DETERMINISTIC], b[DETERMINISTIC])
    assert a["rc"].dtype == float and a["spilled"].dtype == bool and a["poured_count"].dtype == "int64"


def test_corrupt_shard_is_detected_and_regenerated(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    generate(4, 5, out, workers=1, config=FAST, shard_size=2, progress=False)
    before = load_dataset(out)
    shard = out / "shard-00001.parquet"
    shard.write_bytes(shard.read_bytes()[:-20] + b"\x00" * 20)
    with pytest.raises(DatasetError, match="corrupt"):
        load_dataset(out)
    assert not shard_is_valid(out, 1, range(2, 4))
    summary = generate(4, 5, out, workers=1, config=FAST, shard_size=2, progress=False)
    assert summary.shards_written == 1 and summary.shards_reused == 1
    pd.testing.assert_frame_equal(load_dataset(out)[DETERMINISTIC], before[DETERMINISTIC])


def test_partial_shard_without_sidecar_is_regenerated(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    generate(4, 5, out, workers=1, config=FAST, shard_size=2, progress=False)
    (out / "shard-00000.json").unlink()
    summary = generate(4, 5, out, workers=1, config=FAST, shard_size=2, progress=False)
    assert summary.shards_written == 1 and summary.rows == 4


def test_resume_with_other_config_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    generate(2, 5, out, workers=1, config=FAST, shard_size=2, progress=False)
    other = SimConfig(max_sim_time_s=0.5, settle_time_s=0.1, early_exit=False)
    with pytest.raises(DatasetError, match="config_hash"):
        generate(2, 5, out, workers=1, config=other, shard_size=2, progress=False)
    with pytest.raises(DatasetError, match="seed"):
        generate(2, 6, out, workers=1, config=FAST, shard_size=2, progress=False)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="n must"):
        generate(0, 1, "/tmp/unused-ds", progress=False)
    with pytest.raises(ValueError, match="workers"):
        generate(1, 1, "/tmp/unused-ds", workers=0, progress=False)


KILL_SCRIPT = """
import sys
from pouring_env.dataset import generate
from pouring_env.sim.pour import SimConfig
FAST = SimConfig(max_sim_time_s=0.4, settle_time_s=0.1, early_exit=False)
generate(16, 21, sys.argv[1], workers=2, config=FAST, shard_size=2, progress=False)
"""


@pytest.mark.slow
def test_sigkill_mid_run_then_resume_gives_exactly_the_uninterrupted_rows(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    script = tmp_path / "gen.py"
    script.write_text(KILL_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), str(out)], start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("shard-*.json"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the whole group: parent and workers
    proc.wait()
    done_before = len(list(out.glob("shard-*.json")))
    assert 1 <= done_before < 8, "the run must be killed part-way"
    subprocess.run([sys.executable, str(script), str(out)], check=True)
    ref = tmp_path / "ref"
    subprocess.run([sys.executable, str(script), str(ref)], check=True)
    a, b = load_dataset(out), load_dataset(ref)
    assert list(a["trial"]) == list(range(16))  # none missing, none duplicated
    pd.testing.assert_frame_equal(a[DETERMINISTIC], b[DETERMINISTIC])
    assert json.loads((out / "manifest.json").read_text())["n"] == 16


@pytest.mark.slow
def test_ray_backend_matches_process_backend(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    try:
        generate(4, 9, tmp_path / "ray", backend="ray", config=FAST, shard_size=2, progress=False)
    finally:
        ray.shutdown()
    generate(4, 9, tmp_path / "proc", workers=2, config=FAST, shard_size=2, progress=False)
    a, b = load_dataset(tmp_path / "ray"), load_dataset(tmp_path / "proc")
    pd.testing.assert_frame_equal(a[DETERMINISTIC], b[DETERMINISTIC])


def test_schema_1_dataset_is_refused_then_migrated_without_simulation(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from pouring_env.dataset import _sha256, migrate_dataset

    out = tmp_path / "ds"
    generate(4, 5, out, workers=1, config=FAST, shard_size=2, progress=False)
    current = load_dataset(out)
    # rewrite it as schema 1 did: poured_count counted the marbles in the target
    for meta in out.glob("shard-*.json"):
        data = meta.with_suffix(".parquet")
        df = pd.read_parquet(data)
        df["poured_count"] = df.pop("in_target_count")
        df["rv"] = 0.0
        pq.write_table(__import__("pyarrow").Table.from_pandas(df, preserve_index=False), data)
        info = json.loads(meta.read_text())
        info.pop("outcome_schema")
        info["sha256"] = _sha256(data)
        meta.write_text(json.dumps(info))
    manifest = json.loads((out / "manifest.json").read_text())
    manifest.pop("outcome_schema")
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="migrate"):
        load_dataset(out)
    assert migrate_dataset(out) == 2
    assert migrate_dataset(out) == 0  # idempotent
    migrated = load_dataset(out)
    pd.testing.assert_frame_equal(
        migrated[[*DETERMINISTIC, "in_target_count"]], current[[*DETERMINISTIC, "in_target_count"]]
    )
