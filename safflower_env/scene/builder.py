"""Compose the MuJoCo harvesting scene with `mujoco.MjSpec`: floor, pot or bed, plants, arm, cameras, lights.

The only code that writes MJCF. World frame: metres, x/y origin at the target plant (plant 0), z = 0 on the
floor, +z up. The arm stands at `arm_azimuth_rad` (default pi, the -x side) `arm_distance_m` from plant 0,
its front (the DH chain's -x) facing the plant.

Collision bits: 1 floor/pot/bed, 2 arm, 4 plant colliders. The arm touches everything; plant colliders touch
only the arm. Plant meshes are visual only (contype = conaffinity = 0).
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from safflower_env.arm import arm_indices
from safflower_env.labels import BACKGROUND, CLASS_NAMES, NO_INSTANCE
from safflower_env.plant.types import Plant
from safflower_env.robot import RobotDescription
from safflower_env.scene import names
from safflower_env.scene.config import (
    ARM_BIT,
    PLANT_BIT,
    TCP_SERVO_GROUP,
    SceneConfig,
)
from safflower_env.scene.environment import add_environment
from safflower_env.scene.plant_mjcf import add_plant
from safflower_env.sensors.config import CameraConfig

logger = logging.getLogger(__name__)


@dataclass
class Scene:
    """A compiled harvesting scene.

    Attributes:
        model, data: the MuJoCo model and its data (reset to the `home` keyframe).
        config: the `SceneConfig` used.
        plants: the plants, in plant-index order (plant 0 is the target).
        plant_positions: (P, 3) float64 world position of each plant frame's origin, metres (no rotation).
        geom_organ: (ngeom,) int64 organ class of every geom (mesh or collider), -1 for non-plant geoms.
        geom_head: (ngeom,) int64 head id of every plant geom, -1 for none (stem, leaf, non-plant).
        geom_plant: (ngeom,) int64 plant index of every plant geom, -1 for non-plant geoms.
        geom_is_collider: (ngeom,) bool, True for the plant's primitive colliders.
        head_sites: {(plant, head): site id} of the ground-truth picking points (site z axis = head axis).
        head_bodies: {(plant, head): body id} of the head bodies.
        tuft_bodies: {(plant, head): body id} of the detachable tufts (`SceneConfig.detachable_tufts`).
        tuft_welds: {(plant, head): equality id} of the welds holding them to their heads.
        sensor_cameras: names of the sensor cameras, in `config.rig.all_cameras` order.
        render_camera: name of the human render camera.
        robot: the arm's `RobotDescription` (its scene names are `robot.names`).
        tcp_site: site id of the cutter's TCP.
        arm_qpos_adr, arm_dof_adr: (n,) int64 qpos / qvel addresses of the arm joints.
        arm_actuators: (n,) int64 actuator ids of the arm.
        home_key: keyframe id of the robot's home keyframe (`arm/home`).
        build_time_s: seconds spent building and compiling.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    config: SceneConfig
    plants: list[Plant]
    plant_positions: np.ndarray
    geom_organ: np.ndarray
    geom_head: np.ndarray
    geom_plant: np.ndarray
    geom_is_collider: np.ndarray
    head_sites: dict[tuple[int, int], int]
    head_bodies: dict[tuple[int, int], int]
    sensor_cameras: tuple[str, ...]
    render_camera: str
    robot: RobotDescription
    tcp_site: int
    arm_qpos_adr: np.ndarray
    arm_dof_adr: np.ndarray
    arm_actuators: np.ndarray
    home_key: int
    build_time_s: float = 0.0
    tuft_bodies: dict[tuple[int, int], int] = field(default_factory=dict)
    tuft_welds: dict[tuple[int, int], int] = field(default_factory=dict)
    sensing_masks: SensingMasks | None = None

    def sense_contacts(self, data: mujoco.MjData | None = None) -> None:
        """`plant_contact="sensed"`: refill `data.contact` with every contact at the data's geom poses,
        arm-plant pairs included (the physics never sees those: its masks skip them). Nothing to do for the
        other contact models, whose physics steps already find them. After `mj_step` the geom poses are
        those of the last substep's start, where the other models' contacts are found too."""
        if self.sensing_masks is not None:
            self.sensing_masks.collide(self.model, self.data if data is None else data)

    def release_tuft(self, plant: int, head: int, data: mujoco.MjData | None = None) -> None:
        """Cut tuft (plant, head) off its head: its weld is switched off and gravity acts on it (it falls).

        The weld's state lives in `data.eq_active` (reset by `mj_resetData*`); the gravity compensation is
        the model's and is restored by `restore_tufts`."""
        d = self.data if data is None else data
        d.eq_active[self.tuft_welds[(plant, head)]] = 0
        self.model.body_gravcomp[self.tuft_bodies[(plant, head)]] = 0.0

    def restore_tufts(self) -> None:
        """Every tuft gravity-compensated again (call with a reset; the welds come back with the data)."""
        for b in self.tuft_bodies.values():
            self.model.body_gravcomp[b] = 1.0

    @property
    def camera_ids(self) -> dict[str, int]:
        """{name: camera id} of the sensor cameras and the render camera."""
        return {n: self.id("camera", n) for n in (*self.sensor_cameras, self.render_camera)}

    def id(self, obj: str, name: str) -> int:
        """Id of the element `name` of type `obj` ("body", "geom", "site", "camera", "joint", "actuator").

        Raises:
            KeyError: naming the element when it does not exist.
        """
        obj_type = getattr(mujoco.mjtObj, f"mjOBJ_{obj.upper()}")
        i = mujoco.mj_name2id(self.model, obj_type, name)
        if i < 0:
            raise KeyError(f"no {obj} named {name!r} in this scene")
        return int(i)

    def reset(self, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Reset `data` (default `self.data`) to the `home` keyframe and run forward kinematics."""
        data = self.data if data is None else data
        mujoco.mj_resetDataKeyframe(self.model, data, self.home_key)
        mujoco.mj_forward(self.model, data)
        return data

    def tcp_pos(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(3,) world position of the TCP, metres (from the last kinematics pass)."""
        data = self.data if data is None else data
        return data.site_xpos[self.tcp_site].copy()

    def tcp_axis(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(3,) world direction of the tool axis (the TCP site's z axis)."""
        data = self.data if data is None else data
        return data.site_xmat[self.tcp_site].reshape(3, 3)[:, 2].copy()

    def plant_to_world(self, plant: int = 0) -> np.ndarray:
        """(4, 4) homogeneous transform from plant `plant`'s frame to the world frame."""
        t = np.eye(4)
        t[:3, 3] = self.plant_positions[plant]
        return t

    def picking_points(
        self, plant: int = 0, data: mujoco.MjData | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World picking points (K, 3) and axes (K, 3) of plant `plant`'s heads, from the sites (these follow
        wind motion once the simulation has run)."""
        data = self.data if data is None else data
        ids = [self.head_sites[(plant, h.id)] for h in self.plants[plant].heads]
        if not ids:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return data.site_xpos[ids].copy(), data.site_xmat[ids].reshape(-1, 3, 3)[:, :, 2].copy()

    def contact_organ(self, geom1: int, geom2: int) -> tuple[int, int, int]:
        """Classify a contact pair: (organ class, plant, head) of its plant geom, or (-1, -1, -1) if neither
        geom is part of a plant. Organ names are `safflower_env.labels.CLASS_NAMES`."""
        for g in (geom1, geom2):
            if self.geom_organ[g] >= 0:
                return int(self.geom_organ[g]), int(self.geom_plant[g]), int(self.geom_head[g])
        return BACKGROUND, -1, NO_INSTANCE

    def arm_contacts(self, data: mujoco.MjData | None = None) -> list[tuple[str, int, int]]:
        """Active contacts between the arm and plant colliders: a list of (organ name, plant, head) (with
        `plant_contact="sensed"`, found now by `sense_contacts`)."""
        data = self.data if data is None else data
        self.sense_contacts(data)
        out = []
        for c in data.contact[: data.ncon]:
            organ, plant, head = self.contact_organ(int(c.geom1), int(c.geom2))
            if organ >= 0:
                out.append((CLASS_NAMES[organ], plant, head))
        return out


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def plant_positions(config: SceneConfig, count: int) -> np.ndarray:
    """(count, 2) xy positions of the plant frames, metres: plant 0 at the origin, others closest first.

    "row": rows run perpendicular to the arm direction; row 0 holds plant 0 and the next rows lie behind
    it, away from the arm, `row_spacing_m` apart; plants in a row are `in_row_spacing_m` apart.
    """
    if count < 1:
        raise ValueError("build_scene needs at least one plant")
    if config.layout == "potted":
        if count != 1:
            raise ValueError(f"layout 'potted' holds exactly one plant, got {count}; use layout='row'")
        return np.zeros((1, 2))
    per_row = math.ceil(count / config.row_count) + 2
    cand = []
    for r in range(config.row_count):
        for k in range(-per_row, per_row + 1):
            cand.append((r * config.row_spacing_m, k * config.in_row_spacing_m))
    cand = np.array(cand)
    order = np.lexsort((cand[:, 1], np.hypot(cand[:, 0], cand[:, 1])))
    local = cand[order[:count]]
    # Local frame: +x away from the arm (the arm is at local -x), +y along the row.
    away = config.arm_azimuth_rad + math.pi
    c, s = math.cos(away), math.sin(away)
    return np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)


def _add_camera(parent: mujoco.MjsBody, name: str, cam: CameraConfig) -> None:
    parent.add_camera(name=name, pos=list(cam.position), quat=cam.quat_mujoco().tolist(), fovy=cam.fovy_deg)


def _exact_speedup_flags(model: mujoco.MjModel, keep_gravity: bool = False) -> int:
    """The scene's MuJoCo disable flags: gravity where it cancels (a speed-up) and the midphase (as recorded).

    - midphase: the bounding-volume trees only prune geom pairs before the same narrow-phase tests, so both
      find the same contacts, but not in the same order: with the trees on, a replay of 16 scripted
      episodes ends in other bits (measured, MuJoCo 4.1), and the trees cost 3 % of `mj_step` near the home
      pose while saving ~10 % of it when the arm works inside the plant. Off, as the pinned episodes
      (`tests/test_env_pinned.py`) were recorded; turning it on is a physics change (a new env version).
    - gravity, when every moving body is fully gravity-compensated (`gravcomp="1"`, the arm) as a passive
      force (not through actuators): gravity and its compensation then cancel exactly, so dropping both
      changes the motion by rounding only (~1e-14) and saves ~8 % of `mj_step`. Scenes with wind joints
      (heads that sag under gravity) and detachable tufts (`keep_gravity`: compensated until a cut
      releases them) keep gravity.
    """
    flags = int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    moving = model.body_weldid[1:] != 0  # bodies that move relative to the world
    compensated = model.body_gravcomp[1:] == 1.0
    if not keep_gravity and np.all(compensated | ~moving) and not np.any(model.jnt_actgravcomp):
        flags |= int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    return flags


def _with_body_masks(
    model: mujoco.MjModel, g_type: np.ndarray, g_aff: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(geom contype, geom conaffinity, body contype, body conaffinity): a body's masks are the OR of its
    geoms' (as MuJoCo compiles them; its broadphase filters body pairs by them)."""
    b_type, b_aff = np.zeros_like(model.body_contype), np.zeros_like(model.body_conaffinity)
    np.bitwise_or.at(b_type, model.geom_bodyid, g_type)
    np.bitwise_or.at(b_aff, model.geom_bodyid, g_aff)
    return g_type, g_aff, b_type, b_aff


@dataclass(frozen=True)
class SensingMasks:
    """The collision masks of a `plant_contact="sensed"` scene: the physics' (every compiled pair but
    arm-plant) and the sensing pass's (the compiled ones: every pair), each (geom contype, geom
    conaffinity, body contype, body conaffinity) as int32 arrays, and `model`: a copy of the compiled model
    under the sensing masks and with the midphase on (made by `install`), on which the sensing pass collides
    the scene's data, so that no step rewrites the physics' masks (two mask swaps cost about a third of the
    pass in Python). The copy holds the model as compiled: later edits of the scene model's collision
    geometry or options do not reach the sensing pass. The pass finds the contacts the compliant physics
    finds at the same pose, in another order (`data.contact`)."""

    physics: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    sensing: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    model: mujoco.MjModel | None = field(default=None, compare=False, repr=False)

    @classmethod
    def install(cls, model: mujoco.MjModel) -> SensingMasks:
        """Derive both mask sets from a compiled model, keep a copy of it under the sensing masks and leave
        the model with the physics' ones."""
        c_type, c_aff = model.geom_contype.copy(), model.geom_conaffinity.copy()
        plant, arm = (c_type & PLANT_BIT) != 0, (c_type & ARM_BIT) != 0
        # Physics: every compiled pair but arm-plant; a plant collider nothing else meets (all but falling
        # tufts) leaves the broadphase.
        p_type, p_aff = c_type.copy(), c_aff.copy()
        p_aff[plant] &= ~ARM_BIT
        p_aff[arm] &= ~PLANT_BIT
        p_type[plant & (p_aff == 0)] = 0
        sensing = _with_body_masks(model, c_type, c_aff)
        sensing_model = copy.copy(model)  # a deep copy (MuJoCo's mj_copyModel)
        cls.apply(sensing_model, sensing)
        # The midphase prunes geom pairs before the same narrow-phase tests: the same contacts in another
        # order (counts per organ unchanged), ~15 % of the pass (the physics' flags stay as recorded).
        sensing_model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
        masks = cls(_with_body_masks(model, p_type, p_aff), sensing, sensing_model)
        masks.apply(model, masks.physics)
        return masks

    @staticmethod
    def apply(model: mujoco.MjModel, m: tuple[np.ndarray, ...]) -> None:
        """Write a mask set (geom contype, geom conaffinity, body contype, body conaffinity) into `model`."""
        model.geom_contype[:], model.geom_conaffinity[:], model.body_contype[:], model.body_conaffinity[:] = m

    def collide(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """`mj_collision` of `data` under the sensing masks: on the sensing copy (`self.model`), else on
        `model` with the masks swapped in and the physics' ones restored after (also on error)."""
        if self.model is not None:
            mujoco.mj_collision(self.model, data)
            return
        self.apply(model, self.sensing)
        try:
            mujoco.mj_collision(model, data)
        finally:
            self.apply(model, self.physics)


def build_scene(
    plants: Plant | list[Plant], config: SceneConfig | None = None, robot: RobotDescription | None = None
) -> Scene:
    """Build and compile a harvesting scene.

    Args:
        plants: one plant or a list (plant 0 is the target; "potted" takes exactly one).
        config: scene options (default `SceneConfig()`).
        robot: the arm to attach (default `RobotDescription()`, the description's defaults: the UR5e cutter);
            every arm name in the scene is this instance's (`robot.names`).

    Returns:
        The compiled `Scene`, its data reset to the arm's `home` keyframe.

    Raises:
        ValueError: for an empty plant list, several plants with layout "potted", or malformed plants.
    """
    t0 = time.perf_counter()
    config = SceneConfig() if config is None else config
    robot = RobotDescription() if robot is None else robot
    plant_list = _check_plants(plants)
    xy = plant_positions(config, len(plant_list))
    spec = _new_spec(config)
    base_z = add_environment(spec, config, xy)
    positions = np.column_stack([xy, np.full(len(xy), base_z)])
    records: list[tuple[str, int, int, int, bool]] = []
    for i, p in enumerate(plant_list):
        add_plant(spec, p, i, positions[i], config, records)
    _attach_arm(spec, config, robot)
    if config.tcp_ref_site:  # controller="site": the TCP servos, disabled until the env switches to them
        _add_tcp_servos(spec, robot.scoped(robot.tcp_site))
    sensor_names = _add_cameras(spec, config, robot.names)

    model = spec.compile()
    model.opt.disableflags |= _exact_speedup_flags(model, keep_gravity=config.detachable_tufts)
    sensing = SensingMasks.install(model) if config.plant_contact == "sensed" else None
    geom_organ, geom_head, geom_plant, geom_is_collider = _geom_tables(model, records)
    head_sites, head_bodies, tuft_bodies, tuft_welds = _head_ids(model, plant_list, config)
    qadr, dadr, act, tcp_site, home_key = arm_indices(model, robot.names)
    scene = Scene(
        model=model,
        data=mujoco.MjData(model),
        config=config,
        plants=plant_list,
        plant_positions=positions,
        geom_organ=geom_organ,
        geom_head=geom_head,
        geom_plant=geom_plant,
        geom_is_collider=geom_is_collider,
        head_sites=head_sites,
        head_bodies=head_bodies,
        sensor_cameras=tuple(sensor_names),
        render_camera=names.RENDER_CAMERA,
        robot=robot,
        tcp_site=tcp_site,
        arm_qpos_adr=qadr,
        arm_dof_adr=dadr,
        arm_actuators=act,
        home_key=home_key,
        tuft_bodies=tuft_bodies,
        tuft_welds=tuft_welds,
        sensing_masks=sensing,
    )
    scene.reset()
    scene.build_time_s = time.perf_counter() - t0
    logger.debug(
        "built scene: %d plants, %d geoms in %.1f ms", len(plant_list), model.ngeom, 1e3 * scene.build_time_s
    )
    return scene


def _check_plants(plants: Plant | list[Plant]) -> list[Plant]:
    """`plants` as a list, each a `Plant` with faces (ValueError otherwise)."""
    plant_list = [plants] if isinstance(plants, Plant) else list(plants)
    for i, p in enumerate(plant_list):
        if not isinstance(p, Plant):
            raise ValueError(f"plants[{i}] is a {type(p).__name__}, expected safflower_env.plant.Plant")
        if len(p.faces) == 0:
            raise ValueError(f"plants[{i}] has no faces")
    return plant_list


def _new_spec(config: SceneConfig) -> mujoco.MjSpec:
    """An empty `MjSpec` with the scene's physics options and render settings."""
    spec = mujoco.MjSpec()
    spec.modelname = "safflower_pick"
    spec.option.timestep = config.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.degree = False
    # Depth precision and clipping: near 0.02 m, far 10 m (extent 2 m); offscreen buffer for 1280x960 renders.
    spec.stat.extent = 2.0
    spec.stat.center = [0.0, 0.0, 0.5]
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 5.0
    # No multisampling: segmentation ids and depth must not be blended across edges (a depth camera has no
    # anti-aliasing either), and single-sample rendering is faster.
    spec.visual.quality.offsamples = 0
    cams = config.rig.all_cameras
    spec.visual.global_.offwidth = max([1280, *(c.width for c in cams)])
    spec.visual.global_.offheight = max([960, *(c.height for c in cams)])
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    return spec


def _attach_arm(spec: mujoco.MjSpec, config: SceneConfig, robot: RobotDescription) -> None:
    """The arm (the robot description) on its pedestal, front (the base's -x) facing plant 0."""
    az = config.arm_azimuth_rad
    base_xy = config.arm_distance_m * np.array([math.cos(az), math.sin(az)])
    base_y_axis = np.array([-math.sin(az), math.cos(az)])
    base_xy = base_xy + robot.home_lateral_m * base_y_axis  # cancels the home TCP's lateral offset
    mount = spec.worldbody.add_body(
        name=names.ARM_MOUNT_BODY, pos=[*base_xy.tolist(), 0.0], quat=_yaw_quat(az).tolist()
    )
    if config.arm_base_height_m > 0:
        # Pedestal: a 0.09 m radius column, visual only (the arm cannot reach below its own base).
        h = config.arm_base_height_m
        mount.add_geom(
            name=names.PEDESTAL_GEOM,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.09, h / 2, 0],
            pos=[0, 0, h / 2],
            rgba=[0.3, 0.3, 0.32, 1],
            contype=0,
            conaffinity=0,
            group=2,
        )
    frame = mount.add_frame(pos=[0.0, 0.0, config.arm_base_height_m])
    arm = mujoco.MjSpec.from_file(str(robot.mjcf_path()))
    spec.attach(arm, prefix=robot.prefix, frame=frame)


def _add_tcp_servos(spec: mujoco.MjSpec, tcp_site: str) -> None:
    """`names.TCP_REF_SITE` (world body, at the origin) and six position servos on the site `tcp_site`
    referred to it (`names.tcp_servo(i)`: x, y, z, rx, ry, rz), in `TCP_SERVO_GROUP`, which the spec's
    options disable; their gains are set by `safflower_env.control_site.SiteController`."""
    spec.worldbody.add_site(name=names.TCP_REF_SITE, size=[0.004, 0.0, 0.0], group=5)
    for i in range(6):
        gear = [0.0] * 6
        gear[i] = 1.0
        spec.add_actuator(
            name=names.tcp_servo(i),
            trntype=mujoco.mjtTrn.mjTRN_SITE,
            target=tcp_site,
            refsite=names.TCP_REF_SITE,
            gear=gear,
            group=TCP_SERVO_GROUP,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            gainprm=[1.0] + [0.0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            biasprm=[0.0, -1.0] + [0.0] * 8,
            ctrllimited=0,
            forcelimited=1,
            forcerange=[-1.0, 1.0],
        )
    spec.option.disableactuator |= 1 << TCP_SERVO_GROUP


def _add_cameras(spec: mujoco.MjSpec, config: SceneConfig, arm_names: Any) -> list[str]:
    """The sensor cameras (fixed, then wrist) and the human render camera; returns the sensors' names."""
    sensor_names = []
    for i, cam in enumerate(config.rig.cameras):
        _add_camera(spec.worldbody, names.sensor_camera(i), cam)
        sensor_names.append(names.sensor_camera(i))
    if config.rig.wrist_camera is not None:
        _add_camera(spec.body(arm_names.flange_body), arm_names.wrist_camera, config.rig.wrist_camera)
        sensor_names.append(arm_names.wrist_camera)
    render_cam = CameraConfig(position=config.render_camera_position, target=config.render_camera_target)
    spec.worldbody.add_camera(
        name=names.RENDER_CAMERA,
        pos=list(render_cam.position),
        quat=render_cam.quat_mujoco().tolist(),
        fovy=config.render_fovy_deg,
    )
    return sensor_names


def _geom_tables(
    model: mujoco.MjModel, records: list[tuple[str, int, int, int, bool]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(organ, head, plant, is-collider) per geom (ngeom,) from the plants' (name, organ, head, plant,
    collider) records; background, no instance, -1, False elsewhere."""
    ngeom = model.ngeom
    geom_organ = np.full(ngeom, BACKGROUND, dtype=np.int64)
    geom_head = np.full(ngeom, NO_INSTANCE, dtype=np.int64)
    geom_plant = np.full(ngeom, -1, dtype=np.int64)
    geom_is_collider = np.zeros(ngeom, dtype=bool)
    for gname, organ, head, pi, is_col in records:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, gname)
        geom_organ[g], geom_head[g], geom_plant[g], geom_is_collider[g] = organ, head, pi, is_col
    return geom_organ, geom_head, geom_plant, geom_is_collider


def _head_ids(
    model: mujoco.MjModel, plant_list: list[Plant], config: SceneConfig
) -> tuple[dict, dict, dict, dict]:
    """({(plant, head): picking-point site id}, {...: head body id}, {(0, head): tuft body id},
    {(0, head): tuft weld id}; the last two only with detachable tufts)."""
    head_sites, head_bodies = {}, {}
    for pi, p in enumerate(plant_list):
        for h in p.heads:
            head_sites[(pi, h.id)] = mujoco.mj_name2id(
                model, mujoco.mjtObj.mjOBJ_SITE, names.head_site(pi, h.id)
            )
            head_bodies[(pi, h.id)] = mujoco.mj_name2id(
                model, mujoco.mjtObj.mjOBJ_BODY, names.head_body(pi, h.id)
            )
    tuft_bodies, tuft_welds = {}, {}
    if config.detachable_tufts:
        for h in plant_list[0].heads:
            tuft_bodies[(0, h.id)] = model.body(names.tuft_body(0, h.id)).id
            tuft_welds[(0, h.id)] = model.equality(names.tuft_weld(0, h.id)).id
    return head_sites, head_bodies, tuft_bodies, tuft_welds
