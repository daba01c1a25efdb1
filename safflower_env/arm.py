"""The arm bound to a compiled scene: its MuJoCo indices, IK controller and home pose, from a robot
description (`safflower_env.robot.RobotDescription`) and the names it gives its elements.

`ArmBinding.bind` is the one place that turns a description into indices of a model; the bank keeps one
per scene (`BankEntry.arm`) and the step loop reads the arm through it (ManiSkill3's agent bound to a
scene).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from safflower_env.control import IKConfig, TcpController
from safflower_env.robot import ArmNames, RobotDescription

__all__ = ["ArmBinding", "arm_geoms", "arm_indices"]


def arm_indices(
    model: mujoco.MjModel, names: ArmNames
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """(qpos addresses, dof addresses, actuator ids, TCP site id, home keyframe id) of an arm in `model`,
    found by its scene names (KeyError naming a missing element); the arrays are (n,) int64."""
    jids = [model.joint(n).id for n in names.joints]
    return (
        model.jnt_qposadr[jids].astype(np.int64),
        model.jnt_dofadr[jids].astype(np.int64),
        np.array([model.actuator(n).id for n in names.actuators], dtype=np.int64),
        int(model.site(names.tcp_site).id),
        int(model.key(names.home_key).id),
    )


def arm_geoms(model: mujoco.MjModel, base_body: str) -> np.ndarray:
    """(ngeom,) bool: every geom on a body below (or on) the body named `base_body`."""
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_body)
    in_arm = np.zeros(model.nbody, dtype=bool)
    for b in range(model.nbody):
        p = b
        while p > 0 and p != base:
            p = model.body_parentid[p]
        in_arm[b] = p == base
    return in_arm[model.geom_bodyid]


@dataclass(frozen=True, eq=False)
class ArmBinding:
    """One robot in one compiled scene.

    Attributes:
        robot: the description it was bound from (names, cutter geometry).
        qadr, dadr: (n,) int64 qpos / dof addresses of the driven joints, base to wrist.
        act: (n,) int64 actuator ids of their servos, same order.
        tcp_site: site id of the TCP; key_id: id of the home keyframe.
        home_q: (n,) home joint angles, radians (from the keyframe).
        hold_quat: (4,) TCP orientation (w, x, y, z) at the home pose.
        geoms: (ngeom,) bool, the geoms on the arm (every body below its base body).
        ctrl: the TCP IK controller of the driven joints.
    """

    robot: RobotDescription
    qadr: np.ndarray
    dadr: np.ndarray
    act: np.ndarray
    tcp_site: int
    key_id: int
    home_q: np.ndarray
    hold_quat: np.ndarray
    geoms: np.ndarray
    ctrl: TcpController

    @property
    def n_joints(self) -> int:
        """Number of driven joints."""
        return len(self.qadr)

    @classmethod
    def bind(cls, model: mujoco.MjModel, robot: RobotDescription, ik: IKConfig | None = None) -> ArmBinding:
        """Bind `robot` to `model` by its scene names (KeyError naming a missing element)."""
        names = robot.names
        qadr, dadr, act, tcp_site, key = arm_indices(model, names)
        home_q = model.key_qpos[key][qadr].copy()
        ctrl = TcpController.from_robot(model, robot, ik)
        _, mat = ctrl.forward(home_q)
        hold_quat = np.zeros(4)
        mujoco.mju_mat2Quat(hold_quat, mat.ravel())
        return cls(
            robot=robot,
            qadr=qadr,
            dadr=dadr,
            act=act,
            tcp_site=tcp_site,
            key_id=key,
            home_q=home_q,
            hold_quat=hold_quat,
            geoms=arm_geoms(model, names.base_body),
            ctrl=ctrl,
        )
