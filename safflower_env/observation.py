"""The SafflowerPick state vector: its layout (one definition, read by the env and `agents.scripted`), its
bounds and observation spaces, and `StateObserver`, which assembles it from live MuJoCo views.

Layout (n = the robot's joint count, 6): joint angles [0, n), joint speeds [n, 2n), TCP position (3),
TCP quaternion w, x, y, z (4), target picking point (3), target axis (3), TCP - target (3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from safflower_env.control import clip_array
from safflower_env.robot import UR5E_CUTTER

__all__ = [
    "JOINT_BOUND_RAD",
    "JOINT_SPEED_BOUND",
    "STATE_DIM_EXTRA",
    "WORKSPACE_BOUND_M",
    "ObsLayout",
    "StateObserver",
]

_mat2quat = mujoco.mju_mat2Quat  # bound once: `StateObserver.read` runs every step
_sqrt = math.sqrt

STATE_DIM_EXTRA = 3 + 4 + 3 + 3 + 3
"""TCP position, TCP quaternion, target point, target axis, TCP - target."""
JOINT_BOUND_RAD = 2 * math.pi + 0.5
"""Observation bound of joint angles, radians (the wrists turn +-2 pi; MuJoCo's soft limits may overshoot)."""
JOINT_SPEED_BOUND = 30.0
"""Observation bound (clip) of joint speeds, rad/s (a UR5e moves at most ~3.1 rad/s)."""
WORKSPACE_BOUND_M = 5.0
"""Observation bound of world positions, metres (the scene fits in +-2 m)."""


@dataclass(frozen=True)
class ObsLayout:
    """Index ranges of the SafflowerPick-v0 state vector (see the env's Observation Space table).

    Attributes:
        n_arm: number of arm joints (default: the robot description's, 6); the state starts with n_arm
            angles and n_arm velocities.
    """

    n_arm: int = UR5E_CUTTER.n_joints

    def __post_init__(self) -> None:
        if not isinstance(self.n_arm, int) or not 1 <= self.n_arm <= 32:
            raise ValueError(f"ObsLayout.n_arm={self.n_arm!r} is invalid; valid range: [1, 32]")

    @property
    def joints(self) -> slice:
        """Arm joint angles (n_arm,), radians."""
        return slice(0, self.n_arm)

    @property
    def velocities(self) -> slice:
        """Arm joint speeds (n_arm,), rad/s."""
        return slice(self.n_arm, 2 * self.n_arm)

    @property
    def tcp(self) -> slice:
        """TCP position (3,), metres, world frame."""
        return slice(2 * self.n_arm, 2 * self.n_arm + 3)

    @property
    def tcp_quat(self) -> slice:
        """TCP orientation quaternion (4,), (w, x, y, z)."""
        return slice(2 * self.n_arm + 3, 2 * self.n_arm + 7)

    @property
    def target(self) -> slice:
        """Target picking point (3,), metres, world frame."""
        return slice(2 * self.n_arm + 7, 2 * self.n_arm + 10)

    @property
    def axis(self) -> slice:
        """Target approach (head) axis (3,), unit, fruit ball -> filaments."""
        return slice(2 * self.n_arm + 10, 2 * self.n_arm + 13)

    @property
    def diff(self) -> slice:
        """TCP position - target picking point (3,), metres."""
        return slice(2 * self.n_arm + 13, 2 * self.n_arm + 16)

    @property
    def size(self) -> int:
        """Length of the state vector (2 n_arm + 16)."""
        return 2 * self.n_arm + STATE_DIM_EXTRA

    def bounds(self) -> np.ndarray:
        """(size,) float64 symmetric bounds of the state (the observation space is [-hi, hi])."""
        n = self.n_arm
        return np.concatenate(
            [
                np.full(n, JOINT_BOUND_RAD),
                np.full(n, JOINT_SPEED_BOUND),
                np.full(3, WORKSPACE_BOUND_M),
                np.ones(4),
                np.full(3, WORKSPACE_BOUND_M),
                np.ones(3),
                np.full(3, 2 * WORKSPACE_BOUND_M),
            ]
        )

    def state(self, obs: Any) -> np.ndarray:
        """The flat state vector (size,) of a `state`, `goal` (`observation`) or `pointcloud` (`state`) obs;
        a task's entries after the layout's (the harvest task's cutter observation) are left off."""
        if isinstance(obs, dict):
            for key in ("observation", "state"):
                if key in obs:
                    obs = obs[key]
                    break
            else:
                raise ValueError(
                    f"observation dict has no 'observation' or 'state' key (keys: {sorted(obs)})"
                )
        state = np.asarray(obs, dtype=np.float64)
        if state.ndim != 1 or state.shape[0] < self.size:
            raise ValueError(
                f"state vector has shape {state.shape}; expected ({self.size},) for {self.n_arm} arm joints "
                "(or more, with a task's entries after them)"
            )
        return state[: self.size] if state.shape[0] > self.size else state


@dataclass(frozen=True)
class ImageSpec:
    """What the image observation modes hold: per sensor camera (render order) `<name>_rgb` (H, W, 3) uint8
    and / or `<name>_depth` (H, W, 1) float32 metres (0 where outside the camera's depth range).

    Attributes:
        names: key prefix per sensor camera (`sensor0`, `sensor1`, ..., `wrist`).
        width, height: pixels.
        max_range_m: far end of each camera's depth range, metres (the depth space's upper bound).
        rgb, depth: which images the observation holds.
    """

    names: tuple[str, ...]
    width: int
    height: int
    max_range_m: tuple[float, ...]
    rgb: bool = True
    depth: bool = True

    @classmethod
    def from_config(cls, obs_mode: str, rig: Any, width: int, height: int) -> ImageSpec:
        """The spec of an image `obs_mode` ("rgb", "depth", "rgbd") for a `SensorRigConfig`."""
        from safflower_env.scene.names import sensor_camera

        names = tuple(sensor_camera(i) for i in range(len(rig.cameras)))  # the MJCF camera names
        names += ("wrist",) if rig.wrist_camera is not None else ()
        ranges = tuple(float(c.max_range_m) for c in rig.all_cameras)
        return cls(names, int(width), int(height), ranges, rgb=obs_mode != "depth", depth=obs_mode != "rgb")

    def spaces(self) -> dict[str, Any]:
        """Observation key -> gymnasium Box."""
        from gymnasium import spaces

        out: dict[str, Any] = {}
        for name, far in zip(self.names, self.max_range_m):
            if self.rgb:
                out[f"{name}_rgb"] = spaces.Box(0, 255, (self.height, self.width, 3), dtype=np.uint8)
            if self.depth:
                out[f"{name}_depth"] = spaces.Box(0.0, far, (self.height, self.width, 1), dtype=np.float32)
        return out


def observation_space(
    obs_mode: str,
    layout: ObsLayout,
    pointcloud_points: int,
    images: ImageSpec | None = None,
    extra_bounds: np.ndarray | None = None,
) -> Any:
    """The observation space of `obs_mode` for a state `layout`: `state`, `goal`, `pointcloud`, or an
    image mode (`rgb`, `depth`, `rgbd`: the state plus `images`' per-camera keys, flat so that SB3's
    `MultiInputPolicy` takes it). `extra_bounds` (k,): symmetric bounds of k task entries appended to the
    state (the harvest task's cutter observation)."""
    from gymnasium import spaces

    hi = layout.bounds()
    if extra_bounds is not None:
        hi = np.concatenate([hi, np.asarray(extra_bounds, dtype=np.float64)])
    state_space = spaces.Box(-hi, hi, dtype=np.float64)
    if obs_mode == "state":
        return state_space
    if obs_mode == "goal":
        goal = spaces.Box(-WORKSPACE_BOUND_M, WORKSPACE_BOUND_M, shape=(3,), dtype=np.float64)
        return spaces.Dict({"observation": state_space, "achieved_goal": goal, "desired_goal": goal})
    if obs_mode != "pointcloud":
        if images is None:
            raise ValueError(f"obs_mode={obs_mode!r} needs an ImageSpec")
        return spaces.Dict({"state": state_space, **images.spaces()})
    w = WORKSPACE_BOUND_M
    lo_pt = np.tile(np.array([-w, -w, -w, 0.0, 0.0, 0.0], dtype=np.float32), (pointcloud_points, 1))
    hi_pt = np.tile(np.array([w, w, w, 1.0, 1.0, 1.0], dtype=np.float32), (pointcloud_points, 1))
    return spaces.Dict({"state": state_space, "pointcloud": spaces.Box(lo_pt, hi_pt, dtype=np.float32)})


class StateObserver:
    """Assembles the state vector from live MuJoCo views into one buffer and returns clipped copies.

    `bind` fixes the episode's views and target (written into the buffer once); `read` copies the arm
    state, computes the TCP quaternion and the TCP - target difference, and returns the clipped state with
    the TCP-target and TCP-true-point distances (metres), in `goal_distance`'s operation order so that
    `compute_reward` reproduces step rewards bit for bit.
    """

    def __init__(self, layout: ObsLayout) -> None:
        self.layout = layout
        hi = layout.bounds()
        self._lo, self._hi = -hi, hi
        lay = layout
        self._slices = (lay.joints, lay.velocities, lay.tcp, lay.tcp_quat, lay.target, lay.axis, lay.diff)
        self._ops: tuple[Any, ...] = ()
        self._views: tuple[Any, ...] = ()

    def bind(
        self, qpos: np.ndarray, qvel: np.ndarray, tcp_pos: np.ndarray, tcp_mat: np.ndarray,
        target: np.ndarray, axis: np.ndarray, true_point: np.ndarray,
    ) -> None:  # fmt: skip
        """Fix the live views (arm qpos, qvel, TCP position and rotation matrix) and the target."""
        self._views = (qpos, qvel, tcp_pos, tcp_mat)
        s_q, s_v, s_tcp, s_quat, s_target, s_axis, s_diff = self._slices
        buf = np.zeros(self._lo.shape[0])
        buf[s_target] = target
        buf[s_axis] = axis
        # `read`'s operands in one tuple (one attribute load instead of ~14).
        self._ops = (
            buf[s_q], qpos, buf[s_v], qvel, buf[s_tcp], tcp_pos, buf[s_quat], tcp_mat, buf[s_diff], target,
            true_point.tolist(), buf, self._lo, self._hi,
        )  # fmt: skip

    def retarget(self, target: np.ndarray, axis: np.ndarray, true_point: np.ndarray) -> None:
        """A new target on the views of the last `bind` (a target that follows its head in the wind)."""
        self.bind(*self._views, target, axis, true_point)

    def read(self) -> tuple[np.ndarray, float, float]:
        """The state vector (a new array), the TCP-target distance and the TCP-true-point distance, metres."""
        b_q, qpos_v, b_v, qvel_v, tcp, tcp_v, b_quat, tcp_mat_v, diff, target, true_l, buf, lo, hi = self._ops
        b_q[:] = qpos_v
        b_v[:] = qvel_v
        tcp[:] = tcp_v
        _mat2quat(b_quat, tcp_mat_v)
        np.subtract(tcp, target, diff)
        dx, dy, dz = diff.tolist()
        px, py, pz = tcp.tolist()
        tx, ty, tz = true_l
        px, py, pz = px - tx, py - ty, pz - tz
        st = clip_array(buf, lo, hi)
        # Same operation order as `goal_distance`, so compute_reward reproduces the step reward exactly.
        return st, _sqrt(dx * dx + dy * dy + dz * dz), _sqrt(px * px + py * py + pz * pz)
