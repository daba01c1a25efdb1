"""Tasks of the SafflowerPick env loop: `Task` (the hooks), `TaskContext` (what a task is built from),
`ReachTask` (SafflowerPick-v0) and `HarvestTask` (SafflowerHarvest-v0).

`TASKS` maps a task name to its class: the env's task registry, read by `SafflowerPickEnv(task=...)`
(`SafflowerHarvest-v0` is the registration of the one env class with `task="harvest"`).
"""

from __future__ import annotations

from safflower_env.tasks.base import Task, TaskContext
from safflower_env.tasks.harvest import HarvestConfig, HarvestTask
from safflower_env.tasks.reach import ReachReward, ReachTask, goal_distance

TASKS: dict[str, type[Task]] = {ReachTask.name: ReachTask, HarvestTask.name: HarvestTask}

__all__ = [
    "TASKS",
    "HarvestConfig",
    "HarvestTask",
    "ReachReward",
    "ReachTask",
    "Task",
    "TaskContext",
    "goal_distance",
]
