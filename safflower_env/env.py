"""`SafflowerPick-v0`: reach a safflower head's picking point with a UR5e-class arm and a cutter.

The only module of SafflowerPick that imports Gymnasium's environment machinery. See `SafflowerPickEnv`.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from safflower_env import _headless
from safflower_env.control import IKConfig, TcpController, blade_aligned_quat, clip_array
from safflower_env.env_config import EnvConfig
from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, STEM
from safflower_env.scene import names

logger = logging.getLogger(__name__)

STATE_DIM_EXTRA = 3 + 4 + 3 + 3 + 3
"""TCP position, TCP quaternion, target point, target axis, TCP - target."""
JOINT_BOUND_RAD = 2 * math.pi + 0.5
"""Observation bound of joint angles, radians (the wrists turn +-2 pi; MuJoCo's soft limits may overshoot)."""
JOINT_SPEED_BOUND = 30.0
"""Observation bound (clip) of joint speeds, rad/s (a UR5e moves at most ~3.1 rad/s)."""
WORKSPACE_BOUND_M = 5.0
"""Observation bound of world positions, metres (the scene fits in +-2 m)."""
MATCH_RADIUS_M = 0.03
"""Scoring only: a perceived picking point belongs to a head when it lies within 3 cm of the head's true
picking point; a perception target farther than this from every harvestable head is a `false_pick`."""
MIN_PICK_CONFIDENCE = 0.25
"""Perception targets: the least `PickResult.confidence` of a pick the env may target. The rule's confidence
is >= 0.2 for any pick whose fruit ball has the expected size (0.4 for a ball seen as a ball); a pick below
0.25 has a ball far outside the expected size range or barely any points. Set from the confidence formula
(`perception.picking`), not tuned on any evaluation set."""
_BAD_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQACC),
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
)
_BAD_WARN_SLICE = slice(min(_BAD_WARNINGS), max(_BAD_WARNINGS) + 1)
"""The bad-state warnings are adjacent in `mjtWarning`, so the step loop checks one view of three counters."""
assert _BAD_WARN_SLICE.stop - _BAD_WARN_SLICE.start == len(_BAD_WARNINGS)
_TERM_ORDER = ("distance", "filament", "stem", "leaf", "success")
_ORGANS = ("filament", "fruit_ball", "stem", "leaf", "target_filament")
_NO_CONTACTS = dict.fromkeys(_ORGANS, 0)  # copied per contact-free step (never handed out)


def shipped_weights_path() -> str:
    """Path of the shipped PointSafNet weights `assets/weights/pointsafnet.pt` (it may not exist)."""
    return str(resources.files("assets") / "weights" / "pointsafnet.pt")


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis, metres: (..., 3), (..., 3) -> (...) float64.

    Computed as sqrt((dx*dx + dy*dy) + dz*dz), the operation order of the step loop, so that
    `compute_reward` reproduces step rewards bit for bit.
    """
    diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    if diff.shape[-1:] != (3,):
        raise ValueError(f"goals must have a last axis of size 3 (x, y, z metres); got shape {diff.shape}")
    dx, dy, dz = diff[..., 0], diff[..., 1], diff[..., 2]
    return np.sqrt((dx * dx + dy * dy) + dz * dz)


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _as_slice(idx: np.ndarray, what: str) -> slice:
    """A slice for contiguous ascending indices, so that the step loop reads and writes MuJoCo arrays
    through views. Raises RuntimeError otherwise (the arm is one chain: its joints and actuators are
    contiguous in every scene the builder makes)."""
    idx = np.asarray(idx)
    if len(idx) and np.all(np.diff(idx) == 1):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    raise RuntimeError(f"the arm's {what} indices {idx.tolist()} are not contiguous in this scene")


def _check_index(name: str, value: Any) -> int:
    """`value` as an int; anything but an integer (bools, floats such as 1.7, strings) raises ValueError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} is invalid; give an integer")
    return int(value)


@contextlib.contextmanager
def _torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with torch at `n` intra-op threads (restored after); None leaves torch alone.

    A child forked after torch was used stays at one thread (its inherited OpenMP team is gone)."""
    torch = sys.modules.get("torch")
    if n is None or torch is None:
        yield
        return
    n = 1 if _headless.FORKED_AFTER_TORCH else n
    prev = torch.get_num_threads()
    if prev != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if prev != n:
            torch.set_num_threads(prev)


class _BoundedBox(spaces.Box):
    """A `Box` whose `sample()` skips Gymnasium's per-call interval-type masking when every coordinate is
    bounded (then Gymnasium draws exactly one `np_random.uniform(low, high)` per coordinate): the same draws
    from the same generator, so bit-identical samples, about 8x faster (random policies, SB3 warm-up)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        lo, hi = np.unique(self.low), np.unique(self.high)
        # One (low, high) pair for every coordinate: draw with Python floats (the same doubles Gymnasium
        # computes from the float32 bounds), cheaper than broadcasting the bound arrays.
        fast = self.dtype.kind == "f" and self.is_bounded() and len(lo) == 1 and len(hi) == 1
        self._uniform = (float(lo[0]), float(hi[0])) if fast else None
        # When high - low is a power of two, `low + (high - low) * u` (Generator.uniform's formula on one
        # `random()` double u) is a single rounding in any evaluation order: computed on Python floats below.
        span = float(hi[0]) - float(lo[0]) if fast else 0.0
        self._pow2_span = fast and math.isfinite(span) and span > 0 and math.frexp(span)[0] == 0.5

    def sample(self, mask: None = None, probability: None = None) -> np.ndarray:
        """A uniform sample of the box (Gymnasium's general `Box.sample` for masks or other boxes)."""
        if self._uniform is None or mask is not None or probability is not None:
            return super().sample(mask=mask, probability=probability)
        lo, hi = self._uniform
        if self._pow2_span:
            span = hi - lo
            shape = self.shape
            if len(shape) == 1:
                return np.array([lo + span * x for x in self.np_random.random(shape).tolist()], self.dtype)
            u = self.np_random.random(shape).ravel().tolist()
            return np.array([lo + span * x for x in u], self.dtype).reshape(shape)
        return self.np_random.uniform(lo, hi, self.shape).astype(self.dtype)


@dataclass(frozen=True)
class TrueHead:
    """A head of the target plant as the ground truth knows it (for scoring only).

    Attributes:
        head: head id (`Head.id`) in plant 0.
        site_id, body_id: MuJoCo ids of its picking-point site and head body.
        point: (3,) world picking point at rest, metres; axis: (3,) unit head axis.
        harvestable: whether its stage is harvestable (`Head.harvestable`).
    """

    head: int
    site_id: int
    body_id: int
    point: np.ndarray
    axis: np.ndarray
    harvestable: bool


@dataclass
class ReachableHead:
    """A harvestable, IK-reachable head of the target plant (the oracle's candidates), or the episode's
    scored head (`_cand`): for a perception target, the harvestable head nearest the perceived point, with
    the IK solution and orientation of the perceived target in `q_reach` / `hold_quat`.

    Attributes:
        head: head id (`Head.id`) in plant 0.
        site_id, body_id: MuJoCo ids of its picking-point site and head body.
        point: (3,) world picking point at rest, metres; axis: (3,) unit head axis.
        q_reach: (6,) arm joint angles (radians) that put the TCP on the point with `hold_quat`.
        hold_quat: (4,) TCP orientation (w, x, y, z) held while picking this head: blade plane perpendicular
            to its axis (`tool_orientation="head"`, when that pose passes the reachability check), else the
            home orientation.
        blade_aligned: whether `hold_quat` is the blade-aligned orientation (False: the home one).
    """

    head: int
    site_id: int
    body_id: int
    point: np.ndarray
    axis: np.ndarray
    q_reach: np.ndarray
    hold_quat: np.ndarray
    blade_aligned: bool


