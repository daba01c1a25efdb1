"""The reach task of `SafflowerPick-v0`: move the cutting point to a head's picking point without damage.

`ReachTask` owns the episode's target (the oracle's reachable head or a perceived pick chosen without the
truth, `safflower_env.tasks.perception_target`), the reward (`ReachReward`: one definition for the step
reward, `compute_reward` and the training curriculum), success and the info dict (`ReachTask.info`, the one
builder of reset and step infos).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace
from typing import Any

import mujoco
import numpy as np

from safflower_env.bank import BankEntry, ReachableHead, perception_cache_rng
from safflower_env.env_config import EnvConfig
from safflower_env.sensing import MIN_CLOUD_POINTS
from safflower_env.tasks.base import Task, TaskContext
from safflower_env.tasks.perception_target import PerceivedTarget, choose_target

__all__ = ["ORGANS", "TERM_ORDER", "ReachReward", "ReachTask", "goal_distance"]

TERM_ORDER = ("distance", "filament", "stem", "leaf", "success")
"""The reward terms, in the order they are summed."""
ORGANS = ("filament", "fruit_ball", "stem", "leaf", "target_filament")
"""Keys of `info["contacts"]`."""
NO_CONTACTS = dict.fromkeys(ORGANS, 0)  # copied per contact-free step (never handed out)
_NO_TERMS = {"filament": 0.0, "stem": 0.0, "leaf": 0.0}


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis, metres: (..., 3), (..., 3) -> (...) float64.

    Computed as sqrt((dx*dx + dy*dy) + dz*dz), the operation order of the step loop, so that
    `compute_reward` reproduces step rewards bit for bit.
    """
    diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    if diff.shape[-1:] != (3,):
        raise ValueError(f"goals must have a last axis of size 3 (x, y, z metres); got shape {diff.shape}")
    dx, dy, dz = diff[..., 0], diff[..., 1], diff[..., 2]
    return np.sqrt((dx * dx + dy * dy) + dz * dz)


