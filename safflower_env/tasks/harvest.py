"""The harvest task of `SafflowerHarvest-v0`: cut every harvestable head of a plant, one after another.

`HarvestTask` extends the reach task (`ReachTask`: the target, the distance reward, the info keys) with the
cutter: a cut (`evaluate_cut`) takes a head off only with its neck (the filament / fruit-ball junction, the
picking point) between the blades and the blades across the head axis; the cut tuft is released in the
physics (`Scene.release_tuft`: its weld switches off and it falls); after each cut the task re-runs
perception on the current sensor frames and chooses the next target without the ground truth. The truth
only scores: which heads a cut takes off or damages, false cuts, missed heads.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from perception.validate import check_choice, check_number
from safflower_env.bank import TARGET_PLANT, BankEntry, ReachableHead
from safflower_env.env_config import EnvConfig
from safflower_env.observation import StateTerm
from safflower_env.sensing import MIN_CLOUD_POINTS
from safflower_env.tasks.base import TaskContext
from safflower_env.tasks.cut import CutOutcome, evaluate_cut, outcome_dict
from safflower_env.tasks.perception_target import PerceivedTarget, choose_target
from safflower_env.tasks.reach import TERM_ORDER, ReachReward, ReachTask, goal_distance

if TYPE_CHECKING:  # annotations only: perception is imported where it runs (the env's sensors)
    from perception.pipeline import Perception

__all__ = [
    "CUT_TERMS",
    "CUT_THRESHOLD",
    "DEFAULT_CAMERAS",
    "HARVEST_STATE_TERMS",
    "TARGET_IN_TCP_BOUND",
    "CutOutcome",
    "HarvestConfig",
    "HarvestTask",
    "evaluate_cut",
]

CUT_TERMS = ("harvest", "damage", "false_cut", "empty_cut", "missed")
"""Reward terms of the harvest task beyond the reach terms (`reach.TERM_ORDER`), in summation order."""
DEFAULT_CAMERAS = "single_wrist"
"""The harvest task's sensor rig unless `cameras` is given: the fixed camera and the wrist camera (from the
harvester's retreat pose it sees the plant from a second side; heads hidden from the fixed camera are
found). `SafflowerPick-v0` keeps the fixed camera alone."""
CUT_THRESHOLD = 0.0
"""The blades close on a step whose cutter command (the action's last component) exceeds this (with
`HarvestConfig.cut_trigger="rising"` only when the previous command did not)."""
TARGET_IN_TCP_BOUND = 10.0
"""Bound (clip) of the target-in-TCP-frame state entries, in full action steps (`max_ee_step_m`)."""
HARVEST_STATE_TERMS = (
    StateTerm("target_in_tcp", 3, TARGET_IN_TCP_BOUND),
    StateTerm("axis_in_tcp", 3, 1.0),
    StateTerm("awaiting", 1, 1.0),
    StateTerm("closed", 1, 1.0),
)
"""The harvest task's state entries after the reach entries (`HarvestTask.fill_state`): the target picking
point in the TCP frame, `R_tcp^T (target - tcp) / max_ee_step_m` (1.0 = one full action step), clipped to
+-10; the target's unit axis in the TCP frame, `R_tcp^T axis`; `awaiting`, 1.0 from a cut at the current
target (within `tried_radius_m`: the task then re-perceives after `settle_steps`) until the next target is
set, else 0.0; `closed`, 1.0 when the last cutter command was above `CUT_THRESHOLD` (with the "rising"
trigger the blades stay shut until it drops: a policy must see whether they are open)."""


DECAYED_MEMORY = ("majority", "any")
"""`HarvestConfig.decayed_memory` values."""


def vote_stages(votes: list[list[Any]], picks: list[tuple[np.ndarray, bool]], radius_m: float) -> None:
    """Add one perception's stage estimates to the memory `votes` (in place): each (point (3,), flagged
    decayed) counts for the remembered place whose first point is nearest within `radius_m`, else starts a
    new place; a place is `[point (3,), times flagged, times seen]` (one count per perception and place)."""
    now: dict[int, bool] = {}  # place -> flagged in this view
    for point, flagged in picks:
        best, best_d = -1, radius_m
        for k, (q, _, _) in enumerate(votes):
            d = float(np.linalg.norm(point - q))
            if d <= best_d:
                best, best_d = k, d
        if best < 0:
            votes.append([np.asarray(point, dtype=np.float64).copy(), 0, 0])
            best = len(votes) - 1
        now[best] = now.get(best, False) or bool(flagged)
    for k, flagged in now.items():
        votes[k][1] += int(flagged)
        votes[k][2] += 1


def voted_decayed(votes: list[list[Any]], rule: str) -> list[np.ndarray]:
    """The remembered places that `rule` ("majority": flagged in at least half of the views that saw them;
    "any": flagged once) calls decayed, their first points."""
    if rule == "any":
        return [q for q, f, _ in votes if f > 0]
    return [q for q, f, n in votes if f > 0 and 2 * f >= n]


@dataclass(frozen=True)
class HarvestConfig:
    """Settings of the harvest task (keyword arguments of `gym.make("SafflowerHarvest-v0", ...)`).

    Attributes:
        max_axis_angle_deg: a cut takes a head off only when the head axis lies within this angle of the
            blades' width direction (tool y: the blades then close across the neck), degrees, (0, 90].
        neck_band_m: ... and when the neck lies within this distance of the blades' mid-plane along tool y,
            metres (default: half the 10 mm blade width), (0, 0.02].
        harvest_bonus: reward per harvestable head cut off (10: well above the arm-plant contact penalties
            that reaching a head among its neighbours costs, 2-7 a head for the scripted harvester; at 1
            its return was below that of a policy that never moves).
        damage_penalty: per head whose florets or fruit ball a cut hit without taking it off.
        false_cut_penalty: per cut through a stem, a leaf or a non-harvestable (decayed) head.
        empty_cut_penalty: per cut with nothing between the blades.
        missed_head_penalty: per harvestable head still on the plant when the episode terminates.
        settle_steps: control steps after a cut before perception re-runs for the next target (the cut
            tuft falls away meanwhile; the policy sees the old target until then), [0, 100].
        tried_radius_m: the robot's memory: a perceived pick within this distance of a point it has already
            cut at, or of a pick it perceived as decayed earlier in the episode, is not targeted (but see
            `recut_shift_m`), metres, (0, 0.05].
        recut_shift_m: a second cut where a fresher view moved the estimate: a fresh pick within
            `tried_radius_m` of exactly one earlier cut (one re-cut per place at most) is targeted again when
            it lies at least this far from that cut, metres, [0, 0.05]; None: a place cut at is never
            targeted again. The robot does not know what its cut took off, so a re-cut where the head did
            come off is an empty cut. Oracle targets never move, so they are never re-cut. 3 mm chosen on
            development bank 0 (`single_wrist`, `bench/harvest_misses.py --set recut_shift_m=...`: None ->
            3 mm 93.61 -> 96.35 % of the heads cut, empty cuts 2 -> 15; 2 mm the same, 5 mm 94.98 %), never
            on banks 1 and 2.
        decayed_memory: how the robot's memory decides that a place is a decayed head, from the stage
            estimates of the perceptions that saw a pick there (within `tried_radius_m` of the first):
            "majority" (default): flagged decayed in at least half of them; "any": flagged once (a harvestable
            head that one view flags is then never targeted again). A view that flags a pick still keeps it
            from being that view's target. Chosen on development banks 0 and 10-12 (`single_wrist`,
            `bench/harvest_misses.py --set decayed_memory='"any"'`), never on banks 1 and 2: "any" ->
            "majority" 96.35 -> 96.80, 96.71 -> 97.65, 96.24 -> 96.71, 95.87 -> 96.33 % of the heads cut,
            false cuts 0, 3, 1, 4 -> 0, 3, 1, 5. Most false decayed flags fall on wilting heads (harvestable,
            darkening; on bank 0 5 of the 6 with "any", all 5 left with "majority": the script's
            `flagged_decayed_stages`), which some views flag and others do not.
        cut_trigger: "level" (default): every step whose cutter command is above the threshold is one cut
            (the blades close and open again within the step); "rising": a cut only when the command rises
            above it (holding it up keeps the blades shut: no further cut until it drops). Under "rising" a
            learner can hold the blades shut at the price of one empty cut; under "level" every closing
            away from a neck costs `empty_cut_penalty`, which is what lets a critic learn when to cut.
        shaping_weight: the reach part of the dense reward, per metre: with a weight w > 0 the step's
            `distance` term is the potential-based shaping `shaping_gamma * phi(s') - phi(s)` with
            `phi = -w * d` (d: TCP to the current target, metres; phi = 0 once the harvest is done),
            which leaves the optimal policy of the other terms unchanged (Ng, Harada & Russell 1999) and
            pays the approach to each new target; 0 = the reach env's per-step penalty
            `-distance_weight * d` instead (under which staying at a reached neck beats cutting it: the
            next target's distance is then penalised). [0, 1000].
        shaping_gamma: the discount of the shaping term, (0, 1]. 1 (default): the terms telescope in the
            undiscounted return (an episode's return is its cut and contact terms plus phi(last) -
            phi(first), so returns and best-model selection rank policies by what they cut; below 1 a
            policy that stands still far from the target collects (1 - gamma) w d a step); for a learner
            of discount g it adds (1 - g) w d a step to the distance penalty, small beside the cut terms.
            The learner's own gamma makes it exactly policy-invariant for that learner.
    """

    max_axis_angle_deg: float = 40.0
    neck_band_m: float = 0.005
    harvest_bonus: float = 10.0
    damage_penalty: float = 5.0
    false_cut_penalty: float = 5.0
    empty_cut_penalty: float = 0.05
    missed_head_penalty: float = 5.0
    settle_steps: int = 20
    tried_radius_m: float = 0.015
    recut_shift_m: float | None = 0.003
    decayed_memory: str = "majority"
    cut_trigger: str = "level"
    shaping_weight: float = 5.0
    shaping_gamma: float = 1.0

    def __post_init__(self) -> None:
        ranges = {  # name: (low, high, low end open), the env config's range check
            "max_axis_angle_deg": (0.0, 90.0, True),
            "neck_band_m": (0.0, 0.02, True),
            "harvest_bonus": (0.0, 100.0, False),
            "damage_penalty": (0.0, 100.0, False),
            "false_cut_penalty": (0.0, 100.0, False),
            "empty_cut_penalty": (0.0, 100.0, False),
            "missed_head_penalty": (0.0, 100.0, False),
            "settle_steps": (0, 100, False),
            "tried_radius_m": (0.0, 0.05, True),
            "shaping_weight": (0.0, 1000.0, False),
            "shaping_gamma": (0.0, 1.0, True),
        }
        check_choice("HarvestConfig", "cut_trigger", self.cut_trigger, ("level", "rising"))
        check_choice("HarvestConfig", "decayed_memory", self.decayed_memory, DECAYED_MEMORY)
        if self.recut_shift_m is not None:
            check_number("HarvestConfig", "recut_shift_m", self.recut_shift_m, 0.0, 0.05)
        for name, (lo, hi, lo_open) in ranges.items():
            integer = name == "settle_steps"
            check_number("HarvestConfig", name, getattr(self, name), lo, hi, integer=integer, lo_open=lo_open)

    @classmethod
    def split_kwargs(cls, kwargs: dict[str, Any]) -> tuple[HarvestConfig, dict[str, Any]]:
        """(the HarvestConfig of the harvest keys in `kwargs`, the remaining env keyword arguments)."""
        names = {f.name for f in fields(cls)}
        mine = {k: v for k, v in kwargs.items() if k in names}
        return cls(**mine), {k: v for k, v in kwargs.items() if k not in names}


class HarvestTask(ReachTask):
    """Harvest every harvestable head of the target plant (SafflowerHarvest-v0); see the env docstring.

    The reach task (target, distance reward, info keys) plus the cutter: one extra action entry (the cutter
    command, `apply_action`), the cut and re-targeting after the physics (`after_physics`), the cut terms in
    the reward (`evaluate`) and `HARVEST_STATE_TERMS` in the state (`fill_state`). Episode state beyond
    `ReachTask`'s: `attached` (head ids still on the plant), `harvested`, `damaged`, `tried` (points the
    robot has cut at, its memory), the cut counters, the steps until the next perception (`pending`) and
    `awaiting` (a cut at the current target, the next target not yet set).

    Args:
        context: config, robot and sensors.
        harvest: the task's settings (default `HarvestConfig()`).
    """

    name = "harvest"
    extra_action_dims = 1
    action_names = ("cutter",)
    scene_overrides = MappingProxyType({"detachable_tufts": True})
    default_cameras = DEFAULT_CAMERAS
    keep_renderers = True  # perception re-runs on the current frames after every cut
    state_terms = HARVEST_STATE_TERMS

    def __init__(self, context: TaskContext, harvest: HarvestConfig | None = None) -> None:
        super().__init__(context)
        self.harvest = harvest or HarvestConfig()
        # The reach reward without its success bonus (here a harvested head is the success), and without its
        # distance penalty when the distance term is the potential-based shaping.
        reach = replace(ReachReward.from_config(self.config), success_bonus=0.0)
        self.shaped = self.harvest.shaping_weight > 0 and self.config.reward_type == "dense"
        self.reward_fn = replace(reach, distance_weight=0.0) if self.shaped else reach
        self._phi = 0.0
        self._level = self.harvest.cut_trigger == "level"
        self._dt = 1.0 / self.config.control_hz
        self._per_step = 1.0 / self.config.max_ee_step_m
        self._reset_counters()

    @classmethod
    def split_kwargs(cls, kwargs: dict[str, Any]) -> tuple[dict[str, object], dict[str, Any]]:
        """`harvest=HarvestConfig(...)` or the `HarvestConfig` fields as keywords (not both)."""
        rest = dict(kwargs)
        harvest = rest.pop("harvest", None)
        split, rest = HarvestConfig.split_kwargs(rest)
        if harvest is not None and not isinstance(harvest, HarvestConfig):
            raise ValueError(
                f"harvest={harvest!r} is invalid; give a HarvestConfig or its fields as keywords"
            )
        if harvest is not None and split != HarvestConfig():
            raise ValueError("give either harvest=HarvestConfig(...) or its fields as keywords, not both")
        return {"harvest": harvest if harvest is not None else split}, rest

    @classmethod
    def check_config(cls, config: EnvConfig) -> None:
        """Only `control="ee_delta"`, no wind (detachable tufts have no sway)."""
        if config.control != "ee_delta":
            raise ValueError(f"SafflowerHarvest-v0 supports control='ee_delta' only, got {config.control!r}")
        if config.wind:
            raise ValueError("SafflowerHarvest-v0 does not support wind=True (detachable tufts have no sway)")

    @property
    def needs_after_physics(self) -> bool:
        """The cut and the re-targeting run after every step's physics."""
        return True

    def _reset_counters(self) -> None:
        self.attached: set[int] = set()
        self.harvested: list[int] = []
        self.damaged: set[int] = set()
        self.tried: list[np.ndarray] = []
        self.decayed: list[np.ndarray] = []
        self.stage_votes: list[list[Any]] = []
        self.memory: list[tuple[Any, str | None]] = []
        self.brightest: float | None = None
        self.cuts = self.false_cuts = self.empty_cuts = 0
        self.pending = -1
        self.done = False
        self.awaiting = False
        self.n_harvestable = 0
        self.steps = 0
        self._cut_prev = self._cut_now = False
        self._terms = dict.fromkeys(CUT_TERMS, 0.0)
        self._outcome: CutOutcome | None = None

    def initialize_episode(
        self, entry: BankEntry, wanted: ReachableHead | None, rng: np.random.Generator,
        timing: dict[str, float],
    ) -> None:  # fmt: skip
        """Every head back on the plant, the counters cleared, then the first target (as the reach task)."""
        entry.scene.restore_tufts()
        self._reset_counters()
        self.attached = {h.head for h in entry.true_heads}
        self.n_harvestable = sum(h.harvestable for h in entry.true_heads)
        super().initialize_episode(entry, wanted, rng, timing)
        if self.last_perception is not None:
            self._remember(self.last_perception)

    def reset_info(self, dist: float, true_dist: float) -> dict[str, Any]:
        """The reach task's reset info with the cut terms (0) and the harvest metrics; the shaping potential
        of the episode's first state."""
        self.start_potential(dist)
        info = super().reset_info(dist, true_dist)
        info["cut"] = None
        info["reward_terms"].update(dict.fromkeys(CUT_TERMS, 0.0))
        return self.harvest_info(info, 0.0)

    def _remember_decayed(self, seen: Perception | None) -> None:
        """The robot's memory of the places it perceived as decayed (`HarvestConfig.decayed_memory`: a later
        view may miss what earlier ones flagged, or flag what they did not); later perceptions also compare
        tufts with the brightest tuft seen this episode (`brightest`), so that a decayed head is still
        flagged once the bright ones are harvested."""
        if seen is None:
            return
        rule = self.harvest.decayed_memory
        if rule == "any":  # every flagged pick's point, as first released
            for pick, stage in zip(seen.picks, seen.stages):
                if pick.ok and stage == "decayed":
                    self.decayed.append(np.asarray(pick.point, dtype=np.float64).copy())
            return
        picks = []
        for pick, stage in zip(seen.picks, seen.stages):
            if pick.ok:
                picks.append((np.asarray(pick.point, dtype=np.float64), stage == "decayed"))
        vote_stages(self.stage_votes, picks, self.harvest.tried_radius_m)
        self.decayed = voted_decayed(self.stage_votes, rule)

    # ------------------------------------------------------------------ the step
    def apply_action(self, action: list[float]) -> None:
        """The cutter command: one cut on a step where it is above `CUT_THRESHOLD` (`cut_trigger="level"`)
        or rises above it (`"rising"`)."""
        closing = action[0] > CUT_THRESHOLD
        self._cut_now = closing and (self._level or not self._cut_prev)
        self._cut_prev = closing

    def after_physics(self, entry: BankEntry, rng: np.random.Generator) -> bool:
        """The step's cut (at the TCP pose after the physics), then the next target once the settle time
        after a cut at the target has passed; True when the target changed."""
        self.steps += 1
        d = entry.data
        tcp = d.site_xpos[entry.arm.tcp_site].copy()
        tcp_mat = d.site_xmat[entry.arm.tcp_site].reshape(3, 3).copy()
        before = self.target
        self._terms, self._outcome = self._cut_and_retarget(entry, self._cut_now, tcp, tcp_mat, rng)
        return self.target is not before

    def _cut_and_retarget(
        self, entry: BankEntry, cut: bool, tcp: np.ndarray, tcp_mat: np.ndarray, rng: np.random.Generator
    ) -> tuple[dict[str, float], CutOutcome | None]:
        """Cut (when `cut`), count, and re-target once the settle time after a cut has passed.

        A cut within `tried_radius_m` of the target re-runs perception after `settle_steps` (the target is
        remembered as tried); a cut elsewhere keeps the target (its penalty is its only effect), except that
        oracle targets move on when the target head itself came off.

        Returns:
            (the cut reward terms `CUT_TERMS`, the cut's outcome or None).
        """
        h = self.harvest
        terms = dict.fromkeys(CUT_TERMS, 0.0)
        outcome = None
        if cut and not self.done:
            robot = self.robot
            flange = entry.model.body(robot.names.flange_body).id
            outcome = evaluate_cut(entry, entry.data, tcp, tcp_mat, robot.cutter, h, self.attached, flange)
            at_target = float(np.linalg.norm(tcp - self.target)) <= h.tried_radius_m
            self._apply_cut(entry, outcome, at_target)
            terms["harvest"] = h.harvest_bonus * len(outcome.harvested)
            terms["damage"] = -h.damage_penalty * len(outcome.damaged)
            terms["false_cut"] = -h.false_cut_penalty * float(outcome.false_cut)
            terms["empty_cut"] = -h.empty_cut_penalty * float(outcome.empty)
            # Perception re-runs after a cut at the target (what the robot knows); only the oracle may also
            # re-target because the truth says its head came off elsewhere.
            oracle_lost = self.config.target_source == "oracle" and self.cand.head not in self.attached
            if at_target:
                self.awaiting = True
            if at_target or oracle_lost:
                self.pending = h.settle_steps
        if self.pending == 0:
            self._next_target(entry, rng)
        if self.pending >= 0:
            self.pending -= 1
        if self.done:
            missed = sum(heads.harvestable for heads in entry.true_heads if heads.head in self.attached)
            terms["missed"] = -h.missed_head_penalty * missed
        return terms, outcome

    def fill_state(self, out: np.ndarray, tcp: np.ndarray, tcp_mat: np.ndarray) -> None:
        """`HARVEST_STATE_TERMS`: the target (in action steps) and its axis in the TCP frame, `awaiting`,
        `closed`."""
        rot = tcp_mat.reshape(3, 3)  # world columns of the tool axes: R_tcp^T v is v in the TCP frame
        out[0:3] = (rot.T @ (self.target - tcp)) * self._per_step
        out[3:6] = rot.T @ self.axis
        out[6] = 1.0 if self.awaiting else 0.0
        out[7] = 1.0 if self._cut_prev else 0.0

    def evaluate(
        self, dist: float, true_dist: float, contacts: dict[str, int], unstable: bool
    ) -> tuple[float, bool, dict[str, Any]]:
        """(reward, terminated, info): the reach terms to the current target (with `shaped`, the distance
        term is the potential-based shaping) plus the step's cut terms, the harvest metrics; terminated when
        no target is left. The reward is the sum of `info["reward_terms"]` in `TERM_ORDER + CUT_TERMS`."""
        _, _, info = super().evaluate(dist, true_dist, contacts, unstable)
        terms = info["reward_terms"]
        if self.shaped:
            terms["distance"] = self.shaping_term(dist)
        terms.update(self._terms)
        reward = 0.0
        for k in (*TERM_ORDER, *CUT_TERMS):
            reward += terms[k]
        reward = float(reward)
        info["cut"] = None if self._outcome is None else outcome_dict(self._outcome)
        return reward, bool(self.done), self.harvest_info(info, self.steps * self._dt)

    def _apply_cut(self, entry: BankEntry, outcome: CutOutcome, at_target: bool) -> None:
        self.cuts += 1
        self.false_cuts += int(outcome.false_cut)
        self.empty_cuts += int(outcome.empty)
        if at_target:  # the robot's memory: it has cut at this target
            self.tried.append(np.asarray(self.target, dtype=np.float64).copy())
        for hid in (*outcome.harvested, *outcome.cut_non_harvestable):
            entry.scene.release_tuft(TARGET_PLANT, hid, entry.data)
            self.attached.discard(hid)
        self.harvested.extend(outcome.harvested)
        self.damaged.update(outcome.damaged)

    def _next_target(self, entry: BankEntry, rng: np.random.Generator) -> None:
        """The next target: perception on the current frames (or the oracle's next head); done when none."""
        self.awaiting = False
        if self.config.target_source == "perception":
            chosen = self._perceive_now(entry, rng)
            if chosen is not None:
                self._set_perceived(chosen)
                return
            self.done = True
            return
        left = [c for c in entry.candidates if c.head in self.attached and not self._was_tried(c.point)]
        if not left:
            self.done = True
            return
        cand = left[int(rng.integers(len(left)))]
        self.cand, self.hold_quat = cand, cand.hold_quat
        self.set_target(cand.point.copy(), cand.axis.copy(), cand.point)
        self.episode_info.update(head=cand.head, tool_quat=tuple(cand.hold_quat.tolist()))

    def _was_tried(self, point: np.ndarray) -> bool:
        """Whether the robot's memory rules `point` out as a place already cut at: within `tried_radius_m`
        of an earlier cut, unless it is a re-cut (`HarvestConfig.recut_shift_m`)."""
        h = self.harvest
        dist = [float(np.linalg.norm(np.asarray(point) - t)) for t in self.tried]
        near = [d for d in dist if d <= h.tried_radius_m]
        if not near:
            return False
        return h.recut_shift_m is None or len(near) > 1 or near[0] < h.recut_shift_m

    def _near(self, point: np.ndarray, memory: list[np.ndarray]) -> bool:
        r = self.harvest.tried_radius_m
        return any(float(np.linalg.norm(np.asarray(point) - t)) <= r for t in memory)

    def _perceive_now(self, entry: BankEntry, rng: np.random.Generator) -> PerceivedTarget | None:
        """Sense the current scene, perceive, and choose a pick the robot has neither cut at nor seen as
        decayed: among this perception's picks first, else among those remembered from earlier
        perceptions of the episode (a small tuft may drop below the rule's point count in one view)."""
        cloud = self.sensors.sense(entry, rng, reuse=False)
        seen = None
        if len(cloud.points) >= MIN_CLOUD_POINTS:
            seen = self.sensors.perceive(entry, cloud, rng, stage_reference=self.brightest)
            self.last_perception = seen
            self._remember(seen)
        fresh = [] if seen is None else [(p, st) for p, st in zip(seen.picks, seen.stages) if p.ok]
        fresh_pts = [np.asarray(p.point, dtype=np.float64) for p, _ in fresh]
        remembered = [(p, st) for p, st in self.memory if not self._near(p.point, fresh_pts)]
        cfg = self.config
        for group in (fresh, remembered):
            group = [(p, st) for p, st in group if not self._was_tried(p.point)]
            group = [(p, st) for p, st in group if not self._near(p.point, self.decayed)]
            if not group or self.last_perception is None:
                continue
            picks = replace(
                self.last_perception,
                picks=[p for p, _ in group],
                perceived_stages=tuple(st for _, st in group),
            )
            chosen, _ = choose_target(entry, picks, None, rng, self.parts.plant, cfg.tool_orientation)
            if chosen is not None:
                return chosen
        return None

    def _remember(self, seen: Perception) -> None:
        """Add a perception to the robot's memory: its decayed picks, and its usable picks (a fresher pick
        replaces a remembered one within `tried_radius_m`)."""
        self._remember_decayed(seen)
        if seen.brightest_tuft is not None:
            self.brightest = max(self.brightest or 0.0, seen.brightest_tuft)
        for pick, stage in zip(seen.picks, seen.stages):
            if not pick.ok:
                continue
            point = np.asarray(pick.point, dtype=np.float64)
            self.memory = [
                (p, st) for p, st in self.memory
                if float(np.linalg.norm(np.asarray(p.point) - point)) > self.harvest.tried_radius_m
            ]  # fmt: skip
            self.memory.append((pick, stage))

    def _set_perceived(self, chosen: PerceivedTarget) -> None:
        self.cand, self.hold_quat = chosen.scored, chosen.quat
        self.set_target(chosen.point, chosen.axis, chosen.scored.point)
        self.episode_info.update(
            head=chosen.scored.head,
            tool_quat=tuple(chosen.quat.tolist()),
            false_pick=chosen.false_pick,
            false_pick_on_non_harvestable=chosen.on_non_harvestable,
            pick_confidence=chosen.confidence,
            perception_error=float(np.linalg.norm(self.target_offset)),
        )

    # ------------------------------------------------------------------ observation and reward
    def start_potential(self, dist: float) -> None:
        """The shaping potential of the episode's first state (`dist`: TCP to the target, metres)."""
        self._phi = -self.harvest.shaping_weight * dist

    def shaping_term(self, dist: float) -> float:
        """The step's potential-based `distance` term (0.0 without shaping); advances the potential."""
        if not self.shaped:
            return 0.0
        phi = 0.0 if self.done else -self.harvest.shaping_weight * dist
        term = self.harvest.shaping_gamma * phi - self._phi
        self._phi = phi
        return term

    def harvest_info(self, info: dict[str, Any], sim_time: float) -> dict[str, Any]:
        """Add the harvest metrics to a step or reset info (ground truth, scoring only); `sim_time`: the
        episode's simulated seconds so far."""
        n = len(self.harvested)
        info["heads_harvested"] = n
        info["harvestable_heads"] = self.n_harvestable
        info["harvested_fraction"] = n / self.n_harvestable if self.n_harvestable else 0.0
        info["damaged_heads"] = len(self.damaged - set(self.harvested))
        info["cuts"] = self.cuts
        info["false_cuts"] = self.false_cuts
        info["empty_cuts"] = self.empty_cuts
        info["sim_time_s"] = sim_time
        info["time_per_head_s"] = sim_time / n if n else None
        info["harvest_done"] = self.done
        info["is_success"] = bool(self.n_harvestable) and n == self.n_harvestable
        return info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """The reach terms from the goals plus the step's cut terms from `info["reward_terms"]` (HER). With
        the shaping (`shaped`) every term is the step's own, from the info: the potential-based distance
        term depends on the previous state, which the goals do not hold."""
        shape = np.shape(goal_distance(achieved_goal, desired_goal))
        if self.shaped:
            return _cut_sum(info, shape, TERM_ORDER + CUT_TERMS)
        return self.reward_fn(achieved_goal, desired_goal, info) + self.extra_reward(info, shape)

    @staticmethod
    def extra_reward(info: Any, shape: tuple[int, ...]) -> Any:
        """The cut terms of one info dict or an array of them (the reward beyond the goals), shaped like
        `shape` (a Python float for `()`); `SuccessRadiusCurriculum` adds them to its reward."""
        return _cut_sum(info, shape)

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> Any:
        """Termination is the harvest's end (no target left), recorded in the info."""
        shape = np.shape(goal_distance(achieved_goal, desired_goal))
        if info is None or isinstance(info, dict):
            done = bool((info or {}).get("harvest_done", False))
            return done if shape == () else np.full(shape, done)
        flat = [bool((i or {}).get("harvest_done", False)) for i in np.asarray(info, dtype=object).ravel()]
        return np.array(flat, dtype=bool).reshape(shape)


def _cut_sum(info: Any, shape: tuple[int, ...], keys: tuple[str, ...] = CUT_TERMS) -> Any:
    """Sum of the `keys` terms of one info dict or an array of them, shaped like `shape`."""
    if info is None or isinstance(info, dict):
        t = (info or {}).get("reward_terms") or {}
        s = sum(float(t.get(k, 0.0)) for k in keys)
        return s if shape == () else np.full(shape, s)
    rows = [
        sum(float(((i or {}).get("reward_terms") or {}).get(k, 0.0)) for k in keys)
        for i in np.asarray(info, dtype=object).ravel()
    ]
    return np.array(rows, dtype=np.float64).reshape(shape)
