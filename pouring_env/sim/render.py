"""Offscreen rendering of a pour: frames a person can read, videos, side-by-side animations.

Headless machines: install OSMesa (``apt-get install -y libosmesa6``) and set
``MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa`` before importing mujoco.

What a frame shows: the pour framed closely from the side (a free camera placed from the trial's
layout), both cups see-through so the marbles inside show, marbles green while in play and red
once they have spilled. A spilled marble is taken out of the dynamics and set on the floor
(``pouring_env.sim.pour.Pour.freeze``), far below the view; ``SpillTracker`` remembers where it was
last seen in play and the frame draws it there, in red.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from pouring_env.params import PourParams
from pouring_env.sim import geometry as geo
from pouring_env.sim.outcome import in_source, in_target, marble_positions
from pouring_env.sim.pour import Pour, PourResult, SimConfig, run_pour
from pouring_env.sim.scene import TARGET_RIM_Z_M

CUP_ALPHA = 0.12
"""Opacity of the cup walls in frames (the simulation's own colours are more opaque)."""
IN_PLAY_RGBA = (0.15, 0.65, 0.25, 1.0)
SPILLED_RGBA = (0.9, 0.1, 0.1, 1.0)


class RenderError(RuntimeError):
    """No OpenGL context could be made (e.g. no display and MUJOCO_GL not set to osmesa/egl)."""


class SpillTracker:
    """An ``on_check`` callback that remembers each marble's last position while in play.

    Spilled marbles are frozen on the floor by the simulation; frames draw them where they
    were last seen in play instead (``display_positions``)."""

    def __init__(self) -> None:
        self.last: np.ndarray | None = None

    def __call__(self, pour: Pour) -> None:
        pos = marble_positions(pour.data, pour.index)
        if self.last is None or len(self.last) != len(pos):
            self.last = pos.copy()
        live = ~pour.frozen
        self.last[live] = pos[live]

    def display_positions(self, pour: Pour) -> np.ndarray:
        pos = marble_positions(pour.data, pour.index).copy()
        if self.last is not None and len(self.last) == len(pos):
            pos[pour.frozen] = self.last[pour.frozen]
        return pos


def spilled_now(pour: Pour, final: bool) -> np.ndarray:
    """Marbles to draw red: those decided spilled (frozen) so far and, once the pour is over
    (``final``), every marble outside both cups (the outcome's definition)."""
    spilled = pour.frozen.copy()
    if final:
        pos = marble_positions(pour.data, pour.index)
        r = pour.config.marble_radius_m
        spilled |= ~in_target(pos, pour.layout.target, r) & ~in_source(
            pos, pour.data, pour.index, pour.layout, r
        )
    return spilled


def close_camera(pour: Pour) -> mujoco.MjvCamera:
    """A free camera that frames the target's rim and the tilting source from the side."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    source_reach = 2 * geo.SOURCE_CUP.apothem_m + 2 * geo.WALL_THICKNESS_M
    left = pour.layout.lip_pos[0] - source_reach  # the upright source's far wall
    right = pour.layout.target.outer_radius_m
    cam.lookat[:] = [(left + right) / 2, 0.0, TARGET_RIM_Z_M + 0.035]
    cam.distance = max(0.3, 1.3 * (right - left))
    cam.azimuth = 90.0  # looking along +y, as the "side" camera
    cam.elevation = -12.0
    return cam


class PourRenderer:
    """One GL context and render context for every pour of this project's scene.

    ``mujoco.Renderer`` binds one compiled model, and every pour compiles its own (cup sizes and
    marble counts differ). Our scenes hold no meshes, textures or height fields, so the render
    context of the first model serves them all; only the abstract scene is refreshed per frame.
    That is why this is written here rather than taken from ``mujoco.Renderer``.
    """

    def __init__(self, width: int = 480, height: int = 360) -> None:
        self.width, self.height = int(width), int(height)
        self._gl: Any = None
        self._ctx: mujoco.MjrContext | None = None
        self._scene: mujoco.MjvScene | None = None
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._buffer = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def _context(self, model: mujoco.MjModel) -> tuple[mujoco.MjrContext, mujoco.MjvScene]:
        if model.nmesh or model.ntex or model.nhfield or model.nflex or model.nskin:
            raise ValueError(
                "PourRenderer serves scenes without meshes, textures, height fields, flexes or skins"
            )
        if self._ctx is None:
            if self.width > model.vis.global_.offwidth or self.height > model.vis.global_.offheight:
                g = model.vis.global_
                raise ValueError(
                    f"width, height must be at most {g.offwidth} x {g.offheight} (the scene's "
                    f"offscreen buffer), got {self.width} x {self.height}"
                )
            try:
                self._gl = mujoco.GLContext(self.width, self.height)
                self._gl.make_current()
                self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
            # any failure: each GL backend raises its own types (PyOpenGL's NullFunctionError when
            # the OSMesa library is missing), and every one means the same thing here
            except Exception as err:
                self._gl = None
                gl = os.environ.get("MUJOCO_GL", "unset")
                raise RenderError(
                    f"no OpenGL context for offscreen rendering (MUJOCO_GL={gl}): {err}. On a headless "
                    "machine set MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa before importing mujoco "
                    "(apt-get install -y libosmesa6)"
                ) from err
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
            self._scene = mujoco.MjvScene(model, maxgeom=4000)
        else:
            self._gl.make_current()
        assert self._scene is not None
        return self._ctx, self._scene

    def render(
        self,
        pour: Pour,
        *,
        positions: np.ndarray | None = None,
        spilled: np.ndarray | None = None,
        camera: mujoco.MjvCamera | None = None,
    ) -> np.ndarray:
        """An RGB frame (height, width, 3) of the pour's current state.

        Args:
            pour: The pour to draw.
            positions: Where to draw each marble (default: where it is).
            spilled: Marbles to draw red (default: ``spilled_now(pour, final=False)``).
            camera: Default ``close_camera(pour)``.
        """
        model, data = pour.model, pour.data
        ctx, scene = self._context(model)
        cam = camera if camera is not None else close_camera(pour)
        mujoco.mjv_updateScene(model, data, self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
        spilled = spilled_now(pour, final=False) if spilled is None else spilled
        marble_of = {int(g): i for i, g in enumerate(pour.index.marble_geoms)}
        for k in range(scene.ngeom):
            g = scene.geoms[k]
            if g.objtype != mujoco.mjtObj.mjOBJ_GEOM:
                continue
            i = marble_of.get(int(g.objid))
            if i is None:
                if g.rgba[3] > 0:  # the cups (the removed funnel is already invisible)
                    g.rgba[3] = min(float(g.rgba[3]), CUP_ALPHA)
                continue
            g.rgba[:] = SPILLED_RGBA if spilled[i] else IN_PLAY_RGBA
            if positions is not None:
                g.pos[:] = positions[i]
        mujoco.mjr_render(self._rect, scene, ctx)
        mujoco.mjr_readPixels(self._buffer, None, self._rect, ctx)
        return np.flipud(self._buffer).copy()

    def close(self) -> None:
        if self._ctx is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> PourRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def render_frame(pour: Pour, width: int = 480, height: int = 360) -> np.ndarray:
    """An RGB frame of the pour's current state (a renderer made for this one frame)."""
    with PourRenderer(width, height) as renderer:
        return renderer.render(pour)


def record_pour(
    params: PourParams,
    seed: int,
    config: SimConfig | None = None,
    width: int = 480,
    height: int = 360,
    fps: int = 25,
    renderer: PourRenderer | None = None,
) -> tuple[PourResult, list[np.ndarray]]:
    """Simulate a pour and collect frames at about ``fps`` frames per simulated second; the
    last frame shows the outcome (every marble outside both cups red)."""
    frames: list[np.ndarray] = []
    tracker = SpillTracker()
    own = renderer is None
    rend = renderer or PourRenderer(width, height)
    next_t = [0.0]

    def grab(pour: Pour) -> None:
        tracker(pour)
        if pour.data.time + 1e-9 >= next_t[0]:
            frames.append(rend.render(pour, positions=tracker.display_positions(pour)))
            next_t[0] = pour.data.time + 1.0 / fps

    try:
        result, pour = run_pour(params, seed, config, on_check=grab)
        pos = tracker.display_positions(pour)
        frames.append(rend.render(pour, positions=pos, spilled=spilled_now(pour, final=True)))
    finally:
        if own:
            rend.close()
    return result, frames


def label_frame(
    frame: np.ndarray, lines: Sequence[str], colour: tuple[int, int, int] = (0, 0, 0)
) -> np.ndarray:
    """The frame with ``lines`` of text on a white band at its top (Pillow, which matplotlib
    installs; the agent extra has it)."""
    from PIL import Image, ImageDraw, ImageFont

    size = max(11, frame.shape[0] // 26)
    font = ImageFont.load_default(size=size)
    line_h = int(size * 1.3)
    band = line_h * len(lines) + 6
    img = Image.new("RGB", (frame.shape[1], frame.shape[0] + band), "white")
    img.paste(Image.fromarray(frame), (0, band))
    draw = ImageDraw.Draw(img)
    for k, text in enumerate(lines):
        draw.text((6, 3 + k * line_h), text, fill=colour if k == 0 else (40, 40, 40), font=font)
    return np.asarray(img)


def side_by_side(panels: Sequence[Sequence[np.ndarray]], gap: int = 6) -> list[np.ndarray]:
    """Frames of several animations next to each other; a shorter one holds its last frame."""
    n = max(len(p) for p in panels)
    h = max(p[0].shape[0] for p in panels)
    out = []
    for t in range(n):
        row = []
        for k, p in enumerate(panels):
            f = p[min(t, len(p) - 1)]
            if f.shape[0] < h:
                f = np.pad(f, ((0, h - f.shape[0]), (0, 0), (0, 0)), constant_values=255)
            row.append(f)
            if k < len(panels) - 1:
                row.append(np.full((h, gap, 3), 255, dtype=np.uint8))
        out.append(np.concatenate(row, axis=1))
    return out


def save_video(frames: Sequence[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """Write frames as an animated ``.gif`` (Pillow) or a video (``.mp4``: the ``video`` extra)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        try:
            from PIL import Image
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError(
                "saving a GIF needs Pillow: pip install pillow (the agent extra has it)"
            ) from err
        images = [Image.fromarray(np.asarray(f)) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0, optimize=True
        )
        return path
    try:
        import imageio.v3 as iio
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(f"saving {path.suffix} needs imageio: pip install 'pouring-spill[video]'") from err
    iio.imwrite(path, np.stack(frames), fps=fps)
    return path
