"""Worlds (``pouring_env.worlds``): named physics variants in the hash, the manifest and the env,
each re-simulating bit for bit and each changing the pour."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import pouring_env  # noqa: F401  (registers the envs)
from pouring_env.dataset import generate, load_dataset
from pouring_env.envs import pouring_spill_v2
from pouring_env.params import PourParams
from pouring_env.paths import data_root, dataset_dir, dataset_name, shipped_dir
from pouring_env.sim.config import SimConfig
from pouring_env.sim.geometry import marble_count
from pouring_env.sim.pour import simulate_pour
from pouring_env.suites import get_suite
from pouring_env.worlds import (
    DESIGN_WORLDS,
    HELD_OUT,
    SHIPPED,
    WORLDS,
    World,
    get_world,
    world_dataset,
    world_of,
)

SPILLY = PourParams(rc=0.8, fu=0.9, rd=0.7)


def test_the_shipped_world_is_the_shipped_configuration() -> None:
    assert WORLDS[SHIPPED].config() == SimConfig()
    assert SimConfig().config_hash() == "4fa8789008b4d727"  # the shipped datasets' hash, unchanged
    assert world_of(SimConfig()) == SHIPPED and world_of(SimConfig(iterations=30)) is None


def test_one_mapping_names_each_worlds_datasets_and_every_user_resolves_it() -> None:
    # the shipped world's train and val are the package's own splits; its final pool is a world's
    assert world_dataset(SHIPPED, "train") == "train" and world_dataset(SHIPPED, "val") == "val"
    assert world_dataset(SHIPPED, "final") == "worlds/shipped/final"
    assert world_dataset("sticky", "val") == "worlds/sticky/val"
    for world in WORLDS:
        for split in ("train", "val", "final"):
            name = world_dataset(world, split)
            assert dataset_name(name) == name  # a shipped name, resolved from the package
            assert dataset_dir(name).parts[-1] == split
    # the env's bank and the suites in a world are the same names
    assert pouring_spill_v2.world_bank(SHIPPED) == "train"
    assert get_suite("val-design", "sticky").dataset == world_dataset("sticky", "val")
    with pytest.raises(ValueError, match="split must be one of"):
        world_dataset("sticky", "test")
    with pytest.raises(ValueError, match="world must be one of"):
        world_dataset("moon", "train")


def test_the_shipped_pours_are_found_from_a_cwd_holding_folders_of_their_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A researcher's cwd often holds train/ and val/: the env's default bank and the suites still
    read the package's pours; a user's own dataset there is theirs by name where they pass it."""
    (tmp_path / "train").mkdir()  # a folder of the user's that holds no dataset
    generate(2, seed=5, out=tmp_path / "val", workers=1, progress=False)  # one that does
    monkeypatch.chdir(tmp_path)
    shipped_val = load_dataset(data_root() / "val")
    assert dataset_dir("train") == data_root() / "train"  # not hidden by the empty folder
    assert dataset_dir("val") == Path("val") and len(load_dataset("val")) == 2  # the user's, by name
    assert shipped_dir("val") == data_root() / "val"
    suite = get_suite("val-design").scenarios(3)
    first = shipped_val[shipped_val["spilled"]].sort_values("trial").iloc[:3]
    assert [s.trial for s in suite] == list(first["trial"])  # the package's val, not the cwd's
    for env_id in ("PouringSpill-v1", "PouringSpill-v2"):
        env = gym.make(env_id)
        env.reset(seed=0)
        assert len(env.unwrapped.bank) == 2574, env_id  # data/train's spills
        env.close()


def test_worlds_hash_apart_and_change_one_part_each() -> None:
    assert len(WORLDS) >= 5  # the shipped one and at least four variants
    hashes = {name: w.config().config_hash() for name, w in WORLDS.items()}
    assert len(set(hashes.values())) == len(WORLDS)
    mechanisms = [WORLDS[w].mechanism for w in DESIGN_WORLDS if w != SHIPPED]
    assert {"pose", "tilt speed", "material", "marble size"} <= set(mechanisms)
    assert len(mechanisms) == len(set(mechanisms))  # one design world per mechanism
    held = {WORLDS[w].mechanism for w in HELD_OUT}
    assert len(HELD_OUT) >= 3 and held - set(mechanisms) and held & set(mechanisms)  # new and known
    assert set(HELD_OUT).isdisjoint(DESIGN_WORLDS) and set(HELD_OUT) | set(DESIGN_WORLDS) == set(WORLDS)
    for w in WORLDS.values():
        assert world_of(w.config()) == w.name
    assert WORLDS["big-marbles"].config().n_full == 90  # 155 x (7.5 / 9)^3, by volume


def test_bad_worlds_and_settings_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="world must be one of"):
        get_world("mars")
    with pytest.raises(ValueError, match="unknown SimConfig settings"):
        World("x", "pose", "typo", {"lip_dx": 0.01})
    with pytest.raises(ValueError, match=r"marble_radius_m=0.02 must be in \[0.004, 0.0125\]"):
        SimConfig(marble_radius_m=0.02)
    with pytest.raises(ValueError, match="tilt_speed_rad_s"):
        SimConfig(tilt_speed_rad_s=0.0)


