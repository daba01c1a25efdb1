"""The MuJoCo harvesting scene: arm, pot or bed, plants with colliders and picking-point sites, cameras.

Public API: `SceneConfig`, `Scene`, `build_scene(plants, config) -> Scene`, `plant_from_mesh(...)`, and the
element names in `safflower_env.scene.names`.
"""

from __future__ import annotations

from safflower_env.scene import names
from safflower_env.scene.builder import Scene, SceneConfig, build_scene, plant_positions

__all__ = ["Scene", "SceneConfig", "build_scene", "names", "plant_positions"]
