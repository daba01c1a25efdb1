"""Headless rendering default (MuJoCo's EGL backend when no display is present) and fork safety.

Imported first by `safflower_env/__init__.py`, before anything imports mujoco. A user's explicit
`MUJOCO_GL` (egl, osmesa, glfw) is always respected. If EGL is unavailable on a machine, set
`MUJOCO_GL=osmesa` (Debian package `libosmesa6`) before importing safflower_env.

Fork safety (`install_fork_handlers`, run on import): a process that forks after it rendered or ran torch
hands its child an OpenGL driver and an OpenMP pool whose threads do not exist there, and the child
deadlocks on its first render (Mesa waits on its screen's threads, even to terminate the display) or
torch op (libgomp waits on its team). So, around every `os.fork` (multiprocessing's default on Linux,
`AsyncVectorEnv`): before it, the renderers of every live `RendererCache` are closed (they re-create
themselves on next use) and, when no other `mujoco.Renderer` is alive, MuJoCo's EGL display is terminated,
so that the child starts with no driver state and the parent re-initialises on its next render; in the
child, torch is set to one intra-op thread.
"""

from __future__ import annotations

import gc
import logging
import os
import sys

logger = logging.getLogger(__name__)

FORKED_AFTER_TORCH = False
"""True in a child forked after torch was imported: torch must stay at one intra-op thread there."""
_installed = False


def configure_headless_gl() -> str | None:
    """Set `MUJOCO_GL=egl` (and PyOpenGL's platform) when unset and no display exists; return the value."""
    if "MUJOCO_GL" not in os.environ:
        has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        if sys.platform.startswith("linux") and not has_display:
            os.environ["MUJOCO_GL"] = "egl"
    if os.environ.get("MUJOCO_GL") in ("egl", "osmesa") and "PYOPENGL_PLATFORM" not in os.environ:
        os.environ["PYOPENGL_PLATFORM"] = os.environ["MUJOCO_GL"]
    return os.environ.get("MUJOCO_GL")


def _before_fork() -> None:
    """Close the sensing code's renderers and, when no renderer is left alive, the EGL display."""
    camera = sys.modules.get("safflower_env.sensors.camera")
    if camera is not None:
        camera.close_all_renderers()
    egl = sys.modules.get("mujoco.egl")
    if egl is None or getattr(egl, "EGL_DISPLAY", None) is None:
        return
    live = _live_mujoco_renderers()
    if live:
        logger.warning(
            "forking with %d open mujoco.Renderer(s): the child cannot render (close them before forking, "
            "or use the 'spawn' or 'forkserver' start method)",
            live,
        )
        return
    egl.EGL.eglTerminate(egl.EGL_DISPLAY)
    egl.EGL_DISPLAY = None


def _live_mujoco_renderers() -> int:
    """Number of `mujoco.Renderer`s not closed in this process (a heap scan, only at fork time; `type()`,
    not `isinstance`, which would trip lazy module attributes such as torch's deprecated ones)."""
    renderer_cls = getattr(sys.modules.get("mujoco"), "Renderer", None)
    if renderer_cls is None:
        return 0
    return sum(
        1
        for o in gc.get_objects()
        if issubclass(type(o), renderer_cls) and getattr(o, "_mjr_context", None) is not None
    )


def _after_fork_in_child() -> None:
    """Pin torch to one intra-op thread: the parent's OpenMP team is gone, a parallel region would hang."""
    global FORKED_AFTER_TORCH
    torch = sys.modules.get("torch")
    if torch is not None and hasattr(torch, "set_num_threads"):
        torch.set_num_threads(1)
        FORKED_AFTER_TORCH = True


def install_fork_handlers() -> None:
    """Register the fork handlers once per process (idempotent; no-op without `os.register_at_fork`)."""
    global _installed
    if not _installed and hasattr(os, "register_at_fork"):
        os.register_at_fork(before=_before_fork, after_in_child=_after_fork_in_child)
        _installed = True


install_fork_handlers()  # on import: safflower_env imports this module first
