"""SafflowerPick: a simulated safflower harvesting environment (MuJoCo + Gymnasium).

`import safflower_env` registers `SafflowerPick-v0 ... -v3` and `SafflowerHarvest-v0 ... -v3` with Gymnasium
(`safflower_env.registration`) and, on a machine without a display, selects MuJoCo's headless EGL backend
(`MUJOCO_GL=egl`) unless the user chose a backend already.
"""

from __future__ import annotations

from safflower_env._headless import configure_headless_gl

configure_headless_gl()

from safflower_env.registration import register_envs  # noqa: E402

register_envs()

__version__ = "0.1.0"
__all__ = ["__version__"]
