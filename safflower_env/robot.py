"""The arm as a robot description: its MJCF, joints, actuators, TCP, home pose and cutter, in one place.

A `RobotDescription` is a value passed in, as ManiSkill3 injects an agent into an env: the env takes one
(`SafflowerPickEnv(robot=...)`, default `UR5E_CUTTER`, the only place that names it) and hands it to the
scene builder (`build_scene(..., robot=)`: which MJCF to attach, with which prefix, where the base goes),
the bank's arm binding (`safflower_env.arm.ArmBinding`: indices, controller, home pose), the state layout
(`ObsLayout.for_robot`) and the tasks; the scripted policies read `env.unwrapped.robot`. The arm's scene
names are the instance's (`RobotDescription.names`, an `ArmNames`), so a second arm is a second description.
The home joint angles themselves live in the MJCF's `home` keyframe (one definition); the description
names it. This module imports neither mujoco nor gymnasium.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from safflower_env.assets import asset_path

__all__ = [
    "UR5E_CUTTER", "ArmNames", "CutterDescription", "RobotDescription", "arm_scene_xml_path", "arm_xml_path",
]  # fmt: skip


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
class ArmNames:
    """The scene (prefixed) MJCF names of one robot's elements, derived from its description
    (`RobotDescription.names`).

    Attributes:
        prefix: the `MjSpec.attach` prefix (`arm/`).
        joints: driven joints, base to wrist; actuators: their position actuators, same order.
        bodies: bodies from the base to the tool flange; base_body, flange_body: the root and the flange.
        tcp_site: the cutting point; home_key: the home keyframe; wrist_camera: the optional wrist camera.
        cutter_geoms: collision geoms of the end effector (housing and blades).
    """

    prefix: str
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    bodies: tuple[str, ...]
    base_body: str
    flange_body: str
    tcp_site: str
    home_key: str
    wrist_camera: str
    cutter_geoms: tuple[str, ...]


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

    @property
    def names(self) -> ArmNames:
        """The robot's element names in a scene (its `prefix` on every unprefixed name)."""
        s = self.scoped
        return ArmNames(
            prefix=self.prefix,
            joints=self.joint_names,
            actuators=self.actuator_names,
            bodies=tuple(s(b) for b in self.bodies),
            base_body=s(self.base_body),
            flange_body=s(self.flange_body),
            tcp_site=s(self.tcp_site),
            home_key=s(self.home_key),
            wrist_camera=s(self.wrist_camera),
            cutter_geoms=tuple(s(g) for g in self.cutter.collision_geoms),
        )

    def mjcf_path(self) -> Path:
        """Filesystem path of the robot's MJCF (FileNotFoundError naming package and file if missing)."""
        return asset_path(self.package, self.mjcf)

    def scene_mjcf_path(self) -> Path:
        """Filesystem path of the robot's stand-alone scene MJCF."""
        return asset_path(self.package, self.scene_mjcf)


UR5E_CUTTER = RobotDescription()
"""The UR5e-class arm with the opposed-blade cutter (`assets/arms/ur5e_cutter`): the env's default robot
(`SafflowerPickEnv(robot=...)`); every other module is handed a description."""


def arm_xml_path() -> Path:
    """Path of the arm MJCF `assets/arms/ur5e_cutter/ur5e_cutter.xml` (`UR5E_CUTTER.mjcf_path()`)."""
    return UR5E_CUTTER.mjcf_path()


def arm_scene_xml_path() -> Path:
    """Path of the stand-alone arm scene `assets/arms/ur5e_cutter/scene.xml` (floor, light, arm)."""
    return UR5E_CUTTER.scene_mjcf_path()
