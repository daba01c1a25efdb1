"""`SafflowerPick-v0 ... -v3` and `SafflowerHarvest-v0 ... -v3`: reach a safflower head's picking point with
a UR5e-class arm and a cutter, or harvest every head of the plant (v1: the v0 env with the faster contact
model by default; v2: v1 with MuJoCo's TCP site servos in place of the Python IK; v3: v2 at three physics
substeps of 1/60 s per control step; `safflower_env.registration`).

The env is one thin loop over four parts (ManiSkill3's robot / sensor / task split): the robot description
(`safflower_env.robot`) and its controller (`safflower_env.control`), the physics of a bank scene
(`safflower_env.bank`), the sensors (`safflower_env.sensing`, `safflower_env.observation`) and the task
(`safflower_env.tasks`: `ReachTask` or `HarvestTask`, hooks the loop calls; chosen by `task=`, the
`TASKS` registry). The only module of SafflowerPick that defines a Gymnasium environment. See
`SafflowerPickEnv`.
"""

from __future__ import annotations

import logging
import math
import os
import time
import warnings
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from perception.pipeline import Perception
from perception.validate import check_choice
from safflower_env.action_space import BoundedBox as _BoundedBox
from safflower_env.bank import (
    TARGET_PLANT,
    BankEntry,
    BuildStats,
    ReachableHead,
    TrueHead,
    build_entry,
)
from safflower_env.env_config import IMAGE_OBS_MODES, EnvConfig
from safflower_env.env_parts import EnvParts
from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, STEM
from safflower_env.observation import ImageSpec, ObsLayout, StateObserver, observation_space
from safflower_env.robot import UR5E_CUTTER, RobotDescription
from safflower_env.scene import names
from safflower_env.scene.config import MAX_TIMESTEP_S
from safflower_env.sensing import MIN_CLOUD_POINTS, EnvSensors, default_target_source, shipped_weights_path
from safflower_env.sensors import RendererCache
from safflower_env.tasks import TASKS, Task, TaskContext
from safflower_env.tasks.perception_target import MATCH_RADIUS_M, MIN_PICK_CONFIDENCE
from safflower_env.tasks.reach import NO_CONTACTS, goal_distance

logger = logging.getLogger(__name__)

_MIN_TIMESTEP = 0.0005
_MAX_TIMESTEP = 0.01
"""Physics timestep bounds, seconds, of every contact model and controller."""
_MAX_COARSE_TIMESTEP = MAX_TIMESTEP_S
"""The largest physics timestep, seconds (1/60: `SafflowerPick-v3`'s three substeps at 20 Hz), allowed only
with `plant_contact="sensed"` and `controller="site"`: the compliant plant contacts and the joint servos drift
there (measured: the scripted picker's episodes longer by up to 6 steps, more contacts), the site servos on a
plant that never enters the physics stay within v2's tolerances (`tests/test_env_versions.py`)."""
_NO_EPISODE = "no episode is running (none started yet, or the last reset failed); call reset() before step()"


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _check_index(name: str, value: Any) -> int:
    """`value` as an int; anything but an integer (bools, floats such as 1.7, strings) raises ValueError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} is invalid; give an integer")
    return int(value)


def task_class(task: str) -> type[Task]:
    """The task class registered as `task` in `safflower_env.tasks.TASKS` (ValueError listing the valid)."""
    check_choice("", "task", task, tuple(TASKS))
    return TASKS[task]


def _resolve_config(render_mode: str | None, config: EnvConfig | None, kwargs: dict[str, Any]) -> EnvConfig:
    """The env's `EnvConfig` from `config=` or keyword arguments, `target_source=None` resolved."""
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
        source = default_target_source(cfg.weights)
        if source == "oracle":
            warnings.warn(
                "SafflowerPick: shipped PointSafNet weights assets/weights/pointsafnet.pt not found; "
                "using target_source='oracle' (train them with `safflower train`, or pass "
                "target_source='oracle' to silence this warning)",
                stacklevel=4,
            )
        return cfg.replace(target_source=source)
    return cfg


