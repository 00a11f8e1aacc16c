"""Offscreen rendering of a pour (frames, video).

Headless machines: install OSMesa (``apt-get install -y libosmesa6``) and set
``MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa`` before importing mujoco.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from pouring_env.params import PourParams
from pouring_env.sim import Pour, PourResult, SimConfig, run_pour

DEFAULT_CAMERA = "side"


def render_frame(pour: Pour, width: int = 480, height: int = 360, camera: str = DEFAULT_CAMERA) -> np.ndarray:
    """An RGB frame (height, width, 3) of the pour's current state."""
    with mujoco.Renderer(pour.model, height=height, width=width) as renderer:
        renderer.update_scene(pour.data, camera=camera)
        return renderer.render().copy()


def record_pour(
    params: PourParams,
    seed: int,
    config: SimConfig | None = None,
    width: int = 480,
    height: int = 360,
    fps: int = 25,
) -> tuple[PourResult, list[np.ndarray]]:
    """Simulate a pour and collect frames at about ``fps`` frames per simulated second."""
    frames: list[np.ndarray] = []
    state: dict[str, object] = {"renderer": None, "next_t": 0.0}

    def grab(pour: Pour) -> None:
        if state["renderer"] is None:
            state["renderer"] = mujoco.Renderer(pour.model, height=height, width=width)
        if pour.data.time + 1e-9 >= float(state["next_t"]):  # type: ignore[arg-type]
            renderer = state["renderer"]
            assert isinstance(renderer, mujoco.Renderer)
            renderer.update_scene(pour.data, camera=DEFAULT_CAMERA)
            frames.append(renderer.render().copy())
            state["next_t"] = pour.data.time + 1.0 / fps

    try:
        result, _ = run_pour(params, seed, config, on_check=grab)
    finally:
        if isinstance(state["renderer"], mujoco.Renderer):
            state["renderer"].close()
    return result, frames


def save_video(frames: list[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """Write frames as a video (``.mp4`` needs the ``video`` extra) or an animated ``.gif``."""
    try:
        import imageio.v3 as iio
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError("saving video needs imageio: pip install 'pouring-spill[video]'") from err
    path = Path(path)
    if path.suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps)
    return path
