"""Gymnasium wrappers for SafflowerPick envs.

`SuccessRadiusCurriculum` is the success-radius curriculum that makes the sparse 5 mm goal task learnable
with hindsight experience replay (HER) in one line, for any algorithm::

    env = SuccessRadiusCurriculum(gym.make("SafflowerPick-v0", obs_mode="goal", target_source="oracle",
                                           reward_type="sparse"))

Why: with the env's 5 mm success radius, the goals HER relabels from early, nearly random motion are rarely
within reach of the TCP, so the sparse reward is -1 almost everywhere: SAC + HER with SB3's defaults
succeeded in 0 of 50 evaluation episodes after 60 000 steps (issue 13). Counting a goal as reached within
a wider radius first (5 cm) and shrinking it to the env's own tolerance lets the critic learn "closer is
better" before it has to learn the last millimetres.
`agents/train.py` (`safflower train-agent`) uses this same wrapper.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym

from safflower_env.tasks.reach import ReachReward, goal_distance

__all__ = ["DEFAULT_ANNEAL_STEPS", "DEFAULT_START_RADIUS_M", "SuccessRadiusCurriculum", "curriculum_radius"]

DEFAULT_START_RADIUS_M = 0.05
"""Start of the curriculum, metres: 10x the env's default 5 mm tolerance (the recipe of `safflower
train-agent`, 90 % evaluation success at 35 000 steps with it, 0 % at 20 000 without it)."""
SCHEDULES = ("steps", "success")
"""How the radius shrinks: with the step count, or with the episodes' success at the current radius."""
DEFAULT_ANNEAL_STEPS = 25_000
"""Env steps (of the wrapped env) over which the radius shrinks to the env's tolerance."""


def curriculum_radius(step: float, start_m: float, end_m: float, anneal_steps: float) -> float:
    """The success radius after `step` env steps, metres: geometric from `start_m` to `end_m`.

    `start_m * (end_m / start_m) ** min(1, step / anneal_steps)`: each step shrinks the radius by the same
    factor, so the time spent between 5 and 2.5 cm equals the time between 1 and 0.5 cm; from
    `anneal_steps` on it stays at `end_m`.

    Args:
        step: env steps taken so far, >= 0.
        start_m: radius at step 0, metres, > 0.
        end_m: final radius, metres, > 0.
        anneal_steps: steps to reach `end_m`; values below 1 count as 1.
    """
    frac = min(1.0, max(0.0, float(step)) / max(1.0, float(anneal_steps)))
    return float(start_m) * (float(end_m) / float(start_m)) ** frac


def _positive(name: str, value: Any, *, integer: bool = False) -> None:
    kind = int if integer else (int, float)
    bad_type = isinstance(value, bool) or not isinstance(value, kind)
    if bad_type or not math.isfinite(value) or (value < 0 if integer else value <= 0):
        what = "an integer >= 0" if integer else "a positive number"
        raise ValueError(f"SuccessRadiusCurriculum: {name}={value!r} is invalid; it must be {what}")


class SuccessRadiusCurriculum(gym.Wrapper):
    """Sparse goal reward with a success radius that shrinks from `start_m` to the env's tolerance.

    The step reward and `compute_reward(achieved_goal, desired_goal, info)` (what HER relabels with) both
    return `-(|achieved - desired| > radius)`, so the goal-env invariant `reward == compute_reward(...)`
    holds at every radius. The radius follows `curriculum_radius` over the wrapper's own step count
    (`num_steps`: every `step()` call, across episodes; a step's reward uses the radius after counting it).
    Observations, termination and `info` stay the wrapped env's: `info["is_success"]`, the episode end on
    success and every evaluation keep the env's own tolerance. Wrap the training env only (evaluate on a
    plain env).

    Works on any goal-observation env whose `unwrapped.config` has `reward_type="sparse"` and a `tolerance`
    (`SafflowerPick-v0` with `obs_mode="goal", reward_type="sparse"`); for another goal env pass `end_m`.

    Args:
        env: a goal-observation env (dict with `achieved_goal` and `desired_goal`, a `compute_reward`).
        start_m: radius at step 0, metres; must exceed `end_m` (default 0.05).
        anneal_steps: steps of this env over which the radius shrinks (default 25 000). With `n` vectorised
            envs each counts its own steps: pass `total_anneal_steps // n`.
        end_m: final radius, metres; None (default) reads the env's `tolerance`.
        start_step: steps already taken, e.g. when resuming a run (default 0).
        schedule: "steps" (default): the radius follows `curriculum_radius` over the step count;
            "success": it shrinks by `shrink` each time `gate` of the last `window` episodes ended within the
            current radius (final TCP-goal distance), so a slower learner keeps the wide radius longer.
        gate, window, shrink: the "success" schedule's settings (0 < gate <= 1, window >= 1,
            0 < shrink < 1).

    Raises:
        ValueError: for a non-goal env, a dense reward, or bad radii / step counts (one line each).
    """

    def __init__(
        self,
        env: gym.Env,
        start_m: float = DEFAULT_START_RADIUS_M,
        anneal_steps: int = DEFAULT_ANNEAL_STEPS,
        end_m: float | None = None,
        start_step: int = 0,
        schedule: str = "steps",
        gate: float = 0.6,
        window: int = 20,
        shrink: float = 0.8,
    ):
        super().__init__(env)
        space = env.observation_space
        goal_keys = {"achieved_goal", "desired_goal"}
        if not isinstance(space, gym.spaces.Dict) or not goal_keys <= set(space.spaces):
            raise ValueError(
                "SuccessRadiusCurriculum needs a goal-observation env (a dict with achieved_goal and "
                "desired_goal): make it with obs_mode='goal'"
            )
        config = getattr(env.unwrapped, "config", None)
        reward_type = getattr(config, "reward_type", None)
        if reward_type is not None and reward_type != "sparse":
            raise ValueError(
                f"SuccessRadiusCurriculum shapes the sparse reward; the env has reward_type={reward_type!r}: "
                "make it with reward_type='sparse'"
            )
        if end_m is None:
            end_m = getattr(config, "tolerance", None)
            if end_m is None:
                raise ValueError("SuccessRadiusCurriculum: the env has no config.tolerance; pass end_m")
        _positive("start_m", start_m)
        _positive("end_m", end_m)
        _positive("anneal_steps", anneal_steps, integer=True)
        _positive("start_step", start_step, integer=True)
        if not float(start_m) > float(end_m):
            raise ValueError(
                f"SuccessRadiusCurriculum: start_m={start_m!r} must exceed the final radius end_m={end_m!r}"
            )
        if schedule not in SCHEDULES:
            raise ValueError(f"SuccessRadiusCurriculum: schedule={schedule!r}; valid: {', '.join(SCHEDULES)}")
        bad_window = isinstance(window, bool) or not isinstance(window, int) or window < 1
        if not (0 < float(gate) <= 1 and 0 < float(shrink) < 1) or bad_window:
            raise ValueError(
                f"SuccessRadiusCurriculum: gate={gate!r} must be in (0, 1], shrink={shrink!r} in (0, 1), "
                f"window={window!r} an integer >= 1"
            )
        self.schedule = schedule
        self.gate, self.window, self.shrink = float(gate), int(window), float(shrink)
        self._outcomes: list[bool] = []
        self._gated_m = float(start_m)
        self._extra = getattr(getattr(env.unwrapped, "task", None), "extra_reward", None)
        self.start_m = float(start_m)
        self.end_m = float(end_m)
        self.anneal_steps = int(anneal_steps)
        self.num_steps = int(start_step)

    @property
    def radius(self) -> float:
        """The current success radius of the reward, metres."""
        if self.schedule == "success":
            return self._gated_m
        return curriculum_radius(self.num_steps, self.start_m, self.end_m, self.anneal_steps)

    def set_num_steps(self, num_steps: int) -> None:
        """Set the step count the radius follows (a trainer's own count; `VecEnv.env_method` reaches it)."""
        _positive("num_steps", num_steps, integer=True)
        self.num_steps = int(num_steps)

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Sparse reward of (batches of) goals at the current radius: (..., 3), (..., 3) -> (...) float64.

        0 within `radius` of the desired goal, else -1 (a Python float for single goals), plus the task's
        terms that do not depend on the goals, from `info` (`SafflowerHarvest-v0`'s cut terms; none for the
        reach task).
        """
        reward = ReachReward(dense=False, tolerance=self.radius)(achieved_goal, desired_goal, info)
        if self._extra is None:
            return reward
        return reward + self._extra(info, goal_distance(achieved_goal, desired_goal).shape)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env; the reward is the sparse reward at the radius of this step."""
        obs, _, terminated, truncated, info = self.env.step(action)
        self.num_steps += 1  # before the reward, so that compute_reward right after the step agrees with it
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        if self.schedule == "success" and (terminated or truncated):
            self._episode_end(float(goal_distance(obs["achieved_goal"], obs["desired_goal"])))
        return obs, float(reward), terminated, truncated, info

    def _episode_end(self, distance_m: float) -> None:
        """The "success" schedule: count the episode, shrink the radius once the gate is passed."""
        self._outcomes.append(distance_m <= self._gated_m)
        self._outcomes = self._outcomes[-self.window :]
        if len(self._outcomes) == self.window and sum(self._outcomes) >= self.gate * self.window:
            self._gated_m = max(self.end_m, self._gated_m * self.shrink)
            self._outcomes = []
