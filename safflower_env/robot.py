"""The arm as a robot description: its MJCF, joints, actuators, TCP, home pose and cutter, in one place.

A `RobotDescription` is what the scene builder (`safflower_env.scene.builder`: which MJCF to attach, with
which prefix, where the base goes), the controller (`safflower_env.control.TcpController.from_robot`:
which joints drive which site), the env (`safflower_env.env`: arm bodies, home keyframe, action and
observation sizes) and the scripted policy (`agents.scripted`: the cutter's blade geometry) read, as
ManiSkill3 registers an agent per robot. The MJCF element names of the arm in `safflower_env.scene.names`
are derived from `UR5E_CUTTER`.
The home joint angles themselves live in the MJCF's `home` keyframe (one definition); the description
names it. This module imports neither mujoco nor gymnasium.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from safflower_env.assets import asset_path

__all__ = ["UR5E_CUTTER", "CutterDescription", "RobotDescription", "arm_scene_xml_path", "arm_xml_path"]


@dataclass(frozen=True)
class CutterDescription:
    """The end effector: a compact opposed-blade cutter (`assets/arms/ur5e_cutter/ur5e_cutter.xml`).

    Tool frame (site `tcp`): z is the tool / approach axis (away from the wrist), the blades close along x,
    their 10 mm width lies along y; the blade plane is the tool's y-z plane.

    Attributes:
        blade_gap_m: distance between the two blades along tool x, metres (open jaw).
        blade_width_m: width of a blade along tool y, metres.
        blade_reach_m: how far the blade tips reach beyond the cutting point (`tcp`) along tool z, metres.
        blade_thickness_m: thickness of a blade along tool x, metres (the open jaw between the blades' inner
            faces is `blade_gap_m - blade_thickness_m`).
        blade_length_m: length of a blade along tool z, metres (the jaw runs from `blade_reach_m -
            blade_length_m` to `blade_reach_m` about the cutting point).
        collision_geoms: unprefixed collision geoms of the end effector (housing and the two blades).
    """

    blade_gap_m: float = 0.024
    blade_width_m: float = 0.010
    blade_reach_m: float = 0.010
    blade_thickness_m: float = 0.004
    blade_length_m: float = 0.070
    collision_geoms: tuple[str, ...] = ("cutter_collision", "blade_left_collision", "blade_right_collision")

    @property
    def jaw_half_m(self) -> float:
        """Half the open jaw between the blades' inner faces, along tool x, metres."""
        return (self.blade_gap_m - self.blade_thickness_m) / 2

    @property
    def jaw_z_m(self) -> tuple[float, float]:
        """(low, high) extent of the blades along the tool axis about the cutting point, metres."""
        return self.blade_reach_m - self.blade_length_m, self.blade_reach_m


@dataclass(frozen=True)
class RobotDescription:
    """One arm: where its MJCF is, the names of its elements (unprefixed), and the facts of its tool.

    Attributes:
        name: robot name.
        package: Python package holding the MJCF files (`importlib.resources`).
        mjcf: the robot's MJCF file in `package`.
        scene_mjcf: a stand-alone scene (floor, light, the robot) in `package`.
        prefix: `MjSpec.attach` prefix of the robot's elements in a scene.
        joints: the driven 1-DoF joints, base to wrist (the observation and `joint_delta` action order).
        actuators: position actuators of `joints`, same order.
        bodies: bodies from the base to the tool flange.
        base_body: the root body (every geom below it is the arm's).
        flange_body: the tool flange (a wrist camera mounts here).
        tcp_site: the cutting point; its frame is the tool frame (`CutterDescription`).
        home_key: keyframe of the home pose (joint angles and servo targets, in the MJCF).
        wrist_camera: name of the optional wrist sensor camera (added on `flange_body`).
        home_lateral_m: at the home keyframe the TCP lies this far to the base's -y, metres (d4 of the UR5e
            DH parameters); the scene builder shifts the base to cancel it.
        cutter: the end effector.
    """

    name: str = "ur5e_cutter"
    package: str = "assets.arms.ur5e_cutter"
    mjcf: str = "ur5e_cutter.xml"
    scene_mjcf: str = "scene.xml"
    prefix: str = "arm/"
    joints: tuple[str, ...] = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
    actuators: tuple[str, ...] = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
    bodies: tuple[str, ...] = (
        "base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
        "wrist_3_link", "flange",
    )  # fmt: skip
    base_body: str = "base"
    flange_body: str = "flange"
    tcp_site: str = "tcp"
    home_key: str = "home"
    wrist_camera: str = "wrist_cam"
    home_lateral_m: float = 0.1333
    cutter: CutterDescription = CutterDescription()

    def __post_init__(self) -> None:
        if len(self.joints) != len(self.actuators) or not self.joints:
            raise ValueError(
                f"RobotDescription {self.name!r}: {len(self.joints)} joints and {len(self.actuators)} "
                "actuators; give one position actuator per driven joint"
            )

    @property
    def n_joints(self) -> int:
        """Number of driven joints (the arm's DoF)."""
        return len(self.joints)

    def scoped(self, element: str) -> str:
        """The scene name of one of the robot's elements (`tcp` -> `arm/tcp`)."""
        return self.prefix + element

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Prefixed joint names, in `joints` order."""
        return tuple(self.scoped(j) for j in self.joints)

    @property
    def actuator_names(self) -> tuple[str, ...]:
        """Prefixed actuator names, in `joints` order."""
        return tuple(self.scoped(a) for a in self.actuators)

    def mjcf_path(self) -> Path:
        """Filesystem path of the robot's MJCF (FileNotFoundError naming package and file if missing)."""
        return asset_path(self.package, self.mjcf)

    def scene_mjcf_path(self) -> Path:
        """Filesystem path of the robot's stand-alone scene MJCF."""
        return asset_path(self.package, self.scene_mjcf)


UR5E_CUTTER = RobotDescription()
"""The UR5e-class arm with the opposed-blade cutter (`assets/arms/ur5e_cutter`), the arm of every scene."""


def arm_xml_path() -> Path:
    """Path of the arm MJCF `assets/arms/ur5e_cutter/ur5e_cutter.xml` (`UR5E_CUTTER.mjcf_path()`)."""
    return UR5E_CUTTER.mjcf_path()


def arm_scene_xml_path() -> Path:
    """Path of the stand-alone arm scene `assets/arms/ur5e_cutter/scene.xml` (floor, light, arm)."""
    return UR5E_CUTTER.scene_mjcf_path()
