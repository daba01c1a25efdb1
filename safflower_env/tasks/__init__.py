"""Tasks of the SafflowerPick env loop: `Task` (the interface), `ReachTask` (SafflowerPick-v0) and
`HarvestTask` (SafflowerHarvest-v0).

`TASKS` maps a task name to its class (the env's task registry).
"""

from __future__ import annotations

from safflower_env.tasks.base import Task
from safflower_env.tasks.harvest import HarvestConfig, HarvestTask
from safflower_env.tasks.reach import ReachReward, ReachTask, goal_distance

TASKS: dict[str, type[Task]] = {ReachTask.name: ReachTask, HarvestTask.name: HarvestTask}

__all__ = ["TASKS", "HarvestConfig", "HarvestTask", "ReachReward", "ReachTask", "Task", "goal_distance"]
