"""The task interface of the SafflowerPick env loop (controller -> physics -> sensors -> task).

A task owns what makes an episode a task, as ManiSkill3's `_initialize_episode` / `evaluate` /
`compute_dense_reward` and dm_control's `Task` do: the episode's target (initialisation), the task's part of
the action, what happens after the physics (a cut, re-perception, a target that follows its head), the
whole reward and info, and termination. The env (`safflower_env.env.SafflowerPickEnv`) owns the one step
loop: the scene bank, the robot's controller, the physics and the sensors; it calls the task's hooks and
never patches what they return. A task never sees the env: it is built from a `TaskContext` (config, robot,
sensors) and gets the episode's random generator and bank entry per call.

A task declares what it needs of the loop as class attributes: `extra_action_dims` (action entries after
the controller's, validated by the loop like the rest: shape, NaN / inf), `scene_overrides` (fields of
`safflower_env.scene.SceneConfig`), `default_cameras` (the sensor rig unless `cameras` is given),
`keep_renderers` (the sensor renderers stay alive: it senses during episodes) and `state_terms` (its own
state-vector entries, filled by `fill_state`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from safflower_env.bank import BankEntry, ReachableHead
from safflower_env.env_config import EnvConfig
from safflower_env.env_parts import EnvParts
from safflower_env.observation import StateTerm
from safflower_env.robot import RobotDescription
from safflower_env.sensing import EnvSensors

if TYPE_CHECKING:  # annotations only: perception is imported where it runs (the env's sensors)
    from perception.pipeline import Perception

__all__ = ["Task", "TaskContext"]


@dataclass(frozen=True)
class TaskContext:
    """What a task is built from: the env's validated config, its robot, its sensors and the config's parts.

    Attributes:
        config: the env config.
        robot: the arm's description (cutter geometry, flange body).
        sensors: the env's sensor cameras and perception (`safflower_env.sensing.EnvSensors`).
        parts: the config resolved once (`safflower_env.env_parts.EnvParts`: the plant source, ...).
    """

    config: EnvConfig
    robot: RobotDescription
    sensors: EnvSensors
    parts: EnvParts


class Task:
    """Base class of a SafflowerPick task (the hooks the env's loop calls).

    Episode state every task keeps (the loop reads it): `target` (3,) the picking point the TCP is sent to,
    metres; `axis` (3,) its unit head axis; `true_point` (3,) the scored head's true picking point; `cand`
    (the scored `ReachableHead`); `hold_quat` (4,) the TCP orientation `ee_delta` holds; `last_perception`.

    Args:
        context: config, robot and sensors.
    """

    name: ClassVar[str] = ""
    extra_action_dims: ClassVar[int] = 0
    """Action entries after the controller's (`apply_action` gets them, validated and clipped)."""
    action_names: ClassVar[tuple[str, ...]] = ()
    """Names of those entries (error messages)."""
    scene_overrides: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    """`SceneConfig` fields the task's scenes need (the harvest task's `detachable_tufts`)."""
    default_cameras: ClassVar[str | None] = None
    """The sensor-rig preset unless `cameras` is given (None: `EnvConfig`'s default)."""
    keep_renderers: ClassVar[bool] = False
    """Keep the sensor renderers alive (the task senses during episodes)."""
    state_terms: ClassVar[tuple[StateTerm, ...]] = ()
    """The task's own state-vector entries, after the reach entries (`fill_state` writes them)."""

    def __init__(self, context: TaskContext) -> None:
        self.config = context.config
        self.robot = context.robot
        self.sensors = context.sensors
        self.parts = context.parts
        self.target = np.zeros(3)
        self.axis = np.array([0.0, 0.0, 1.0])
        self.true_point = np.zeros(3)
        self.cand: ReachableHead | None = None
        self.hold_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.last_perception: Perception | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def split_kwargs(cls, kwargs: dict[str, Any]) -> tuple[dict[str, object], dict[str, Any]]:
        """(the task's own constructor keywords taken from the env's keyword arguments, the rest)."""
        return {}, dict(kwargs)

    @classmethod
    def check_config(cls, config: EnvConfig) -> None:
        """Raise ValueError when the task cannot run with `config` (the default accepts every config)."""

    @property
    def needs_after_physics(self) -> bool:
        """Whether the loop calls `after_physics` (looked up once, at construction of the loop)."""
        return False

    # ------------------------------------------------------------------ hooks
    def initialize_episode(
        self, entry: BankEntry, wanted: ReachableHead | None, rng: np.random.Generator,
        timing: dict[str, float],
    ) -> None:  # fmt: skip
        """Start an episode in bank entry `entry` (after the env reset the physics): choose the target,
        drawing from `rng`; `wanted` is a requested head (`reset(options={"head": i})`) or None; stage
        seconds go into `timing`."""
        raise NotImplementedError

    def reset_info(self, dist: float, true_dist: float) -> dict[str, Any]:
        """The reset's info from the TCP-target and TCP-true-point distances, metres."""
        raise NotImplementedError

    def apply_action(self, action: list[float]) -> None:
        """The task's part of a step's action (`extra_action_dims` floats in [-1, 1], validated), before the
        physics."""

    def after_physics(self, entry: BankEntry, rng: np.random.Generator) -> bool:
        """After the physics of a step (only when `needs_after_physics`): True when the target (or the held
        orientation) changed, so that the loop re-binds the observation to it."""
        return False

    def fill_state(self, out: np.ndarray, tcp: np.ndarray, tcp_mat: np.ndarray) -> None:
        """Write the task's `state_terms` into `out` (a view, unclipped) from the TCP position (3,) and
        rotation matrix (9,) row-major (a `safflower_env.observation.StateFill`)."""
        raise NotImplementedError

    def evaluate(
        self, dist: float, true_dist: float, contacts: dict[str, int], unstable: bool
    ) -> tuple[float, bool, dict[str, Any]]:
        """(reward, terminated, info) of a control step from the task's distances and the step's arm
        contacts: the whole reward and info (the loop adds nothing)."""
        raise NotImplementedError

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """The goal-env reward of (batches of) goals; equals the step reward for the step's goals and info."""
        raise NotImplementedError

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """Whether (batches of) goals count as terminal."""
        raise NotImplementedError