@dataclass
class BankEntry:
    """One pre-built scene of the bank (`SafflowerPickEnv.bank_entry(i)`), with what the step loop needs.

    Attributes:
        index: position in the bank; scene: the `safflower_env.scene.Scene`; model, data: its MuJoCo model
            and the data the env steps; ctrl: the TCP IK controller; qadr, dadr, act: arm qpos / dof /
            actuator indices; tcp_site, key_id: TCP site and `arm/home` keyframe ids; home_q: (6,) home
            joint angles; hold_quat: (4,) TCP orientation of the home pose; frame_skip: physics steps per
            control step; arm_geom: (ngeom,) bool; geom_organ: (ngeom,) organ class (-1: not a plant, and
            arm geoms); contact_organ: (ngeom * ngeom,) int8, 1 + the organ class of the plant geom of an
            arm-plant geom pair (g1 * ngeom + g2), 0 for other pairs; heads: plant 0's `Head`s; candidates:
            its `ReachableHead`s; n_harvestable: its harvestable head count; wind_bodies: head body ids
            swayed by wind; build_s: seconds per build stage; true_heads: every head of plant 0
            (`TrueHead`, reachable or not, harvestable or not: perception targets are scored against them).
    """

    index: int
    scene: Any
    model: mujoco.MjModel
    data: mujoco.MjData
    ctrl: TcpController
    qadr: np.ndarray
    dadr: np.ndarray
    act: np.ndarray
    tcp_site: int
    key_id: int
    home_q: np.ndarray
    hold_quat: np.ndarray
    frame_skip: int
    arm_geom: np.ndarray
    geom_organ: np.ndarray
    contact_organ: np.ndarray
    heads: list[Any]
    candidates: list[ReachableHead]
    n_harvestable: int
    n_kinematic: int
    wind_bodies: np.ndarray
    build_s: dict[str, float] = field(default_factory=dict)
    crop: Any = None
    frames: Any = None
    true_heads: list[TrueHead] = field(default_factory=list)


