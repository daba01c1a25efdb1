"""TCP control of the arm: damped-least-squares inverse kinematics on MuJoCo's site Jacobian.

The controller works on a private scratch `MjData` so that it can evaluate forward kinematics at the
commanded joint targets (not the measured, lagging joint angles): commands do not wind up while the position
actuators track, and a zero action holds the arm still. Only the arm's own joints move; every other joint of
the model (plant wind joints) stays at its reference position in the scratch data. The scratch data belongs
to a geometry-free copy of the kinematic chain from the world to the TCP (same body frames and joints, FK
bit-identical to the scene's), so one IK update costs ~10 bodies of kinematics instead of the whole scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from safflower_env.robot import RobotDescription

try:  # NumPy's clip ufunc: one call where `np.clip` adds a Python wrapper and max+min take two
    from numpy._core.umath import clip as clip_array
except ImportError:  # pragma: no cover - NumPy builds without the private module

    def clip_array(
        x: np.ndarray, lo: np.ndarray, hi: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """`x` clipped elementwise to [lo, hi] (NaN kept), into `out` when given."""
        return np.minimum(np.maximum(x, lo, out=out), hi, out=out)


def blade_aligned_quat(home_quat: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """TCP orientation with the cutter's blade plane perpendicular to a head axis.

    The result has tool y = `axis` (the blades' 10 mm width along the head, so their upper edges stay under
    the tuft of a tilted head), tool z = the home tool axis projected onto the plane perpendicular to
    `axis` (the cutter still points away from the arm) and tool x = y x z (the blades close across the neck).
    When the home tool axis is (nearly) parallel to `axis` the home tool x is projected instead.

    Args:
        home_quat: (4,) home TCP orientation (w, x, y, z), world frame.
        axis: (3,) head axis (fruit ball -> filaments), any length > 0.

    Returns:
        (4,) float64 unit quaternion (w, x, y, z).
    """
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(home_quat, dtype=np.float64))
    rot = mat.reshape(3, 3)
    y = np.asarray(axis, dtype=np.float64)
    y = y / max(float(np.linalg.norm(y)), 1e-12)
    z = rot[:, 2] - (rot[:, 2] @ y) * y
    if float(np.linalg.norm(z)) < 1e-6:  # tool axis along the head axis: keep the blade-closing direction
        x = rot[:, 0] - (rot[:, 0] @ y) * y
        x /= np.linalg.norm(x)
        z = np.cross(x, y)
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x, y, z]).ravel())
    return quat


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


def _kinematic_chain(
    model: mujoco.MjModel, site_id: int, joint_ids: np.ndarray
) -> tuple[mujoco.MjModel, int, np.ndarray] | None:
    """A model of only the bodies from the world to `site_id`'s body, with the same body frames, joints and
    site, for forward kinematics and Jacobians; None when that chain has joints other than `joint_ids`
    (their reference positions would have to be kept) or lacks one of them.

    Returns:
        (chain model, its site id, its joint ids in the order of `joint_ids`).
    """
    chain = []
    b = int(model.site_bodyid[site_id])
    while b > 0:
        chain.append(b)
        b = int(model.body_parentid[b])
    chain.reverse()
    wanted = [int(j) for j in joint_ids]
    on_chain = [
        j for bb in chain for j in range(model.body_jntadr[bb], model.body_jntadr[bb] + model.body_jntnum[bb])
    ]
    if sorted(on_chain) != sorted(wanted) or len(set(wanted)) != len(wanted):
        return None
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    parent = spec.worldbody
    names: dict[int, str] = {}
    for bb in chain:
        body = parent.add_body(
            name=f"b{bb}", pos=model.body_pos[bb].tolist(), quat=model.body_quat[bb].tolist()
        )
        # Inertia only makes the compiler accept moving bodies; kinematics and Jacobians do not use it.
        body.mass = 1.0
        body.inertia = [1e-3, 1e-3, 1e-3]
        body.explicitinertial = True
        for j in range(model.body_jntadr[bb], model.body_jntadr[bb] + model.body_jntnum[bb]):
            names[j] = f"j{j}"
            body.add_joint(
                name=names[j],
                type=mujoco.mjtJoint(int(model.jnt_type[j])),
                axis=model.jnt_axis[j].tolist(),
                pos=model.jnt_pos[j].tolist(),
                ref=float(model.qpos0[model.jnt_qposadr[j]]),
            )
        parent = body
    parent.add_site(name="tcp", pos=model.site_pos[site_id].tolist(), quat=model.site_quat[site_id].tolist())
    km = spec.compile()
    kin_joints = np.array([km.joint(names[j]).id for j in wanted], dtype=np.int64)
    return km, km.site("tcp").id, kin_joints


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
        self._bind_joints(model, site, joints)
        self._init_scratch(model)
        self._hot = self._pack_hot()

    def _bind_joints(self, model: mujoco.MjModel, site: str | int, joints: list[str] | list[int]) -> None:
        """The TCP site id, the driven joints' ids, qpos / dof addresses, limits (ValueError: not found)."""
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
        n = len(self.joint_ids)
        self.n = n

    def _init_scratch(self, model: mujoco.MjModel) -> None:
        """The scratch kinematics the IK evaluates on and its fixed-memory buffers."""
        sid, n = self.site_id, self.n
        # Scratch kinematics: a copy of just the kinematic chain from the world to the TCP (no geoms, no
        # other bodies) when the chain's joints are exactly the driven ones, so each IK evaluation pays for
        # ~10 bodies instead of the whole scene; otherwise the full model (other joints stay at qpos0).
        chain = _kinematic_chain(model, sid, self.joint_ids)
        if chain is not None:
            self._kin_model, self._kin_site, kin_joints = chain
        else:
            self._kin_model, self._kin_site, kin_joints = model, sid, self.joint_ids
        km = self._kin_model
        self._data = mujoco.MjData(km)
        d = self._data
        kq = km.jnt_qposadr[kin_joints].astype(np.int64)
        kd = km.jnt_dofadr[kin_joints].astype(np.int64)
        nv = km.nv
        # Fixed-memory views: MuJoCo writes into these buffers in place, so the views stay current.
        self._jac = np.zeros((6, nv))
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]
        self._jjt = np.zeros((6, 6))
        lam2 = self.config.damping**2
        w = float(self.config.rotation_weight)
        # Weighted DLS: J^T (J J^T + lambda^2 W^-2)^-1 e with W = diag(1, 1, 1, w, w, w) equals the DLS of
        # the row-weighted Jacobian W J on the weighted error W e.
        self._damp = np.diag([lam2] * 3 + [lam2 / (w * w)] * 3)
        self._y = np.zeros(6)
        self._dq = np.zeros(nv)
        self._err = np.zeros(6)
        self._err_pos, self._err_rot = self._err[:3], self._err[3:]
        self._quat = np.zeros(4)
        self._vel = np.zeros(3)
        self._xpos = d.site_xpos[self._kin_site]
        self._xmat = d.site_xmat[self._kin_site]
        contiguous = n == 1 or bool(np.all(np.diff(kd) == 1))
        self._dsel: slice | np.ndarray = slice(int(kd[0]), int(kd[0]) + n) if contiguous else kd
        self._max_step = float(self.config.max_step_rad)
        # The scratch qpos written by `_fk_jac`: a view of the chain's contiguous block (`[:]` into it) or
        # the whole vector with an index array.
        if n == 1 or bool(np.all(np.diff(kq) == 1)):
            self._q_v, self._qsel_v = d.qpos[int(kq[0]) : int(kq[0]) + n], slice(None)
        else:
            self._q_v, self._qsel_v = d.qpos, kq

    def _pack_hot(self) -> tuple:
        """`track_step`'s operands in one tuple (one attribute load and an unpack instead of ~20 loads)."""
        d, km, nv = self._data, self._kin_model, self._kin_model.nv
        return (
            km,
            d,
            self._q_v,
            self._qsel_v,
            self._jacp,
            self._jacr,
            self._kin_site,
            self._xpos,
            self._xmat,
            self._err_pos,
            self._quat,
            self._vel,
            self._err_rot,
            self._jac,
            self._jjt,
            self._damp,
            self._y,
            self._err,
            self._dq,
            None if isinstance(self._dsel, slice) and self._dsel == slice(0, nv) else self._dsel,  # None: all
            self._max_step,
            self.lower,
            self.upper,
        )

    @property
    def num_joints(self) -> int:
        """Number of driven joints."""
        return self.n

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (n,) clipped to the joint limits."""
        return clip_array(q, self.lower, self.upper)

    @classmethod
    def from_robot(
        cls, model: mujoco.MjModel, robot: RobotDescription, config: IKConfig | None = None
    ) -> TcpController:
        """The controller of `robot` in a scene: its TCP site driven by its joints (names from the
        description, with its prefix)."""
        return cls(model, robot.scoped(robot.tcp_site), list(robot.joint_names), config)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose at joint angles `q` (n,): position (3,) metres and rotation matrix (3, 3), world frame."""
        self._q_v[self._qsel_v] = q
        mujoco.mj_kinematics(self._kin_model, self._data)
        return self._xpos.copy(), self._xmat.reshape(3, 3).copy()

    def _fk_jac(self, q: np.ndarray) -> None:
        """Forward kinematics at `q` and the (6, nv) site Jacobian (columns of other joints are zero)."""
        self._q_v[self._qsel_v] = q
        m, d = self._kin_model, self._data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._kin_site)

    def _rot_error(self, target_quat: np.ndarray) -> None:
        """Write into `_err_rot` the world-frame rotation vector from the TCP orientation to `target_quat`."""
        mujoco.mju_mat2Quat(self._quat, self._xmat)
        mujoco.mju_subQuat(self._vel, target_quat, self._quat)  # in the TCP frame
        mujoco.mju_mulMatVec3(self._err_rot, self._xmat, self._vel)

    def _dls(self) -> np.ndarray:
        """Damped-least-squares joint step (n,) for the error in `_err` (a view into a buffer)."""
        jjt = self._jjt
        mujoco.mju_mulMatMatT(jjt, self._jac, self._jac)
        np.add(jjt, self._damp, out=jjt)
        mujoco.mju_cholFactor(jjt, 0.0)
        mujoco.mju_cholSolve(self._y, jjt, self._err)
        dq = self._dq
        mujoco.mju_mulMatTVec(dq, self._jac, self._y)
        step = dq[self._dsel]
        m = max(map(abs, step.tolist()))
        if m > self._max_step:
            step = step * (self._max_step / m)
        return step

    def track_step(
        self, q_cmd: np.ndarray, target_pos: np.ndarray, hold_quat: np.ndarray, max_err_m: float = math.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """One DLS update of the commanded joint angles towards a TCP position, orientation held.

        The error is taken at the forward kinematics of `q_cmd`, so a shortfall left by the damping is
        recovered on the next call when the caller keeps `target_pos`; `max_err_m` bounds the position error
        (anti wind-up: the returned target is moved to within `max_err_m` of the commanded TCP).

        Args:
            q_cmd: (n,) current joint targets, radians.
            target_pos: (3,) desired TCP position, metres, world frame.
            hold_quat: (4,) TCP orientation to hold (w, x, y, z), world frame.
            max_err_m: largest position error used, metres.

        Returns:
            (n,) new joint targets (radians, within the joint limits) and the (3,) target actually used.
        """
        # The step loop's hot path: `_fk_jac`, `_rot_error` and `_dls` inlined (same operations).
        (
            m,
            d,
            q_v,
            qsel,
            jacp,
            jacr,
            site,
            xpos,
            xmat,
            ep,
            quat,
            vel,
            err_rot,
            jac,
            jjt,
            damp,
            y,
            err,
            dq,
            dsel,
            max_step,
            lower,
            upper,
        ) = self._hot
        q_v[qsel] = q_cmd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        np.subtract(target_pos, xpos, ep)
        ex, ey, ez = ep.tolist()
        norm = math.sqrt(ex * ex + ey * ey + ez * ez)
        if norm > max_err_m:
            ep *= max_err_m / norm
            target_pos = xpos + ep
        mujoco.mju_mat2Quat(quat, xmat)
        mujoco.mju_subQuat(vel, hold_quat, quat)
        mujoco.mju_mulMatVec3(err_rot, xmat, vel)
        mujoco.mju_mulMatMatT(jjt, jac, jac)
        np.add(jjt, damp, jjt)
        mujoco.mju_cholFactor(jjt, 0.0)
        mujoco.mju_cholSolve(y, jjt, err)
        mujoco.mju_mulMatTVec(dq, jac, y)
        step = dq if dsel is None else dq[dsel]
        mx = max(map(abs, step.tolist()))
        if mx > max_step:
            step = step * (max_step / mx)
        q = q_cmd + step
        return clip_array(q, lower, upper, q), target_pos

    @property
    def last_tcp_pos(self) -> np.ndarray:
        """(3,) TCP position, metres, at the joint angles of the last `track_step`/`forward` call (a copy)."""
        return self._xpos.copy()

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
        iters = cfg.max_iters if max_iters is None else max_iters
        lam2 = cfg.damping**2
        it = 0
        while True:
            self._fk_jac(q)
            np.subtract(target_pos, self._xpos, out=self._err_pos)
            if quat is None:
                self._err_rot[:] = 0.0
            else:
                self._rot_error(quat)
            pos_err = float(np.linalg.norm(self._err_pos))
            rot_err = float(np.linalg.norm(self._err_rot))
            ok = pos_err <= cfg.pos_tol_m and rot_err <= cfg.rot_tol_rad
            if ok or it >= iters:
                return IKResult(q, pos_err, rot_err, ok, it)
            if quat is None:
                jp = self._jacp[:, self._dsel]
                step = jp.T @ np.linalg.solve(jp @ jp.T + lam2 * np.eye(3), self._err_pos)
                m = float(np.max(np.abs(step)))
                if m > self._max_step:
                    step *= self._max_step / m
            else:
                step = self._dls()
            q = self.clip(q + step)
            it += 1
