"""The scene's surroundings in MJCF: sky and floor, the sun and a fill light, the pot (potted) or the bed
(row)."""

from __future__ import annotations

import mujoco
import numpy as np

from safflower_env.scene import names
from safflower_env.scene.config import ARM_BIT, ENV_BIT, SceneConfig

__all__ = ["add_environment"]


def add_environment(spec: mujoco.MjSpec, config: SceneConfig, xy: np.ndarray) -> float:
    """Floor, lights, pot or bed; returns the height of the plants' stem bases, metres."""
    wb = spec.worldbody
    # With detachable tufts the ground's own (rigid) contact model wins over the compliant plant colliders
    # (priority above theirs), so that a cut tuft lands instead of sinking; the arm's contacts are the same.
    rigid = 2 if config.detachable_tufts else 0
    # Sky for the human render camera (sensor renders switch the skybox off): a small gradient texture.
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.15, 0.2, 0.3],
        width=64,
        height=384,
    )
    tex = spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.42, 0.36, 0.28],
        rgb2=[0.38, 0.32, 0.25],
        width=256,
        height=256,
    )
    mat = spec.add_material(name="ground", texrepeat=[8, 8], texuniform=True, reflectance=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    wb.add_geom(
        name=names.FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        material="ground",
        contype=ENV_BIT,
        conaffinity=ARM_BIT,
        priority=rigid,
    )
    _add_lights(wb, config.shadows)
    if config.layout == "potted":
        pot = wb.add_body(name=names.POT_BODY, pos=[xy[0, 0], xy[0, 1], 0.0])
        h = max(config.pot_height_m, 1e-3)
        pot.add_geom(
            name=names.POT_GEOM,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[config.pot_radius_m, h / 2, 0],
            pos=[0, 0, h / 2],
            rgba=[0.55, 0.3, 0.18, 1],
            contype=ENV_BIT,
            conaffinity=ARM_BIT,
            priority=rigid,
        )
        # Soil: a 5 mm dark disc flush with the pot top (visual only).
        pot.add_geom(
            name=names.SOIL_GEOM,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[config.pot_radius_m * 0.94, 0.0025, 0],
            pos=[0, 0, h - 0.002],
            rgba=[0.22, 0.16, 0.1, 1],
            contype=0,
            conaffinity=0,
            group=2,
        )
        return config.pot_height_m
    lo, hi = xy.min(axis=0) - 0.15, xy.max(axis=0) + 0.15  # 0.15 m bed margin around the outer plants
    h = max(config.bed_height_m, 1e-3)
    wb.add_geom(
        name=names.BED_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, h / 2],
        pos=[(hi[0] + lo[0]) / 2, (hi[1] + lo[1]) / 2, h / 2],
        rgba=[0.3, 0.22, 0.14, 1],
        contype=ENV_BIT,
        conaffinity=ARM_BIT,
        priority=rigid,
    )
    return config.bed_height_m


def _add_lights(wb: mujoco.MjsBody, shadows: bool) -> None:
    """Sun from above-front (casting shadows when `shadows`) and a weak fill from the opposite side."""
    sun = wb.add_light(name=names.MAIN_LIGHT, pos=[0.5, -0.5, 2.5], dir=[-0.2, 0.2, -1.0])
    sun.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    sun.castshadow = shadows
    sun.diffuse = [0.7, 0.7, 0.7]
    fill = wb.add_light(name=names.FILL_LIGHT, pos=[-1.0, 1.0, 2.0], dir=[0.4, -0.4, -1.0])
    fill.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    fill.castshadow = False
    fill.diffuse = [0.3, 0.3, 0.3]
