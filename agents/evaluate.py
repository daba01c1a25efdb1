"""Episode metrics shared by the scripted demo and SB3 evaluation (`safflower eval-agent`).

Metrics follow ManiSkill's evaluation conventions: whole episodes on one env, no partial resets, with
`success_once` (the TCP reached the target at some step), `success_at_end` (it is there at the last step),
`harvest_success` (at the *cut* step — the first step the target was reached, else the last step — the TCP is
within the env's tolerance of the ground-truth picking point), the return, the episode length and the number
of steps with arm–plant contact per organ (`filament`, `stem`, `leaf`, read from `info["contacts"]`).
`filament_before_neck` flags a contact with the target head's own florets (`info["contacts"]
["target_filament"]`) on any step before the cut step: sweeping through the tuft on the way in is the damage a
picker must avoid; `any_filament_before_neck` counts the florets of every head (neighbours brushed too).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "CONTACT_ORGANS",
    "EpisodeResult",
    "run_episode",
    "summarize",
]

TEST_BANK_SEED = 1000
"""`safflower eval-agent`'s default bank seed: plants that no training run of this project sees (runs train
on bank seed 0, select their best model on bank seed 1)."""
CONTACT_ORGANS: tuple[str, ...] = ("filament", "stem", "leaf", "target_filament")
"""Organs whose contacts with the arm the env reports in `info["contacts"]`."""

Policy = Callable[[Any], np.ndarray]
StepHook = Callable[[Any, dict[str, Any]], None]


@dataclass
class EpisodeResult:
    """Outcome of one episode.

    Attributes:
        seed: reset seed.
        steps: number of env steps taken.
        ret: undiscounted return.
        success_once: `info["is_success"]` was true on some step.
        success_at_end: `info["is_success"]` on the last step.
        harvest_success: `info["harvest_success"]` at the cut step (first success step, else the last step).
        true_error_mm: `info["true_distance"]` at the cut step, millimetres (NaN if the env lacks it).
        perception_error_mm: `info["perception_error"]` at reset, millimetres (NaN if absent).
        contacts: steps with contact per organ (`CONTACT_ORGANS`).
        filament_before_neck: a contact with the target head's florets occurred on a step before the cut step.
        any_filament_before_neck: a contact with any head's florets occurred on a step before the cut step.
        cut_step: 1-based step index of the first success (None if never reached).
        terminated: the episode ended by termination (not by the time limit).
        target_source: `info["target_source"]` at reset ("" if absent).
        false_pick: `info["false_pick"]` at reset: the perception target lies within 3 cm of no harvestable
            head (scored by the ground truth; False for oracle targets).
        perception_fallback: `info["perception_fallback"]` at reset (perception found no target).
        bank_index: `info["bank_index"]` at reset (the bank scene of the episode).
        heads_harvested, harvestable_heads, cuts, false_cuts, damaged_heads: the harvest env's counts at the
            last step (None for SafflowerPick-v0).
    """

    seed: int | None
    steps: int = 0
    ret: float = 0.0
    success_once: bool = False
    success_at_end: bool = False
    harvest_success: bool = False
    true_error_mm: float = math.nan
    perception_error_mm: float = math.nan
    contacts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CONTACT_ORGANS, 0))
    filament_before_neck: bool = False
    any_filament_before_neck: bool = False
    cut_step: int | None = None
    terminated: bool = False
    target_source: str = ""
    false_pick: bool = False
    perception_fallback: bool = False
    bank_index: int | None = None
    heads_harvested: int | None = None
    harvestable_heads: int | None = None
    cuts: int | None = None
    false_cuts: int | None = None
    damaged_heads: int | None = None


def _contact_flags(info: dict[str, Any]) -> dict[str, bool]:
    raw = info.get("contacts") or {}
    return {organ: bool(np.any(np.asarray(raw.get(organ, 0)) > 0)) for organ in CONTACT_ORGANS}


def _mm(value: Any) -> float:
    try:
        return float(value) * 1000.0
    except (TypeError, ValueError):
        return math.nan


def run_episode(
    env: Any,
    policy: Policy,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    on_step: StepHook | None = None,
    max_steps: int | None = None,
) -> EpisodeResult:
    """Run one whole episode of `policy` on a (non-vectorised) Gymnasium env.

    Args:
        env: a SafflowerPick-v0 env (any wrappers), reporting the info keys of the module docstring.
        policy: `obs -> action`; if it has a `reset(obs, info)` method, that is called after `env.reset`.
        seed: reset seed.
        options: reset options (e.g. `{"head": 0}`).
        on_step: called as `on_step(obs, info)` after the reset and after every step (frame capture).
        max_steps: safety cap on steps when the env has no time limit.

    Returns:
        The episode's `EpisodeResult`.
    """
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset(obs, info)
    res = EpisodeResult(seed=seed, target_source=str(info.get("target_source", "")))
    res.false_pick = bool(info.get("false_pick", False))
    res.perception_fallback = bool(info.get("perception_fallback", False))
    res.perception_error_mm = _mm(info.get("perception_error", math.nan))
    res.bank_index = None if info.get("bank_index") is None else int(info["bank_index"])
    if on_step is not None:
        on_step(obs, info)
    filament_seen = any_seen = False
    last_info = info
    cap = max_steps if max_steps is not None else 10_000
    while res.steps < cap:
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        res.steps += 1
        res.ret += float(reward)
        flags = _contact_flags(info)
        for organ, hit in flags.items():
            res.contacts[organ] += int(hit)
        success = bool(info.get("is_success", False))
        if success and res.cut_step is None:
            res.cut_step = res.steps
            res.success_once = True
            res.harvest_success = bool(info.get("harvest_success", False))
            res.true_error_mm = _mm(info.get("true_distance", math.nan))
            res.filament_before_neck, res.any_filament_before_neck = filament_seen, any_seen
        filament_seen = filament_seen or flags["target_filament"]
        any_seen = any_seen or flags["filament"]
        last_info = info
        if on_step is not None:
            on_step(obs, info)
        if terminated or truncated:
            res.terminated = bool(terminated)
            break
    res.success_at_end = bool(last_info.get("is_success", False))
    if "harvestable_heads" in last_info:
        for key in _HARVEST_COUNTS:
            setattr(res, key, int(last_info[key]))
    if res.cut_step is None:
        res.harvest_success = bool(last_info.get("harvest_success", False))
        res.true_error_mm = _mm(last_info.get("true_distance", math.nan))
        res.filament_before_neck, res.any_filament_before_neck = filament_seen, any_seen
    return res


_HARVEST_COUNTS = ("heads_harvested", "harvestable_heads", "cuts", "false_cuts", "damaged_heads")


def harvest_metrics(results: list[EpisodeResult]) -> dict[str, Any]:
    """Harvest figures of SafflowerHarvest-v0 episodes: `harvest_rate` (heads cut off / harvestable heads,
    over all episodes), `false_cut_episode_rate` (episodes with a cut through a stem, a leaf or a decayed
    head), `plant_success_rate` (every harvestable head cut), `damaged_rate` (damaged heads / harvestable),
    `cuts_per_episode`, the totals and `plants` (distinct bank scenes). Empty for reach episodes."""
    rows = [r for r in results if r.harvestable_heads is not None]
    if not rows:
        return {}
    n = len(rows)
    harvestable = sum(r.harvestable_heads or 0 for r in rows)
    cut = sum(r.heads_harvested or 0 for r in rows)
    return {
        "harvest_rate": cut / harvestable if harvestable else 0.0,
        "heads_harvested": cut,
        "harvestable_heads": harvestable,
        "false_cut_episode_rate": sum((r.false_cuts or 0) > 0 for r in rows) / n,
        "plant_success_rate": sum(r.heads_harvested == r.harvestable_heads for r in rows) / n,
        "damaged_rate": sum(r.damaged_heads or 0 for r in rows) / harvestable if harvestable else 0.0,
        "cuts_per_episode": sum(r.cuts or 0 for r in rows) / n,
        "plants": len({r.bank_index for r in rows}),
    }


def _nanmean(values: Iterable[float]) -> float | None:
    arr = np.asarray(list(values), dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(arr.mean()) if arr.size else None


def summarize(results: list[EpisodeResult], wall_s: float | None = None) -> dict[str, Any]:
    """Aggregate metrics (JSON-ready) over episodes: rates in 0..1, errors in mm, per-episode lists.

    Raises:
        ValueError: if `results` is empty.
    """
    if not results:
        raise ValueError("summarize needs at least one episode result")
    n = len(results)
    summary: dict[str, Any] = {
        "episodes": n,
        "success_once": sum(r.success_once for r in results) / n,
        "success_at_end": sum(r.success_at_end for r in results) / n,
        "harvest_success": sum(r.harvest_success for r in results) / n,
        "return": float(np.mean([r.ret for r in results])),
        "episode_len": float(np.mean([r.steps for r in results])),
        "mean_true_error_mm": _nanmean(r.true_error_mm for r in results),
        "mean_perception_error_mm": _nanmean(r.perception_error_mm for r in results),
        "contacts": {organ: [r.contacts[organ] for r in results] for organ in CONTACT_ORGANS},
        "contact_episode_rate": {
            organ: sum(r.contacts[organ] > 0 for r in results) / n for organ in CONTACT_ORGANS
        },
        "no_filament_before_neck_rate": sum(not r.filament_before_neck for r in results) / n,
        "no_any_filament_before_neck_rate": sum(not r.any_filament_before_neck for r in results) / n,
        "target_sources": sorted({r.target_source for r in results}),
        "false_pick_rate": sum(r.false_pick for r in results) / n,
        "perception_fallback_rate": sum(r.perception_fallback for r in results) / n,
        **harvest_metrics(results),
        "per_episode": [asdict(r) for r in results],
    }
    if wall_s is not None:
        summary["wall_s"] = float(wall_s)
    return summary