class SafflowerPickEnv(gym.Env, EzPickle):
    r"""Reach the picking point of a safflower flower head with a 6-DoF arm and a cutter (`task="reach"`,
    `SafflowerPick-v0`), or harvest every head of the plant (`task="harvest"`, `SafflowerHarvest-v0`, see
    "Harvest task" below).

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
    targets, turns it into position targets of the arm's servos. Opt-in `controller="site"`: MuJoCo's own
    position servos on the TCP site hold the desired TCP (kept within `max_ee_step_m` of the measured one)
    and the held orientation instead, in C at every physics substep (`safflower_env.control_site`; no
    Python IK, other motion for the same actions).

    | Num | Action                   | Min | Max | Unit (scaled)     |
    |-----|--------------------------|-----|-----|-------------------|
    | 0   | TCP translation along x  | -1  | 1   | `max_ee_step_m` m |
    | 1   | TCP translation along y  | -1  | 1   | `max_ee_step_m` m |
    | 2   | TCP translation along z  | -1  | 1   | `max_ee_step_m` m |

    `SafflowerHarvest-v0`: `Box(-1, 1, (4,), float32)`, the TCP translation and (Num 3) the cutter command:
    one cut on every step where it is above `CUT_THRESHOLD` (0) (`HarvestConfig.cut_trigger="level"`;
    `"rising"`: only where it rises above it) (only `ee_delta`).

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

    `SafflowerHarvest-v0`'s state has 36 entries: the 28 above (the current target's) and its cutter terms
    (`safflower_env.tasks.harvest.HARVEST_STATE_TERMS`, `ObsLayout.term(name)`):

    | Num   | Observation                                          | Name            | Bound | Unit          |
    |-------|------------------------------------------------------|-----------------|-------|---------------|
    | 28-30 | target in the TCP frame, `R_tcp^T (target - tcp)`    | `target_in_tcp` | 10    | max_ee_step_m |
    | 31-33 | target axis (unit) in the TCP frame, `R_tcp^T axis`  | `axis_in_tcp`   | 1     | -             |
    | 34    | 1 from a cut at the target (within `tried_radius_m`) | `awaiting`      | 1     | -             |
    |       | until the next target is set, else 0                 |                 |       |               |
    | 35    | 1 when the last cutter command was above 0           | `closed`        | 1     | -             |

    `obs_mode="goal"`: `Dict(observation=Box(28,), achieved_goal=Box(3,) (TCP), desired_goal=Box(3,)
    (target))`, the Gymnasium-Robotics goal-env layout (for HER), with a vectorised `compute_reward`
    (`observation` and the dict modes' `state` are the task's state vector: 36 entries for the harvest).
    `obs_mode="pointcloud"`: `Dict(state=Box(28,), pointcloud=Box((N, 6), float32))`: the state plus a
    fixed-size world-frame cloud of the target plant from the sensor cameras (x, y, z metres, r, g, b in
    0..1), N = `pointcloud_points`, re-rendered every `pointcloud_every_k` steps (drawn with replacement when
    fewer points are visible, all zeros when none are).
    `obs_mode="rgb"` / `"depth"` / `"rgbd"`: `Dict(state=Box(28,), <camera>_rgb=Box((H, W, 3), uint8),
    <camera>_depth=Box((H, W, 1), uint8))` per sensor camera (`sensor0`, ..., `wrist`), H x W =
    `image_height` x `image_width`, re-rendered every `pointcloud_every_k` steps
    (`safflower_env.observation.ImageSpec`). Depth is an image SB3's CNN takes: 0 where there is no depth
    (outside the camera's range), else 1..255 linear over the camera's range [`min_range_m`, `max_range_m`]
    (`safflower_env.observation.depth_to_uint8`; 11.4 mm steps for the default 0.1-3 m camera, 1.7 mm for
    the 0.07-0.5 m wrist camera; `env.unwrapped.images.depth_metres(key, image)` decodes);
    `depth_dtype="float32"` gives float32 metres instead (0 outside the range).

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
    (`ok`) with `confidence >= MIN_PICK_CONFIDENCE` (0.25), not perceived as decayed
    (`perception.stage.estimate_stages`: a dark, dull or collapsed tuft), whose point the IK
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

    ## Harvest task (`task="harvest"`, `SafflowerHarvest-v0`)
    The same loop with `safflower_env.tasks.harvest.HarvestTask`: each head's filament tuft is a body of its
    own, welded to the head until a cut releases it (it then falls under gravity; the plant loses it). A cut
    takes a head off only with its neck (the picking point) between the blades (inside the 20 mm jaw, within
    `neck_band_m` of the blades' mid-plane, along the blade length) and the blades across the head axis
    (within `max_axis_angle_deg`); whatever else the closing blades meet is cut too: another head's florets
    or fruit ball (a damaged head), a stem or peduncle, a leaf (false cuts) (`evaluate_cut`). `settle_steps`
    after a cut at the target the task re-runs perception on the current sensor frames (the arm where it
    is, the cut tuft gone or falling) and chooses the next target without the ground truth (as at reset,
    skipping picks within `tried_radius_m` of a point already cut at, but one re-cut of a pick that moved
    `recut_shift_m`); with `target_source="oracle"` the
    next reachable harvestable head still on the plant. The episode terminates when no target is left.
    Rewards: the reach contact terms, a `distance` term that is potential-based shaping to the current
    target (`shaping_gamma * phi(s') - phi(s)`, `phi = -shaping_weight * d`, 0 once done; with
    `shaping_weight=0` the reach penalty `-distance_weight * d`), no success bonus, plus per cut
    `harvest` (+`harvest_bonus` per harvestable head taken off), `damage` (-`damage_penalty` per head hit
    but not taken off), `false_cut` (-`false_cut_penalty` for a cut through a stem, a leaf or a
    non-harvestable head), `empty_cut` (-`empty_cut_penalty`), and at termination `missed`
    (-`missed_head_penalty` per harvestable head left), all in `info["reward_terms"]`; `compute_reward`
    (goal mode) reproduces the step reward from the goals and the info. Info beyond the reach keys (ground
    truth, scoring only): `heads_harvested`, `harvestable_heads`, `harvested_fraction`, `damaged_heads`,
    `cuts`, `false_cuts`, `empty_cuts`, `sim_time_s`, `time_per_head_s` (simulated seconds per harvested
    head, None before the first), `harvest_done`, `cut` (the step's `CutOutcome` as a dict, None without a
    cut); `is_success`: every harvestable head harvested. Sensor rig: `cameras` defaults to
    `DEFAULT_CAMERAS` ("single_wrist"). `wind=True` and `control="joint_delta"` are not supported.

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
    invalid values raise `ValueError` listing the valid ones. `task` names the task in
    `safflower_env.tasks.TASKS` ("reach", default; "harvest", which `SafflowerHarvest-v0` registers); the
    harvest task also takes the `safflower_env.tasks.harvest.HarvestConfig` fields
    (`gym.make("SafflowerHarvest-v0", settle_steps=5)`) or `harvest=HarvestConfig(...)`. The physics
    timestep is `1 / (control_hz * frame_skip)` (0.01 s by default). `wind=True` puts each head on damped
    spring hinges swayed by an Ornstein-Uhlenbeck force drawn from `np_random`; the target follows its head.
    `render_mode="human"` is declared only where a display exists. `perception_cache=K` keeps K perceptions
    per bank scene for the reset's perception target (each from its own noise draw, computed once, a slot
    drawn by `np_random` every reset; `env.unwrapped.task.perception_draw` is the episode's slot): resets at
    about the oracle's cost for K distinct perception errors per plant instead of a fresh one per episode
    (`EnvConfig.perception_cache`). `env.unwrapped.last_perception` holds
    the last perception reset's `perception.pipeline.Perception`; `perceive_scene(bank_index, rng)` runs the
    same perception on a bank scene without touching the episode (the demo's figure). The parts of the
    loop: `env.unwrapped.robot` (the `safflower_env.robot.RobotDescription` given as `robot=`, default
    `UR5E_CUTTER`; each bank scene binds it as `bank_entry(i).arm`), `.task` (the
    `safflower_env.tasks` task: target, its part of the action, after-physics hooks, reward, termination,
    info), `.sensors` (`safflower_env.sensing.EnvSensors`), `.parts` (the config resolved once,
    `safflower_env.env_parts.EnvParts`), `.layout` (the state's
    `safflower_env.observation.ObsLayout`, with the task's entries).

    Bad reset options (an unknown `head` or `bank_index`, a wrong type) raise `ValueError` before anything
    changes: the current episode goes on untouched. A reset that fails later (a sensor or perception
    error) leaves no episode: `step()` refuses with a `RuntimeError` until the next good reset. The
    registrations turn Gymnasium's passive env checker off (it breaks on a failed first reset, upstream);
    see `safflower_env.registration`.

    ## Version History
    * v3 (`SafflowerPick-v3`, `SafflowerHarvest-v3`): v2 with `frame_skip=3` by default (three physics
      substeps of 1/60 s per 20 Hz control step instead of five of 0.01 s; the same control rate, actions,
      observations, rewards and time limits): about 1.3x v2's step (`bench/env_step.py`), within the
      tolerances of v2 stated and tested in `tests/test_env_versions.py` (the scripted picker's success,
      damage, length, contact steps and final distance, the scripted harvester's cuts). A physics timestep
      above 0.01 s is refused unless the plant contacts are sensed and the controller is the site servos.
    * v2 (`SafflowerPick-v2`, `SafflowerHarvest-v2`): v1 with `controller="site"` by default (MuJoCo position
      servos on the TCP site, `safflower_env.control_site`, hold the Cartesian setpoint in C at every
      physics substep; no Python IK): faster than v1 (`bench/env_step.py`, `bench/step_parts.py`), within
      the tolerances of v1 stated and tested in `tests/test_env_versions.py` (the scripted picker's
      success, damage, length and contact steps, the scripted harvester's cuts). Another control law: the
      same actions move the arm along another path. The bank's scenes, heads and targets are v1's.
    * v1 (`SafflowerPick-v1`, `SafflowerHarvest-v1`; `safflower_env.registration.VERSION_DEFAULTS`): v0
      with `plant_contact="sensed"` by default (the plant yields freely; its contacts with the arm are found
      once per control step for the reward and `info["contacts"]`, and never enter the physics) and
      `fruit_ball_collider="sphere"` (the fruit balls' colliders spheres of their ellipsoids' volume): the
      faster step while the arm works in the plant (`bench/env_step.py`), within the tolerances of v0
      stated and tested in `tests/test_env_versions.py` (contact counts per organ, damage, the scripted
      picker's and harvester's results). Everything else, the arguments included, is v0's.
    * v0: initial version. Perception targets are chosen without the ground truth (they were kept only
      within 3 cm of a true head's picking point before; the `false_pick` info keys came with the change),
      and the env passes every camera centre of a fused cloud to the picking rule (it passed none with
      more than one camera). Oracle observations, rewards and episodes are unchanged (pinned by
      `tests/test_env_pinned.py`). The opt-in `plant_contact="sensed"` (the plant yields freely; its
      contacts are found once per step) came later; the default, "compliant", is unchanged. Later still,
      without changing `SafflowerPick-v0`'s state, rewards or episodes: the depth images of the "depth"
      and "rgbd" modes became uint8 codes over each camera's range (float32 metres before; now
      `depth_dtype="float32"`); `SafflowerHarvest-v0` became `task="harvest"` of the one loop (its image
      observations now refresh every `pointcloud_every_k` steps; they stayed the reset images before), its
      state gained the 8 cutter entries (28 -> 36), and its reward and cut were made learnable (the
      distance term became potential-based shaping, a head 10 instead of 1, the other cut terms scaled
      with it, the cut level-triggered: `HarvestConfig(shaping_weight=0, harvest_bonus=1,
      damage_penalty=0.5, false_cut_penalty=0.5, missed_head_penalty=0.5, cut_trigger="rising")` gives the
      earlier reward and cut; the scripted harvester's episodes are unchanged); the registrations turned
      the passive env checker off. In every version since (oracle episodes unchanged): the perception
      targets' picks carry the learned per-head correction (`pick_model="shipped"`; `pick_model=None`
      gives the geometric rule alone) and the rule keeps big heads whole; the harvest task may re-cut a
      place once where a fresh pick moved `recut_shift_m` (`recut_shift_m=None` gives the earlier memory);
      the opt-in `controller="site"` came; the harvest's memory of decayed heads became a vote of the
      perceptions that saw each place (`decayed_memory="any"` gives the once-flagged memory).
    """

    metadata = {"render_modes": ["rgb_array", "depth_array", "human"], "render_fps": 20}

    def __init__(
        self, render_mode: str | None = None, config: EnvConfig | None = None, task: str = "reach",
        robot: RobotDescription = UR5E_CUTTER, **kwargs: Any,
    ) -> None:  # fmt: skip
        EzPickle.__init__(self, render_mode=render_mode, config=config, task=task, robot=robot, **kwargs)
        if not isinstance(robot, RobotDescription):
            raise ValueError(f"robot={robot!r} is invalid; give a safflower_env.robot.RobotDescription")
        task_cls = task_class(task)
        task_kwargs, kwargs = task_cls.split_kwargs(kwargs)
        if config is None and task_cls.default_cameras is not None:
            kwargs.setdefault("cameras", task_cls.default_cameras)
        cfg = _resolve_config(render_mode, config, kwargs)
        task_cls.check_config(cfg)
        self.config = cfg
        self.render_mode = cfg.render_mode
        modes = list(type(self).metadata["render_modes"])
        if not _has_display():
            modes.remove("human")  # declared only where it can work (env checkers make every declared mode)
        self.metadata = {"render_modes": modes, "render_fps": int(round(cfg.control_hz))}
        self.parts = EnvParts.of(cfg)
        """The config resolved once (`safflower_env.env_parts.EnvParts`: rig, plant, control, sensing)."""
        self.frame_skip = cfg.frame_skip
        self.physics_timestep = self.parts.control.physics_timestep_s
        coarse = cfg.plant_contact == "sensed" and cfg.controller == "site"
        top = _MAX_COARSE_TIMESTEP if coarse else _MAX_TIMESTEP
        if not _MIN_TIMESTEP <= self.physics_timestep <= top * (1 + 1e-9):
            raise ValueError(
                f"control_hz={cfg.control_hz} with frame_skip={cfg.frame_skip} gives a physics timestep of "
                f"{self.physics_timestep:.5f} s; valid: [{_MIN_TIMESTEP}, {top:.5f}] s "
                "(change frame_skip so that 1 / (control_hz * frame_skip) lies in that range; up to "
                f"{_MAX_COARSE_TIMESTEP:.5f} s only with plant_contact='sensed' and controller='site')"
            )
        self.robot = robot
        """The arm's `RobotDescription` (`robot=`; the scenes, the arm bindings, the state layout, the tasks
        and the scripted policies are given this one)."""
        self.sensors = EnvSensors(cfg, keep_renderers=task_cls.keep_renderers)
        """Sensor cameras, depth noise and perception (`safflower_env.sensing.EnvSensors`)."""
        self.task = task_cls(TaskContext(cfg, self.robot, self.sensors, self.parts), **task_kwargs)
        """The task (`safflower_env.tasks`: `ReachTask` or `HarvestTask`): target, its part of the action,
        after-physics hooks, reward, termination and info."""
        self.n_arm = self.robot.n_joints
        self.layout = ObsLayout.for_robot(robot, task_cls.state_terms)
        """The state-vector layout (`safflower_env.observation.ObsLayout`, with the task's entries)."""
        self.state_dim = self.layout.size
        n_ctrl = 3 if cfg.control == "ee_delta" else self.n_arm
        n_act = n_ctrl + task_cls.extra_action_dims
        self.action_space = _BoundedBox(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self.images = (
            ImageSpec.from_config(
                cfg.obs_mode, self.parts.rig, cfg.image_width, cfg.image_height, cfg.depth_dtype
            )
            if cfg.obs_mode in IMAGE_OBS_MODES
            else None
        )
        """The image observations' `ImageSpec` (None outside the "rgb", "depth" and "rgbd" modes)."""
        self.observation_space = observation_space(
            cfg.obs_mode, self.layout, cfg.pointcloud_points, self.images
        )
        self._scene_overrides = dict(task_cls.scene_overrides)
        self._init_runtime(cfg, n_ctrl, n_act)

    def _init_runtime(self, cfg: EnvConfig, n_ctrl: int, n_act: int) -> None:
        """Per-step constants of the (frozen) config and the task, bound once so that `step` does no
        attribute chains, and the state of the loop between steps."""
        task = self.task
        self._ee = cfg.control == "ee_delta"
        self._wind_on = cfg.wind
        self._pc = cfg.obs_mode == "pointcloud"
        self._img = cfg.obs_mode in IMAGE_OBS_MODES
        self._every_k = cfg.pointcloud_every_k
        self._obs_state = cfg.obs_mode == "state"
        self._ee_step = cfg.max_ee_step_m
        self._act_shape = (n_act,)
        names = ("TCP translation x, y, z",) if self._ee else ("joint target increments",)
        self._act_doc = f" ({', '.join(names + type(task).action_names)})"
        self._n_ctrl = n_ctrl
        self._n_task_act = n_act - n_ctrl
        self._task_action = task.apply_action
        self._after_physics = task.after_physics if task.needs_after_physics else None
        self._tcp_slice = self.layout.tcp
        self._observer = StateObserver(self.layout, task.fill_state if self.layout.extra else None)
        self._build_stats = BuildStats()
        self._bank: dict[int, BankEntry] = {}
        self._entry: BankEntry | None = None
        self._render_cache: Any = None
        """The `render()` renderer (`RendererCache(sensor=False)`, one scene at a time)."""
        self._viewer: Any = None
        self._viewer_model: Any = None
        self._q_cmd = np.zeros(self.n_arm)
        self._p_des = np.zeros(3)
        self._hold_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._cloud = np.zeros((cfg.pointcloud_points, 6), dtype=np.float32)
        self._frames: dict[str, np.ndarray] = {}
        self._steps = 0
        self._wind_force = np.zeros((0, 3))
        self._sense: Any = None
        """`plant_contact="sensed"`: the bound entry's sensing pass (`SensingMasks.collide`), else None."""
        self._site: Any = None
        """`controller="site"`: the bound entry's `SiteController`, else None."""
        self._tcp_v = np.zeros(3)
        self._site_ctrl: Any = None

    # The episode's target, held by the task (read-only views for tests, benches and tools).
    @property
    def last_perception(self) -> Any:
        """After a perception reset: its `perception.pipeline.Perception` (the cleaned cloud `points` (M, 6),
        `labels` (M,), `picks`, `seconds`, `view_points`), None before or when the cloud was too small."""
        return self.task.last_perception

    @property
    def _target(self) -> np.ndarray:
        return self.task.target

    @property
    def _axis(self) -> np.ndarray:
        return self.task.axis

    @property
    def _true_point(self) -> np.ndarray:
        return self.task.true_point

    # ------------------------------------------------------------------ bank
    def bank_entry(self, index: int) -> BankEntry:
        """The bank entry `index` (built on first use)."""
        index = _check_index("bank index", index)
        if not 0 <= index < self.config.plant_bank_size:
            raise ValueError(
                f"bank index {index} is out of range; valid: 0..{self.config.plant_bank_size - 1}"
            )
        entry = self._bank.get(index)
        if entry is None:
            entry = build_entry(self.parts, self.robot, index, self._build_stats, self._scene_overrides)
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
        skipped, skipped_kin = self._build_stats.skipped_harvestable, self._build_stats.skipped_kinematic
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
            cand = self.task.requested_head(entry, head)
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

    def _start_episode(
        self, entry: BankEntry, wanted: ReachableHead | None, timing: dict[str, float]
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the robot in `entry`, let the task choose the target, make the episode current."""
        q_cmd, p_des = self._reset_robot(entry)
        task = self.task
        task.initialize_episode(entry, wanted, self.np_random, timing)
        self._hold_quat = task.hold_quat
        self._q_cmd, self._p_des = q_cmd, p_des
        self._steps = 0
        self._wind_force = np.zeros((len(entry.wind_bodies), 3))
        self._entry = entry
        try:
            self._bind_observer(entry)
            if self._site is not None:
                self._site.hold(self._site_ctrl, self._hold_quat, p_des)
            if self._pc:
                t = time.perf_counter()
                self._cloud = self.sensors.observe_cloud(entry, self.np_random, reuse=True)
                timing["pointcloud"] = time.perf_counter() - t
            if self._img:
                t = time.perf_counter()
                self._frames = self.sensors.observe_images(entry, self.images)
                timing["images"] = time.perf_counter() - t
        except BaseException:
            self._entry = None
            raise
        state, dist, true_dist = self._observer.read()
        info = task.reset_info(dist, true_dist)
        info["reset_time_s"] = timing
        if self.render_mode == "human":
            self.render()
        return self._wrap_obs(state), info

    def _reset_robot(self, entry: BankEntry) -> tuple[np.ndarray, np.ndarray]:
        """Physics to the home keyframe plus uniform joint noise (servos on it); (joint targets, TCP).

        The poses only (`mj_kinematics`, `mj_comPos`, `mj_camlight`: bodies, geoms, sites, cameras and
        lights, what the reset's observation, target and sensors read), not a whole `mj_forward`: the first
        `mj_step` runs its own forward pass from qpos, qvel and ctrl, so the episode is the same to the bit
        (~9 us less per reset)."""
        m, d, arm = entry.model, entry.data, entry.arm
        if arm.key_id >= 0:
            mujoco.mj_resetDataKeyframe(m, d, arm.key_id)
        else:
            mujoco.mj_resetData(m, d)
        n = self.config.init_qpos_noise_rad
        q = arm.ctrl.clip(arm.home_q + self.np_random.uniform(-n, n, size=self.n_arm))
        d.qpos[arm.qadr] = q
        d.ctrl[arm.act] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_camlight(m, d)
        return q.copy(), d.site_xpos[arm.tcp_site].copy()

    def _bind_observer(self, entry: BankEntry) -> None:
        """Point the step loop at `entry`'s live views and the task's current target."""
        _, qpos, qvel, tcp, tcp_mat, self._ctrl_v, self._bad_warn_v = entry.live_views()
        self._tcp_v, self._site = tcp, entry.site_control
        self._site_ctrl = None if self._site is None else entry.data.ctrl[self._site.act]
        masks = entry.scene.sensing_masks
        self._sense = None if masks is None else masks.collide
        task = self.task
        self._observer.bind(qpos, qvel, tcp, tcp_mat, task.target, task.axis, task.true_point)

    # ------------------------------------------------------------------ perception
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

        entry = self.bank_entry(bank_index)
        rng = np.random.default_rng(0) if rng is None else rng
        cloud = self.sensors.sense(entry, rng, reuse=True)
        if len(cloud.points) < MIN_CLOUD_POINTS:
            none = np.zeros(0, np.int64)
            msg = f"the sensor cloud has only {len(cloud.points)} plant points"
            return Perception(np.zeros((0, 6), np.float32), none, none, [], failure=msg)
        return self.sensors.perceive(entry, cloud, rng, true_labels=true_labels)

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """One control step: controller (and the task's part of the action) -> physics (`frame_skip` steps)
        -> the task's after-physics hook -> sensors -> the task's reward, termination and info.

        NaN/inf actions raise ValueError."""
        entry = self._entry
        if entry is None:
            raise RuntimeError(_NO_EPISODE)
        self._control(entry, action)
        # Physics: wind, `frame_skip` steps, the instability check (truncates, never raises).
        if self._wind_on:
            self._apply_wind(entry)
        m, d = entry.model, entry.data
        mujoco.mj_step(m, d, entry.frame_skip)
        self._steps += 1
        unstable = False
        bad = self._bad_warn_v  # live view of MuJoCo's bad qpos/qvel/qacc warning counters
        if bad[0] or bad[1] or bad[2]:
            unstable = self._recover(entry)
        sense = self._sense  # plant_contact="sensed": the arm-plant contacts, once (`Scene.sense_contacts`)
        if sense is not None:
            sense(m, d)
        # The task after the physics (a cut, re-perception, a target that follows its swaying head).
        after = self._after_physics
        if after is not None and after(entry, self.np_random):
            task = self.task
            self._hold_quat = task.hold_quat
            if self._site is not None:
                self._site.hold(self._site_ctrl, self._hold_quat, self._p_des)
            self._observer.retarget(task.target, task.axis, task.true_point)
        # Sensors: the point-cloud or image observation every k steps.
        if self._pc and self._steps % self._every_k == 0:
            self._cloud = self.sensors.observe_cloud(entry, self.np_random)
        elif self._img and self._steps % self._every_k == 0:
            self._frames = self.sensors.observe_images(entry, self.images)
        contacts = self._contacts(entry) if d.ncon else NO_CONTACTS.copy()
        # Task: the whole reward, termination and info from the observed distances and the contacts.
        state, dist, true_dist = self._observer.read()
        reward, terminated, info = self.task.evaluate(dist, true_dist, contacts, unstable)
        if self.render_mode == "human":
            self.render()
        if self._obs_state:
            return state, reward, terminated, unstable, info
        return self._wrap_obs(state), reward, terminated, unstable, info

    def _control(self, entry: BankEntry, action: Any) -> None:
        """Validate and clip the action, hand the task its part, run the controller, write the servo
        targets."""
        if type(action) is np.ndarray and action.dtype.kind == "f":
            a = action  # float32/float64 arrays: the Python floats below are the exact float64 values
        else:
            if np.iscomplexobj(action):
                raise ValueError(f"action {action!r} is complex; give real numbers in [-1, 1]")
            a = np.asarray(action, dtype=np.float64)
        if a.shape != self._act_shape:
            raise ValueError(f"action has shape {a.shape}; expected {self._act_shape}{self._act_doc}")
        vals = a.tolist()
        if not math.isfinite(sum(vals)) and not all(map(math.isfinite, vals)):
            raise ValueError(f"action contains NaN or inf: {vals}; the policy output is invalid")
        if min(vals) < -1.0 or max(vals) > 1.0:
            vals = [-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in vals]
        if self._n_task_act:
            n = self._n_ctrl
            self._task_action(vals[n:])
            vals = vals[:n]
        if self._site is not None:  # controller="site": the TCP servos' setpoint, no IK
            self._p_des = self._site.track_step(
                self._site_ctrl, self._tcp_v, self._p_des, vals, self._ee_step
            )
            return
        if self._ee:
            # The same float64 operations as `a * step_m + p_des` elementwise, on Python floats.
            s = self._ee_step
            vx, vy, vz = vals
            px, py, pz = self._p_des.tolist()
            target = np.array((vx * s + px, vy * s + py, vz * s + pz))
            self._q_cmd, self._p_des = entry.arm.ctrl.track_step(self._q_cmd, target, self._hold_quat, s)
        else:
            self._q_cmd = entry.arm.ctrl.clip(self._q_cmd + np.array(vals) * self.config.max_joint_step_rad)
        self._ctrl_v[:] = self._q_cmd

    def _recover(self, entry: BankEntry) -> bool:
        """After a MuJoCo instability warning: log, reset the physics to the home pose, report True."""
        logger.warning(
            "SafflowerPick: MuJoCo became unstable at step %d; truncating the episode", self._steps
        )
        m, d, arm = entry.model, entry.data, entry.arm
        mujoco.mj_resetDataKeyframe(m, d, arm.key_id)
        mujoco.mj_forward(m, d)
        self._q_cmd = d.qpos[arm.qadr].copy()
        self._p_des = d.site_xpos[arm.tcp_site].copy()
        if self._site is not None:
            self._site.hold(self._site_ctrl, self._hold_quat, self._p_des)
        return True

    def _apply_wind(self, entry: BankEntry) -> None:
        cfg = self.config
        dt = 1.0 / cfg.control_hz
        a = math.exp(-dt / cfg.wind_tau_s)
        noise = self.np_random.standard_normal(self._wind_force.shape)
        self._wind_force = a * self._wind_force + cfg.wind_force_n * math.sqrt(1.0 - a * a) * noise
        entry.data.xfrc_applied[entry.wind_bodies, :3] = self._wind_force

    def _contacts(self, entry: BankEntry) -> dict[str, int]:
        """Arm contacts per plant organ at the end of the step (counts of contact points); `target_filament`:
        those on the target head's own florets (the rest of the filament ones brush neighbouring heads).

        Counted with numpy: a loop over `data.contact.geom.tolist()` with Python-list lookup tables was ~5 us
        faster per step, but under pytest the process's memory grew by ~35 MiB per 150k steps with it
        (`tests/test_soak.py`), and not with this. `data.contact` holds exactly `ncon` contacts; the pair
        keys `g1 * ngeom + g2` come from one product with `entry.pair_key` (~1.3 us less than the slices)."""
        geom = entry.data.contact.geom
        organ = entry.contact_organ[geom @ entry.pair_key]
        counts = np.bincount(organ, minlength=5).tolist()
        target_fil = 0
        if counts[FILAMENT + 1]:  # which of them touch the target head's own florets (the rest: neighbours)
            g = geom[organ == FILAMENT + 1]
            plant_g = np.where(entry.arm.geoms[g[:, 0]], g[:, 1], g[:, 0])
            sc = entry.scene
            own = (sc.geom_head[plant_g] == self.task.cand.head) & (sc.geom_plant[plant_g] == TARGET_PLANT)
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
        return self._observer.read()

    def _wrap_obs(self, state: np.ndarray) -> Any:
        mode = self.config.obs_mode
        if mode == "state":
            return state
        if mode == "goal":
            return {
                "observation": state,
                "achieved_goal": state[self._tcp_slice].copy(),
                "desired_goal": self.task.target.copy(),
            }
        if self._img:
            return {"state": state, **{k: v.copy() for k, v in self._frames.items()}}
        return {"state": state, "pointcloud": self._cloud.copy()}

    # ------------------------------------------------------------------ goal-env API
    @property
    def compute_reward(self) -> Any:
        """The goal-env reward function (`ReachTask.compute_reward`); defined in `obs_mode="goal"` only.

        Tools detect goal envs by this attribute (SB3's checker and HER), so the other observation modes do
        not have it: `hasattr(env.unwrapped, "compute_reward")` is False there. It reproduces the step
        reward bit for bit from the goals and `info` (vectorised over a batch of goals and an array of
        infos; infos without `reward_terms`, like SB3 HER's placeholders, count as no contact).
        """
        if self.config.obs_mode != "goal":
            raise AttributeError(
                f"compute_reward is defined for obs_mode='goal' only (this env has obs_mode="
                f"{self.config.obs_mode!r})"
            )
        return self.task.compute_reward

    def compute_terminated(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray | bool:
        """Whether the goals count as terminal (success with `terminate_on_success`)."""
        return self.task.compute_terminated(achieved_goal, desired_goal, info)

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
        if self.render_mode == "human":
            self._render_human(entry)
            return None
        cam = mujoco.mj_name2id(entry.model, mujoco.mjtObj.mjOBJ_CAMERA, names.RENDER_CAMERA)
        if self._render_cache is None:
            self._render_cache = RendererCache(max_size=1, sensor=False)
        renderer = self._render_cache.get(entry.model, self.config.render_width, self.config.render_height)
        depth = self.render_mode == "depth_array"
        if depth:
            renderer.enable_depth_rendering()
        renderer.update_scene(entry.data, camera=cam if cam >= 0 else -1)
        out = renderer.render()
        return out.astype(np.float32) if depth else out

    def _render_human(self, entry: BankEntry) -> None:
        if self._viewer is not None and self._viewer_model is not entry.model:
            self._viewer.close()  # a new bank scene: the viewer shows one model
            self._viewer = None
        if self._viewer is None:
            from mujoco import viewer as mj_viewer  # optional: MuJoCo's GLFW viewer, render_mode 'human' only

            self._viewer = mj_viewer.launch_passive(entry.model, entry.data)
            self._viewer_model = entry.model
        self._viewer.sync()

    def close(self) -> None:
        """Release the renderers, the viewer and the scene bank; safe to call more than once."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self.sensors.close(scenes=True)
        if self._render_cache is not None:
            self._render_cache.close()
        self._render_cache = None
        self._bank.clear()
        self._entry = self.task.cand = self.task.last_perception = None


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
