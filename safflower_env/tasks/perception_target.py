"""Perception targets: choose a target among the perceived picks without the ground truth, then score it.

The choice uses only what a robot knows (pick confidence, the perceived stage, IK reachability, an order
drawn from the episode's generator); the truth (`TrueHead`s of the bank entry) only scores the choice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from safflower_env.bank import REACH_ITERS, BankEntry, ReachableHead, TrueHead
from safflower_env.control import blade_aligned_quat

__all__ = ["MATCH_RADIUS_M", "MIN_PICK_CONFIDENCE", "PerceivedTarget", "choose_target", "score"]

MATCH_RADIUS_M = 0.03
"""Scoring only: a perceived picking point belongs to a head when it lies within 3 cm of the head's true
picking point; a perception target farther than this from every harvestable head is a `false_pick`."""
MIN_PICK_CONFIDENCE = 0.25
"""Perception targets: the least `PickResult.confidence` of a pick the env may target. The rule's confidence
is >= 0.2 for any pick whose fruit ball has the expected size (0.4 for a ball seen as a ball); a pick below
0.25 has a ball far outside the expected size range or barely any points. Set from the confidence formula
(`perception.picking`), not tuned on any evaluation set."""


@dataclass(frozen=True)
class PerceivedTarget:
    """A perception target: the perceived point (3,) and axis (3,), the TCP orientation (4,) the IK reached
    it with, the pick's confidence, the head it is scored against, whether it is a false pick and whether
    that false pick lies on a non-harvestable head."""

    point: np.ndarray
    axis: np.ndarray
    quat: np.ndarray
    confidence: float
    scored: ReachableHead
    false_pick: bool
    on_non_harvestable: bool


def _eligible(seen: Any, plant_cfg: Any) -> list[tuple[int, Any]]:
    """(index in `seen.picks`, pick) of the usable picks with `confidence >= MIN_PICK_CONFIDENCE` of a
    harvestable perceived stage (when the picking result has one)."""
    harvest = getattr(plant_cfg, "harvestable", None)
    eligible = []
    for k, (pick, stage) in enumerate(zip(seen.picks, seen.stages)):
        if not pick.ok or pick.confidence < MIN_PICK_CONFIDENCE:
            continue
        if stage is not None and harvest is not None and not harvest(stage):
            continue
        eligible.append((k, pick))
    return eligible


def choose_target(
    entry: BankEntry,
    seen: Any,
    wanted: ReachableHead | None,
    rng: np.random.Generator,
    plant_cfg: Any,
    tool_orientation: str,
    memo: dict[tuple[int, str], Any] | None = None,
) -> tuple[PerceivedTarget | None, str | None]:
    """The target among the perceived picks (`seen`, a `perception.pipeline.Perception`), from what the robot
    knows only.

    Eligible: usable picks (`ok`) with `confidence >= MIN_PICK_CONFIDENCE` whose perceived stage (when the
    picking result has one) is harvestable under `plant_cfg`. They are tried in an order drawn from `rng`;
    the first whose point the IK reaches (blade-aligned to the perceived axis first with
    `tool_orientation="head"`, else the home orientation, from the home pose) is the target. No true point or
    label is read. `memo` (a cached perception's, `BankEntry.reach_memo`) keeps each pick's IK result, a
    pure function of the scene and the pick, for the next reset that draws the same perception. Only with
    an explicit `reset(options={"head": i})` (`wanted`) does the ground truth steer the choice: then the
    eligible picks within `MATCH_RADIUS_M` of head i's true point are tried, nearest first. The truth then
    scores the target (`score`).

    Returns:
        (the target or None, the reason when None).
    """
    eligible = _eligible(seen, plant_cfg)
    if not eligible:
        return None, (
            f"no perceived picking point with confidence >= {MIN_PICK_CONFIDENCE} "
            f"({len(seen.usable)} usable, best {max(p.confidence for p in seen.usable):.2f})"
        )
    if wanted is not None:
        dist = [float(np.linalg.norm(np.asarray(p.point) - wanted.point)) for _, p in eligible]
        order = [int(i) for i in np.argsort(dist, kind="stable") if dist[int(i)] <= MATCH_RADIUS_M]
        if not order:
            far = f"no perceived picking point within {MATCH_RADIUS_M * 1e3:.0f} mm of the requested head"
            return None, far
    else:
        order = [int(i) for i in rng.permutation(len(eligible))]
    for i in order:
        k, pick = eligible[i]
        point = np.asarray(pick.point, dtype=np.float64).copy()
        axis = np.asarray(pick.axis, dtype=np.float64).copy()
        if memo is None:
            solved = reach_perceived(entry, point, axis, tool_orientation)
        else:
            key = (k, tool_orientation)
            if key not in memo:
                memo[key] = reach_perceived(entry, point, axis, tool_orientation)
            solved = memo[key]
        if solved is not None:
            quat, q, aligned = solved[0].copy(), solved[1].copy(), solved[2]
            scored, false_pick, on_other = score(entry, point, wanted)
            head = ReachableHead(
                scored.head, scored.site_id, scored.body_id, scored.point, scored.axis, q, quat, aligned
            )
            conf = float(pick.confidence)
            return PerceivedTarget(point, axis, quat, conf, head, false_pick, on_other), None
    return None, "no perceived picking point is reachable"


def reach_perceived(
    entry: BankEntry, point: np.ndarray, axis: np.ndarray, tool_orientation: str
) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """(TCP orientation, joint angles, blade-aligned) that put the TCP on a perceived point, or None."""
    arm = entry.arm
    quats = [(arm.hold_quat, False)]
    if tool_orientation == "head":
        quats.insert(0, (blade_aligned_quat(arm.hold_quat, axis), True))
    for quat, aligned in quats:
        res = arm.ctrl.solve(point, quat, arm.home_q, max_iters=REACH_ITERS)
        if res.success:
            return np.array(quat, dtype=np.float64), res.q.copy(), aligned
    return None


def score(
    entry: BankEntry, point: np.ndarray, wanted: ReachableHead | None
) -> tuple[ReachableHead | TrueHead, bool, bool]:
    """Ground truth, for scoring only: (the head a perceived target is scored against: the requested head,
    else the harvestable head of the target plant whose true picking point is nearest; whether the target is
    a false pick: no harvestable head's true picking point within `MATCH_RADIUS_M`; whether it is instead
    within `MATCH_RADIUS_M` of a non-harvestable head, e.g. a decayed one)."""
    heads = [h for h in entry.true_heads if h.harvestable]
    dist = np.array([float(np.linalg.norm(point - h.point)) for h in heads])
    false_pick = float(dist.min()) > MATCH_RADIUS_M
    other = [float(np.linalg.norm(point - h.point)) for h in entry.true_heads if not h.harvestable]
    on_other = false_pick and bool(other) and min(other) <= MATCH_RADIUS_M
    return (wanted if wanted is not None else heads[int(np.argmin(dist))]), false_pick, on_other