@dataclass(frozen=True)
class ReachReward:
    """The reach task's reward, one definition for scalars (a step) and arrays (batches of goals, HER).

    Dense: `distance + filament + stem + leaf + success`, summed in that order, with `distance =
    -distance_weight * d`, `filament = -filament_penalty` when the arm touches a filament (likewise stem and
    leaf) and `success = success_bonus` when d <= tolerance. Sparse: `-(d > tolerance)` (the other terms 0).

    Attributes:
        dense: dense (True) or sparse (False) reward.
        tolerance: success radius, metres.
        distance_weight, filament_penalty, stem_penalty, leaf_penalty, success_bonus: the dense weights.
    """

    dense: bool
    tolerance: float
    distance_weight: float = 0.0
    filament_penalty: float = 0.0
    stem_penalty: float = 0.0
    leaf_penalty: float = 0.0
    success_bonus: float = 0.0

    def __post_init__(self) -> None:
        # The fields as one tuple: `compute` runs every step and unpacks it in one go.
        consts = (
            bool(self.dense), self.tolerance, self.distance_weight, self.filament_penalty, self.stem_penalty,
            self.leaf_penalty, self.success_bonus,
        )  # fmt: skip
        object.__setattr__(self, "_consts", consts)

    @classmethod
    def from_config(cls, cfg: EnvConfig) -> ReachReward:
        """The reward of an `EnvConfig`: `dense` from its `reward_type`, every other field from the config's
        field of the same name."""
        weights = {f.name: getattr(cfg, f.name) for f in fields(cls) if f.name != "dense"}
        return cls(dense=cfg.reward_type == "dense", **weights)

    def with_tolerance(self, tolerance: float) -> ReachReward:
        """The same reward with another success radius, metres (the training curriculum)."""
        return replace(self, tolerance=float(tolerance))

    def compute(self, dist: Any, filament: Any, stem: Any, leaf: Any) -> tuple[Any, dict[str, Any]]:
        """(reward, its terms by name in `TERM_ORDER`) of TCP-target distances `dist` (metres, a float or an
        array) and contact flags or counts (non-zero where the arm touches a filament / stem / leaf; arrays
        broadcast against `dist`). The one definition of the reward: the step loop calls it on Python floats
        and ints, `__call__` (the goal-env `compute_reward`) on arrays; the same float64 operations either
        way."""
        dense, tol, weight, p_fil, p_stem, p_leaf, bonus = self._consts
        if not dense:
            t_dist = 0.0 - (dist > tol)  # 0.0 or -1.0 (never -0.0)
            terms = {"distance": t_dist, "filament": 0.0, "stem": 0.0, "leaf": 0.0, "success": 0.0}
            return (((t_dist + 0.0) + 0.0) + 0.0) + 0.0, terms
        # `0.0 - penalty * flag` is 0.0 without contact and exactly -penalty with one.
        t_dist = -weight * dist
        t_fil = 0.0 - p_fil * (filament != 0)
        t_stem = 0.0 - p_stem * (stem != 0)
        t_leaf = 0.0 - p_leaf * (leaf != 0)
        t_succ = bonus * (dist <= tol)
        terms = {"distance": t_dist, "filament": t_fil, "stem": t_stem, "leaf": t_leaf, "success": t_succ}
        return (((t_dist + t_fil) + t_stem) + t_leaf) + t_succ, terms

    def __call__(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray | float:
        """Reward of (batches of) goals; equals the step reward for the step's goals and info (HER).

        Args:
            achieved_goal: (..., 3) TCP positions, metres.
            desired_goal: (..., 3) target picking points, metres.
            info: the step's info dict, or an array/list of them (one per goal), for the contact terms
                (infos without `reward_terms`, like SB3 HER's default placeholders, count as no contact;
                build `HerReplayBuffer` with `copy_info_dict=True` to keep the penalties).

        Returns:
            float64 rewards of shape (...) (a Python float for single goals).
        """
        dist = goal_distance(achieved_goal, desired_goal)
        fil, stem, leaf = _contact_flags(info, np.shape(dist)) if self.dense else (0, 0, 0)
        reward = self.compute(dist, fil, stem, leaf)[0]
        return float(reward) if np.ndim(reward) == 0 else np.asarray(reward, dtype=np.float64)


def _contact_flags(info: Any, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Filament/stem/leaf contact flags (a non-zero reward term) of one info dict or an array of them,
    shaped like `shape`. Infos without `reward_terms` count as no contact."""
    if info is None or isinstance(info, dict):
        t = (info or {}).get("reward_terms") or _NO_TERMS
        return tuple(np.full(shape, t[k] != 0.0) for k in ("filament", "stem", "leaf"))  # type: ignore[return-value]
    flat = np.asarray(info, dtype=object).ravel()
    rows = []
    for i in flat:
        t = (i or {}).get("reward_terms") or _NO_TERMS
        rows.append((t["filament"], t["stem"], t["leaf"]))
    arr = np.array(rows, dtype=np.float64).reshape((*shape, 3)) != 0.0
    return arr[..., 0], arr[..., 1], arr[..., 2]


class ReachTask(Task):
    """Reach one harvestable head's picking point (SafflowerPick-v0); see the env docstring.

    Episode state (after `initialize_episode`), beyond `Task`'s: `target_offset` (target - true point),
    `episode_info` (the per-episode info keys), `perception_draw` (the `perception_cache` slot, else None).
    """

    name = "reach"

    def __init__(self, context: TaskContext) -> None:
        super().__init__(context)
        self.reward_fn = ReachReward.from_config(self.config)
        self._stop_on_success = self.config.terminate_on_success
        self.target_offset = np.zeros(3)
        self.episode_info: dict[str, Any] = {}
        self.perception_draw: int | None = None
        """With `perception_cache`: the cached perception slot of the episode's reset, else None."""

    @property
    def needs_after_physics(self) -> bool:
        """With wind the target follows its head after every step's physics."""
        return self.config.wind

    def after_physics(self, entry: BankEntry, rng: np.random.Generator) -> bool:
        """The target follows its swaying head (wind); the target changed."""
        self.follow_head(entry.data)
        return True

    @staticmethod
    def requested_head(entry: BankEntry, head: int | None) -> ReachableHead | None:
        """The candidate for a requested head id (None when none was requested); ValueError if invalid."""
        if head is None:
            return None
        valid = [c.head for c in entry.candidates]
        if head not in valid:
            raise ValueError(
                f"reset option head={head!r} is not a harvestable, reachable head of this scene "
                f"(bank entry {entry.index}); valid heads: {valid}"
            )
        return entry.candidates[valid.index(head)]

    def initialize_episode(
        self, entry: BankEntry, wanted: ReachableHead | None, rng: np.random.Generator,
        timing: dict[str, float],
    ) -> None:  # fmt: skip
        """The target: perception first (its draws from `rng` do not depend on how many true heads are
        reachable), else the oracle's draw among the reachable heads (also the perception fallback)."""
        source, fallback, reason = "oracle", False, None
        perceived: PerceivedTarget | None = None
        if self.config.target_source == "perception":
            perceived, reason, ptime = self._perceive(entry, wanted, rng)
            timing.update(ptime)
            fallback = perceived is None
        if perceived is not None:
            target, axis, hold_quat, cand = perceived.point, perceived.axis, perceived.quat, perceived.scored
            source = "perception"
        else:
            cand = wanted or entry.candidates[int(rng.integers(len(entry.candidates)))]
            target, axis, hold_quat = cand.point.copy(), cand.axis.copy(), cand.hold_quat
        self.cand, self.hold_quat = cand, hold_quat
        self.set_target(target, axis, cand.point)
        self.episode_info = {
            "target_source": source,
            "perception_fallback": fallback,
            "perception_reason": reason,
            "perception_error": float(np.linalg.norm(self.target_offset)),
            "false_pick": False if perceived is None else perceived.false_pick,
            "false_pick_on_non_harvestable": False if perceived is None else perceived.on_non_harvestable,
            "pick_confidence": None if perceived is None else perceived.confidence,
            "head": cand.head,
            "bank_index": entry.index,
            "tool_quat": tuple(self.hold_quat.tolist()),
        }

    def set_target(self, target: np.ndarray, axis: np.ndarray, true_point: np.ndarray) -> None:
        """Store the target (3,), its unit axis and the scored head's true picking point (3,)."""
        self.target = np.array(target, dtype=np.float64)
        self.true_point = np.array(true_point, dtype=np.float64)
        self.target_offset = self.target - self.true_point
        self.axis = np.asarray(axis, dtype=np.float64) / max(float(np.linalg.norm(axis)), 1e-12)

    def follow_head(self, data: mujoco.MjData) -> None:
        """With wind: the target moves with its head (the true point is the head's site, the target keeps
        its offset from it)."""
        sid = self.cand.site_id
        site = data.site_xpos[sid]
        self.set_target(site + self.target_offset, data.site_xmat[sid][2::3], site)

    def _perceive(
        self, entry: BankEntry, wanted: ReachableHead | None, rng: np.random.Generator
    ) -> tuple[PerceivedTarget | None, str | None, dict[str, float]]:
        """Sensing -> `perception.pipeline.perceive` -> a target chosen without the ground truth.

        With `perception_cache=K` the perception is cached slot `perception_draw` (drawn from `rng`) of the
        entry's K, computed on its first draw from its own generator (`perception_cache_rng`); the target
        is then chosen among its picks with `rng`, as for a fresh perception.

        Returns:
            (the chosen target or None, the reason when None, seconds per stage).
        """
        timing: dict[str, float] = {}
        self.last_perception = None
        slots = self.config.perception_cache
        if slots:
            t = time.perf_counter()
            slot = self.perception_draw = int(rng.integers(slots))
            cached = entry.perceptions.get(slot)
            if cached is None:
                slot_rng = perception_cache_rng(self.config.bank_seed, entry.index, slot)
                cached = entry.perceptions[slot] = self._sense_and_perceive(entry, slot_rng, timing)
            else:
                timing["perception_cache"] = time.perf_counter() - t
            seen, reason = cached
            memo = entry.reach_memo.setdefault(slot, {})
        else:
            self.perception_draw = memo = None
            seen, reason = self._sense_and_perceive(entry, rng, timing)
        self.last_perception = seen
        if reason is not None:
            return None, reason, timing
        cfg = self.config
        chosen, reason = choose_target(entry, seen, wanted, rng, self.parts.plant, cfg.tool_orientation, memo)
        return chosen, reason, timing

    def _sense_and_perceive(
        self, entry: BankEntry, rng: np.random.Generator, timing: dict[str, float]
    ) -> tuple[Any, str | None]:
        """(the `Perception` of `entry` at rest, sensed and perceived with `rng`, or None when the cloud is
        too small; the reason when it gives no target), stage seconds into `timing`."""
        cloud = self.sensors.sense(entry, rng, timing, reuse=True)
        if len(cloud.points) < MIN_CLOUD_POINTS:
            return None, f"the sensor cloud has only {len(cloud.points)} plant points"
        seen = self.sensors.perceive(entry, cloud, rng)
        timing.update(seen.seconds)
        return seen, seen.reason

    def reset_info(self, dist: float, true_dist: float) -> dict[str, Any]:
        """The reset's info (no reward terms, no contacts)."""
        return self.info(dist, true_dist)

    def evaluate(
        self, dist: float, true_dist: float, contacts: dict[str, int], unstable: bool
    ) -> tuple[float, bool, dict[str, Any]]:
        """(reward, terminated, info) of a control step: `ReachReward` on the TCP-target distance and the
        contacts; terminated on success with `terminate_on_success`."""
        reward, terms = self.reward_fn.compute(dist, contacts["filament"], contacts["stem"], contacts["leaf"])
        info = self.info(dist, true_dist, contacts, terms, unstable)
        return reward, info["is_success"] and self._stop_on_success, info

    def info(
        self, dist: float, true_dist: float, contacts: dict[str, int] | None = None,
        terms: dict[str, float] | None = None, unstable: bool = False,
    ) -> dict[str, Any]:  # fmt: skip
        """The info dict of a reset (no terms, no contacts) or a step."""
        tol = self.reward_fn.tolerance
        info = self.episode_info.copy()
        info["is_success"] = dist <= tol
        info["distance"] = dist
        info["true_distance"] = true_dist
        info["harvest_success"] = true_dist <= tol
        info["contacts"] = dict.fromkeys(ORGANS, 0) if contacts is None else contacts
        info["reward_terms"] = dict.fromkeys(TERM_ORDER, 0.0) if terms is None else terms
        info["physics_unstable"] = unstable
        return info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """`ReachReward` of (batches of) goals (see `ReachReward.__call__`)."""
        return self.reward_fn(achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """Whether the goals count as terminal (success with `terminate_on_success`)."""
        done = goal_distance(achieved_goal, desired_goal) <= self.reward_fn.tolerance
        done = done & self.config.terminate_on_success
        return bool(done) if np.ndim(done) == 0 else done
