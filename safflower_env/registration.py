"""Gymnasium registration of SafflowerPick environments (one `register` per version).

Both ids are the one env class, `safflower_env.env:SafflowerPickEnv`; a task is a registration keyword
(`task="harvest"`, resolved through `safflower_env.tasks.TASKS`), as Gymnasium-Robotics' Fetch variants are.
Gymnasium's passive env checker is off (`disable_env_checker=True`): the env passes the full
`gymnasium.utils.env_checker.check_env` in its tests, and the passive wrapper breaks after a failed first
reset (its first step then fails inside the checker with "cannot unpack non-iterable NoneType", upstream,
also for CartPole). `gym.make(..., disable_env_checker=False)` turns it back on; after a failed first reset
such an env must be made again.
"""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "SafflowerPick-v0"
MAX_EPISODE_STEPS = 100
"""100 control steps at 20 Hz = 5 s of simulated time."""
HARVEST_ENV_ID = "SafflowerHarvest-v0"
HARVEST_MAX_EPISODE_STEPS = 600
"""600 control steps at 20 Hz = 30 s of simulated time for one plant (the bank's plants have 2-6
harvestable heads; the scripted harvester takes about 2.4 s per head)."""
TASK_ENV_IDS = {"reach": ENV_ID, "harvest": HARVEST_ENV_ID}
"""The env id of each task name (`safflower_env.tasks.TASKS`)."""
MAX_STEPS = {"reach": MAX_EPISODE_STEPS, "harvest": HARVEST_MAX_EPISODE_STEPS}
"""The registered time limit of each task's env, control steps."""
ENTRY_POINT = "safflower_env.env:SafflowerPickEnv"


def register_envs() -> None:
    """Register `SafflowerPick-v0` and `SafflowerHarvest-v0` once (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point=ENTRY_POINT,
            max_episode_steps=MAX_EPISODE_STEPS,
            disable_env_checker=True,
        )
    if HARVEST_ENV_ID not in gym.registry:
        gym.register(
            id=HARVEST_ENV_ID,
            entry_point=ENTRY_POINT,
            max_episode_steps=HARVEST_MAX_EPISODE_STEPS,
            disable_env_checker=True,
            kwargs={"task": "harvest"},
        )