class SafflowerPickEnv(gym.Env, EzPickle):
    r"""Reach the picking point of a safflower flower head with a 6-DoF arm and a cutter.

    ## Description
    A procedural safflower plant (`safflower_env.plant`) stands in a pot (or in a field row) in front of a
    UR5e-class arm whose tool is a compact opposed-blade cutter (`assets/arms/ur5e_cutter`). At reset one
    harvestable head that the arm can reach is the target. Its picking point (the centre of the filament /
    fruit-ball junction, where the paper cuts) comes from the ground truth ("oracle") or from the paper's
    perception pipeline: sensor cameras -> depth noise -> `perception.pipeline.perceive` (preprocessing ->
    PointSafNet segmentation -> centroid + OBB picking rule; the call `safflower eval-picking` measures)
    ("perception"). The agent moves the cutting point (site `arm/tcp`) to the
    target without damaging the flower (filament contacts) or hitting stems and leaves.

    ## Action Space
    `control="ee_delta"` (default): `Box(-1, 1, (3,), float32)`, a world-frame TCP translation scaled to at
    most `max_ee_step_m` (2 cm) per step, with a TCP orientation held for the episode: by default
    (`tool_orientation="head"`) the cutter turned so that its blade plane is perpendicular to the target's
    observed head axis (from the arm's home orientation, over the first steps), else the home orientation
    (`"home"`, or a head whose aligned pose is not reachable). Damped-least-squares
    IK on MuJoCo's site Jacobian (`safflower_env.control.TcpController`), evaluated at the commanded joint
    targets, turns it into position targets of the arm's servos.

    | Num | Action                   | Min | Max | Unit (scaled)     |
    |-----|--------------------------|-----|-----|-------------------|
    | 0   | TCP translation along x  | -1  | 1   | `max_ee_step_m` m |
    | 1   | TCP translation along y  | -1  | 1   | `max_ee_step_m` m |
    | 2   | TCP translation along z  | -1  | 1   | `max_ee_step_m` m |

    `control="joint_delta"`: `Box(-1, 1, (6,), float32)`, increments of the joint targets of
    `arm/shoulder_pan`, `arm/shoulder_lift`, `arm/elbow`, `arm/wrist_1`, `arm/wrist_2`, `arm/wrist_3`,
    scaled to `max_joint_step_rad` per step.

    The action space is a `Box` whose `sample()` draws the same numbers as Gymnasium's `Box.sample` in one
    `np_random.uniform` call (about 10x faster). Out-of-range actions are clipped to [-1, 1]. An action with
    NaN or inf entries raises `ValueError` (a policy that outputs NaN is broken; clipping it silently would
    hide that).

    ## Observation Space
    `obs_mode="state"` (default): `Box((28,), float64)`; values are clipped to the bounds below.

    | Num   | Observation                                    | Name (MJCF)            | Bound | Unit  |
    |-------|------------------------------------------------|------------------------|-------|-------|
    | 0-5   | arm joint angles                               | `arm/shoulder_pan` ... | 6.78  | rad   |
    | 6-11  | arm joint velocities                           | `arm/shoulder_pan` ... | 30    | rad/s |
    | 12-14 | TCP position (world)                           | site `arm/tcp`         | 5     | m     |
    | 15-18 | TCP orientation quaternion (w, x, y, z)        | site `arm/tcp`         | 1     | -     |
    | 19-21 | target picking point (world)                   | oracle or perception   | 5     | m     |
    | 22-24 | target approach axis, unit (ball -> filaments) | oracle or perception   | 1     | -     |
    | 25-27 | TCP position - target picking point            |                        | 10    | m     |

    `obs_mode="goal"`: `Dict(observation=Box(28,), achieved_goal=Box(3,) (TCP), desired_goal=Box(3,)
    (target))`, the Gymnasium-Robotics goal-env layout (for HER), with a vectorised `compute_reward`.
    `obs_mode="pointcloud"`: `Dict(state=Box(28,), pointcloud=Box((N, 6), float32))`: the state plus a
    fixed-size world-frame cloud of the target plant from the sensor cameras (x, y, z metres, r, g, b in
    0..1), N = `pointcloud_points`, re-rendered every `pointcloud_every_k` steps (drawn with replacement when
    fewer points are visible, all zeros when none are).

    ## Rewards
    `reward_type="dense"`: `distance + filament + stem + leaf + success` where `distance =
    -distance_weight * d` (d = |TCP - target|, metres), `filament = -filament_penalty` on a step that ends
    with an arm-filament contact (flower damage), likewise `stem` and `leaf`, and `success = success_bonus`
    on a step that ends with d <= `tolerance`. The terms are in `info["reward_terms"]` and sum exactly to the
    reward. `reward_type="sparse"`: `-(d > tolerance)`. In `obs_mode="goal"`,
    `compute_reward(achieved_goal, desired_goal, info)` reproduces the step reward bit for bit from the goals
    and `info` (vectorised over a batch of goals and an array of infos, as SB3's HER buffer calls it).

    ## Starting State
    A scene is drawn with `np_random` from a bank of `plant_bank_size` pre-built scenes (plants generated and
    compiled once per env instance on first use; entry i comes from the seed `(bank_seed, i)`, so the bank
    does not depend on reset seeds). The arm starts at the `arm/home` keyframe plus uniform joint noise of
    +-`init_qpos_noise_rad`. The target is one harvestable, reachable head of the target plant, drawn with
    `np_random` or chosen with `reset(options={"head": i})` (`options={"bank_index": j}` picks the scene).
    Reachable (`reachability="physical"`, default): the IK puts the TCP on the picking point with the held
    orientation (blade-aligned first, else home), and the arm held there by its servos for 1 s against the
    plant colliders stays within `tolerance` (the cutter fits around the head); `reachability="kinematic"`:
    the IK alone (2 mm).
    Plants without a reachable head are replaced when the bank is built (`reachability()` counts them).
    With `target_source="perception"` the sensor cameras render once (the plant at rest) and the target is
    chosen among the perceived picks with what a robot knows, never the ground truth: a usable pick
    (`ok`) with `confidence >= MIN_PICK_CONFIDENCE` (0.25), of a harvestable perceived stage when the picking
    rule estimates one (the shipped rule does not: picks on decayed heads are possible), whose point the IK
    reaches with the blades turned to the perceived axis (else the home orientation); among several, the
    order is drawn with `np_random`. The ground truth only scores the episode: the scored head is the
    harvestable head whose true picking point is nearest the target (`info["head"]`), `true_distance` and
    `harvest_success` are measured to it, and `info["false_pick"]` is set when the target lies more than
    `MATCH_RADIUS_M` (3 cm) from every harvestable head's true picking point (a pick on a leaf, between two
    heads, or on a decayed head: `info["false_pick_on_non_harvestable"]`). The reward and `distance` always
    use the perceived target. Only `reset(options={"head": i})` lets the truth steer the choice: the
    eligible pick nearest head i's true point, within 3 cm. When perception finds no eligible, reachable
    pick, the documented fallback applies: the oracle target, with `info["perception_fallback"] = True`
    and the reason in `info["perception_reason"]`.

    ## Episode End
    Terminated on success (d <= `tolerance`) when `terminate_on_success` (default True). Truncated after 100
    steps (the registration's `max_episode_steps`, 5 s at 20 Hz), or at once when the physics becomes
    unstable (a MuJoCo bad qpos/qvel/qacc warning): `info["physics_unstable"] = True`, the physics resets to
    the home pose, never an exception.

    ## Info
    `is_success`, `distance` (m, TCP to target), `true_distance` (m, TCP to the true picking point of the
    scored head), `harvest_success` (true distance <= tolerance), `perception_error` (m, target vs that true
    point; 0 for the oracle), `false_pick` (the perception target lies within 3 cm of no harvestable head;
    False for the oracle), `false_pick_on_non_harvestable` (a false pick within 3 cm of a non-harvestable
    head), `pick_confidence` (the chosen pick's confidence; None for the oracle), `contacts` (arm contact
    points per organ at the end of the step: `filament`, `fruit_ball`, `stem`, `leaf`, and
    `target_filament`, the filament contacts on the target head itself; the rest brush neighbouring heads),
    `target_source` (the source actually used), `perception_fallback`, `perception_reason`, `head` (the
    target head; for perception targets the scored head), `bank_index`, `tool_quat` (the TCP orientation
    `ee_delta` holds this episode, a tuple w, x, y, z), `reward_terms`, `physics_unstable`; reset's info adds
    `reset_time_s` (seconds per stage: `render`, `cloud`, `preprocessing`, `network`, `picking`, ...).

    ## Arguments
    Every field of `safflower_env.env_config.EnvConfig` is a keyword argument, e.g.
    `gym.make("SafflowerPick-v0", obs_mode="goal", reward_type="sparse", target_source="oracle")`; unknown or
    invalid values raise `ValueError` listing the valid ones. The physics timestep is
    `1 / (control_hz * frame_skip)` (0.01 s by default). `wind=True` puts each head on damped spring hinges
    swayed by an Ornstein-Uhlenbeck force drawn from `np_random`; the target follows its head.
    `render_mode="human"` is declared only where a display exists. `env.unwrapped.last_perception` holds
    the last perception reset's `perception.pipeline.Perception`; `perceive_scene(bank_index, rng)` runs the
    same perception on a bank scene without touching the episode (the demo's figure).

    ## Version History
    * v0: initial version. Perception targets are chosen without the ground truth (they were kept only
      within 3 cm of a true head's picking point before; the `false_pick` info keys came with the change),
      and the env passes every camera centre of a fused cloud to the picking rule (it passed none with
      more than one camera). Oracle observations, rewards and episodes are unchanged (pinned by
      `tests/test_env_pinned.py`).
    """

    metadata = {"render_modes": ["rgb_array", "depth_array", "human"], "render_fps": 20}

    def __init__(
        self, render_mode: str | None = None, config: EnvConfig | None = None, **kwargs: Any
    ) -> None:
        EzPickle.__init__(self, render_mode=render_mode, config=config, **kwargs)
        if config is not None:
            if kwargs:
                raise ValueError("give either config=EnvConfig(...) or keyword arguments, not both")
            cfg = config.replace(render_mode=render_mode) if render_mode is not None else config
        else:
            cfg = EnvConfig.from_kwargs(render_mode=render_mode, **kwargs)
        if cfg.render_mode == "human" and not _has_display():
            raise ValueError(
                "render_mode='human' needs a display (DISPLAY/WAYLAND_DISPLAY are unset); "
                "use render_mode='rgb_array' or 'depth_array' on a headless machine"
            )
        if cfg.target_source is None:
            if cfg.weights is not None or os.path.exists(shipped_weights_path()):
                cfg = cfg.replace(target_source="perception")
            else:
                warnings.warn(
                    "SafflowerPick: shipped PointSafNet weights assets/weights/pointsafnet.pt not found; "
                    "using target_source='oracle' (train them with `safflower train`, or pass "
                    "target_source='oracle' to silence this warning)",
                    stacklevel=2,
                )
                cfg = cfg.replace(target_source="oracle")
        self.config = cfg
        self.render_mode = cfg.render_mode
        modes = list(type(self).metadata["render_modes"])
        if not _has_display():
            modes.remove("human")  # declared only where it can work (env checkers make every declared mode)
        self.metadata = {"render_modes": modes, "render_fps": int(round(cfg.control_hz))}

        self.frame_skip = cfg.frame_skip
        self.physics_timestep = 1.0 / (cfg.control_hz * cfg.frame_skip)
        if not _MIN_TIMESTEP <= self.physics_timestep <= _MAX_TIMESTEP:
            raise ValueError(
                f"control_hz={cfg.control_hz} with frame_skip={cfg.frame_skip} gives a physics timestep of "
                f"{self.physics_timestep:.5f} s; valid: [{_MIN_TIMESTEP}, {_MAX_TIMESTEP}] s "
                "(change frame_skip so that 1 / (control_hz * frame_skip) lies in that range)"
            )
        self._skipped_harvestable = 0
        self._skipped_kinematic = 0
        self._ee = cfg.control == "ee_delta"
        self._dense = cfg.reward_type == "dense"
        self._wind_on = cfg.wind
        self._pc = cfg.obs_mode == "pointcloud"
        # Per-step constants of the config (frozen), bound once so that `step` does no attribute lookups.
        self._tol = cfg.tolerance
        self._ee_step = cfg.max_ee_step_m
        self._stop_on_success = cfg.terminate_on_success
        self._rew_consts = (
            -cfg.distance_weight,
            -cfg.filament_penalty,
            -cfg.stem_penalty,
            -cfg.leaf_penalty,
            cfg.success_bonus,
        )
        self._obs_state = cfg.obs_mode == "state"
        self.n_arm = len(names.ARM_JOINT_NAMES)
        state_dim = 2 * self.n_arm + STATE_DIM_EXTRA
        self.state_dim = state_dim
        n_act = 3 if cfg.control == "ee_delta" else self.n_arm
        self.action_space = _BoundedBox(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self._act_shape = (n_act,)
        n = self.n_arm
        hi = np.concatenate(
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
        self._state_hi, self._state_lo = hi, -hi
        state_space = spaces.Box(-hi, hi, dtype=np.float64)
        if cfg.obs_mode == "state":
            self.observation_space = state_space
        elif cfg.obs_mode == "goal":
            goal = spaces.Box(-WORKSPACE_BOUND_M, WORKSPACE_BOUND_M, shape=(3,), dtype=np.float64)
            self.observation_space = spaces.Dict(
                {"observation": state_space, "achieved_goal": goal, "desired_goal": goal}
            )
        else:
            w = WORKSPACE_BOUND_M
            lo = np.tile(np.array([-w, -w, -w, 0.0, 0.0, 0.0], dtype=np.float32), (cfg.pointcloud_points, 1))
            hi = np.tile(np.array([w, w, w, 1.0, 1.0, 1.0], dtype=np.float32), (cfg.pointcloud_points, 1))
            self.observation_space = spaces.Dict(
                {"state": state_space, "pointcloud": spaces.Box(lo, hi, dtype=np.float32)}
            )

        self._bank: dict[int, BankEntry] = {}
        self._views: dict[int, tuple[Any, ...]] = {}
        """Per bank entry: its MjData and the live views `_set_target` hands to the step loop."""
        self._entry: BankEntry | None = None
        self._segmenter: Any = None
        self._renderers: Any = None
        """Sensor renderers (`RendererCache`), created on first use."""
        self._render_cache: Any = None
        """The `render()` renderer (`RendererCache(sensor=False)`, one scene at a time)."""
        self.last_perception: Any = None
        """After a perception reset: its `perception.pipeline.Perception` (the cleaned cloud `points` (M, 6),
        `labels` (M,), `picks`, `seconds`, `view_points`), None before or when the cloud was too small."""
        self._viewer: Any = None
        self._viewer_model: Any = None
        self._target = np.zeros(3)
        self._target_offset = np.zeros(3)
        self._axis = np.array([0.0, 0.0, 1.0])
        self._true_point = np.zeros(3)
        self._cand: ReachableHead | None = None
        self._q_cmd = np.zeros(self.n_arm)
        self._p_des = np.zeros(3)
        self._hold_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._quat = np.zeros(4)
        self._cloud = np.zeros((cfg.pointcloud_points, 6), dtype=np.float32)
        self._steps = 0
        self._wind_force = np.zeros((0, 3))
        self._episode_info: dict[str, Any] = {}

    # ------------------------------------------------------------------ bank
    def _plant_config(self) -> Any:
        """The `PlantConfig` of `config.plant`, or its fixed `Plant` (`env_config.plant_source`)."""
        from safflower_env.env_config import plant_source

        return plant_source(self.config.plant)

    def _rig(self) -> Any:
        from safflower_env.sensors import SensorRigConfig, ring_cameras

        cams = self.config.cameras
        if isinstance(cams, str):
            return SensorRigConfig.preset(cams)
        if cams == 1:
            return SensorRigConfig.preset("single")
        return SensorRigConfig(cameras=tuple(ring_cameras(cams)))

    def _scene_config(self) -> Any:
        from safflower_env.scene import SceneConfig

        cfg = self.config
        return SceneConfig(
            layout=cfg.scene, wind_joints=cfg.wind, timestep_s=self.physics_timestep, rig=self._rig()
        )

    def _build_entry(self, index: int) -> BankEntry:
        from safflower_env.env_config import make_plant
        from safflower_env.scene import build_scene

        cfg = self.config
        scene_cfg = self._scene_config()
        timings: dict[str, float] = {"plant": 0.0, "scene": 0.0, "reachability": 0.0}
        last_reason = ""
        for attempt in range(_MAX_BUILD_ATTEMPTS):
            rng = np.random.default_rng([cfg.bank_seed, index, attempt])
            t0 = time.perf_counter()
            n_plants = 1 if cfg.scene == "potted" else _ROW_PLANTS
            plants = [make_plant(self._plant_config(), rng) for _ in range(n_plants)]
            t1 = time.perf_counter()
            scene = build_scene(plants, scene_cfg)
            t2 = time.perf_counter()
            entry = self._make_entry(index, scene)
            t3 = time.perf_counter()
            timings["plant"] += t1 - t0
            timings["scene"] += t2 - t1
            timings["reachability"] += t3 - t2
            if entry.candidates:
                entry.build_s = timings
                if attempt:
                    logger.info("bank entry %d: used attempt %d (%s)", index, attempt, last_reason)
                return entry
            last_reason = (
                f"attempt {attempt}: {entry.n_harvestable} harvestable heads, {entry.n_kinematic} within IK "
                f"reach, none {cfg.reachability}ly reachable"
            )
            self._skipped_harvestable += entry.n_harvestable
            self._skipped_kinematic += entry.n_kinematic
        raise RuntimeError(
            f"SafflowerPick: no plant with a harvestable, reachable head in {_MAX_BUILD_ATTEMPTS} attempts "
            f"for bank entry {index} ({last_reason}); check the plant ({cfg.plant!r}) and the scene "
            f"({cfg.scene!r})"
        )

    def _make_entry(self, index: int, scene: Any) -> BankEntry:
        cfg = self.config
        model, data = scene.model, scene.data
        jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names.ARM_JOINT_NAMES]
        qadr = np.asarray(scene.arm_qpos_adr, dtype=np.int64)
        dadr = np.asarray(scene.arm_dof_adr, dtype=np.int64)
        key = int(scene.home_key)
        home_q = model.key_qpos[key][qadr].copy()
        ctrl = TcpController(model, int(scene.tcp_site), jids, IKConfig(damping=cfg.ik_damping))
        _, mat = ctrl.forward(home_q)
        hold_quat = np.zeros(4)
        mujoco.mju_mat2Quat(hold_quat, mat.ravel())

        # Arm geoms: every geom on a body below the arm base.
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, names.ARM_BASE_BODY)
        in_arm = np.zeros(model.nbody, dtype=bool)
        for b in range(model.nbody):
            p = b
            while p > 0 and p != base:
                p = model.body_parentid[p]
            in_arm[b] = p == base
        arm_geom = in_arm[model.geom_bodyid]
        geom_organ = np.asarray(scene.geom_organ, dtype=np.int64).copy()
        geom_organ[arm_geom] = -1

        heads = list(scene.plants[_TARGET_PLANT].heads)
        candidates: list[ReachableHead] = []
        true_heads: list[TrueHead] = []
        n_harv = n_kin_fail = 0
        scratch = mujoco.MjData(model) if cfg.reachability == "physical" else None
        for h in heads:
            sid = int(scene.head_sites[(_TARGET_PLANT, h.id)])
            bid = int(scene.head_bodies[(_TARGET_PLANT, h.id)])
            point = data.site_xpos[sid].copy()
            axis = data.site_xmat[sid].reshape(3, 3)[:, 2].copy()
            true_heads.append(TrueHead(h.id, sid, bid, point.copy(), axis.copy(), bool(h.harvestable)))
            if not h.harvestable:
                continue
            n_harv += 1
            # The blade-aligned orientation first (tool_orientation="head"), else the home orientation.
            quats = [(hold_quat, False)]
            if cfg.tool_orientation == "head":
                quats.insert(0, (blade_aligned_quat(hold_quat, axis), True))
            kin_ok = False
            for quat, aligned in quats:
                res = ctrl.solve(point, quat, home_q, max_iters=_REACH_ITERS)
                if not res.success:
                    continue
                kin_ok = True
                physical = cfg.reachability == "physical"
                if physical and not self._holds_at(scene, key, qadr, res.q, sid, scratch):
                    continue
                candidates.append(
                    ReachableHead(h.id, sid, bid, point, axis, res.q.copy(), quat.copy(), aligned)
                )
                break
            n_kin_fail += not kin_ok
        wind_bodies = np.array(sorted(int(b) for b in scene.head_bodies.values() if b >= 0), dtype=np.int64)
        return BankEntry(
            index=index,
            scene=scene,
            model=model,
            data=data,
            ctrl=ctrl,
            qadr=qadr,
            dadr=dadr,
            act=np.asarray(scene.arm_actuators, dtype=np.int64),
            tcp_site=int(scene.tcp_site),
            key_id=key,
            home_q=home_q,
            hold_quat=hold_quat,
            frame_skip=self.frame_skip,
            arm_geom=arm_geom,
            geom_organ=geom_organ,
            contact_organ=_contact_organ_table(arm_geom, geom_organ),
            heads=heads,
            candidates=candidates,
            n_harvestable=n_harv,
            n_kinematic=n_harv - n_kin_fail,
            wind_bodies=wind_bodies,
            true_heads=true_heads,
        )

    def _holds_at(
        self, scene: Any, key: int, qadr: np.ndarray, q: np.ndarray, site: int, data: mujoco.MjData
    ) -> bool:
        """Whether the arm, put at joint angles `q` and held there by its servos for `_HOLD_STEPS` control
        steps, keeps the TCP within `tolerance` of the picking-point site (which follows a compliant head)."""
        model = scene.model
        mujoco.mj_resetDataKeyframe(model, data, key)
        data.qpos[qadr] = q
        data.ctrl[scene.arm_actuators] = q
        mujoco.mj_forward(model, data)
        mujoco.mj_step(model, data, nstep=_HOLD_STEPS * self.frame_skip)
        if any(data.warning[w].number for w in _BAD_WARNINGS):
            return False
        diff = data.site_xpos[scene.tcp_site] - data.site_xpos[site]
        return float(np.sqrt(diff @ diff)) <= self.config.tolerance

    def bank_entry(self, index: int) -> BankEntry:
        """The bank entry `index` (built on first use)."""
        index = _check_index("bank index", index)
        if not 0 <= index < self.config.plant_bank_size:
            raise ValueError(
                f"bank index {index} is out of range; valid: 0..{self.config.plant_bank_size - 1}"
            )
        entry = self._bank.get(index)
        if entry is None:
            entry = self._build_entry(index)
            self._bank[index] = entry
        return entry

    def warm_bank(self) -> None:
        """Build every bank entry now (otherwise each is built on the first reset that draws it)."""
        for i in range(self.config.plant_bank_size):
            self.bank_entry(i)

    def reachability(self) -> dict[str, float]:
        """Head counts over the built bank entries: harvestable, kinematic (IK reaches the point), reachable
        (passes `config.reachability`), their fractions of harvestable, skipped_harvestable (harvestable
        heads of plants rejected because none of their heads was reachable; the fractions include them) and
        blade_aligned (reachable heads picked with the blades turned to the head, `tool_orientation="head"`;
        the others keep the home orientation)."""
        entries = list(self._bank.values())
        skipped, skipped_kin = self._skipped_harvestable, self._skipped_kinematic
        harv = sum(e.n_harvestable for e in entries) + skipped
        kin = sum(e.n_kinematic for e in entries) + skipped_kin
        reach = sum(len(e.candidates) for e in entries)
        return {
            "harvestable": harv,
            "kinematic": kin,
            "reachable": reach,
            "kinematic_fraction": kin / harv if harv else 0.0,
            "fraction": reach / harv if harv else 0.0,
            "skipped_harvestable": skipped,
            "blade_aligned": sum(c.blade_aligned for e in entries for c in e.candidates),
            "check": self.config.reachability,
        }

    # ------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode; `options`: `head` (head id of the target plant), `bank_index` (bank scene).

        Invalid options raise ValueError before anything changes: the previous episode (and `np_random`)
        stay as they were. Should a later stage fail, the env refuses `step()` until the next good reset.
        """
        t0 = time.perf_counter()
        head, index = self._check_options(options)
        saved_rng = self._rng_snapshot()
        super().reset(seed=seed)
        try:
            if index is None:
                index = int(self.np_random.integers(self.config.plant_bank_size))
            built = index not in self._bank
            entry = self.bank_entry(index)
            cand = self._requested_head(entry, head)
        except Exception:
            self._rng_restore(saved_rng)
            raise
        timing = {"bank_build" if built else "bank_lookup": time.perf_counter() - t0}
        if built:
            timing.update({f"bank_{k}": v for k, v in entry.build_s.items()})
        self._entry = None  # until the episode below is fully set up: step() refuses a half-reset env
        obs, info = self._start_episode(entry, cand, timing)
        info["reset_time_s"]["total"] = time.perf_counter() - t0
        return obs, info

    @staticmethod
    def _check_options(options: dict[str, Any] | None) -> tuple[int | None, int | None]:
        """(head, bank_index) of reset options, None where not given; bad names or types raise ValueError."""
        options = dict(options or {})
        unknown = set(options) - {"head", "bank_index"}
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; valid options: 'head', 'bank_index'"
            )
        head, index = options.get("head"), options.get("bank_index")
        return (
            None if head is None else _check_index("reset option head", head),
            None if index is None else _check_index("reset option bank_index", index),
        )

    def _rng_snapshot(self) -> tuple[Any, Any, Any]:
        rng = self._np_random
        return rng, self._np_random_seed, None if rng is None else rng.bit_generator.state

    def _rng_restore(self, saved: tuple[Any, Any, Any]) -> None:
        rng, seed, state = saved
        if rng is not None:
            rng.bit_generator.state = state
        self._np_random, self._np_random_seed = rng, seed

    @staticmethod
    def _requested_head(entry: BankEntry, head: int | None) -> ReachableHead | None:
        """The candidate for a requested head id (None when none was requested); ValueError if invalid."""
        if head is None:
            return None
        valid = [c.head for c in entry.candidates]
        if head not in valid:
            raise ValueError(
                f"reset option head={head!r} is not a harvestable, reachable head of this scene "
                f"(bank entry {entry.index}); valid heads: {valid}"
            )
        return entry.candidates[valid.index(head)]

    def _start_episode(
        self, entry: BankEntry, wanted: ReachableHead | None, timing: dict[str, float]
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the physics of `entry`, choose the target and make the episode current."""
        m, d = entry.model, entry.data
        if entry.key_id >= 0:
            mujoco.mj_resetDataKeyframe(m, d, entry.key_id)
        else:
            mujoco.mj_resetData(m, d)
        n = self.config.init_qpos_noise_rad
        q = entry.ctrl.clip(entry.home_q + self.np_random.uniform(-n, n, size=self.n_arm))
        d.qpos[entry.qadr] = q
        d.ctrl[entry.act] = q
        mujoco.mj_forward(m, d)
        q_cmd, p_des = q.copy(), d.site_xpos[entry.tcp_site].copy()
        source, fallback, reason = "oracle", False, None
        false_pick = on_other = False
        confidence, perceived = None, None
        if self.config.target_source == "perception":
            # Perception first: its draws from np_random do not depend on how many true heads are reachable.
            perceived, reason, ptime = self._perceive(entry, wanted)
            timing.update(ptime)
            fallback = perceived is None
        if perceived is not None:
            target, axis, hold_quat = perceived.point, perceived.axis, perceived.quat
            cand, false_pick = perceived.scored, perceived.false_pick
            on_other, confidence = perceived.on_non_harvestable, perceived.confidence
            source = "perception"
        else:  # the oracle target (also the documented perception fallback)
            cand = wanted or entry.candidates[int(self.np_random.integers(len(entry.candidates)))]
            target, axis, hold_quat = cand.point.copy(), cand.axis.copy(), cand.hold_quat
        self._cand, self._hold_quat = cand, hold_quat
        self._q_cmd, self._p_des = q_cmd, p_des
        self._steps = 0
        self._wind_force = np.zeros((len(entry.wind_bodies), 3))
        self._entry = entry
        try:
            self._set_target(target, axis, cand.point)
            if self._pc:
                t = time.perf_counter()
                self._cloud = self._observe_cloud(entry, reuse=True)
                timing["pointcloud"] = time.perf_counter() - t
        except BaseException:
            self._entry = None
            raise
        self._episode_info = {
            "target_source": source,
            "perception_fallback": fallback,
            "perception_reason": reason,
            "perception_error": float(np.linalg.norm(self._target_offset)),
            "false_pick": false_pick,
            "false_pick_on_non_harvestable": on_other,
            "pick_confidence": confidence,
            "head": cand.head,
            "bank_index": entry.index,
            "tool_quat": tuple(self._hold_quat.tolist()),
        }
        state, dist, true_dist = self._state()
        info = self._info(dist, true_dist, dict.fromkeys(_TERM_ORDER, 0.0), dict.fromkeys(_ORGANS, 0), False)
        info["reset_time_s"] = timing
        if self.render_mode == "human":
            self.render()
        return self._wrap_obs(state), info

    def _set_target(self, target: np.ndarray, axis: np.ndarray, true_point: np.ndarray) -> None:
        """Store the episode's target and the per-episode observation template."""
        entry = self._entry
        assert entry is not None
        d = entry.data
        self._target = np.array(target, dtype=np.float64)
        self._true_point = np.array(true_point, dtype=np.float64)
        self._target_offset = self._target - self._true_point
        self._axis = np.asarray(axis, dtype=np.float64) / max(float(np.linalg.norm(axis)), 1e-12)
        self._true_l = self._true_point.tolist()
        n = self.n_arm
        k = 2 * n
        # The state is assembled in `buf` through fixed views (target and axis are written once here) and
        # returned as a clipped copy.
        buf = np.zeros(self.state_dim)
        buf[k + 7 : k + 10] = self._target
        buf[k + 10 : k + 13] = self._axis
        self._buf = buf
        self._b_q, self._b_v, self._b_p = buf[:n], buf[n:k], buf[k : k + 3]
        self._b_quat, self._b_diff = buf[k + 3 : k + 7], buf[k + 13 : k + 16]
        views = self._views.get(entry.index)
        if views is None or views[0] is not d:
            qs, ds = _as_slice(entry.qadr, "qpos"), _as_slice(entry.dadr, "dof")
            views = (
                d,
                d.qpos[qs],
                d.qvel[ds],
                d.site_xpos[entry.tcp_site],
                d.site_xmat[entry.tcp_site],
                d.ctrl[_as_slice(entry.act, "actuator")],
                d.warning.number[_BAD_WARN_SLICE],
            )
            self._views[entry.index] = views
        _, self._qpos_v, self._qvel_v, self._tcp_v, self._tcp_mat_v, self._ctrl_v, self._bad_warn_v = views
        # `_state`'s operands in one tuple (one attribute load instead of ~14).
        self._state_ops = (
            self._b_q,
            self._qpos_v,
            self._b_v,
            self._qvel_v,
            self._b_p,
            self._tcp_v,
            self._b_quat,
            self._tcp_mat_v,
            self._b_diff,
            self._target,
            self._true_l,
            buf,
            self._state_lo,
            self._state_hi,
        )

    # ------------------------------------------------------------------ perception
    def _sense(
        self,
        entry: BankEntry,
        timing: dict[str, float] | None = None,
        reuse: bool = False,
        rng: np.random.Generator | None = None,
    ) -> Any:
        """The target plant's labelled cloud (`LabelledCloud`) from the sensor cameras, depth noise applied.

        With `reuse`, the bank entry's rest frames (`_rest_frames`) are used: at reset the plant is at rest
        and the arm near home, so only the depth noise (drawn anew from `np_random`) and the back-projection
        run. Without it, the current state is rendered (point-cloud observations during an episode).
        The depth noise draws from `rng` (default `np_random`).
        """
        from safflower_env.sensors import frames_to_cloud, render_frames
        from safflower_env.sensors.capture import plant_crop_box
        from safflower_env.sensors.noise import noise_config

        t = time.perf_counter()
        if entry.crop is None:
            entry.crop = plant_crop_box(entry.scene, _TARGET_PLANT)
        if reuse:
            frames = self._rest_frames(entry)
        else:
            frames = render_frames(entry.scene, None, self._sensor_cache(), data=entry.data)
        t1 = time.perf_counter()
        noise = noise_config(self.config.noise)
        cloud = frames_to_cloud(
            frames,
            crop_box=entry.crop,
            noise=None if noise.is_off else noise,
            rng=self.np_random if rng is None else rng,
        )
        if timing is not None:
            timing["render"] = t1 - t
            timing["cloud"] = time.perf_counter() - t1
        return cloud

    def _sensor_cache(self) -> Any:
        """This env's sensor renderers: at most `_SENSOR_RENDERERS` (~20 MiB each), least recently used
        closed first."""
        if self._renderers is None:
            from safflower_env.sensors import RendererCache

            self._renderers = RendererCache(max_size=min(self.config.plant_bank_size, _SENSOR_RENDERERS))
        return self._renderers

    def _rest_frames(self, entry: BankEntry) -> Any:
        """The sensor frames of `entry` at rest with the arm exactly at its home keyframe, rendered once.

        They depend on the bank entry alone (not on the reset seed, the arm's reset noise or earlier
        episodes), so a fresh env and a reused one given the same seed sense the same cloud. Envs that
        render nothing else (no point-cloud observations) then close their sensor renderer.
        """
        if entry.frames is None:
            from safflower_env.sensors import render_frames

            rest = mujoco.MjData(entry.model)
            if entry.key_id >= 0:
                mujoco.mj_resetDataKeyframe(entry.model, rest, entry.key_id)
            mujoco.mj_forward(entry.model, rest)
            entry.frames = render_frames(entry.scene, None, self._sensor_cache(), data=rest)
            if not self._pc:
                self._renderers.close()
        return entry.frames

    def _load_segmenter(self) -> Any:
        weights = self.config.weights
        if weights == "ground_truth":
            return None
        if self._segmenter is None:
            from perception.segment import Segmenter

            self._segmenter = Segmenter.from_weights(weights or shipped_weights_path())
        return self._segmenter

    def _perceive(
        self, entry: BankEntry, wanted: ReachableHead | None
    ) -> tuple[_PerceivedTarget | None, str | None, dict[str, float]]:
        """Sensing -> `perception.pipeline.perceive` -> a target chosen without the ground truth.

        Returns:
            (the chosen target or None, the reason when None, seconds per stage).
        """
        timing: dict[str, float] = {}
        self.last_perception = None
        cloud = self._sense(entry, timing, reuse=True)
        if len(cloud.points) < _MIN_CLOUD_POINTS:
            return None, f"the sensor cloud has only {len(cloud.points)} plant points", timing
        seen = self._run_pipeline(entry, cloud, self.np_random)
        timing.update(seen.seconds)
        self.last_perception = seen
        if seen.reason is not None:
            return None, seen.reason, timing
        chosen, reason = self._choose_target(entry, seen, wanted)
        return chosen, reason, timing

    def perceive_scene(
        self, bank_index: int, rng: np.random.Generator | None = None, *, true_labels: bool = False
    ) -> Any:
        """The env's perception of bank scene `bank_index` at rest, as a perception reset runs it.

        The same sensing (rest frames, depth noise), `perception.pipeline.perceive` call (outlier filter,
        the configured weights, `picking_variant`, every camera centre) as `reset` with
        `target_source="perception"`, drawing from `rng` (default seed 0) instead of `np_random`: the current
        episode and the env's generator are left as they are. `true_labels` uses the cloud's true labels
        instead of the network (as `weights="ground_truth"` does).

        Returns:
            A `perception.pipeline.Perception` (its `failure` set when the cloud is too small).
        """
        from perception.pipeline import Perception

        entry = self.bank_entry(bank_index)
        rng = np.random.default_rng(0) if rng is None else rng
        cloud = self._sense(entry, reuse=True, rng=rng)
        if len(cloud.points) < _MIN_CLOUD_POINTS:
            none = np.zeros(0, np.int64)
            msg = f"the sensor cloud has only {len(cloud.points)} plant points"
            return Perception(np.zeros((0, 6), np.float32), none, none, [], failure=msg)
        return self._run_pipeline(entry, cloud, rng, true_labels=true_labels)

    def _run_pipeline(
        self, entry: BankEntry, cloud: Any, rng: np.random.Generator, true_labels: bool = False
    ) -> Any:
        """`perception.pipeline.perceive` on a sensed cloud: the one perception call of the project."""
        from perception.pipeline import perceive

        segmenter = None if true_labels else self._load_segmenter()
        # All camera centres (one camera or a fused rig): the corrected rule removes the view bias.
        centres = np.stack([np.asarray(f.cam_to_world, dtype=np.float64)[:3, 3] for f in entry.frames])
        with _torch_threads(self.config.torch_threads):
            return perceive(
                cloud.points,
                segmenter,
                labels=cloud.labels if segmenter is None else None,
                view_points=centres,
                variant=self.config.picking_variant,
                rng=rng,
            )

    def _choose_target(
        self, entry: BankEntry, seen: Any, wanted: ReachableHead | None
    ) -> tuple[_PerceivedTarget | None, str | None]:
        """The target among the perceived picks, from what the robot knows only.

        Eligible: usable picks (`ok`) with `confidence >= MIN_PICK_CONFIDENCE` whose perceived stage (when
        the picking result has one) is harvestable under the plant config. They are tried in an order drawn
        from `np_random`; the first whose point the IK reaches (blade-aligned to the perceived axis first
        with `tool_orientation="head"`, else the home orientation, from the home pose) is the target. No true
        point or label is read. Only with an explicit `reset(options={"head": i})` does the ground truth
        steer the choice: then the eligible picks within `MATCH_RADIUS_M` of head i's true point are tried,
        nearest first. The truth then scores the target (`_score`).
        """
        plant_cfg = self._plant_config()
        harvest = getattr(plant_cfg, "harvestable", None)
        eligible = []
        for pick, stage in zip(seen.picks, seen.stages):
            if not pick.ok or pick.confidence < MIN_PICK_CONFIDENCE:
                continue
            if stage is not None and harvest is not None and not harvest(stage):
                continue
            eligible.append(pick)
        if not eligible:
            return None, (
                f"no perceived picking point with confidence >= {MIN_PICK_CONFIDENCE} "
                f"({len(seen.usable)} usable, best {max(p.confidence for p in seen.usable):.2f})"
            )
        if wanted is not None:
            dist = [float(np.linalg.norm(np.asarray(p.point) - wanted.point)) for p in eligible]
            order = [int(i) for i in np.argsort(dist, kind="stable") if dist[int(i)] <= MATCH_RADIUS_M]
            if not order:
                return (
                    None,
                    f"no perceived picking point within {MATCH_RADIUS_M * 1e3:.0f} mm of the requested head",
                )
        else:
            order = [int(i) for i in self.np_random.permutation(len(eligible))]
        for i in order:
            pick = eligible[i]
            point = np.asarray(pick.point, dtype=np.float64).copy()
            axis = np.asarray(pick.axis, dtype=np.float64).copy()
            solved = self._reach_perceived(entry, point, axis)
            if solved is not None:
                quat, q, aligned = solved
                scored, false_pick, on_other = self._score(entry, point, wanted)
                head = ReachableHead(
                    scored.head, scored.site_id, scored.body_id, scored.point, scored.axis, q, quat, aligned
                )
                conf = float(pick.confidence)
                return _PerceivedTarget(point, axis, quat, conf, head, false_pick, on_other), None
        return None, "no perceived picking point is reachable"

    def _reach_perceived(
        self, entry: BankEntry, point: np.ndarray, axis: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, bool] | None:
        """(TCP orientation, joint angles, blade-aligned) that put the TCP on a perceived point, or None."""
        quats = [(entry.hold_quat, False)]
        if self.config.tool_orientation == "head":
            quats.insert(0, (blade_aligned_quat(entry.hold_quat, axis), True))
        for quat, aligned in quats:
            res = entry.ctrl.solve(point, quat, entry.home_q, max_iters=_REACH_ITERS)
            if res.success:
                return np.array(quat, dtype=np.float64), res.q.copy(), aligned
        return None

    @staticmethod
    def _score(entry: BankEntry, point: np.ndarray, wanted: ReachableHead | None) -> tuple[Any, bool, bool]:
        """Ground truth, for scoring only: (the head a perceived target is scored against: the requested
        head, else the harvestable head of the target plant whose true picking point is nearest; whether the
        target is a false pick: no harvestable head's true picking point within `MATCH_RADIUS_M`; whether
        it is instead within `MATCH_RADIUS_M` of a non-harvestable head, e.g. a decayed one)."""
        heads = [h for h in entry.true_heads if h.harvestable]
        dist = np.array([float(np.linalg.norm(point - h.point)) for h in heads])
        false_pick = float(dist.min()) > MATCH_RADIUS_M
        other = [float(np.linalg.norm(point - h.point)) for h in entry.true_heads if not h.harvestable]
        on_other = false_pick and bool(other) and min(other) <= MATCH_RADIUS_M
        return (wanted if wanted is not None else heads[int(np.argmin(dist))]), false_pick, on_other

    def _observe_cloud(self, entry: BankEntry, reuse: bool = False) -> np.ndarray:
        """The fixed-size (N, 6) float32 observed cloud, drawn from the sensed cloud with `np_random`."""
        n = self.config.pointcloud_points
        cloud = self._sense(entry, reuse=reuse)
        pts = np.asarray(cloud.points, dtype=np.float32)
        if len(pts) == 0:
            return np.zeros((n, 6), dtype=np.float32)
        idx = self.np_random.choice(len(pts), size=n, replace=len(pts) < n)
        out = pts[idx].copy()
        np.clip(out[:, 3:], 0.0, 1.0, out=out[:, 3:])
        return out

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Apply one control step (`frame_skip` physics steps). NaN/inf actions raise ValueError."""
        entry = self._entry
        if entry is None:
            raise RuntimeError(_NO_EPISODE)
        if type(action) is np.ndarray and action.dtype.kind == "f":
            a = action  # float32/float64 arrays: the Python floats below are the exact float64 values
        else:
            if np.iscomplexobj(action):
                raise ValueError(f"action {action!r} is complex; give real numbers in [-1, 1]")
            a = np.asarray(action, dtype=np.float64)
        if a.shape != self._act_shape:
            raise ValueError(f"action has shape {a.shape}; expected {self._act_shape}")
        vals = a.tolist()
        if not math.isfinite(sum(vals)) and not all(map(math.isfinite, vals)):
            raise ValueError(f"action contains NaN or inf: {vals}; the policy output is invalid")
        if min(vals) < -1.0 or max(vals) > 1.0:
            vals = [-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in vals]
        if self._ee:
            # The same float64 operations as `a * step_m + p_des` elementwise, on Python floats.
            s = self._ee_step
            vx, vy, vz = vals
            px, py, pz = self._p_des.tolist()
            target = np.array((vx * s + px, vy * s + py, vz * s + pz))
            self._q_cmd, self._p_des = entry.ctrl.track_step(self._q_cmd, target, self._hold_quat, s)
        else:
            a = np.array(vals)
            self._q_cmd = entry.ctrl.clip(self._q_cmd + a * self.config.max_joint_step_rad)
        self._ctrl_v[:] = self._q_cmd
        d = entry.data
        wind = self._wind_on
        if wind:
            self._apply_wind(entry)
        mujoco.mj_step(entry.model, d, entry.frame_skip)
        self._steps += 1

        unstable = False
        bad = self._bad_warn_v  # live view of MuJoCo's bad qpos/qvel/qacc warning counters
        if bad[0] or bad[1] or bad[2]:
            unstable = self._recover(entry)
        if wind:
            site = d.site_xpos[self._cand.site_id]
            self._set_target(site + self._target_offset, d.site_xmat[self._cand.site_id][2::3], site)
        if self._pc and self._steps % self.config.pointcloud_every_k == 0:
            self._cloud = self._observe_cloud(entry)

        if d.ncon:
            contacts = self._contacts(entry)
            fil, stem, leaf = contacts["filament"], contacts["stem"], contacts["leaf"]
        else:
            contacts = _NO_CONTACTS.copy()
            fil = stem = leaf = 0
        state, dist, true_dist = self._state()
        tol = self._tol
        success = dist <= tol
        if self._dense:
            w_dist, p_fil, p_stem, p_leaf, bonus = self._rew_consts
            t_dist = w_dist * dist
            t_fil = p_fil if fil else 0.0
            t_stem = p_stem if stem else 0.0
            t_leaf = p_leaf if leaf else 0.0
            t_succ = bonus if success else 0.0
            reward = (((t_dist + t_fil) + t_stem) + t_leaf) + t_succ
        else:
            reward = t_dist = -1.0 if dist > tol else 0.0
            t_fil = t_stem = t_leaf = t_succ = 0.0
        info = self._episode_info.copy()
        info["is_success"] = success
        info["distance"] = dist
        info["true_distance"] = true_dist
        info["harvest_success"] = true_dist <= tol
        info["contacts"] = contacts
        info["reward_terms"] = {
            "distance": t_dist,
            "filament": t_fil,
            "stem": t_stem,
            "leaf": t_leaf,
            "success": t_succ,
        }
        info["physics_unstable"] = unstable
        if self.render_mode == "human":
            self.render()
        if self._obs_state:
            return state, reward, success and self._stop_on_success, unstable, info
        return self._wrap_obs(state), reward, success and self._stop_on_success, unstable, info

    def _recover(self, entry: BankEntry) -> bool:
        """After a MuJoCo instability warning: log, reset the physics to the home pose, report True."""
        logger.warning(
            "SafflowerPick: MuJoCo became unstable at step %d; truncating the episode", self._steps
        )
        m, d = entry.model, entry.data
        mujoco.mj_resetDataKeyframe(m, d, entry.key_id)
        mujoco.mj_forward(m, d)
        self._q_cmd = d.qpos[entry.qadr].copy()
        self._p_des = d.site_xpos[entry.tcp_site].copy()
        return True

    def _apply_wind(self, entry: BankEntry) -> None:
        cfg = self.config
        dt = 1.0 / cfg.control_hz
        a = math.exp(-dt / cfg.wind_tau_s)
        noise = self.np_random.standard_normal(self._wind_force.shape)
        self._wind_force = a * self._wind_force + cfg.wind_force_n * math.sqrt(1.0 - a * a) * noise
        entry.data.xfrc_applied[entry.wind_bodies, :3] = self._wind_force

    def _contacts(self, entry: BankEntry) -> dict[str, int]:
        """Arm contacts per plant organ at the end of the step (counts of contact points)."""
        d = entry.data
        geom = d.contact.geom[: d.ncon]
        pair = geom[:, 0] * entry.model.ngeom + geom[:, 1]
        organ = entry.contact_organ[pair]
        counts = np.bincount(organ, minlength=5).tolist()
        target_fil = 0
        if counts[FILAMENT + 1]:  # which of them touch the target head's own florets (the rest: neighbours)
            g = geom[organ == FILAMENT + 1]
            plant_g = np.where(entry.arm_geom[g[:, 0]], g[:, 1], g[:, 0])
            sc = entry.scene
            own = (sc.geom_head[plant_g] == self._cand.head) & (sc.geom_plant[plant_g] == _TARGET_PLANT)
            target_fil = int(np.count_nonzero(own))
        return {
            "filament": counts[FILAMENT + 1],
            "fruit_ball": counts[FRUIT_BALL + 1],
            "stem": counts[STEM + 1],
            "leaf": counts[LEAF + 1],
            "target_filament": target_fil,
        }

    def _state(self) -> tuple[np.ndarray, float, float]:
        """The state vector (a new array), the TCP-target distance and the TCP-true-point distance, metres."""
        b_q, qpos_v, b_v, qvel_v, tcp, tcp_v, b_quat, tcp_mat_v, diff, target, true_l, buf, lo, hi = (
            self._state_ops
        )
        b_q[:] = qpos_v
        b_v[:] = qvel_v
        tcp[:] = tcp_v
        mujoco.mju_mat2Quat(b_quat, tcp_mat_v)
        np.subtract(tcp, target, diff)
        dx, dy, dz = diff.tolist()
        px, py, pz = tcp.tolist()
        tx, ty, tz = true_l
        px, py, pz = px - tx, py - ty, pz - tz
        st = clip_array(buf, lo, hi)
        # Same operation order as `goal_distance`, so compute_reward reproduces the step reward exactly.
        return st, math.sqrt(dx * dx + dy * dy + dz * dz), math.sqrt(px * px + py * py + pz * pz)

    def _wrap_obs(self, state: np.ndarray) -> Any:
        mode = self.config.obs_mode
        if mode == "state":
            return state
        k = 2 * self.n_arm
        if mode == "goal":
            return {
                "observation": state,
                "achieved_goal": state[k : k + 3].copy(),
                "desired_goal": self._target.copy(),
            }
        return {"state": state, "pointcloud": self._cloud.copy()}

    def _info(
        self, dist: float, true_dist: float, terms: dict[str, float], contacts: dict[str, int], unstable: bool
    ) -> dict[str, Any]:
        tol = self.config.tolerance
        return {
            **self._episode_info,
            "is_success": dist <= tol,
            "distance": dist,
            "true_distance": true_dist,
            "harvest_success": true_dist <= tol,
            "contacts": contacts,
            "reward_terms": terms,
            "physics_unstable": unstable,
        }

    # ------------------------------------------------------------------ goal-env API
    @property
    def compute_reward(self) -> Any:
        """The goal-env reward function; defined in `obs_mode="goal"` only.

        Tools detect goal envs by this attribute (SB3's checker and HER), so the other observation modes do
        not have it: `hasattr(env.unwrapped, "compute_reward")` is False there.
        """
        if self.config.obs_mode != "goal":
            raise AttributeError(
                f"compute_reward is defined for obs_mode='goal' only (this env has obs_mode="
                f"{self.config.obs_mode!r})"
            )
        return self._compute_reward

    def _compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray | float:
        """Reward of (batches of) goals; equals the step reward for the step's goals and info (HER).

        Args:
            achieved_goal: (..., 3) TCP positions, metres.
            desired_goal: (..., 3) target picking points, metres.
            info: the step's info dict, or an array/list of them (one per goal), for the contact terms
                (infos without `reward_terms`, like SB3 HER's default placeholders, count as no contact;
                build `HerReplayBuffer` with `copy_info_dict=True` to keep the penalties).

        Returns:
            float64 rewards of shape (...) (a Python float for single goals).
        """
        cfg = self.config
        dist = goal_distance(achieved_goal, desired_goal)
        if cfg.reward_type == "sparse":
            reward = -(dist > cfg.tolerance).astype(np.float64)
        else:
            fil, stem, leaf = _contact_terms(info, np.shape(dist))
            success = np.where(dist <= cfg.tolerance, cfg.success_bonus, 0.0)
            reward = (((-cfg.distance_weight * dist + fil) + stem) + leaf) + success
        return float(reward) if np.ndim(reward) == 0 else reward

    def compute_terminated(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray | bool:
        """Whether the goals count as terminal (success with `terminate_on_success`)."""
        done = goal_distance(achieved_goal, desired_goal) <= self.config.tolerance
        done = done & self.config.terminate_on_success
        return bool(done) if np.ndim(done) == 0 else done

    def compute_truncated(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray | bool:
        """Truncation does not depend on the goals (time limit, physics instability)."""
        shape = np.shape(goal_distance(achieved_goal, desired_goal))
        return False if shape == () else np.zeros(shape, dtype=bool)

    # ------------------------------------------------------------------ render / close
    def render(self) -> np.ndarray | None:
        """`rgb_array`: (H, W, 3) uint8; `depth_array`: (H, W) float32 metres; `human`: a viewer window."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        entry = self._entry or self.bank_entry(0)
        cam = mujoco.mj_name2id(entry.model, mujoco.mjtObj.mjOBJ_CAMERA, names.RENDER_CAMERA)
        if self.render_mode == "human":
            if self._viewer is not None and self._viewer_model is not entry.model:
                self._viewer.close()  # a new bank scene: the viewer shows one model
                self._viewer = None
            if self._viewer is None:
                from mujoco import viewer as mj_viewer

                self._viewer = mj_viewer.launch_passive(entry.model, entry.data)
                self._viewer_model = entry.model
            self._viewer.sync()
            return None
        if self._render_cache is None:
            from safflower_env.sensors import RendererCache

            self._render_cache = RendererCache(max_size=1, sensor=False)
        renderer = self._render_cache.get(entry.model, self.config.render_width, self.config.render_height)
        depth = self.render_mode == "depth_array"
        if depth:
            renderer.enable_depth_rendering()
        renderer.update_scene(entry.data, camera=cam if cam >= 0 else -1)
        out = renderer.render()
        return out.astype(np.float32) if depth else out

    def close(self) -> None:
        """Release the renderers, the viewer and the scene bank; safe to call more than once."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        for cache in (self._renderers, self._render_cache):
            if cache is not None:
                cache.close()
        self._renderers = self._render_cache = None
        self._bank.clear()
        self._views.clear()
        self._entry = self._cand = self.last_perception = None


@dataclass(frozen=True)
class _PerceivedTarget:
    """A perception target: the perceived point (3,) and axis (3,), the TCP orientation (4,) the IK reached
    it with, the pick's confidence, the head it is scored against, whether it is a false pick and whether
    that false pick lies on a non-harvestable head."""

    point: np.ndarray
    axis: np.ndarray
    quat: np.ndarray
    confidence: float
    scored: ReachableHead
    false_pick: bool
    on_non_harvestable: bool


_TARGET_PLANT = 0
_MAX_BUILD_ATTEMPTS = 20
_SENSOR_RENDERERS = 4
"""Sensor renderers (one per bank scene, ~20 MiB each, sharing one GL context) kept by a point-cloud env;
older ones are re-created. Other envs render each scene's rest frames once and keep no renderer."""
_MIN_CLOUD_POINTS = 50
_REACH_ITERS = 150
_HOLD_STEPS = 20
"""Control steps (1 s at 20 Hz) of the physical reachability check."""
_MIN_TIMESTEP = 0.0005
_MAX_TIMESTEP = 0.01
"""Physics timestep bounds of the scene builder, seconds."""
"""Index of the target plant in a scene (the middle one of a row)."""
_ROW_PLANTS = 5
"""Plants in a "row" scene: the target plant and its neighbours."""


def _contact_organ_table(arm_geom: np.ndarray, geom_organ: np.ndarray) -> np.ndarray:
    """(ngeom * ngeom,) int8 lookup for contact pairs (g1 * ngeom + g2): 1 + the organ class of the plant
    geom when exactly one geom is on the arm and the other is a plant geom, else 0."""
    arm = np.asarray(arm_geom, dtype=bool)
    organ1 = np.asarray(geom_organ, dtype=np.int64) + 1  # 0: not a plant geom (arm geoms are -1 already)
    first = arm[:, None] & ~arm[None, :]  # g1 on the arm: the organ of g2
    second = ~arm[:, None] & arm[None, :]  # g2 on the arm: the organ of g1
    table = np.where(first, organ1[None, :], np.where(second, organ1[:, None], 0))
    return table.astype(np.int8).ravel()


def _contact_terms(info: Any, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The filament/stem/leaf reward terms from one info dict or an array of them, shaped like `shape`.

    Infos without `reward_terms` count as no contact: SB3's `HerReplayBuffer` passes empty dicts unless it is
    built with `copy_info_dict=True` (pass that to keep the contact penalties in relabelled rewards).
    """
    if info is None or isinstance(info, dict):
        t = (info or {}).get("reward_terms") or _NO_TERMS
        return (
            np.full(shape, t["filament"], dtype=np.float64),
            np.full(shape, t["stem"], dtype=np.float64),
            np.full(shape, t["leaf"], dtype=np.float64),
        )
    flat = np.asarray(info, dtype=object).ravel()
    rows = []
    for i in flat:
        t = (i or {}).get("reward_terms") or _NO_TERMS
        rows.append((t["filament"], t["stem"], t["leaf"]))
    arr = np.array(rows, dtype=np.float64).reshape((*shape, 3))
    return arr[..., 0], arr[..., 1], arr[..., 2]


_NO_TERMS = {"filament": 0.0, "stem": 0.0, "leaf": 0.0}
_NO_EPISODE = "no episode is running (none started yet, or the last reset failed); call reset() before step()"


__all__ = [
    "MATCH_RADIUS_M",
    "MIN_PICK_CONFIDENCE",
    "BankEntry",
    "ReachableHead",
    "SafflowerPickEnv",
    "TrueHead",
    "goal_distance",
    "shipped_weights_path",
]