@pytest.mark.slow
def test_each_world_changes_the_pour_and_resimulates_bit_for_bit(tmp_path: Path) -> None:
    shipped = simulate_pour(SPILLY, 3).outcome
    for name, w in WORLDS.items():
        if name == SHIPPED:
            continue
        out = tmp_path / name
        generate(1, 7, out, workers=1, config=w.config(), progress=False)
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["world"] == name and manifest["config_hash"] == w.config().config_hash()
        row = load_dataset(out).iloc[0]
        again = simulate_pour(PourParams(row["rc"], row["fu"], row["rd"]), int(row["seed"]), w.config())
        assert again.outcome.spilled_count == row["spilled_count"] and again.outcome.rv == row["rv"]
        moved = simulate_pour(SPILLY, 3, w.config()).outcome
        assert (moved.marble_count, moved.spilled_count, moved.poured_count) != (
            shipped.marble_count,
            shipped.spilled_count,
            shipped.poured_count,
        ), f"{name} left this pour unchanged"


def test_the_env_takes_a_world_and_reports_it() -> None:
    env = gym.make("PouringSpill-v1")
    _, info = env.reset(seed=0)
    assert info["world"] == SHIPPED
    with pytest.warns(UserWarning, match="simulates first pours until one spills"):
        sticky = gym.make("PouringSpill-v1", world="sticky", sim_config=None)
    assert sticky.unwrapped.sim_config == WORLDS["sticky"].config()  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="not both"):
        gym.make("PouringSpill-v1", world="sticky", sim_config=SimConfig())
    with pytest.raises(ValueError, match="world must be one of"):
        gym.make("PouringSpill-v1", world="mars")
    with pytest.raises(ValueError, match="recorded under configuration"):  # the shipped bank
        gym.make("PouringSpill-v1", world="sticky", scenarios="train")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings(
            "ignore", message=".*PouringSpill-v1 is out of date", category=DeprecationWarning
        )
        gym.make("PouringSpill-v1", world="sticky", simulated_resets=True)  # asked for: no warning
        lip_back = gym.make("PouringSpill-v2", world="lip-back")  # its shipped bank: no warning
    _, info = lip_back.reset(seed=0)
    assert info["world"] == "lip-back" and info["reset_pours"] == 0


def test_v2_in_a_world_without_pours_says_what_v2_does(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pouring_spill_v2, "world_bank", lambda world: None)  # a world that ships none
    with pytest.warns(UserWarning, match="PouringSpill-v2: world 'bouncy' ships no pours") as caught:
        bouncy = gym.make("PouringSpill-v2", world="bouncy")
    assert not any("use PouringSpill-v2" in str(w.message) for w in caught)  # not v1's advice
    assert bouncy.unwrapped.simulated_resets  # type: ignore[attr-defined]


@pytest.mark.slow
def test_a_world_env_steps_in_that_world() -> None:
    env = gym.make("PouringSpill-v1", world="big-marbles", simulated_resets=True, max_retries=1)
    _, info = env.reset(seed=0, options={"params": SPILLY.as_dict(), "only_spill": False})
    assert info["world"] == "big-marbles" and info["reset_pours"] == 1
    assert info["marble_count"] == marble_count(0.9, 90)
    _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["world"] == "big-marbles" and info["marble_count"] == marble_count(0.65, 90)  # FU mid-range


def test_shift_curves_and_the_paired_change() -> None:
    from benchmarks.world_shift import shift
    from pouring_env.analysis import SPILL_CURVE_BINS as BINS
    from pouring_env.analysis import binned_rates

    rng = np.random.default_rng(0)
    n = 400
    base = pd.DataFrame({"trial": np.arange(n), **{v: rng.uniform(BINS[v][0], BINS[v][-1], n) for v in BINS}})
    shipped = base.assign(spilled=base["rd"] < 0.9)
    world = base.assign(spilled=base["rd"] < 1.1)  # spills more, and only more
    rows = binned_rates(world, "rd", BINS["rd"])
    assert [r["p"] for r in rows] == [1.0, 1.0, 1.0, 1.0, 0.0]
    assert sum(r["n"] for r in rows) == n and all(r["ci"][0] < r["ci"][1] for r in rows)  # Wilson
    out = shift(world, shipped, resamples=500)
    d = out["paired_difference"]
    assert d["became_clean"] == 0 and d["became_spill"] == int(
        ((base["rd"] >= 0.9) & (base["rd"] < 1.1)).sum()
    )
    assert d["mean"] == pytest.approx(d["became_spill"] / n) and d["ci"][0] > 0
    assert out["curves"]["rd"]["shipped"][2]["p"] == 0.0 and out["curves"]["rd"]["world"][2]["p"] == 1.0


def test_the_committed_shift_table_is_the_packages_rendering_of_its_results(tmp_path: Path) -> None:
    """The published world-shift table is made by the package from the committed results."""
    from benchmarks import RESULTS
    from benchmarks.world_shift import shift_markdown, shift_plot

    folder = RESULTS / "worlds"
    result = json.loads((folder / "shift.json").read_text())
    assert shift_markdown(result) == (folder / "shift.md").read_text()
    shift_plot(result, tmp_path / "shift.png")
    assert (tmp_path / "shift.png").stat().st_size > 10_000


def test_a_bank_still_being_generated_is_not_drawn_from(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    from pouring_env.dataset import dataset_dir, is_complete_dataset

    bank = tmp_path / "worlds" / "lip-back" / "train"
    shutil.copytree(dataset_dir("worlds/lip-back/train"), bank)
    assert is_complete_dataset(bank)
    (bank / "shard-00003.json").unlink()  # a shard not yet written
    assert not is_complete_dataset(bank)
    assert not is_complete_dataset(tmp_path / "nothing")
    monkeypatch.setattr(pouring_spill_v2, "is_complete_dataset", lambda name: False)
    assert pouring_spill_v2.world_bank("lip-back") is None  # v2 then simulates, with its warning
