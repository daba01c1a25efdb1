"""The MuJoCo harvesting scene: arm, pot or bed, plants with colliders and picking-point sites, cameras.

Public API: `SceneConfig`, `Scene`, `build_scene(plants, config, robot) -> Scene`, `plant_from_mesh(...)`,
and the element names in `safflower_env.scene.names` (the arm's are its description's, `Scene.robot.names`).
"""

from __future__ import annotations

from safflower_env._headless import configure_headless_gl

# Before mujoco is imported: headless EGL when there is no display (also when this subpackage is imported
# without safflower_env/__init__.py having run).
configure_headless_gl()

from safflower_env.scene import names  # noqa: E402
from safflower_env.scene.builder import Scene, build_scene, plant_positions  # noqa: E402
from safflower_env.scene.config import SceneConfig  # noqa: E402
from safflower_env.scene.user_plant import plant_from_arrays, plant_from_mesh  # noqa: E402

__all__ = [
    "Scene",
    "SceneConfig",
    "build_scene",
    "names",
    "plant_from_arrays",
    "plant_from_mesh",
    "plant_positions",
]
