"""The task interface of the SafflowerPick env loop (controller -> physics -> sensors -> task).

A task owns what makes an episode a task, as ManiSkill3's `_initialize_episode` / `evaluate` /
`compute_dense_reward` and dm_control's `Task` do: the episode's target (initialisation), the reward terms,
success, and the info dict. The env owns the scene bank, the robot's controller, the physics and the
sensors, and calls the task at reset and after every control step.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from safflower_env.env_config import EnvConfig
from safflower_env.robot import RobotDescription

__all__ = ["Task"]


class Task:
    """Base class of a SafflowerPick task.

    Args:
        config: the env config (validated).
        robot: the robot description of the env's arm.
    """

    name: ClassVar[str] = ""

    def __init__(self, config: EnvConfig, robot: RobotDescription) -> None:
        self.config = config
        self.robot = robot

    def initialize_episode(self, env: Any, entry: Any, wanted: Any, timing: dict[str, float]) -> None:
        """Choose the episode's target in bank entry `entry` (after the env reset the physics), drawing from
        `env.np_random`; `wanted` is a requested head (`reset(options={"head": i})`) or None."""
        raise NotImplementedError

    def evaluate(
        self, dist: float, true_dist: float, contacts: dict[str, int], unstable: bool
    ) -> tuple[float, dict[str, Any]]:
        """(reward, info) of a control step from the task's distances and the step's arm contacts."""
        raise NotImplementedError

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """The goal-env reward of (batches of) goals; equals the step reward for the step's goals and info."""
        raise NotImplementedError
