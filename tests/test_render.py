"""Frames a person can read: the pour framed closely, spilled marbles red, labelled panels, GIFs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pouring_env.params import PourParams
from pouring_env.sim.render import label_frame, record_pour, save_video, side_by_side


def _red_pixels(frame: np.ndarray) -> int:
    r, g, b = (frame[..., k].astype(int) for k in range(3))
    return int(((r > 150) & (g < 70) & (b < 70)).sum())


def test_spilled_marbles_are_drawn_red_where_they_left_play() -> None:
    spill, frames = record_pour(PourParams(0.5, 0.9, 0.5), 0, width=240, height=180, fps=4)
    assert spill.outcome.spilled and spill.outcome.spilled_count > 5
    assert _red_pixels(frames[-1]) > 50  # in view, though the simulation froze them on the floor
    assert _red_pixels(frames[0]) == 0  # nothing has spilled before the pour
    clean, frames = record_pour(PourParams(1.5, 0.3, 1.2), 0, width=240, height=180, fps=4)
    assert not clean.outcome.spilled and _red_pixels(frames[-1]) == 0


def test_labelled_side_by_side_gif(tmp_path: Path) -> None:
    a = [np.full((60, 80, 3), v, np.uint8) for v in (10, 20, 30)]
    b = [np.full((60, 80, 3), 200, np.uint8)]
    labelled = [label_frame(f, ["title", "RC=1.00"]) for f in a]
    assert labelled[0].shape[0] > 60 and labelled[0].shape[1] == 80
    frames = side_by_side([labelled, [label_frame(f, ["other", "x"]) for f in b]])
    assert len(frames) == 3 and frames[0].shape[1] == 80 + 6 + 80
    np.testing.assert_array_equal(frames[2][:, -80:], frames[0][:, -80:])  # the short one holds
    path = save_video(frames, tmp_path / "anim.gif", fps=10)
    from PIL import Image

    with Image.open(path) as gif:
        assert gif.n_frames == 3


def test_headless_default_renders_without_any_environment_variable() -> None:
    """The README's main job sets nothing: on headless Linux pouring_env picks OSMesa itself."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    env.pop("WAYLAND_DISPLAY", None)
    code = (
        "import os, pouring_env\n"
        "from pouring_env.params import PourParams\n"
        "from pouring_env.sim.pour import Pour, SimConfig\n"
        "from pouring_env.sim.render import render_frame\n"
        "frame = render_frame(Pour(PourParams(1.5, 0.3, 1.2), 0, SimConfig()), 80, 60)\n"
        "print(os.environ['MUJOCO_GL'], frame.shape, frame.std() > 5)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["osmesa", "(60,", "80,", "3)", "True"]
