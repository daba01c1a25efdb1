"""The scene bank of a SafflowerPick env: pre-built scenes with the robot's controller, arm/plant contact
tables and the target plant's heads (reachable candidates for the oracle, every head for scoring).

Entry i is built from the seed `(bank_seed, i, attempt)`, so the bank does not depend on reset seeds; plants
without a reachable harvestable head are replaced (`build_entry`).
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from safflower_env.arm import ArmBinding
from safflower_env.control import blade_aligned_quat
from safflower_env.control_site import SiteController
from safflower_env.env_config import EnvConfig, make_plant, plant_source
from safflower_env.env_parts import EnvParts
from safflower_env.robot import RobotDescription
from safflower_env.scene import SceneConfig, build_scene
from safflower_env.sensors.photometric import LIGHTINGS, randomize_lights

logger = logging.getLogger(__name__)

__all__ = [
    "BAD_WARNINGS", "BankEntry", "ReachableHead", "TrueHead", "build_entry", "perception_cache_rng",
    "plant_config",
]  # fmt: skip

TARGET_PLANT = 0
"""Index of the target plant in a scene (the middle one of a row)."""
ROW_PLANTS = 5
"""Plants in a "row" scene: the target plant and its neighbours."""
MAX_BUILD_ATTEMPTS = 20
REACH_ITERS = 150
"""IK iterations of the reachability checks (oracle candidates and perceived targets)."""
HOLD_STEPS = 20
"""Control steps (1 s at 20 Hz) of the physical reachability check."""
BAD_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQACC),
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
)
BAD_WARN_SLICE = slice(min(BAD_WARNINGS), max(BAD_WARNINGS) + 1)
"""The bad-state warnings are adjacent in `mjtWarning`, so the step loop checks one view of three counters."""
assert BAD_WARN_SLICE.stop - BAD_WARN_SLICE.start == len(BAD_WARNINGS)


@dataclass(frozen=True)
class TrueHead:
    """A head of the target plant as the ground truth knows it (for scoring only).

    Attributes:
        head: head id (`Head.id`) in plant 0.
        site_id, body_id: MuJoCo ids of its picking-point site and head body.
        point: (3,) world picking point at rest, metres; axis: (3,) unit head axis.
        harvestable: whether its stage is harvestable (`Head.harvestable`).
    """

    head: int
    site_id: int
    body_id: int
    point: np.ndarray
    axis: np.ndarray
    harvestable: bool


@dataclass
class ReachableHead:
    """A harvestable, IK-reachable head of the target plant (the oracle's candidates), or the episode's
    scored head: for a perception target, the harvestable head nearest the perceived point, with the IK
    solution and orientation of the perceived target in `q_reach` / `hold_quat`.

    Attributes:
        head: head id (`Head.id`) in plant 0.
        site_id, body_id: MuJoCo ids of its picking-point site and head body.
        point: (3,) world picking point at rest, metres; axis: (3,) unit head axis.
        q_reach: (6,) arm joint angles (radians) that put the TCP on the point with `hold_quat`.
        hold_quat: (4,) TCP orientation (w, x, y, z) held while picking this head: blade plane perpendicular
            to its axis (`tool_orientation="head"`, when that pose passes the reachability check), else the
            home orientation.
        blade_aligned: whether `hold_quat` is the blade-aligned orientation (False: the home one).
    """

    head: int
    site_id: int
    body_id: int
    point: np.ndarray
    axis: np.ndarray
    q_reach: np.ndarray
    hold_quat: np.ndarray
    blade_aligned: bool


@dataclass
class BankEntry:
    """One pre-built scene of the bank (`SafflowerPickEnv.bank_entry(i)`), with what the step loop needs.

    Attributes:
        index: position in the bank; scene: the `safflower_env.scene.Scene`; model, data: its MuJoCo model
            and the data the env steps; arm: the robot bound to the scene (`safflower_env.arm.ArmBinding`:
            qpos / dof / actuator indices, TCP site, home keyframe and pose, controller, arm geoms);
            frame_skip: physics steps per control step; geom_organ: (ngeom,) organ class (-1: not a plant,
            and arm geoms); contact_organ: (ngeom * ngeom,) int8, 1 + the organ class of the plant geom of
            an arm-plant geom pair (g1 * ngeom + g2), 0 for other pairs; heads: plant 0's `Head`s;
            candidates: its `ReachableHead`s; n_harvestable: its harvestable head count; wind_bodies: head
            body ids swayed by wind; build_s: seconds per build stage; true_heads: every head of plant 0
            (`TrueHead`, reachable or not, harvestable or not: perception targets are scored against them);
            views: the live MuJoCo views of the step loop (`live_views`); perceptions: with
            `perception_cache`, slot -> (its `Perception` or None, the reason when it gives no target),
            filled lazily by the reach task; reach_memo: with `perception_cache`, slot -> {(pick index,
            tool orientation): `perception_target.reach_perceived`'s result}, the IK solves of the slot's
            picks (a pure function of the scene and the pick: computed once, not at every reset).
    """

    index: int
    scene: Any
    model: mujoco.MjModel
    data: mujoco.MjData
    arm: ArmBinding
    frame_skip: int
    geom_organ: np.ndarray
    contact_organ: np.ndarray
    heads: list[Any]
    candidates: list[ReachableHead]
    n_harvestable: int
    n_kinematic: int
    wind_bodies: np.ndarray
    build_s: dict[str, float] = field(default_factory=dict)
    true_heads: list[TrueHead] = field(default_factory=list)
    views: tuple[Any, ...] | None = None
    perceptions: dict[int, tuple[Any, str | None]] = field(default_factory=dict)
    reach_memo: dict[int, dict[tuple[int, str], Any]] = field(default_factory=dict)
    site_control: Any = None
    """`controller="site"`: the scene's `safflower_env.control_site.SiteController` (its servos converted)."""
    pair_key: np.ndarray = field(init=False, repr=False)
    """(2,) int32 `(ngeom, 1)`: `data.contact.geom @ pair_key` is each contact's `contact_organ` index."""

    def __post_init__(self) -> None:
        self.pair_key = np.array([self.model.ngeom, 1], dtype=np.int32)

    def live_views(self) -> tuple[Any, ...]:
        """(data, arm qpos, arm qvel, TCP position, TCP rotation matrix, arm ctrl, bad-warning counters):
        views into `data` that MuJoCo updates in place, made once per entry."""
        d, arm = self.data, self.arm
        if self.views is None or self.views[0] is not d:
            qs, ds = _as_slice(arm.qadr, "qpos"), _as_slice(arm.dadr, "dof")
            self.views = (
                d,
                d.qpos[qs],
                d.qvel[ds],
                d.site_xpos[arm.tcp_site],
                d.site_xmat[arm.tcp_site],
                d.ctrl[_as_slice(arm.act, "actuator")],
                d.warning.number[BAD_WARN_SLICE],
            )
        return self.views


def _as_slice(idx: np.ndarray, what: str) -> slice:
    """A slice for contiguous ascending indices, so that the step loop reads and writes MuJoCo arrays
    through views. Raises RuntimeError otherwise (the arm is one chain: its joints and actuators are
    contiguous in every scene the builder makes)."""
    idx = np.asarray(idx)
    if len(idx) and np.all(np.diff(idx) == 1):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    raise RuntimeError(f"the arm's {what} indices {idx.tolist()} are not contiguous in this scene")


def plant_config(cfg: EnvConfig) -> Any:
    """The `PlantConfig` of the env config's `plant`, or its fixed `Plant` (`env_config.plant_source`)."""
    return plant_source(cfg.plant)


def _scene_config(parts: EnvParts, **overrides: Any) -> Any:
    cfg = parts.config
    base = {
        "layout": cfg.scene,
        "wind_joints": cfg.wind,
        "timestep_s": parts.control.physics_timestep_s,
        "rig": parts.rig,
        "plant_contact": cfg.plant_contact,
        "fruit_ball_collider": cfg.fruit_ball_collider,
        "tcp_ref_site": cfg.controller == "site",
    }
    return SceneConfig(**{**base, **overrides})


@dataclass
class BuildStats:
    """Harvestable and IK-reachable heads of plants the bank rejected (none of their heads was reachable)."""

    skipped_harvestable: int = 0
    skipped_kinematic: int = 0


def build_entry(
    parts: EnvParts,
    robot: RobotDescription,
    index: int,
    stats: BuildStats,
    scene_overrides: dict[str, Any] | None = None,
) -> BankEntry:
    """Build bank entry `index`: plants from `(bank_seed, index, attempt)` until one has a reachable head.

    `parts` is the env's resolved config (its plant source, rig, physics timestep and IK); `scene_overrides`
    are `SceneConfig` fields a task needs (the harvest task's detachable tufts).

    Raises:
        RuntimeError: when `MAX_BUILD_ATTEMPTS` plants have no harvestable, reachable head.
    """

    cfg = parts.config
    scene_cfg = _scene_config(parts, **(scene_overrides or {}))
    timings: dict[str, float] = {"plant": 0.0, "scene": 0.0, "reachability": 0.0}
    last_reason = ""
    for attempt in range(MAX_BUILD_ATTEMPTS):
        rng = np.random.default_rng([cfg.bank_seed, index, attempt])
        t0 = time.perf_counter()
        n_plants = 1 if cfg.scene == "potted" else ROW_PLANTS
        plants = [make_plant(parts.plant, rng) for _ in range(n_plants)]
        t1 = time.perf_counter()
        scene = build_scene(plants, scene_cfg, robot)
        _draw_lights(cfg, scene.model, index)
        t2 = time.perf_counter()
        entry = make_entry(parts, robot, index, scene)
        t3 = time.perf_counter()
        timings["plant"] += t1 - t0
        timings["scene"] += t2 - t1
        timings["reachability"] += t3 - t2
        if entry.candidates:
            entry.build_s = timings
            if cfg.controller == "site":  # after the reachability checks, which ran on the joint servos
                entry.site_control = SiteController(entry.model)
            if attempt:
                logger.info("bank entry %d: used attempt %d (%s)", index, attempt, last_reason)
            return entry
        last_reason = (
            f"attempt {attempt}: {entry.n_harvestable} harvestable heads, {entry.n_kinematic} within IK "
            f"reach, none {cfg.reachability}ly reachable"
        )
        stats.skipped_harvestable += entry.n_harvestable
        stats.skipped_kinematic += entry.n_kinematic
    raise RuntimeError(
        f"SafflowerPick: no plant with a harvestable, reachable head in {MAX_BUILD_ATTEMPTS} attempts "
        f"for bank entry {index} ({last_reason}); check the plant ({_describe_plant(cfg.plant)}) "
        f"and the scene ({cfg.scene!r})"
    )


PERCEPTION_CACHE_STREAM = 1000
"""Third seed word of a cached perception's draws: `(bank_seed, index, PERCEPTION_CACHE_STREAM, slot)`."""


def perception_cache_rng(bank_seed: int, index: int, slot: int) -> np.random.Generator:
    """The generator of cached perception `slot` of bank entry `index` (`EnvConfig.perception_cache`): its
    depth noise and perception draws, from the bank seed, the entry and the slot alone (four seed words, so
    no stream of the bank's three-word seeds repeats it)."""
    return np.random.default_rng([bank_seed, index, PERCEPTION_CACHE_STREAM, slot])


LIGHTING_STREAM = 7
"""Third seed word of the lights of a bank entry: `(bank_seed, index, LIGHTING_STREAM)`."""


def _draw_lights(cfg: EnvConfig, model: mujoco.MjModel, index: int) -> None:
    """The entry's lights from `cfg.lighting` (`safflower_env.sensors.photometric.LIGHTINGS`), drawn once
    per entry from `(bank_seed, index, LIGHTING_STREAM)`: each plant of the bank has its own sun, fill,
    ambient and headlight, the same on every env with this bank seed (no draw for "fixed")."""

    lights = LIGHTINGS[cfg.lighting]
    if lights is not None:
        randomize_lights(model, lights, np.random.default_rng([cfg.bank_seed, index, LIGHTING_STREAM]))


def _describe_plant(plant: Any) -> str:
    """A short description of `EnvConfig.plant` for error messages (a `Plant`'s repr is its whole mesh)."""
    if plant is None or isinstance(plant, (str, os.PathLike)):
        return repr(plant if plant is None else str(plant))
    heads = getattr(plant, "heads", None)
    return f"a {type(plant).__name__}" + (f" with {len(heads)} heads" if heads is not None else "")


def make_entry(parts: EnvParts, robot: RobotDescription, index: int, scene: Any) -> BankEntry:
    """The bank entry of a built scene: the bound arm, contact tables, heads and reachable candidates."""
    cfg = parts.config
    arm = ArmBinding.bind(scene.model, robot, parts.control.ik)
    geom_organ = np.asarray(scene.geom_organ, dtype=np.int64).copy()
    geom_organ[arm.geoms] = -1
    heads = list(scene.plants[TARGET_PLANT].heads)
    true_heads, candidates, n_harv, n_kin = _head_candidates(cfg, scene, arm, heads)
    wind_bodies = np.array(sorted(int(b) for b in scene.head_bodies.values() if b >= 0), dtype=np.int64)
    return BankEntry(
        index=index,
        scene=scene,
        model=scene.model,
        data=scene.data,
        arm=arm,
        frame_skip=cfg.frame_skip,
        geom_organ=geom_organ,
        contact_organ=_contact_organ_table(arm.geoms, geom_organ),
        heads=heads,
        candidates=candidates,
        n_harvestable=n_harv,
        n_kinematic=n_kin,
        wind_bodies=wind_bodies,
        true_heads=true_heads,
    )


def _head_candidates(
    cfg: EnvConfig, scene: Any, arm: ArmBinding, heads: list
) -> tuple[list[TrueHead], list[ReachableHead], int, int]:
    """(every head as `TrueHead`, the reachable harvestable ones, harvestable count, IK-reachable count)."""
    data, ctrl, home_q, hold_quat = scene.data, arm.ctrl, arm.home_q, arm.hold_quat
    candidates: list[ReachableHead] = []
    true_heads: list[TrueHead] = []
    n_harv = n_kin_fail = 0
    physical = cfg.reachability == "physical"
    scratch = mujoco.MjData(scene.model) if physical else None
    for h in heads:
        sid = int(scene.head_sites[(TARGET_PLANT, h.id)])
        bid = int(scene.head_bodies[(TARGET_PLANT, h.id)])
        point = data.site_xpos[sid].copy()
        axis = data.site_xmat[sid].reshape(3, 3)[:, 2].copy()
        true_heads.append(TrueHead(h.id, sid, bid, point.copy(), axis.copy(), bool(h.harvestable)))
        if not h.harvestable:
            continue
        n_harv += 1
        # The blade-aligned orientation first (tool_orientation="head"), else the home orientation.
        quats = [(hold_quat, False)]
        if cfg.tool_orientation == "head":
            quats.insert(0, (blade_aligned_quat(hold_quat, axis), True))
        kin_ok = False
        for quat, aligned in quats:
            res = ctrl.solve(point, quat, home_q, max_iters=REACH_ITERS)
            if not res.success:
                continue
            kin_ok = True
            if physical and not _holds_at(cfg, scene, arm, res.q, sid, scratch):
                continue
            candidates.append(ReachableHead(h.id, sid, bid, point, axis, res.q.copy(), quat.copy(), aligned))
            break
        n_kin_fail += not kin_ok
    return true_heads, candidates, n_harv, n_harv - n_kin_fail


def _holds_at(
    cfg: EnvConfig, scene: Any, arm: ArmBinding, q: np.ndarray, site: int, data: mujoco.MjData
) -> bool:
    """Whether the arm, put at joint angles `q` and held there by its servos for `HOLD_STEPS` control steps,
    keeps the TCP within `tolerance` of the picking-point site (which follows a compliant head)."""
    model = scene.model
    mujoco.mj_resetDataKeyframe(model, data, arm.key_id)
    data.qpos[arm.qadr] = q
    data.ctrl[arm.act] = q
    mujoco.mj_forward(model, data)
    mujoco.mj_step(model, data, nstep=HOLD_STEPS * cfg.frame_skip)
    if any(data.warning[w].number for w in BAD_WARNINGS):
        return False
    diff = data.site_xpos[arm.tcp_site] - data.site_xpos[site]
    return float(np.sqrt(diff @ diff)) <= cfg.tolerance


def _contact_organ_table(arm_geom: np.ndarray, geom_organ: np.ndarray) -> np.ndarray:
    """(ngeom * ngeom,) int8 lookup for contact pairs (g1 * ngeom + g2): 1 + the organ class of the plant
    geom when exactly one geom is on the arm and the other is a plant geom, else 0."""
    arm = np.asarray(arm_geom, dtype=bool)
    organ1 = np.asarray(geom_organ, dtype=np.int64) + 1  # 0: not a plant geom (arm geoms are -1 already)
    first = arm[:, None] & ~arm[None, :]  # g1 on the arm: the organ of g2
    second = ~arm[:, None] & arm[None, :]  # g2 on the arm: the organ of g1
    table = np.where(first, organ1[None, :], np.where(second, organ1[:, None], 0))
    return table.astype(np.int8).ravel()
