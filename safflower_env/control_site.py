"""MuJoCo-native Cartesian control of the TCP (`EnvConfig.controller="site"`, `SafflowerPick-v2`'s default).

Six position servos of their own act on the TCP site instead of the arm's joint servos (MuJoCo's site
transmission with a reference site, `refsite`): three translational and three rotational position
actuators whose lengths are the TCP position and orientation (rotation vector) in the reference site's
frame. MuJoCo then
holds a Cartesian setpoint in C at every physics substep (a stiffness `kp` and damping `kv` at the TCP,
mapped to joint torques by the site Jacobian, within each joint's `actuatorfrcrange`); gravity stays
compensated by the bodies' `gravcomp`. The step loop only writes the setpoint: no Python IK.

The reference site (`TCP_REF_SITE`, on the world body, `SceneConfig.tcp_ref_site`) is turned to the held
TCP orientation every episode (`SiteController.hold`): the rotational setpoints are then 0 and the
rotational lengths small (no rotation-vector wrap at pi), and the translational setpoint is the desired
TCP position in that frame.

The scene builder adds the reference site and the six TCP servos (`SceneConfig.tcp_ref_site`) in their own
actuator group (`TCP_SERVO_GROUP`), disabled; `SiteController(model)` switches a built
bank scene over (the joint servos' group disabled, the TCP servos' enabled) after the bank's reachability
checks ran with the joint servos: the scenes, heads and reachable targets are those of the "ik" controller.
(Re-pointing the compiled joint servos at the site instead is not possible: MuJoCo sizes the sparse
actuator moments at compile time, one dof per joint servo.) Another control law than the IK's (a Cartesian
spring at the TCP, not joint targets from IK), so other motion and other episodes for the same actions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from safflower_env.scene.config import TCP_SERVO_GROUP
from safflower_env.scene.names import TCP_REF_SITE, tcp_servo

__all__ = ["TCP_REF_SITE", "TCP_SERVO_GROUP", "SiteController", "SiteGains"]


@dataclass(frozen=True)
class SiteGains:
    """Gains of the TCP site servos (MuJoCo `position` actuators, force = kp (ctrl - length) - kv velocity).

    Attributes:
        kp_n_per_m, kv_ns_per_m: translational stiffness N/m and damping N s/m at the TCP.
        kp_nm_per_rad, kv_nms_per_rad: rotational stiffness N m/rad and damping N m s/rad.
        max_force_n, max_torque_nm: force / torque limits of each translational / rotational servo.
    """

    kp_n_per_m: float = 20000.0
    kv_ns_per_m: float = 600.0
    kp_nm_per_rad: float = 600.0
    kv_nms_per_rad: float = 25.0
    max_force_n: float = 400.0
    max_torque_nm: float = 40.0


class SiteController:
    """The TCP site servos of one scene, switched on (`install`), and their setpoint per step.

    Args:
        model: a compiled scene with the TCP servos (`SceneConfig.tcp_ref_site`); its actuator groups are
            switched (the joint servos' group 0 disabled, the TCP servos' enabled) and the servos given
            `gains` (default `SiteGains()`).
        gains: the servos' gains.
    """

    def __init__(self, model: mujoco.MjModel, gains: SiteGains | None = None) -> None:
        ref = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, TCP_REF_SITE)
        act = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, tcp_servo(i)) for i in range(6)]
        if ref < 0 or min(act) < 0:
            raise ValueError("controller='site' needs a scene built with SceneConfig(tcp_ref_site=True)")
        if act != list(range(act[0], act[0] + 6)):
            raise RuntimeError(f"the TCP site servos {act} are not contiguous actuators")
        self.model, self.ref_site = model, ref
        self.act = slice(act[0], act[0] + 6)
        """The TCP servos (`data.ctrl[act]`: x, y, z metres, rx, ry, rz radians; reference frame)."""
        model.site_sameframe[ref] = 0  # compiled at the world frame: its quat is set per episode
        model.opt.disableactuator = (model.opt.disableactuator | 1) & ~(1 << TCP_SERVO_GROUP)
        self._rt = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        self.set_gains(gains or SiteGains())

    def set_gains(self, g: SiteGains) -> None:
        """Write `g` into the TCP servos (their parameters only; the model's structure is unchanged)."""
        self.gains = g
        m = self.model
        for i, a in enumerate(range(self.act.start, self.act.stop)):
            rot = i >= 3
            kp, kv = (g.kp_nm_per_rad, g.kv_nms_per_rad) if rot else (g.kp_n_per_m, g.kv_ns_per_m)
            limit = g.max_torque_nm if rot else g.max_force_n
            m.actuator_gainprm[a, 0] = kp
            m.actuator_biasprm[a, 1:3] = (-kp, -kv)
            m.actuator_forcerange[a] = (-limit, limit)

    def hold(self, ctrl: np.ndarray, quat: np.ndarray, p_des: np.ndarray) -> None:
        """Turn the reference site to the TCP orientation `quat` (4,) (w, x, y, z) and write the setpoint:
        the TCP at `p_des` (3,) metres, world frame, with that orientation, into the servos' `ctrl` (6,)."""
        m = self.model
        m.site_pos[self.ref_site] = 0.0  # the world origin: the translational lengths are R^T p_tcp
        m.site_quat[self.ref_site] = quat
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
        r = mat.tolist()
        self._rt = (r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8])  # R^T, row-major
        ctrl[3:] = 0.0
        self.set_point(ctrl, *np.asarray(p_des, dtype=np.float64).tolist())

    def set_point(self, ctrl: np.ndarray, x: float, y: float, z: float) -> None:
        """The translational setpoint: world position (x, y, z) metres in the reference frame, into `ctrl`."""
        a, b, c, d, e, f, g, h, i = self._rt
        ctrl[:3] = (a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z)

    def track_step(
        self, ctrl: np.ndarray, tcp: np.ndarray, p_des: np.ndarray, vals: list[float], step_m: float
    ) -> np.ndarray:
        """One `ee_delta` step: the desired TCP moved by `vals` (3,) x `step_m` metres, kept within `step_m`
        of the measured TCP `tcp` (3,) (anti wind-up), written as the setpoint; returns it (3,), world."""
        vx, vy, vz = vals
        px, py, pz = p_des.tolist()
        tx, ty, tz = tcp.tolist()
        x, y, z = vx * step_m + px, vy * step_m + py, vz * step_m + pz
        ex, ey, ez = x - tx, y - ty, z - tz
        norm = math.sqrt(ex * ex + ey * ey + ez * ez)
        if norm > step_m:
            k = step_m / norm
            x, y, z = tx + ex * k, ty + ey * k, tz + ez * k
        self.set_point(ctrl, x, y, z)
        return np.array((x, y, z))
