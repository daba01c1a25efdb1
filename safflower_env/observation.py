"""The SafflowerPick state vector: its layout (one definition, read by the env and `agents.scripted`), its
bounds and observation spaces, and `StateObserver`, which assembles it from live MuJoCo views.

Layout (n = the robot's joint count, 6): joint angles [0, n), joint speeds [n, 2n), TCP position (3),
TCP quaternion w, x, y, z (4), target picking point (3), target axis (3), TCP - target (3), then the task's
own entries (`StateTerm`s a task declares, e.g. the harvest task's target and axis in the TCP frame).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from safflower_env.control import clip_array
from safflower_env.env_config import DEPTH_DTYPES
from safflower_env.robot import RobotDescription
from safflower_env.scene.names import sensor_camera

__all__ = [
    "JOINT_BOUND_RAD",
    "JOINT_SPEED_BOUND",
    "WORKSPACE_BOUND_M",
    "ImageSpec",
    "ObsLayout",
    "StateFill",
    "StateObserver",
    "StateTerm",
    "depth_from_uint8",
    "depth_to_uint8",
    "reach_terms",
]

_mat2quat = mujoco.mju_mat2Quat  # bound once: `StateObserver.read` runs every step
_sqrt = math.sqrt

JOINT_BOUND_RAD = 2 * math.pi + 0.5
"""Observation bound of joint angles, radians (the wrists turn +-2 pi; MuJoCo's soft limits may overshoot)."""
JOINT_SPEED_BOUND = 30.0
"""Observation bound (clip) of joint speeds, rad/s (a UR5e moves at most ~3.1 rad/s)."""
WORKSPACE_BOUND_M = 5.0
"""Observation bound of world positions, metres (the scene fits in +-2 m)."""


@dataclass(frozen=True)
class StateTerm:
    """Entries a task appends to the state vector (after the reach entries, in declaration order).

    Attributes:
        name: the term's name (`ObsLayout.term(name)` gives its slice).
        size: number of entries, >= 1.
        bound: symmetric observation bound (the values are clipped to [-bound, bound]).
    """

    name: str
    size: int
    bound: float

    def __post_init__(self) -> None:
        if not isinstance(self.size, int) or self.size < 1:
            raise ValueError(f"StateTerm {self.name!r}: size={self.size!r} is invalid; give an integer >= 1")
        if not math.isfinite(self.bound) or self.bound <= 0:
            raise ValueError(
                f"StateTerm {self.name!r}: bound={self.bound!r} is invalid; give a finite bound > 0"
            )


def reach_terms(n_arm: int) -> tuple[StateTerm, ...]:
    """The entries every task's state starts with, in order (the env's Observation Space table): `n_arm`
    joint angles (radians) and speeds (rad/s, clipped), the TCP position (metres, world) and orientation
    quaternion (w, x, y, z), the target picking point (metres, world), its unit approach axis, and TCP -
    target (metres). A new entry is one `StateTerm` here and its value in `StateObserver.read`."""
    return (
        StateTerm("joints", n_arm, JOINT_BOUND_RAD),
        StateTerm("velocities", n_arm, JOINT_SPEED_BOUND),
        StateTerm("tcp", 3, WORKSPACE_BOUND_M),
        StateTerm("tcp_quat", 4, 1.0),
        StateTerm("target", 3, WORKSPACE_BOUND_M),
        StateTerm("axis", 3, 1.0),
        StateTerm("diff", 3, 2 * WORKSPACE_BOUND_M),
    )


@dataclass(frozen=True)
class ObsLayout:
    """Index ranges of the SafflowerPick state vector (see the env's Observation Space table).

    Attributes:
        n_arm: number of arm joints (the robot's: `ObsLayout.for_robot`); the state starts with n_arm
            angles and n_arm velocities.
        extra: the task's own entries after the reach entries (`Task.state_terms`; none for the reach
            task, the harvest task's `HARVEST_STATE_TERMS`).
    """

    n_arm: int
    extra: tuple[StateTerm, ...] = ()

    @classmethod
    def for_robot(cls, robot: RobotDescription, extra: tuple[StateTerm, ...] = ()) -> ObsLayout:
        """The layout of `robot`'s state (its joint count) with a task's `extra` entries."""
        return cls(robot.n_joints, tuple(extra))

    def __post_init__(self) -> None:
        if not isinstance(self.n_arm, int) or not 1 <= self.n_arm <= 32:
            raise ValueError(f"ObsLayout.n_arm={self.n_arm!r} is invalid; valid range: [1, 32]")
        names = [t.name for t in self.terms]
        if len(set(names)) != len(names):
            raise ValueError(f"ObsLayout.extra repeats a term name (the reach terms included): {names}")

    @cached_property
    def terms(self) -> tuple[StateTerm, ...]:
        """Every entry of the state in order: `reach_terms(n_arm)`, then the task's `extra`."""
        return reach_terms(self.n_arm) + self.extra

    @cached_property
    def _slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for t in self.terms:
            out[t.name] = slice(start, start + t.size)
            start += t.size
        return out

    @property
    def joints(self) -> slice:
        """Arm joint angles (n_arm,), radians."""
        return self._slices["joints"]

    @property
    def velocities(self) -> slice:
        """Arm joint speeds (n_arm,), rad/s."""
        return self._slices["velocities"]

    @property
    def tcp(self) -> slice:
        """TCP position (3,), metres, world frame."""
        return self._slices["tcp"]

    @property
    def tcp_quat(self) -> slice:
        """TCP orientation quaternion (4,), (w, x, y, z)."""
        return self._slices["tcp_quat"]

    @property
    def target(self) -> slice:
        """Target picking point (3,), metres, world frame."""
        return self._slices["target"]

    @property
    def axis(self) -> slice:
        """Target approach (head) axis (3,), unit, fruit ball -> filaments."""
        return self._slices["axis"]

    @property
    def diff(self) -> slice:
        """TCP position - target picking point (3,), metres."""
        return self._slices["diff"]

    @property
    def reach_size(self) -> int:
        """Length of the reach entries, the part every task's state starts with (2 n_arm + 16)."""
        return self._slices["diff"].stop

    @property
    def task_entries(self) -> slice:
        """The task's own entries (`extra`), after the reach entries (empty for the reach task)."""
        return slice(self.reach_size, self.size)

    def term(self, name: str) -> slice:
        """The slice of the state term `name` (ValueError naming the valid terms otherwise)."""
        if name not in self._slices:
            raise ValueError(f"state term {name!r} is not in this layout; valid: {list(self._slices)}")
        return self._slices[name]

    @property
    def size(self) -> int:
        """Length of the state vector (2 n_arm + 16 + the task's entries)."""
        return sum(t.size for t in self.terms)

    def bounds(self) -> np.ndarray:
        """(size,) float64 symmetric bounds of the state (the observation space is [-hi, hi])."""
        return np.concatenate([np.full(t.size, float(t.bound)) for t in self.terms])

    def state(self, obs: Any) -> np.ndarray:
        """The flat state vector of a `state`, `goal` (`observation`) or `pointcloud` (`state`) obs."""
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
        if state.ndim != 1 or state.shape[0] != self.size:
            extra = f" and the task's {[t.name for t in self.extra]}" if self.extra else ""
            raise ValueError(
                f"state vector has shape {state.shape}; expected ({self.size},) for {self.n_arm} arm joints"
                f"{extra}"
            )
        return state


def depth_to_uint8(depth: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """Metric depth as a uint8 image a CNN takes: 0 where there is no depth (0: out of the camera's range),
    else `1 + round(254 * (d - near_m) / (far_m - near_m))` (1 = `near_m`, 255 = `far_m`; the steps are
    (far_m - near_m) / 254 metres). Same shape as `depth` (metres, float)."""
    d = np.asarray(depth, dtype=np.float32)
    code = np.rint(1.0 + 254.0 * (d - near_m) / (far_m - near_m))
    np.clip(code, 1.0, 255.0, out=code)
    return np.where(d > 0.0, code, 0.0).astype(np.uint8)


def depth_from_uint8(code: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """The metres (float32) of a `depth_to_uint8` image, 0 where it holds no depth (to within half a step)."""
    q = np.asarray(code).astype(np.float32)
    d = near_m + (q - 1.0) * ((far_m - near_m) / 254.0)
    return np.where(q > 0, d, 0.0).astype(np.float32)


@dataclass(frozen=True)
class ImageSpec:
    """What the image observation modes hold: per sensor camera (render order) `<name>_rgb` (H, W, 3) uint8
    and / or `<name>_depth` (H, W, 1): uint8 codes over the camera's depth range (`depth_to_uint8`: 0 = no
    depth, 1..255 = `min_range_m`..`max_range_m`; the default, an image SB3's CNN takes) or float32 metres
    (0 where outside the camera's depth range; `depth_dtype="float32"`).

    Attributes:
        names: key prefix per sensor camera (`sensor0`, `sensor1`, ..., `wrist`).
        width, height: pixels.
        max_range_m: far end of each camera's depth range, metres.
        min_range_m: near end of each camera's depth range, metres (empty: 0).
        rgb, depth: which images the observation holds.
        depth_dtype: "uint8" (codes) or "float32" (metres).
    """

    names: tuple[str, ...]
    width: int
    height: int
    max_range_m: tuple[float, ...]
    rgb: bool = True
    depth: bool = True
    min_range_m: tuple[float, ...] = ()
    depth_dtype: str = "uint8"

    def __post_init__(self) -> None:
        if self.depth_dtype not in DEPTH_DTYPES:
            raise ValueError(f"depth_dtype={self.depth_dtype!r} is invalid; valid values: {DEPTH_DTYPES}")
        if not self.min_range_m:
            object.__setattr__(self, "min_range_m", (0.0,) * len(self.max_range_m))
        if not len(self.names) == len(self.max_range_m) == len(self.min_range_m):
            raise ValueError("ImageSpec needs one name, min_range_m and max_range_m per camera")

    @classmethod
    def from_config(
        cls, obs_mode: str, rig: Any, width: int, height: int, depth_dtype: str = "uint8"
    ) -> ImageSpec:
        """The spec of an image `obs_mode` ("rgb", "depth", "rgbd") for a `SensorRigConfig`."""

        names = tuple(sensor_camera(i) for i in range(len(rig.cameras)))  # the MJCF camera names
        names += ("wrist",) if rig.wrist_camera is not None else ()
        far = tuple(float(c.max_range_m) for c in rig.all_cameras)
        near = tuple(float(c.min_range_m) for c in rig.all_cameras)
        return cls(
            names, int(width), int(height), far, rgb=obs_mode != "depth", depth=obs_mode != "rgb",
            min_range_m=near, depth_dtype=depth_dtype,
        )  # fmt: skip

    def encode_depth(self, camera: int, depth: np.ndarray) -> np.ndarray:
        """Camera `camera`'s (H, W, 1) float32 metric depth (0 = none) as the observation holds it."""
        if self.depth_dtype == "float32":
            return depth
        return depth_to_uint8(depth, self.min_range_m[camera], self.max_range_m[camera])

    def depth_metres(self, key: str, image: np.ndarray) -> np.ndarray:
        """The float32 metres of the observation's depth image `key` (`<name>_depth`), 0 where none."""
        camera = self.names.index(key.removesuffix("_depth"))
        if self.depth_dtype == "float32":
            return np.asarray(image, dtype=np.float32)
        return depth_from_uint8(image, self.min_range_m[camera], self.max_range_m[camera])

    def spaces(self) -> dict[str, Any]:
        """Observation key -> gymnasium Box."""

        out: dict[str, Any] = {}
        shape = (self.height, self.width)
        for name, far in zip(self.names, self.max_range_m):
            if self.rgb:
                out[f"{name}_rgb"] = spaces.Box(0, 255, (*shape, 3), dtype=np.uint8)
            if self.depth and self.depth_dtype == "uint8":
                out[f"{name}_depth"] = spaces.Box(0, 255, (*shape, 1), dtype=np.uint8)
            elif self.depth:
                out[f"{name}_depth"] = spaces.Box(0.0, far, (*shape, 1), dtype=np.float32)
        return out


def observation_space(
    obs_mode: str, layout: ObsLayout, pointcloud_points: int, images: ImageSpec | None = None
) -> Any:
    """The observation space of `obs_mode` for a state `layout`: `state`, `goal`, `pointcloud`, or an
    image mode (`rgb`, `depth`, `rgbd`: the state plus `images`' per-camera keys, flat so that SB3's
    `MultiInputPolicy` takes it)."""

    hi = layout.bounds()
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


StateFill = Callable[[np.ndarray, np.ndarray, np.ndarray], None]
"""A task's filler of its state entries: `fill(out, tcp, tcp_mat)` writes the task's entries (`out`, a view of
`ObsLayout.task_entries`, unclipped) from the TCP position (3,) and rotation matrix (9,) row-major, metres."""


class StateObserver:
    """Assembles the state vector from live MuJoCo views into one buffer and returns clipped copies.

    `bind` fixes the episode's views and target (written into the buffer once); `read` copies the arm
    state, computes the TCP quaternion and the TCP - target difference, lets the task fill its own entries
    (`fill`, when the layout has any), and returns the clipped state with the TCP-target and TCP-true-point
    distances (metres), in `goal_distance`'s operation order so that `compute_reward` reproduces step
    rewards bit for bit.

    Args:
        layout: the state layout.
        fill: the task's `StateFill` (`Task.fill_state`); needed when `layout.extra` is not empty.
    """

    def __init__(self, layout: ObsLayout, fill: StateFill | None = None) -> None:
        if bool(layout.extra) != (fill is not None):
            raise ValueError("StateObserver needs a fill function exactly when the layout has task entries")
        self.layout = layout
        hi = layout.bounds()
        self._lo, self._hi = -hi, hi
        lay = layout
        self._slices = (lay.joints, lay.velocities, lay.tcp, lay.tcp_quat, lay.target, lay.axis, lay.diff)
        self._fill = fill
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
        # `read`'s operands in one tuple (one attribute load instead of ~16).
        self._ops = (
            buf[s_q], qpos, buf[s_v], qvel, buf[s_tcp], tcp_pos, buf[s_quat], tcp_mat, buf[s_diff], target,
            true_point.tolist(), buf, self._lo, self._hi, self._fill, buf[self.layout.task_entries],
        )  # fmt: skip

    def retarget(self, target: np.ndarray, axis: np.ndarray, true_point: np.ndarray) -> None:
        """A new target on the views of the last `bind` (a target that follows its head in the wind)."""
        self.bind(*self._views, target, axis, true_point)

    def read(self) -> tuple[np.ndarray, float, float]:
        """The state vector (a new array), the TCP-target distance and the TCP-true-point distance, metres."""
        (
            b_q, qpos_v, b_v, qvel_v, tcp, tcp_v, b_quat, tcp_mat_v, diff, target, true_l, buf, lo, hi, fill,
            task_buf,
        ) = self._ops  # fmt: skip
        b_q[:] = qpos_v
        b_v[:] = qvel_v
        tcp[:] = tcp_v
        _mat2quat(b_quat, tcp_mat_v)
        np.subtract(tcp, target, diff)
        if fill is not None:
            fill(task_buf, tcp, tcp_mat_v)
        dx, dy, dz = diff.tolist()
        px, py, pz = tcp.tolist()
        tx, ty, tz = true_l
        px, py, pz = px - tx, py - ty, pz - tz
        st = clip_array(buf, lo, hi)
        # Same operation order as `goal_distance`, so compute_reward reproduces the step reward exactly.
        return st, _sqrt(dx * dx + dy * dy + dz * dz), _sqrt(px * px + py * py + pz * pz)
