"""`SceneConfig`, how a scene is composed, and the scene's collision bits and contact models."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from perception.validate import check_choice, check_number
from safflower_env.sensors.config import CameraConfig, SensorRigConfig

__all__ = [
    "ARM_BIT",
    "ENV_BIT",
    "FRUIT_BALL_COLLIDERS",
    "PLANT_BIT",
    "PLANT_CONTACT_MODELS",
    "TCP_SERVO_GROUP",
    "Layout",
    "SceneConfig",
]

Layout = Literal["potted", "row"]


# Collision bit masks (see module docstring).
ENV_BIT = 1


ARM_BIT = 2


PLANT_BIT = 4


TCP_SERVO_GROUP = 5
"""Actuator group of the TCP site servos (`SceneConfig.tcp_ref_site`): disabled in the compiled model until
`safflower_env.control_site.SiteController` switches the scene to them (the arm's joint servos: group 0)."""

MAX_TIMESTEP_S = 1.0 / 60.0
"""The largest physics timestep a scene takes, seconds (`SafflowerPick-v3`: three substeps per 20 Hz step)."""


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
        timestep_s: physics time step, seconds (0.0005 to `MAX_TIMESTEP_S`, 1/60); 25 steps make one 20 Hz
            control step (the env allows steps above 0.01 s only with sensed contacts and the site servos).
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
        tcp_ref_site: add the world-body site `names.TCP_REF_SITE` that the TCP site servos of
            `EnvConfig.controller="site"` are referred to (`safflower_env.control_site`); nothing else
            changes.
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
    tcp_ref_site: bool = False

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
        check_number("SceneConfig", "timestep_s", self.timestep_s, 0.0005, MAX_TIMESTEP_S)
        check_number("SceneConfig", "render_fovy_deg", self.render_fovy_deg, 5.0, 150.0)
        if not isinstance(self.rig, SensorRigConfig):
            raise ValueError(f"SceneConfig.rig must be a SensorRigConfig, got {type(self.rig).__name__}")
        # Validates the render camera pose (distinct points, not looking straight down).
        CameraConfig(position=self.render_camera_position, target=self.render_camera_target)
