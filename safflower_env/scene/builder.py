"""Compose the MuJoCo harvesting scene with `mujoco.MjSpec`: floor, pot or bed, plants, arm, cameras, lights.

The only code that writes MJCF. World frame: metres, x/y origin at the target plant (plant 0), z = 0 on the
floor, +z up. The arm stands at `arm_azimuth_rad` (default pi, the -x side) `arm_distance_m` from plant 0,
its front (the DH chain's -x) facing the plant.

Collision bits: 1 floor/pot/bed, 2 arm, 4 plant colliders. The arm touches everything; plant colliders touch
only the arm. Plant meshes are visual only (contype = conaffinity = 0).
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np

from perception.validate import check_choice, check_number
from safflower_env.arm import arm_indices
from safflower_env.labels import BACKGROUND, CLASS_NAMES, FILAMENT, FRUIT_BALL, LEAF, NO_INSTANCE, STEM
from safflower_env.plant.geometry import shortest_quat_z_to
from safflower_env.plant.types import Plant
from safflower_env.robot import RobotDescription
from safflower_env.scene import names
from safflower_env.sensors.config import CameraConfig, SensorRigConfig

logger = logging.getLogger(__name__)

Layout = Literal["potted", "row"]

# Collision bit masks (see module docstring).
ENV_BIT = 1
ARM_BIT = 2
PLANT_BIT = 4

# Contact parameters of the plant's primitive colliders. "compliant": priority 1 makes MuJoCo use the plant
# geom's parameters for arm-plant pairs (instead of averaging them with the arm's); a negative solref asks for
# a reference acceleration of 1 m/s^2 per metre of penetration (damping 0.1 /s) and an impedance of 0.01
# scales that down 100-fold: the plant yields almost freely, like florets, leaves and thin peduncles pushed by
# a cutter, so the arm can reach a neck between fruit ball and tuft, and every touch still appears in
# `data.contact` (rewards and damage counts use it). Measured: the IK pick pose held 1 s keeps the TCP within
# 5 mm for 27 of 27 heads (median 0.5 mm) vs 12 of 30 with MuJoCo's default contacts. "rigid": defaults.
# "sensed": the plant yields freely: no arm-plant pair enters the physics, and `Scene.sense_contacts` finds
# them once per control step (the contact parameters are never used).
PLANT_CONTACT_MODELS: dict[str, dict] = {
    "compliant": {"priority": 1, "solref": [-1.0, -0.1], "solimp": [0.01, 0.01, 0.001, 0.5, 2.0]},
    "rigid": {},
    "sensed": {},
}

FRUIT_BALL_COLLIDERS: tuple[str, ...] = ("ellipsoid", "sphere")
"""`SceneConfig.fruit_ball_collider` values."""

_GEOM_TYPES = {
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
}


@dataclass(frozen=True)
class SceneConfig:
    """How to compose a scene.

    Attributes:
        layout: "potted" (plant 0 in a pot, the paper's setting; other plants beside it are not allowed) or
            "row" (plants on a bed in rows; plant 0, the target, in the middle of the first row, neighbours
            occlude it).
        pot_radius_m: pot radius, metres (0.03-0.5).
        pot_height_m: pot height, metres (0-0.5); the plant's stem base sits on the pot's top.
        bed_height_m: raised-bed height for "row", metres (0-0.5).
        row_spacing_m: distance between rows, metres (0.30-0.40, field practice).
        in_row_spacing_m: distance between plants in a row, metres (0.10-0.15).
        row_count: rows of the "row" layout (1-5); rows extend away from the arm.
        arm_distance_m: horizontal distance from plant 0's stem to the arm base axis, metres (0.3-0.9).
        arm_azimuth_rad: direction of the arm base seen from plant 0, radians about +z from +x.
        arm_base_height_m: pedestal height under the arm base, metres (0-1).
        wind_joints: give every head body two damped spring hinges (x, y) so the env can sway heads.
        wind_stiffness_nm_per_rad: hinge stiffness, N m/rad (> 0).
        wind_damping_nms_per_rad: hinge damping, N m s/rad (>= 0).
        wind_pivot_offset_m: hinge pivot below the fruit-ball bottom along the head axis, metres (0-0.2).
        head_mass_kg: mass of a head body (fruit ball + florets), kg (0.001-0.2), used with wind joints.
        timestep_s: physics time step, seconds (0.0005-0.01); 25 steps make one 20 Hz control step.
        rig: sensor cameras to add to the model (`SensorRigConfig`).
        render_camera_position, render_camera_target: the human render camera, metres.
        render_fovy_deg: vertical field of view of the render camera, degrees.
        shadows: let the sun cast shadows (human render camera only; sensor renders switch them off).
        plant_contact: "compliant" (default): arm-plant contacts are detected and reported (for rewards and
            damage counts) but the plant's colliders yield almost freely (see `PLANT_CONTACT_MODELS`), as
            florets, leaves and thin peduncles yield to a cutter; "rigid": plant colliders are solid;
            "sensed": the plant yields freely: arm-plant pairs never enter the physics (every physics step
            skips them) and `Scene.sense_contacts` reports them once per control step (the env's step
            does), at the pose where the other models report theirs.
        detachable_tufts: give every head of plant 0 a separate filament-tuft body (its filament meshes and
            colliders) on a free joint, welded to the head and gravity-compensated until a cut releases it
            (`Scene.release_tuft`; the harvest task). Not with `wind_joints`.
        tuft_mass_kg: mass of a detachable tuft, kg (0.0005-0.05).
        fruit_ball_collider: the fruit balls' colliders: "ellipsoid" (default, as the plant gives them) or
            "sphere" (each near-spherical ellipsoid made the sphere of the same volume: MuJoCo collides a
            sphere with the arm's capsules and boxes in closed form, an ellipsoid through its general convex
            path; `FRUIT_BALL_COLLIDERS`).
    """

    layout: Layout = "potted"
    pot_radius_m: float = 0.11
    pot_height_m: float = 0.15
    bed_height_m: float = 0.05
    row_spacing_m: float = 0.35
    in_row_spacing_m: float = 0.12
    row_count: int = 2
    arm_distance_m: float = 0.55
    arm_azimuth_rad: float = math.pi
    arm_base_height_m: float = 0.3
    wind_joints: bool = False
    wind_stiffness_nm_per_rad: float = 0.02
    wind_damping_nms_per_rad: float = 0.0005
    wind_pivot_offset_m: float = 0.03
    head_mass_kg: float = 0.01
    timestep_s: float = 0.002
    rig: SensorRigConfig = field(default_factory=SensorRigConfig)
    render_camera_position: tuple[float, float, float] = (1.1, -1.1, 1.1)
    render_camera_target: tuple[float, float, float] = (-0.15, 0.0, 0.45)
    render_fovy_deg: float = 45.0
    shadows: bool = True
    plant_contact: str = "compliant"
    detachable_tufts: bool = False
    tuft_mass_kg: float = 0.01
    fruit_ball_collider: str = "ellipsoid"

    def __post_init__(self) -> None:
        if self.detachable_tufts and self.wind_joints:
            raise ValueError("SceneConfig: detachable_tufts and wind_joints cannot be combined (yet)")
        check_number("SceneConfig", "tuft_mass_kg", self.tuft_mass_kg, 0.0005, 0.05)
        check_choice("SceneConfig", "fruit_ball_collider", self.fruit_ball_collider, FRUIT_BALL_COLLIDERS)
        check_choice("SceneConfig", "plant_contact", self.plant_contact, sorted(PLANT_CONTACT_MODELS))
        check_choice("SceneConfig", "layout", self.layout, ("potted", "row"))
        check_number("SceneConfig", "pot_radius_m", self.pot_radius_m, 0.03, 0.5)
        check_number("SceneConfig", "pot_height_m", self.pot_height_m, 0.0, 0.5)
        check_number("SceneConfig", "bed_height_m", self.bed_height_m, 0.0, 0.5)
        check_number("SceneConfig", "row_spacing_m", self.row_spacing_m, 0.30, 0.40)
        check_number("SceneConfig", "in_row_spacing_m", self.in_row_spacing_m, 0.10, 0.15)
        check_number("SceneConfig", "row_count", self.row_count, 1, 5, integer=True)
        check_number("SceneConfig", "arm_distance_m", self.arm_distance_m, 0.3, 0.9)
        check_number("SceneConfig", "arm_azimuth_rad", self.arm_azimuth_rad, -2 * math.pi, 2 * math.pi)
        check_number("SceneConfig", "arm_base_height_m", self.arm_base_height_m, 0.0, 1.0)
        check_number("SceneConfig", "wind_stiffness_nm_per_rad", self.wind_stiffness_nm_per_rad, 1e-6, 100.0)
        check_number("SceneConfig", "wind_damping_nms_per_rad", self.wind_damping_nms_per_rad, 0.0, 10.0)
        check_number("SceneConfig", "wind_pivot_offset_m", self.wind_pivot_offset_m, 0.0, 0.2)
        check_number("SceneConfig", "head_mass_kg", self.head_mass_kg, 0.001, 0.2)
        check_number("SceneConfig", "timestep_s", self.timestep_s, 0.0005, 0.01)
        check_number("SceneConfig", "render_fovy_deg", self.render_fovy_deg, 5.0, 150.0)
        if not isinstance(self.rig, SensorRigConfig):
            raise ValueError(f"SceneConfig.rig must be a SensorRigConfig, got {type(self.rig).__name__}")
        # Validates the render camera pose (distinct points, not looking straight down).
        CameraConfig(position=self.render_camera_position, target=self.render_camera_target)


@dataclass
class Scene:
    """A compiled harvesting scene.

    Attributes:
        model, data: the MuJoCo model and its data (reset to the `home` keyframe).
        config: the `SceneConfig` used.
        plants: the plants, in plant-index order (plant 0 is the target).
        plant_positions: (P, 3) float64 world position of each plant frame's origin, metres (no rotation).
        geom_organ: (ngeom,) int64 organ class of every geom (mesh or collider), -1 for non-plant geoms.
        geom_head: (ngeom,) int64 head id of every plant geom, -1 for none (stem, leaf, non-plant).
        geom_plant: (ngeom,) int64 plant index of every plant geom, -1 for non-plant geoms.
        geom_is_collider: (ngeom,) bool, True for the plant's primitive colliders.
        head_sites: {(plant, head): site id} of the ground-truth picking points (site z axis = head axis).
        head_bodies: {(plant, head): body id} of the head bodies.
        tuft_bodies: {(plant, head): body id} of the detachable tufts (`SceneConfig.detachable_tufts`).
        tuft_welds: {(plant, head): equality id} of the welds holding them to their heads.
        sensor_cameras: names of the sensor cameras, in `config.rig.all_cameras` order.
        render_camera: name of the human render camera.
        robot: the arm's `RobotDescription` (its scene names are `robot.names`).
        tcp_site: site id of the cutter's TCP.
        arm_qpos_adr, arm_dof_adr: (n,) int64 qpos / qvel addresses of the arm joints.
        arm_actuators: (n,) int64 actuator ids of the arm.
        home_key: keyframe id of the robot's home keyframe (`arm/home`).
        build_time_s: seconds spent building and compiling.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    config: SceneConfig
    plants: list[Plant]
    plant_positions: np.ndarray
    geom_organ: np.ndarray
    geom_head: np.ndarray
    geom_plant: np.ndarray
    geom_is_collider: np.ndarray
    head_sites: dict[tuple[int, int], int]
    head_bodies: dict[tuple[int, int], int]
    sensor_cameras: tuple[str, ...]
    render_camera: str
    robot: RobotDescription
    tcp_site: int
    arm_qpos_adr: np.ndarray
    arm_dof_adr: np.ndarray
    arm_actuators: np.ndarray
    home_key: int
    build_time_s: float = 0.0
    tuft_bodies: dict[tuple[int, int], int] = field(default_factory=dict)
    tuft_welds: dict[tuple[int, int], int] = field(default_factory=dict)
    sensing_masks: SensingMasks | None = None

    def sense_contacts(self, data: mujoco.MjData | None = None) -> None:
        """`plant_contact="sensed"`: refill `data.contact` with every contact at the data's geom poses,
        arm-plant pairs included (the physics never sees those: its masks skip them). Nothing to do for the
        other contact models, whose physics steps already find them. After `mj_step` the geom poses are
        those of the last substep's start, where the other models' contacts are found too."""
        if self.sensing_masks is not None:
            self.sensing_masks.collide(self.model, self.data if data is None else data)

    def release_tuft(self, plant: int, head: int, data: mujoco.MjData | None = None) -> None:
        """Cut tuft (plant, head) off its head: its weld is switched off and gravity acts on it (it falls).

        The weld's state lives in `data.eq_active` (reset by `mj_resetData*`); the gravity compensation is
        the model's and is restored by `restore_tufts`."""
        d = self.data if data is None else data
        d.eq_active[self.tuft_welds[(plant, head)]] = 0
        self.model.body_gravcomp[self.tuft_bodies[(plant, head)]] = 0.0

    def restore_tufts(self) -> None:
        """Every tuft gravity-compensated again (call with a reset; the welds come back with the data)."""
        for b in self.tuft_bodies.values():
            self.model.body_gravcomp[b] = 1.0

    @property
    def camera_ids(self) -> dict[str, int]:
        """{name: camera id} of the sensor cameras and the render camera."""
        return {n: self.id("camera", n) for n in (*self.sensor_cameras, self.render_camera)}

    def id(self, obj: str, name: str) -> int:
        """Id of the element `name` of type `obj` ("body", "geom", "site", "camera", "joint", "actuator").

        Raises:
            KeyError: naming the element when it does not exist.
        """
        obj_type = getattr(mujoco.mjtObj, f"mjOBJ_{obj.upper()}")
        i = mujoco.mj_name2id(self.model, obj_type, name)
        if i < 0:
            raise KeyError(f"no {obj} named {name!r} in this scene")
        return int(i)

    def reset(self, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Reset `data` (default `self.data`) to the `home` keyframe and run forward kinematics."""
        data = self.data if data is None else data
        mujoco.mj_resetDataKeyframe(self.model, data, self.home_key)
        mujoco.mj_forward(self.model, data)
        return data

    def tcp_pos(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(3,) world position of the TCP, metres (from the last kinematics pass)."""
        data = self.data if data is None else data
        return data.site_xpos[self.tcp_site].copy()

    def tcp_axis(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(3,) world direction of the tool axis (the TCP site's z axis)."""
        data = self.data if data is None else data
        return data.site_xmat[self.tcp_site].reshape(3, 3)[:, 2].copy()

    def plant_to_world(self, plant: int = 0) -> np.ndarray:
        """(4, 4) homogeneous transform from plant `plant`'s frame to the world frame."""
        t = np.eye(4)
        t[:3, 3] = self.plant_positions[plant]
        return t

    def picking_points(
        self, plant: int = 0, data: mujoco.MjData | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World picking points (K, 3) and axes (K, 3) of plant `plant`'s heads, from the sites (these follow
        wind motion once the simulation has run)."""
        data = self.data if data is None else data
        ids = [self.head_sites[(plant, h.id)] for h in self.plants[plant].heads]
        if not ids:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return data.site_xpos[ids].copy(), data.site_xmat[ids].reshape(-1, 3, 3)[:, :, 2].copy()

    def contact_organ(self, geom1: int, geom2: int) -> tuple[int, int, int]:
        """Classify a contact pair: (organ class, plant, head) of its plant geom, or (-1, -1, -1) if neither
        geom is part of a plant. Organ names are `safflower_env.labels.CLASS_NAMES`."""
        for g in (geom1, geom2):
            if self.geom_organ[g] >= 0:
                return int(self.geom_organ[g]), int(self.geom_plant[g]), int(self.geom_head[g])
        return BACKGROUND, -1, NO_INSTANCE

    def arm_contacts(self, data: mujoco.MjData | None = None) -> list[tuple[str, int, int]]:
        """Active contacts between the arm and plant colliders: a list of (organ name, plant, head) (with
        `plant_contact="sensed"`, found now by `sense_contacts`)."""
        data = self.data if data is None else data
        self.sense_contacts(data)
        out = []
        for c in data.contact[: data.ncon]:
            organ, plant, head = self.contact_organ(int(c.geom1), int(c.geom2))
            if organ >= 0:
                out.append((CLASS_NAMES[organ], plant, head))
        return out


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def plant_positions(config: SceneConfig, count: int) -> np.ndarray:
    """(count, 2) xy positions of the plant frames, metres: plant 0 at the origin, others closest first.

    "row": rows run perpendicular to the arm direction; row 0 holds plant 0 and the next rows lie behind
    it, away from the arm, `row_spacing_m` apart; plants in a row are `in_row_spacing_m` apart.
    """
    if count < 1:
        raise ValueError("build_scene needs at least one plant")
    if config.layout == "potted":
        if count != 1:
            raise ValueError(f"layout 'potted' holds exactly one plant, got {count}; use layout='row'")
        return np.zeros((1, 2))
    per_row = math.ceil(count / config.row_count) + 2
    cand = []
    for r in range(config.row_count):
        for k in range(-per_row, per_row + 1):
            cand.append((r * config.row_spacing_m, k * config.in_row_spacing_m))
    cand = np.array(cand)
    order = np.lexsort((cand[:, 1], np.hypot(cand[:, 0], cand[:, 1])))
    local = cand[order[:count]]
    # Local frame: +x away from the arm (the arm is at local -x), +y along the row.
    away = config.arm_azimuth_rad + math.pi
    c, s = math.cos(away), math.sin(away)
    return np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)


def _add_environment(spec: mujoco.MjSpec, config: SceneConfig, xy: np.ndarray) -> float:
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
    # Sun from above-front and a weak fill from the opposite side.
    sun = wb.add_light(name=names.MAIN_LIGHT, pos=[0.5, -0.5, 2.5], dir=[-0.2, 0.2, -1.0])
    sun.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    sun.castshadow = config.shadows
    sun.diffuse = [0.7, 0.7, 0.7]
    fill = wb.add_light(name=names.FILL_LIGHT, pos=[-1.0, 1.0, 2.0], dir=[0.4, -0.4, -1.0])
    fill.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    fill.castshadow = False
    fill.diffuse = [0.3, 0.3, 0.3]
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


_ORGAN_SHINE = {FILAMENT: (0.1, 0.2), FRUIT_BALL: (0.25, 0.35), LEAF: (0.5, 0.7), STEM: (0.3, 0.4)}
"""(specular, shininess) of each organ's material: leaves are glossy, florets matte."""


def vertex_color_atlas(faces: np.ndarray, vertex_colors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex colours as a texture MuJoCo can render (it has no vertex colours).

    Face k owns a 2 x 2 texel block holding its corner colours c0, c1, c2 and c1 + c2 - c0; its corners map
    to the centres of the first three texels, so bilinear filtering reproduces the linear (Gouraud)
    interpolation of the vertex colours over the face (exact up to clipping of the fourth texel).

    Args:
        faces: (F, 3) int vertex indices.
        vertex_colors: (V, 3) uint8 RGB.

    Returns:
        (image (H, W, 3) uint8, uv (F, 3, 2) float32 texture coordinates of each face's corners).
    """
    nf = len(faces)
    nb = max(1, math.ceil(math.sqrt(nf)))
    size = 2 * nb
    c = vertex_colors.astype(np.int16)[faces]  # (F, 3, 3)
    block = np.stack(
        [
            np.stack([c[:, 0], c[:, 1]], 1),
            np.stack([c[:, 2], np.clip(c[:, 1] + c[:, 2] - c[:, 0], 0, 255)], 1),
        ],
        1,
    )  # (F, 2 rows, 2 cols, 3)
    image = np.zeros((nb * nb, 2, 2, 3), dtype=np.uint8)
    image[:nf] = block
    image = image.reshape(nb, nb, 2, 2, 3).transpose(0, 2, 1, 3, 4).reshape(size, size, 3)
    k = np.arange(nf)
    x0, y0 = 2 * (k % nb), 2 * (k // nb)
    corner = np.array([[0, 0], [1, 0], [0, 1]])
    uv = (np.stack([x0, y0], -1)[:, None, :] + corner[None] + 0.5) / size
    return image, uv.astype(np.float32)


def _add_plant_materials(spec: mujoco.MjSpec, plant: Plant, index: int) -> tuple[dict[int, str], np.ndarray]:
    """One vertex-colour texture per plant and a material per organ; returns (organ -> material, uv)."""
    image, uv = vertex_color_atlas(plant.faces, plant.vertex_colors)
    tex = spec.add_texture(
        name=f"plant{index}_colors",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1],
        height=image.shape[0],
        nchannel=3,
    )
    tex.data = image.tobytes()
    materials = {}
    for organ, (specular, shininess) in _ORGAN_SHINE.items():
        mat = spec.add_material(
            name=f"plant{index}_{CLASS_NAMES[organ]}", specular=specular, shininess=shininess, reflectance=0.0
        )
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        materials[organ] = mat.name
    return materials, uv


def _add_plant(
    spec: mujoco.MjSpec, plant: Plant, index: int, pos: np.ndarray, config: SceneConfig, records: list
) -> None:
    """Add plant `index` at world `pos`; append (geom name, organ, head, plant, is_collider) to `records`."""
    body = spec.worldbody.add_body(name=names.plant_body(index), pos=pos.tolist())
    head_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]] = {}
    tuft_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]] = {}
    tufts = config.detachable_tufts and index == 0
    for head in plant.heads:
        axis = np.asarray(head.axis, dtype=np.float64)
        axis = axis / max(np.linalg.norm(axis), 1e-12)
        pivot = np.asarray(head.ball_center) - axis * (
            head.fruit_ball_height_m / 2 + config.wind_pivot_offset_m
        )
        hb = body.add_body(name=names.head_body(index, head.id), pos=pivot.tolist())
        # Explicit inertia: a point-ish mass at the ball centre (2/5 m r^2, r = half the ball diameter).
        r = head.fruit_ball_diameter_m / 2
        hb.mass = config.head_mass_kg
        hb.ipos = (np.asarray(head.ball_center) - pivot).tolist()
        hb.inertia = [0.4 * config.head_mass_kg * r * r] * 3
        hb.explicitinertial = True
        if config.wind_joints:
            for ax_name, ax in (("x", [1.0, 0.0, 0.0]), ("y", [0.0, 1.0, 0.0])):
                hb.add_joint(
                    name=names.head_wind_joint(index, head.id, ax_name),
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=ax,
                    stiffness=config.wind_stiffness_nm_per_rad,
                    damping=config.wind_damping_nms_per_rad,
                    armature=1e-5,  # kg m^2: keeps the 10 g head stable at the 2 ms step
                    range=[-0.6, 0.6],  # radians of sway
                )
        site_pos = np.asarray(head.picking_point, dtype=np.float64) - pivot
        hb.add_site(
            name=names.head_site(index, head.id),
            pos=site_pos.tolist(),
            quat=shortest_quat_z_to(axis).tolist(),
            size=[0.003, 0, 0],
            group=4,
            rgba=[1, 0, 1, 1],
        )
        head_bodies[head.id] = (hb, pivot)
        if tufts:
            com = np.asarray(head.picking_point) - pivot + 0.01 * axis  # ~1 cm up the tuft from the neck
            tuft_bodies[head.id] = (_add_tuft(spec, index, head, pos + pivot, com, config), pivot)

    # One visual mesh geom per (organ, head) group.
    # (organ, head) pairs in lexicographic order, through one int64 key (instances are >= -1)
    label, inst = plant.face_label.astype(np.int64), plant.face_instance.astype(np.int64)
    span = int(inst.max()) + 2 if len(inst) else 1
    keys = np.unique(label * span + (inst + 1))
    groups = np.stack([keys // span, keys % span - 1])
    materials, uv = _add_plant_materials(spec, plant, index)
    for organ, head in groups.T.tolist():
        mask = (plant.face_label == organ) & (plant.face_instance == head)
        faces = plant.faces[mask]
        used, inverse = np.unique(faces.ravel(), return_inverse=True)
        verts = plant.vertices[used].astype(np.float64)
        parent, origin = _organ_parent(body, head_bodies, tuft_bodies, organ, head)
        # lists: the bindings copy a list ~2x faster than a numpy array (the same float32 / int32 values)
        mesh = spec.add_mesh(
            name=names.organ_mesh(index, organ, head),
            uservert=(verts - origin).astype(np.float32).ravel().tolist(),
            userface=inverse.astype(np.int32).tolist(),
            usertexcoord=uv[mask].astype(np.float32).ravel().tolist(),
            userfacetexcoord=list(range(3 * len(faces))),
        )
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open surfaces have no volume
        gname = names.organ_geom(index, organ, head)
        parent.add_geom(
            name=gname,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh.name,
            contype=0,
            conaffinity=0,
            group=2,
            density=0.0,
            material=materials[organ],
        )
        records.append((gname, organ, head, index, False))

    for ci, col in enumerate(plant.colliders):
        if col.kind not in _GEOM_TYPES:
            raise ValueError(
                f"plant {index} collider {ci}: unknown kind {col.kind!r} (capsule, ellipsoid, sphere)"
            )
        on_head = col.head >= 0 and col.organ in (FILAMENT, FRUIT_BALL) and col.head in head_bodies
        parent, origin = _organ_parent(body, head_bodies, tuft_bodies, col.organ, col.head)
        gname = names.collider_geom(index, col.organ, ci, col.head if on_head else -1)
        # A detachable tuft's colliders also meet the pot and the floor (where a cut tuft lands).
        falls = col.organ == FILAMENT and col.head in tuft_bodies
        kind, size = col.kind, np.asarray(col.size, dtype=np.float64)
        if kind == "ellipsoid" and col.organ == FRUIT_BALL and config.fruit_ball_collider == "sphere":
            kind, size = "sphere", np.array([np.cbrt(np.prod(size)), 0.0, 0.0])  # the same volume
        parent.add_geom(
            name=gname,
            type=_GEOM_TYPES[kind],
            pos=(np.asarray(col.pos) - origin).tolist(),
            quat=np.asarray(col.quat, dtype=np.float64).tolist(),
            size=size.tolist(),
            contype=PLANT_BIT,
            conaffinity=ARM_BIT | (ENV_BIT if falls else 0),
            group=3,
            density=0.0,
            condim=3,
            rgba=[0.2, 0.8, 0.2, 0.4],
            **PLANT_CONTACT_MODELS[config.plant_contact],
        )
        records.append((gname, col.organ, col.head, index, True))


def _organ_parent(
    body: mujoco.MjsBody, heads: dict[int, tuple], tufts: dict[int, tuple], organ: int, head: int
) -> tuple[mujoco.MjsBody, np.ndarray]:
    """(body, its origin in the plant frame) that carries a geom of (organ, head): a detachable tuft for
    filaments when the head has one, the head body for its fruit ball and filaments, else the plant body."""
    if head >= 0 and organ == FILAMENT and head in tufts:
        return tufts[head]
    if head >= 0 and organ in (FILAMENT, FRUIT_BALL) and head in heads:
        return heads[head]
    return body, np.zeros(3)


def _add_tuft(
    spec: mujoco.MjSpec, plant: int, head: Any, world_pos: np.ndarray, com: np.ndarray, config: SceneConfig
) -> mujoco.MjsBody:
    """A free filament-tuft body at `world_pos` (the head body's origin; centre of mass at `com` in its
    frame), welded to its head body."""
    tb = spec.worldbody.add_body(name=names.tuft_body(plant, head.id), pos=world_pos.tolist())
    # Damped (air drag and the florets' give, 0.2 s time constant) so that a cut tuft comes to rest.
    fj = tb.add_freejoint(name=names.tuft_joint(plant, head.id))
    fj.damping = [config.tuft_mass_kg / 0.2, 0.0, 0.0]
    tb.gravcomp = 1.0  # held by its weld without sagging until a cut releases it
    m = config.tuft_mass_kg
    r = max(head.fruit_ball_diameter_m, 0.02)  # a tuft spreads wider than the ball: 2-4 cm
    tb.mass = m
    tb.ipos = np.asarray(com, dtype=np.float64).tolist()
    tb.inertia = [0.4 * m * r * r] * 3
    tb.explicitinertial = True
    weld = spec.add_equality(
        name=names.tuft_weld(plant, head.id),
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=names.tuft_body(plant, head.id),
        name2=names.head_body(plant, head.id),
    )
    weld.data[3:10] = [0.0] * 7  # relative pose from the reference configuration (the tuft at rest)
    weld.data[10] = 1.0  # torquescale
    return tb


def _add_camera(parent: mujoco.MjsBody, name: str, cam: CameraConfig) -> None:
    parent.add_camera(name=name, pos=list(cam.position), quat=cam.quat_mujoco().tolist(), fovy=cam.fovy_deg)


def _exact_speedup_flags(model: mujoco.MjModel, keep_gravity: bool = False) -> int:
    """The scene's MuJoCo disable flags: gravity where it cancels (a speed-up) and the midphase (as recorded).

    - midphase: the bounding-volume trees only prune geom pairs before the same narrow-phase tests, so both
      find the same contacts, but not in the same order: with the trees on, a replay of 16 scripted
      episodes ends in other bits (measured, MuJoCo 4.1), and the trees cost 3 % of `mj_step` near the home
      pose while saving ~10 % of it when the arm works inside the plant. Off, as the pinned episodes
      (`tests/test_env_pinned.py`) were recorded; turning it on is a physics change (a new env version).
    - gravity, when every moving body is fully gravity-compensated (`gravcomp="1"`, the arm) as a passive
      force (not through actuators): gravity and its compensation then cancel exactly, so dropping both
      changes the motion by rounding only (~1e-14) and saves ~8 % of `mj_step`. Scenes with wind joints
      (heads that sag under gravity) and detachable tufts (`keep_gravity`: compensated until a cut
      releases them) keep gravity.
    """
    flags = int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    moving = model.body_weldid[1:] != 0  # bodies that move relative to the world
    compensated = model.body_gravcomp[1:] == 1.0
    if not keep_gravity and np.all(compensated | ~moving) and not np.any(model.jnt_actgravcomp):
        flags |= int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    return flags


def _with_body_masks(
    model: mujoco.MjModel, g_type: np.ndarray, g_aff: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(geom contype, geom conaffinity, body contype, body conaffinity): a body's masks are the OR of its
    geoms' (as MuJoCo compiles them; its broadphase filters body pairs by them)."""
    b_type, b_aff = np.zeros_like(model.body_contype), np.zeros_like(model.body_conaffinity)
    np.bitwise_or.at(b_type, model.geom_bodyid, g_type)
    np.bitwise_or.at(b_aff, model.geom_bodyid, g_aff)
    return g_type, g_aff, b_type, b_aff


@dataclass(frozen=True)
class SensingMasks:
    """The collision masks of a `plant_contact="sensed"` scene: the physics' (every compiled pair but
    arm-plant) and the sensing pass's (the compiled ones: every pair), each (geom contype, geom
    conaffinity, body contype, body conaffinity) as int32 arrays, and `model`: a copy of the compiled model
    under the sensing masks and with the midphase on (made by `install`), on which the sensing pass collides
    the scene's data, so that no step rewrites the physics' masks (two mask swaps cost about a third of the
    pass in Python). The copy holds the model as compiled: later edits of the scene model's collision
    geometry or options do not reach the sensing pass. The pass finds the contacts the compliant physics
    finds at the same pose, in another order (`data.contact`)."""

    physics: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    sensing: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    model: mujoco.MjModel | None = field(default=None, compare=False, repr=False)

    @classmethod
    def install(cls, model: mujoco.MjModel) -> SensingMasks:
        """Derive both mask sets from a compiled model, keep a copy of it under the sensing masks and leave
        the model with the physics' ones."""
        c_type, c_aff = model.geom_contype.copy(), model.geom_conaffinity.copy()
        plant, arm = (c_type & PLANT_BIT) != 0, (c_type & ARM_BIT) != 0
        # Physics: every compiled pair but arm-plant; a plant collider nothing else meets (all but falling
        # tufts) leaves the broadphase.
        p_type, p_aff = c_type.copy(), c_aff.copy()
        p_aff[plant] &= ~ARM_BIT
        p_aff[arm] &= ~PLANT_BIT
        p_type[plant & (p_aff == 0)] = 0
        sensing = _with_body_masks(model, c_type, c_aff)
        sensing_model = copy.copy(model)  # a deep copy (MuJoCo's mj_copyModel)
        cls.apply(sensing_model, sensing)
        # The midphase prunes geom pairs before the same narrow-phase tests: the same contacts in another
        # order (counts per organ unchanged), ~15 % of the pass (the physics' flags stay as recorded).
        sensing_model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
        masks = cls(_with_body_masks(model, p_type, p_aff), sensing, sensing_model)
        masks.apply(model, masks.physics)
        return masks

    @staticmethod
    def apply(model: mujoco.MjModel, m: tuple[np.ndarray, ...]) -> None:
        """Write a mask set (geom contype, geom conaffinity, body contype, body conaffinity) into `model`."""
        model.geom_contype[:], model.geom_conaffinity[:], model.body_contype[:], model.body_conaffinity[:] = m

    def collide(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """`mj_collision` of `data` under the sensing masks: on the sensing copy (`self.model`), else on
        `model` with the masks swapped in and the physics' ones restored after (also on error)."""
        if self.model is not None:
            mujoco.mj_collision(self.model, data)
            return
        self.apply(model, self.sensing)
        try:
            mujoco.mj_collision(model, data)
        finally:
            self.apply(model, self.physics)


def build_scene(
    plants: Plant | list[Plant], config: SceneConfig | None = None, robot: RobotDescription | None = None
) -> Scene:
    """Build and compile a harvesting scene.

    Args:
        plants: one plant or a list (plant 0 is the target; "potted" takes exactly one).
        config: scene options (default `SceneConfig()`).
        robot: the arm to attach (default `RobotDescription()`, the description's defaults: the UR5e cutter);
            every arm name in the scene is this instance's (`robot.names`).

    Returns:
        The compiled `Scene`, its data reset to the arm's `home` keyframe.

    Raises:
        ValueError: for an empty plant list, several plants with layout "potted", or malformed plants.
    """
    t0 = time.perf_counter()
    config = SceneConfig() if config is None else config
    robot = RobotDescription() if robot is None else robot
    arm_names = robot.names
    plant_list = [plants] if isinstance(plants, Plant) else list(plants)
    xy = plant_positions(config, len(plant_list))
    for i, p in enumerate(plant_list):
        if not isinstance(p, Plant):
            raise ValueError(f"plants[{i}] is a {type(p).__name__}, expected safflower_env.plant.Plant")
        if len(p.faces) == 0:
            raise ValueError(f"plants[{i}] has no faces")

    spec = mujoco.MjSpec()
    spec.modelname = "safflower_pick"
    spec.option.timestep = config.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.degree = False
    # Depth precision and clipping: near 0.02 m, far 10 m (extent 2 m); offscreen buffer for 1280x960 renders.
    spec.stat.extent = 2.0
    spec.stat.center = [0.0, 0.0, 0.5]
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 5.0
    # No multisampling: segmentation ids and depth must not be blended across edges (a depth camera has no
    # anti-aliasing either), and single-sample rendering is faster.
    spec.visual.quality.offsamples = 0
    cams = config.rig.all_cameras
    spec.visual.global_.offwidth = max([1280, *(c.width for c in cams)])
    spec.visual.global_.offheight = max([960, *(c.height for c in cams)])
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]

    base_z = _add_environment(spec, config, xy)
    positions = np.column_stack([xy, np.full(len(xy), base_z)])
    records: list[tuple[str, int, int, int, bool]] = []
    for i, p in enumerate(plant_list):
        _add_plant(spec, p, i, positions[i], config, records)

    # Arm (the robot description) on its pedestal, front (the base's -x) facing plant 0.
    az = config.arm_azimuth_rad
    base_xy = config.arm_distance_m * np.array([math.cos(az), math.sin(az)])
    base_y_axis = np.array([-math.sin(az), math.cos(az)])
    base_xy = base_xy + robot.home_lateral_m * base_y_axis  # cancels the home TCP's lateral offset
    mount = spec.worldbody.add_body(
        name=names.ARM_MOUNT_BODY, pos=[*base_xy.tolist(), 0.0], quat=_yaw_quat(az).tolist()
    )
    if config.arm_base_height_m > 0:
        # Pedestal: a 0.09 m radius column, visual only (the arm cannot reach below its own base).
        h = config.arm_base_height_m
        mount.add_geom(
            name=names.PEDESTAL_GEOM,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.09, h / 2, 0],
            pos=[0, 0, h / 2],
            rgba=[0.3, 0.3, 0.32, 1],
            contype=0,
            conaffinity=0,
            group=2,
        )
    frame = mount.add_frame(pos=[0.0, 0.0, config.arm_base_height_m])
    arm = mujoco.MjSpec.from_file(str(robot.mjcf_path()))
    spec.attach(arm, prefix=robot.prefix, frame=frame)

    # Cameras: sensors (fixed, then wrist) and the human render camera.
    sensor_names = []
    for i, cam in enumerate(config.rig.cameras):
        _add_camera(spec.worldbody, names.sensor_camera(i), cam)
        sensor_names.append(names.sensor_camera(i))
    if config.rig.wrist_camera is not None:
        _add_camera(spec.body(arm_names.flange_body), arm_names.wrist_camera, config.rig.wrist_camera)
        sensor_names.append(arm_names.wrist_camera)
    render_cam = CameraConfig(position=config.render_camera_position, target=config.render_camera_target)
    spec.worldbody.add_camera(
        name=names.RENDER_CAMERA,
        pos=list(render_cam.position),
        quat=render_cam.quat_mujoco().tolist(),
        fovy=config.render_fovy_deg,
    )

    model = spec.compile()
    model.opt.disableflags |= _exact_speedup_flags(model, keep_gravity=config.detachable_tufts)
    sensing = SensingMasks.install(model) if config.plant_contact == "sensed" else None
    data = mujoco.MjData(model)

    ngeom = model.ngeom
    geom_organ = np.full(ngeom, BACKGROUND, dtype=np.int64)
    geom_head = np.full(ngeom, NO_INSTANCE, dtype=np.int64)
    geom_plant = np.full(ngeom, -1, dtype=np.int64)
    geom_is_collider = np.zeros(ngeom, dtype=bool)
    for gname, organ, head, pi, is_col in records:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, gname)
        geom_organ[g], geom_head[g], geom_plant[g], geom_is_collider[g] = organ, head, pi, is_col
    head_sites, head_bodies = {}, {}
    for pi, p in enumerate(plant_list):
        for h in p.heads:
            head_sites[(pi, h.id)] = mujoco.mj_name2id(
                model, mujoco.mjtObj.mjOBJ_SITE, names.head_site(pi, h.id)
            )
            head_bodies[(pi, h.id)] = mujoco.mj_name2id(
                model, mujoco.mjtObj.mjOBJ_BODY, names.head_body(pi, h.id)
            )
    tuft_bodies, tuft_welds = {}, {}
    if config.detachable_tufts:
        for h in plant_list[0].heads:
            tuft_bodies[(0, h.id)] = model.body(names.tuft_body(0, h.id)).id
            tuft_welds[(0, h.id)] = model.equality(names.tuft_weld(0, h.id)).id
    qadr, dadr, act, tcp_site, home_key = arm_indices(model, arm_names)
    scene = Scene(
        model=model,
        data=data,
        config=config,
        plants=plant_list,
        plant_positions=positions,
        geom_organ=geom_organ,
        geom_head=geom_head,
        geom_plant=geom_plant,
        geom_is_collider=geom_is_collider,
        head_sites=head_sites,
        head_bodies=head_bodies,
        sensor_cameras=tuple(sensor_names),
        render_camera=names.RENDER_CAMERA,
        robot=robot,
        tcp_site=tcp_site,
        arm_qpos_adr=qadr,
        arm_dof_adr=dadr,
        arm_actuators=act,
        home_key=home_key,
        tuft_bodies=tuft_bodies,
        tuft_welds=tuft_welds,
        sensing_masks=sensing,
    )
    scene.reset()
    scene.build_time_s = time.perf_counter() - t0
    logger.debug(
        "built scene: %d plants, %d geoms in %.1f ms", len(plant_list), ngeom, 1e3 * scene.build_time_s
    )
    return scene
