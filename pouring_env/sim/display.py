"""Whether this process can open a window: the one check behind the headless OSMesa default
(``pouring_env/__init__.py``) and the env's ``render_mode="human"`` guard. Standard library only,
so it can run before MuJoCo is imported."""

from __future__ import annotations

import os
import sys


def headless_linux() -> bool:
    """Linux with neither an X11 nor a Wayland display to open a window on."""
    return sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )
