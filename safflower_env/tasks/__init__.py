"""Tasks of the SafflowerPick env loop: `Task` (the interface) and `ReachTask` (SafflowerPick-v0).

`TASKS` maps a task name to its class (the env's task registry).
"""

from __future__ import annotations

from safflower_env.tasks.base import Task
from safflower_env.tasks.reach import ReachReward, ReachTask, goal_distance

TASKS: dict[str, type[Task]] = {ReachTask.name: ReachTask}

__all__ = ["TASKS", "ReachReward", "ReachTask", "Task", "goal_distance"]
