"""`SafflowerHarvestEnv`: the name under which `SafflowerHarvest-v0` was importable, kept as a thin alias.

`SafflowerHarvest-v0` is the one env class (`safflower_env.env.SafflowerPickEnv`) with `task="harvest"`
(`safflower_env.tasks.harvest.HarvestTask`); `gym.make("SafflowerHarvest-v0", ...)` is the way to make it.
This alias has no loop of its own.
"""

from __future__ import annotations

from typing import Any

from safflower_env.env import SafflowerPickEnv
from safflower_env.env_config import EnvConfig
from safflower_env.tasks.harvest import CUT_THRESHOLD, DEFAULT_CAMERAS

__all__ = ["CUT_THRESHOLD", "DEFAULT_CAMERAS", "SafflowerHarvestEnv"]


class SafflowerHarvestEnv(SafflowerPickEnv):
    """`SafflowerPickEnv(task="harvest", ...)` (see `SafflowerPickEnv`'s manual, its harvest task)."""

    def __init__(
        self, render_mode: str | None = None, config: EnvConfig | None = None, task: str = "harvest",
        **kwargs: Any,
    ) -> None:  # fmt: skip
        if task != "harvest":
            raise ValueError(f"SafflowerHarvestEnv is the harvest task; got task={task!r}")
        super().__init__(render_mode=render_mode, config=config, task="harvest", **kwargs)
