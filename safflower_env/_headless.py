"""Headless rendering default: MuJoCo's EGL backend when no display is present.

Imported first by `safflower_env/__init__.py`, before anything imports mujoco. A user's explicit
`MUJOCO_GL` (egl, osmesa, glfw) is always respected. If EGL is unavailable on a machine, set
`MUJOCO_GL=osmesa` (Debian package `libosmesa6`) before importing safflower_env.
"""

from __future__ import annotations

import os
import sys


def configure_headless_gl() -> str | None:
    """Set `MUJOCO_GL=egl` (and PyOpenGL's platform) when unset and no display exists; return the value."""
    if "MUJOCO_GL" not in os.environ:
        has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        if sys.platform.startswith("linux") and not has_display:
            os.environ["MUJOCO_GL"] = "egl"
    if os.environ.get("MUJOCO_GL") in ("egl", "osmesa") and "PYOPENGL_PLATFORM" not in os.environ:
        os.environ["PYOPENGL_PLATFORM"] = os.environ["MUJOCO_GL"]
    return os.environ.get("MUJOCO_GL")
