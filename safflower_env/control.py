"""TCP control of the arm: damped-least-squares inverse kinematics on MuJoCo's site Jacobian.

The controller works on a private scratch `MjData` so that it can evaluate forward kinematics at the
commanded joint targets (not the measured, lagging joint angles): commands do not wind up while the position
actuators track, and a zero action holds the arm still. Only the arm's own joints move; every other joint of
the model (plant wind joints) stays at its reference position in the scratch data.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class IKConfig:
    """Damped-least-squares IK settings.

    Attributes:
        damping: lambda of `dq = J^T (J J^T + lambda^2 I)^-1 e`, in (0, 1]; larger is smoother near
            singularities.
        rotation_weight: metres per radian weighing orientation rows against position rows, in (0, 10].
        max_iters: iterations of `solve`, in [1, 10000].
        pos_tol_m: position tolerance of `solve`, metres, in (0, 0.1].
        rot_tol_rad: orientation tolerance of `solve`, radians, in (0, 3.15].
        max_step_rad: largest joint change of one iteration (infinity norm), radians, in (0, 3.15].
    """

    damping: float = 0.02
    rotation_weight: float = 0.5
    max_iters: int = 100
    pos_tol_m: float = 0.002
    rot_tol_rad: float = 0.05
    max_step_rad: float = 0.25

    def __post_init__(self) -> None:
        checks = {
            "damping": (self.damping, 0.0, 1.0),
            "rotation_weight": (self.rotation_weight, 0.0, 10.0),
            "pos_tol_m": (self.pos_tol_m, 0.0, 0.1),
            "rot_tol_rad": (self.rot_tol_rad, 0.0, 3.15),
            "max_step_rad": (self.max_step_rad, 0.0, 3.15),
        }
        for name, (value, lo, hi) in checks.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo < value <= hi:
                raise ValueError(f"IKConfig.{name}={value!r} is invalid; valid range: ({lo}, {hi}]")
        if (
            isinstance(self.max_iters, bool)
            or not isinstance(self.max_iters, int)
            or not 1 <= self.max_iters <= 10000
        ):
            raise ValueError(f"IKConfig.max_iters={self.max_iters!r} is invalid; valid range: [1, 10000]")


@dataclass(frozen=True)
class IKResult:
    """Outcome of `TcpController.solve`.

    Attributes:
        q: (n,) float64 joint angles, radians, within the joint limits.
        pos_error_m: remaining TCP position error, metres.
        rot_error_rad: remaining TCP orientation error, radians.
        success: both errors within the configured tolerances.
        iterations: iterations used.
    """

    q: np.ndarray
    pos_error_m: float
    rot_error_rad: float
    success: bool
    iterations: int


def _joint_ids(model: mujoco.MjModel, joints: list[str] | list[int]) -> np.ndarray:
    ids = []
    for j in joints:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) if isinstance(j, str) else int(j)
        if jid < 0 or jid >= model.njnt:
            raise ValueError(f"joint {j!r} is not in the model (it has {model.njnt} joints)")
        if int(model.jnt_type[jid]) not in (
            int(mujoco.mjtJoint.mjJNT_HINGE),
            int(mujoco.mjtJoint.mjJNT_SLIDE),
        ):
            raise ValueError(f"joint {j!r} is not a hinge or slide joint; the IK drives 1-DoF joints only")
        ids.append(jid)
    return np.asarray(ids, dtype=np.int64)


class TcpController:
    """Damped-least-squares IK for a TCP site driven by a set of 1-DoF arm joints.

    Args:
        model: the compiled MuJoCo model.
        site: name or id of the TCP site.
        joints: names or ids of the arm's hinge/slide joints, in actuator order.
        config: IK settings.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site: str | int,
        joints: list[str] | list[int],
        config: IKConfig | None = None,
    ) -> None:
        self.model = model
        self.config = config or IKConfig()
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) if isinstance(site, str) else int(site)
        if sid < 0 or sid >= model.nsite:
            raise ValueError(f"TCP site {site!r} is not in the model")
        self.site_id = sid
        self.joint_ids = _joint_ids(model, joints)
        self.qadr = model.jnt_qposadr[self.joint_ids].astype(np.int64)
        self.dadr = model.jnt_dofadr[self.joint_ids].astype(np.int64)
        limited = model.jnt_limited[self.joint_ids].astype(bool)
        rng = model.jnt_range[self.joint_ids].astype(np.float64)
        self.lower = np.where(limited, rng[:, 0], -np.inf)
        self.upper = np.where(limited, rng[:, 1], np.inf)
        self._data = mujoco.MjData(model)
        n = len(self.joint_ids)
        self.n = n
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._jac = np.zeros((6, n))
        self._jjt = np.zeros((6, 6))
        self._y = np.zeros(6)
        self._dq = np.zeros(n)
        self._err = np.zeros(6)
        self._quat = np.zeros(4)
        self._qerr = np.zeros(4)
        self._qconj = np.zeros(4)
        self._vel = np.zeros(3)
        self._lam2 = self.config.damping**2
        self._rot_w = float(self.config.rotation_weight)
        contiguous = bool(np.all(np.diff(self.dadr) == 1)) if n > 1 else True
        self._dsel: slice | np.ndarray = (
            slice(int(self.dadr[0]), int(self.dadr[0]) + n) if contiguous else self.dadr
        )
        qcontig = bool(np.all(np.diff(self.qadr) == 1)) if n > 1 else True
        self._qsel: slice | np.ndarray = (
            slice(int(self.qadr[0]), int(self.qadr[0]) + n) if qcontig else self.qadr
        )

    @property
    def num_joints(self) -> int:
        """Number of driven joints."""
        return self.n

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (n,) clipped to the joint limits."""
        return np.minimum(np.maximum(q, self.lower), self.upper)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose at joint angles `q` (n,): position (3,) metres and rotation matrix (3, 3), world frame."""
        d = self._data
        d.qpos[self._qsel] = q
        mujoco.mj_kinematics(self.model, d)
        return d.site_xpos[self.site_id].copy(), d.site_xmat[self.site_id].reshape(3, 3).copy()

    def _fk_jac(self, q: np.ndarray, rot_weight: float) -> None:
        """Forward kinematics at `q` and the weighted (6, n) site Jacobian (rotation rows * rot_weight)."""
        d = self._data
        d.qpos[self._qsel] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_jacSite(self.model, d, self._jacp, self._jacr, self.site_id)
        self._jac[:3] = self._jacp[:, self._dsel]
        np.multiply(self._jacr[:, self._dsel], rot_weight, out=self._jac[3:])

    def _rot_error(self, target_quat: np.ndarray) -> np.ndarray:
        """World-frame rotation vector (3,) that takes the current TCP orientation to `target_quat`."""
        mujoco.mju_mat2Quat(self._quat, self._data.site_xmat[self.site_id])
        mujoco.mju_negQuat(self._qconj, self._quat)
        mujoco.mju_mulQuat(self._qerr, target_quat, self._qconj)
        mujoco.mju_quat2Vel(self._vel, self._qerr, 1.0)
        return self._vel

    def _dls(self, err: np.ndarray) -> np.ndarray:
        """Damped-least-squares step (n,) for the weighted error `err` (6,) (rotation rows pre-weighted)."""
        jjt = self._jjt
        mujoco.mju_mulMatMatT(jjt, self._jac, self._jac)
        jjt.flat[::7] += self._lam2
        mujoco.mju_cholFactor(jjt, 0.0)
        mujoco.mju_cholSolve(self._y, jjt, err)
        dq = self._dq
        mujoco.mju_mulMatTVec(dq, self._jac, self._y)
        m = max(-dq.min(), dq.max())
        if m > self.config.max_step_rad:
            dq *= self.config.max_step_rad / m
        return dq

    def track_step(self, q_cmd: np.ndarray, target_pos: np.ndarray, hold_quat: np.ndarray) -> np.ndarray:
        """One DLS update of the commanded joint angles towards a TCP position, orientation held.

        The error is taken at the forward kinematics of `q_cmd` (see `last_tcp_pos`), so a shortfall left by
        the damping is recovered on the next call when the caller keeps `target_pos`.

        Args:
            q_cmd: (n,) current joint targets, radians.
            target_pos: (3,) desired TCP position, metres, world frame.
            hold_quat: (4,) TCP orientation to hold (w, x, y, z), world frame.

        Returns:
            (n,) new joint targets, radians, clipped to the joint limits.
        """
        w = self._rot_w
        self._fk_jac(q_cmd, w)
        err = self._err
        np.subtract(target_pos, self._data.site_xpos[self.site_id], out=err[:3])
        err[3:] = self._rot_error(hold_quat)
        err[3:] *= w
        return self.clip(q_cmd + self._dls(err))

    @property
    def last_tcp_pos(self) -> np.ndarray:
        """(3,) TCP position, metres, at the joint angles of the last `track_step`/`forward` call (a copy)."""
        return self._data.site_xpos[self.site_id].copy()

    def solve(
        self,
        target_pos: np.ndarray,
        target_quat: np.ndarray | None,
        q0: np.ndarray,
        max_iters: int | None = None,
    ) -> IKResult:
        """Iterative IK to a TCP pose (position only when `target_quat` is None), from `q0`.

        Args:
            target_pos: (3,) metres, world frame.
            target_quat: (4,) (w, x, y, z) or None.
            q0: (n,) initial joint angles, radians.
            max_iters: overrides `config.max_iters`.

        Returns:
            An `IKResult`; `success` tells whether the pose is reachable within the joint limits.
        """
        cfg = self.config
        q = self.clip(np.asarray(q0, dtype=np.float64).copy())
        target_pos = np.asarray(target_pos, dtype=np.float64)
        quat = None if target_quat is None else np.asarray(target_quat, dtype=np.float64)
        w = 0.0 if quat is None else self._rot_w
        iters = cfg.max_iters if max_iters is None else max_iters
        err = np.zeros(6)
        it = 0
        while True:
            self._fk_jac(q, w)
            err[:3] = target_pos - self._data.site_xpos[self.site_id]
            err[3:] = 0.0 if quat is None else self._rot_error(quat)
            pos_err = float(np.linalg.norm(err[:3]))
            rot_err = float(np.linalg.norm(err[3:]))
            ok = pos_err <= cfg.pos_tol_m and rot_err <= cfg.rot_tol_rad
            if ok or it >= iters:
                return IKResult(q, pos_err, rot_err, ok, it)
            err[3:] *= w
            q = self.clip(q + self._dls(err))
            it += 1
