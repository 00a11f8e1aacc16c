"""The main job, `pouring-spill explain`, end to end in small: analysis on the ensemble, the
default agent's proposal, replications with intervals next to the predictions, the figures and
the animation."""

from __future__ import annotations

from pathlib import Path

import pytest

from causal_agent import cli


@pytest.mark.slow
def test_explain_replicates_and_animates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cli.main(
        [
            "explain",
            "--rc", "0.70", "--fu", "0.51", "--rd", "0.70", "--rv", "0.728",
            "--replications", "2", "--workers", "1", "--figures", str(tmp_path),
        ]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert "per-variable analysis (probabilistic actual causation) on the shipped ensemble" in out
    assert "RD: path RD -> S" in out
    assert "proposal (greedy-v2 agent): retry with" in out and "expected return" in out
    assert out.count("95% Wilson") == 2 and "model P(S | do)" in out and "reward of the retry pour" in out
    for name in ("actual_causation.png", "causal_probabilities.png", "pour_retry.gif", "pour_retry.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
    from PIL import Image

    with Image.open(tmp_path / "pour_retry.gif") as gif:
        assert gif.n_frames > 10 and gif.width > gif.height  # two panels side by side


def test_explain_rejects_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as err:
        cli.main(["explain", "--rc", "3.0", "--fu", "0.5", "--rd", "1.0", "--rv", "0.5"])
    assert err.value.code == 2 and "rc" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["explain", "--rc", "1.0", "--fu", "0.5", "--rd", "1.0", "--replications", "-1"])


@pytest.mark.slow
def test_explain_without_opengl_skips_only_the_animation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from pouring_env.sim import render

    def no_gl(self: object, model: object) -> None:
        raise render.RenderError("no OpenGL context (test)")

    monkeypatch.setattr(render.PourRenderer, "_context", no_gl)
    args = [
        "explain",
        "--rc", "0.70", "--fu", "0.51", "--rd", "0.70", "--rv", "0.728",
        "--replications", "1", "--workers", "1", "--figures", str(tmp_path),
        "--single-model",  # the paper's one model: the ensemble's analysis is the test above
    ]  # fmt: skip
    cli.main(args)
    captured = capsys.readouterr()
    assert "animation skipped: no OpenGL context (test)" in captured.err
    assert (tmp_path / "actual_causation.png").exists() and not (tmp_path / "pour_retry.gif").exists()
    # the replications are records: the same command reuses them and prints the same
    records = (tmp_path / "replications.jsonl").read_text()
    assert records.count("\n") == 2  # one pour of the original, one of the retry
    cli.main(args)
    assert (
        capsys.readouterr().out == captured.out and (tmp_path / "replications.jsonl").read_text() == records
    )


def test_evaluate_in_a_world_without_its_pours_names_the_worlds_that_have_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from pouring_env import dataset

    real = dataset.is_dataset
    monkeypatch.setattr(  # as if bouncy shipped no val pours, whatever a later job commits
        dataset, "is_dataset", lambda d: False if str(d) == "worlds/bouncy/val" else real(d)
    )
    with pytest.raises(SystemExit) as err:
        cli.main(
            ["evaluate", "give-up", "--suite", "val-design", "--world", "bouncy", "--out", str(tmp_path)]
        )
    message = capsys.readouterr().err
    assert err.value.code != 0 and "world 'bouncy' ships no val pours" in message
    assert "lip-back" in message and "pouring-spill generate --world bouncy" in message
    assert not (tmp_path / "val-design@bouncy").exists()  # refused before any folder or pour


def test_worlds_lists_every_world_and_which_of_its_pours_ship(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from pouring_env import dataset
    from pouring_env.worlds import HELD_OUT, WORLDS

    (tmp_path / "train").mkdir()  # a user's own folder of that name is not the package's data/train
    monkeypatch.chdir(tmp_path)

    real = dataset.shard_progress
    monkeypatch.setattr(  # as if bouncy's train bank were half generated, whatever a job commits
        dataset,
        "shard_progress",
        lambda p: (10, 20, 2000) if Path(p).parts[-2:] == ("bouncy", "train") else real(p),
    )
    cli.main(["worlds"])
    rows = {line.split(" | ")[0].removeprefix("| "): line for line in capsys.readouterr().out.splitlines()}
    for name in WORLDS:
        label = f"{name} (held out)" if name in HELD_OUT else name
        assert label in rows, name
    assert rows["lip-back"].endswith("| 2,000 | 1,000 | 1,000 |")  # the banks a v2 env and evaluate read
    assert "10 of 20 shards (being generated)" in rows["bouncy (held out)"]
    assert rows["shipped"].split(" | ")[3:5] == ["6,000", "3,000"]  # data/train and data/val


def test_train_rl_takes_every_algorithm_and_names_every_set(capsys: pytest.CaptureFixture[str]) -> None:
    from causal_agent.rl import CONFIGS

    doc = " ".join((cli.train_rl.__doc__ or "").split())
    for algo, sets in CONFIGS.items():
        assert algo in doc and all(name in doc for name in sets), algo
        with pytest.raises(SystemExit) as err:  # parsed, then refused by the run: nothing trains
            cli.main(["train-rl", "--algo", algo, "--config", "nope"])
        assert err.value.code == 2 and "config must be one of" in capsys.readouterr().err
