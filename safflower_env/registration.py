"""Gymnasium registration of SafflowerPick environments (one `register` per version)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "SafflowerPick-v0"
MAX_EPISODE_STEPS = 100
"""100 control steps at 20 Hz = 5 s of simulated time."""


def register_envs() -> None:
    """Register `SafflowerPick-v0` once (idempotent)."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="safflower_env.env:SafflowerPickEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
