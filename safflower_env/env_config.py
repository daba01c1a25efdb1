"""Configuration of `SafflowerPick`: one frozen, validated dataclass behind the env's keyword arguments.

`gym.make("SafflowerPick-v0", obs_mode="goal", reward_type="sparse")` builds an `EnvConfig` from the keyword
arguments; unknown keys and invalid values raise `ValueError` naming the field and what is allowed.
This module imports neither gymnasium nor mujoco (numpy only).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from perception.pick_model import load_pick_model
from perception.picking_types import PickingConfig
from perception.validate import check_choice, check_flag, check_number
from safflower_env.plant import PRESETS, generate_plant
from safflower_env.plant.io import load_plant
from safflower_env.plant.types import Plant
from safflower_env.scene.config import FRUIT_BALL_COLLIDERS, PLANT_CONTACT_MODELS
from safflower_env.scene.user_plant import plant_from_mesh
from safflower_env.sensors.config import SensorRigConfig
from safflower_env.sensors.photometric import LIGHTINGS

OBS_MODES: tuple[str, ...] = ("state", "goal", "pointcloud", "rgb", "depth", "rgbd")
IMAGE_OBS_MODES: tuple[str, ...] = ("rgb", "depth", "rgbd")
"""Observation modes with per-camera images (`safflower_env.observation.observation_space`)."""
DEPTH_DTYPES: tuple[str, ...] = ("uint8", "float32")
"""Encodings of the image modes' depth (`EnvConfig.depth_dtype`)."""
TARGET_SOURCES: tuple[str, ...] = ("perception", "oracle")
PICKING_VARIANTS: tuple[str, ...] = ("paper", "corrected")
REACHABILITY_CHECKS: tuple[str, ...] = ("physical", "kinematic")
CONTROLS: tuple[str, ...] = ("ee_delta", "joint_delta")
CONTROLLERS: tuple[str, ...] = ("ik", "site")
"""`EnvConfig.controller` values: the Python DLS IK on joint servos (default) or TCP site servos."""
TOOL_ORIENTATIONS: tuple[str, ...] = ("head", "home")
REWARD_TYPES: tuple[str, ...] = ("dense", "sparse")
NOISE_MODES: tuple[str, ...] = ("off", "realistic")
PLANT_PRESET_NAMES: tuple[str, ...] = ("potted", "field")
SCENE_LAYOUTS: tuple[str, ...] = ("potted", "row")
RENDER_MODES: tuple[str, ...] = ("rgb_array", "depth_array", "human")
MAX_PLANT_BANK = 256
"""Most pre-built scenes per env: each holds a compiled scene and cached sensor frames (about 5 MiB)."""
MAX_RENDER_SIZE = 4096
"""Largest `render()` image side, pixels (the env sizes each scene's offscreen buffer to fit)."""
MAX_TORCH_THREADS = 256
MAX_PERCEPTION_CACHE = 256
"""Most cached perceptions per bank scene (`EnvConfig.perception_cache`)."""
PLANT_MESH_SUFFIXES: tuple[str, ...] = (".ply", ".obj", ".stl")
"""Mesh files `plant=` loads with `safflower_env.scene.plant_from_mesh` (a folder works too)."""
_CLOUD_SUFFIXES = (".txt", ".pcd", ".xyz", ".npz", ".npy", ".las", ".laz")
_PLANT_CACHE_SIZE = 4
_plant_cache: dict[tuple[str, tuple[tuple[str, int, int], ...]], Any] = {}


def _as_python_scalar(value: Any) -> Any:
    """`value`, with a numpy bool / integer / float scalar turned into the Python value (complex stays)."""
    return value.item() if isinstance(value, (np.bool_, np.integer, np.floating)) else value


@dataclass(frozen=True)
class EnvConfig:
    """Every argument of `SafflowerPickEnv` (defaults give the registered `SafflowerPick-v0`; v1 and v2
    change some, `safflower_env.registration.VERSION_DEFAULTS`).

    Attributes:
        obs_mode: "state" (flat vector), "goal" (Gymnasium-Robotics dict with observation / achieved_goal /
            desired_goal), "pointcloud" (dict: state vector + a fixed-size `(N, 6)` world-frame cloud), or
            "rgb" / "depth" / "rgbd" (dict: state vector + per sensor camera `<camera>_rgb` (H, W, 3) uint8
            and / or `<camera>_depth` (H, W, 1), encoded as `depth_dtype` says).
        target_source: "perception" (sensor cameras -> depth noise -> preprocessing -> PointSafNet -> picking
            rule) or "oracle" (ground-truth picking point). None picks "perception" when the shipped weights
            `assets/weights/pointsafnet.pt` exist, else "oracle" with a warning.
        weights: segmentation checkpoint for "perception": None (the shipped PointSafNet weights), a model
            name ("pointsafnet", ...) or a checkpoint path (`safflower train` writes RUN/best.pt), or
            "ground_truth" (the rendered organ labels instead of a network: isolates the sensing and
            picking-rule error from the network's).
        perception_votes: samples of the cloud the network labels per perception, in [1, 64], their class
            probabilities summed (`perception.segment.Segmenter`, votes). Default 1: one network pass, about
            half of a perception reset (`bench/env_step.py`); the offline commands vote over
            `perception.pipeline.DEFAULT_VOTES`.
        perception_cache: K, perceptions kept per bank scene for the reset's perception target, in
            [0, 256]. 0 (default): fresh sensing every reset (new depth noise, a new network input: a new
            perception error every episode). K > 0: each bank scene's K perceptions (sensing, depth noise,
            preprocessing, network, picking rule), each from its own noise draw, seeded by (`bank_seed`,
            scene, slot) alone, are computed lazily, once (on the first reset that draws the slot), and
            every reset draws a slot with the episode's generator: a perception reset then costs about what
            an oracle one does (`bench/env_step.py`), at a price: a plant shows K distinct perception
            errors over training instead of a fresh one per episode (a policy could learn them). The same
            seed gives the same slot and target on a fresh or a used env. Only for
            `target_source="perception"` (the harvest task's re-perception after a cut stays fresh).
        picking_variant: picking rule of "perception": "corrected" (default: the paper's rule with its
            single-view bias removed, using the sensor camera's position; see `perception.picking`) or
            "paper" (the published centroid + OBB rule exactly, ~5 mm off on single-camera clouds).
        pick_model: the learned per-head correction on top of the corrected rule
            (`perception.picking_types.PickingConfig.pick_model`): "shipped" (default,
            `assets/weights/pick_model.json`), the path of a model JSON, or None (the geometric rule alone).
        control: "ee_delta" (3-D TCP translation, orientation held, damped-least-squares IK) or "joint_delta"
            (one target increment per arm joint).
        controller: what turns an "ee_delta" action into motion. "ik" (default): the damped-least-squares
            IK in Python (`safflower_env.control.TcpController`) sets the joint servos' targets. "site"
            (`SafflowerPick-v2`'s default, only with "ee_delta"): the arm's servos act on the TCP site
            instead (MuJoCo's site transmission with a reference site, `safflower_env.control_site`): a
            Cartesian spring at the TCP in C at every physics substep, the step writes only its setpoint
            (the desired TCP, kept within `max_ee_step_m` of the measured one). The same scenes and targets
            (the bank's checks run with the joint servos), another control law: other motion for the same
            actions.
        tool_orientation: TCP orientation that "ee_delta" holds during an episode. "head" (default): the
            cutter turned so that its blade plane is perpendicular to the target's (observed) head axis, the
            way a harvester aligns its cutter with the perceived head before cutting (tool y = axis, tool z
            = the home tool axis projected onto the neck plane); a head whose aligned pose fails the
            reachability check keeps the home orientation. "home": the home pose's orientation for every
            target (blades level whatever the head's tilt).
        reward_type: "dense" (-distance - contact penalties + success bonus) or "sparse"
            (-(distance > tolerance)).
        tolerance: success radius around the target picking point, metres, in (0, 0.1].
        noise: depth-sensor noise of the sensor cameras, "realistic" (stereo model of
            `safflower_env.sensors.noise`, default) or "off".
        cameras: sensor-camera rig, a preset name ("single", "rig3", "single_wrist", "rig3_wrist"), a count
            1..3 of fixed cameras on a ring around the plant, or a `safflower_env.sensors.SensorRigConfig`
            (any cameras: poses, resolutions, fields of view, a wrist camera); checked and turned into a rig
            in one place, `SensorRigConfig.of` (`EnvConfig.rig`).
        plant: the plant of the scene. A generator preset name ("potted", "field") or a
            `safflower_env.plant.PlantConfig`: each bank entry draws a procedural plant. Or one fixed plant,
            e.g. a user's reconstructed plant: a `safflower_env.plant.Plant` (what
            `safflower_env.scene.plant_from_mesh` and `safflower_env.plant.load_plant` return), or the path
            (str or PathLike) of what those read with their defaults (metres, z up): a labelled mesh file
            (.ply with a face or vertex `label`, .obj with groups named after the classes, .stl), a folder
            of organ files (`stem.ply`, `leaf.obj`, ...) or a folder written by `safflower plant`
            (`plant.json` + organ PLYs). The path is loaded when the config is made (errors name the file);
            for other units or a y-up mesh call `plant_from_mesh(path, scale=..., up_axis=...)` and pass the
            `Plant`. A fixed plant stands in every bank entry (and at every position of the "row" scene),
            so `plant_bank_size=1` builds it once; it needs at least one harvestable head.
        scene: scene layout, "potted" (one plant in a pot) or "row" (a field row; neighbours occlude).
        wind: heads on damped spring joints swayed by a random force (drawn from the env's `np_random`).
        plant_contact: how the arm meets the plant (`safflower_env.scene.SceneConfig.plant_contact`):
            "compliant" (default: contacts in every physics step, the plant yields almost freely), "sensed"
            (the plant yields freely: the contacts are found once per control step, for the reward and
            `info["contacts"]`, and never enter the physics; faster while the arm works in the plant,
            `bench/env_step.py`; the "physical" reachability check then meets no plant forces either) or
            "rigid" (solid plant colliders).
        fruit_ball_collider: the fruit balls' colliders (`safflower_env.scene.SceneConfig`): "ellipsoid"
            (default: the plant's near-spherical ellipsoids) or "sphere" (each the sphere of the same
            volume: closed-form collisions with the arm, a cheaper contact pass; `SafflowerPick-v1`).
        render_mode: None, "rgb_array", "depth_array" (metres) or "human" (needs a display).
        render_width: width of `render()` images, pixels, in [16, 4096] (each scene's offscreen buffer is
            sized to fit).
        render_height: height of `render()` images, pixels, in [16, 4096].
        plant_bank_size: number of pre-built scenes (plants generated and compiled once per env instance, on
            first use; about 5 MiB each, released by `close()`); each reset draws one with `np_random`.
            In [1, 256].
        reachability: which heads count as reachable targets. "physical" (default): the IK solution for the
            picking point (held TCP orientation), held by the arm's servos for 1 s of simulation against the
            plant colliders, keeps the TCP within `tolerance` of the picking point (the cutter fits around the
            head); "kinematic": the IK reaches the point within 2 mm (collisions ignored).
        bank_seed: seed of the scene bank (entry i is generated from (bank_seed, i)), >= 0.
        pointcloud_points: N, points of the observed cloud in "pointcloud" mode, in [16, 65536].
        pointcloud_every_k: re-render the observed cloud or images every k control steps ("pointcloud" and
            image modes), in [1, 1000].
        lighting: the scene's lights, a key of `safflower_env.sensors.photometric.LIGHTINGS`: "fixed"
            (default: the scene's own sun, fill and headlight), "randomised" (sun elevation, azimuth and
            intensity, fill, ambient, headlight, specular and colour temperature drawn per bank entry, from
            the bank seed: every plant of the bank under its own light, the same on every env with that
            seed), or a named held-out setting ("low_sun", "overcast"); it changes what the cameras see
            (images, point clouds, perception), not the physics.
        pointcloud_reuse_static: re-sense the observed cloud from the static scene's frames, rendered once per
            plant, and one depth pass of the moving geoms (the arm) per fixed camera, which hides what it
            covers: the same clean cloud as a full three-pass render, bit for bit, at a fraction of the cost.
            Depth noise is then drawn on the whole plant frame (no flying pixels along the arm's outline).
            Cameras that move, moving plant parts (wind) or moving lights always get the full render. Keeps
            one more frame per fixed camera and bank entry (~4 MiB at 640 x 480).
        image_width, image_height: pixels of the image observations ("rgb", "depth", "rgbd"), in
            [16, 1024]; each sensor camera keeps its vertical field of view.
        depth_dtype: the depth images of the "depth" and "rgbd" modes: "uint8" (default; an image SB3's CNN
            takes: 0 where there is no depth, else 1..255 linear over the camera's depth range
            [min_range_m, max_range_m], `safflower_env.observation.depth_to_uint8`, 11 mm steps for the
            default 0.1-3 m camera) or "float32" (metres, 0 where out of range).
        terminate_on_success: end the episode (terminated=True) when the TCP is within `tolerance` of the
            target.
        control_hz: control rate, Hz, in (0, 1000].
        frame_skip: physics steps per control step, in [1, 1000]; the env sets the scene's physics timestep to
            1 / (control_hz * frame_skip) (default 5 -> 0.01 s, as Gymnasium's Pusher; the arm's position
            servos and the implicit-fast integrator are stable there), at most 0.01 s, or 1/60 s with
            plant_contact="sensed" and controller="site" (`SafflowerPick-v3`: frame_skip 3).
        max_ee_step_m: TCP translation of a full-scale `ee_delta` action per step, metres, in (0, 0.05].
        max_joint_step_rad: joint-target increment of a full-scale `joint_delta` action, radians, in (0, 0.5].
        init_qpos_noise_rad: half-width of the uniform noise added to the home joint angles at reset, radians,
            in [0, 0.2].
        ik_damping: damping lambda of the damped-least-squares IK, in (0, 1].
        distance_weight: dense reward weight of the TCP-target distance (per metre), in [0, 1000].
        filament_penalty: dense reward penalty per step with arm-filament contact (flower damage),
            in [0, 1000].
        stem_penalty: dense reward penalty per step with arm-stem contact, in [0, 1000].
        leaf_penalty: dense reward penalty per step with arm-leaf contact, in [0, 1000].
        success_bonus: dense reward bonus on a step that ends within `tolerance`, in [0, 1000].
        wind_force_n: standard deviation of the wind force on each head, newtons, in [0, 10].
        wind_tau_s: correlation time of the wind force (Ornstein-Uhlenbeck), seconds, in (0, 100].
        torch_threads: torch intra-op threads, and the BLAS libraries' threads (threadpoolctl), while
            perception runs (set around each perception call and restored after), in [1, 256], or None to
            leave both alone. Default 1: one env per
            process is the usual layout (vector envs, dataset workers), and many threads per process
            oversubscribe the cores (one PointSafNet call: 32 ms with 1 thread, 1.29 s with every core
            while the other cores were busy). In a process forked after torch was used, 1 is enforced.
    """

    obs_mode: str = "state"
    target_source: str | None = None
    weights: str | None = None
    perception_votes: int = 1
    perception_cache: int = 0
    picking_variant: str = "corrected"
    pick_model: str | None = "shipped"
    control: str = "ee_delta"
    controller: str = "ik"
    tool_orientation: str = "head"
    reward_type: str = "dense"
    tolerance: float = 0.005
    noise: str = "realistic"
    cameras: Any = "single"
    plant: Any = "potted"
    scene: str = "potted"
    wind: bool = False
    plant_contact: str = "compliant"
    fruit_ball_collider: str = "ellipsoid"
    render_mode: str | None = None
    render_width: int = 480
    render_height: int = 480
    plant_bank_size: int = 8
    reachability: str = "physical"
    bank_seed: int = 0
    pointcloud_points: int = 1024
    pointcloud_every_k: int = 5
    pointcloud_reuse_static: bool = True
    lighting: str = "fixed"
    image_width: int = 128
    image_height: int = 128
    depth_dtype: str = "uint8"
    terminate_on_success: bool = True
    control_hz: float = 20.0
    frame_skip: int = 5
    max_ee_step_m: float = 0.02
    max_joint_step_rad: float = 0.1
    init_qpos_noise_rad: float = 0.01
    ik_damping: float = 0.05
    distance_weight: float = 1.0
    filament_penalty: float = 0.5
    stem_penalty: float = 0.1
    leaf_penalty: float = 0.05
    success_bonus: float = 1.0
    wind_force_n: float = 0.05
    wind_tau_s: float = 0.5
    torch_threads: int | None = 1

    def __post_init__(self) -> None:
        for f in fields(self):  # numpy scalars (np.float32(0.01), np.int64(4)) count as their Python values
            value = getattr(self, f.name)
            converted = _as_python_scalar(value)
            if converted is not value:
                object.__setattr__(self, f.name, converted)
        check_choice("", "obs_mode", self.obs_mode, OBS_MODES)
        if self.target_source is not None:
            check_choice("", "target_source", self.target_source, TARGET_SOURCES)
        if self.weights is not None and (not isinstance(self.weights, str) or not self.weights):
            raise ValueError(
                f"weights={self.weights!r} is invalid; give None, a model name, a checkpoint path or "
                "'ground_truth'"
            )
        check_number("", "perception_votes", self.perception_votes, 1, 64, integer=True)
        check_number("", "perception_cache", self.perception_cache, 0, MAX_PERCEPTION_CACHE, integer=True)
        if self.perception_cache and self.target_source == "oracle":
            raise ValueError(
                f"perception_cache={self.perception_cache} caches perception targets; it needs "
                "target_source='perception' (got 'oracle'); give perception_cache=0 for oracle targets"
            )
        check_choice("", "picking_variant", self.picking_variant, PICKING_VARIANTS)
        PickingConfig(variant=self.picking_variant, pick_model=self.pick_model)  # None or a non-empty str
        if self.pick_model is not None:
            load_pick_model(self.pick_model)  # "shipped" or a model file (one-line errors)
        check_choice("", "control", self.control, CONTROLS)
        check_choice("", "controller", self.controller, CONTROLLERS)
        if self.controller == "site" and self.control != "ee_delta":
            raise ValueError(
                f"controller='site' drives the TCP; it needs control='ee_delta' (got {self.control!r})"
            )
        check_choice("", "tool_orientation", self.tool_orientation, TOOL_ORIENTATIONS)
        check_choice("", "reward_type", self.reward_type, REWARD_TYPES)
        check_number("", "tolerance", self.tolerance, 0.0, 0.1, lo_open=True)
        check_choice("", "noise", self.noise, NOISE_MODES)
        self.rig  # noqa: B018  (checks `cameras`: `SensorRigConfig.of` raises on a bad value)
        plant_source(self.plant)  # validates (and loads a path once; cached per file version)
        check_choice("", "scene", self.scene, SCENE_LAYOUTS)
        check_flag("", "wind", self.wind)

        check_choice("", "plant_contact", self.plant_contact, tuple(PLANT_CONTACT_MODELS))
        check_choice("", "fruit_ball_collider", self.fruit_ball_collider, FRUIT_BALL_COLLIDERS)
        if self.render_mode is not None:
            check_choice("", "render_mode", self.render_mode, RENDER_MODES)
        check_number("", "render_width", self.render_width, 16, MAX_RENDER_SIZE, integer=True)
        check_number("", "render_height", self.render_height, 16, MAX_RENDER_SIZE, integer=True)
        check_number("", "plant_bank_size", self.plant_bank_size, 1, MAX_PLANT_BANK, integer=True)
        check_choice("", "reachability", self.reachability, REACHABILITY_CHECKS)
        check_number("", "bank_seed", self.bank_seed, 0, 2**63 - 1, integer=True)
        check_number("", "pointcloud_points", self.pointcloud_points, 16, 65536, integer=True)
        check_number("", "pointcloud_every_k", self.pointcloud_every_k, 1, 1000, integer=True)
        check_number("", "image_width", self.image_width, 16, 1024, integer=True)
        check_number("", "image_height", self.image_height, 16, 1024, integer=True)
        check_choice("", "depth_dtype", self.depth_dtype, DEPTH_DTYPES)
        check_flag("", "terminate_on_success", self.terminate_on_success)
        check_flag("", "pointcloud_reuse_static", self.pointcloud_reuse_static)

        check_choice("", "lighting", self.lighting, tuple(LIGHTINGS))
        check_number("", "control_hz", self.control_hz, 0.0, 1000.0, lo_open=True)
        check_number("", "frame_skip", self.frame_skip, 1, 1000, integer=True)
        check_number("", "max_ee_step_m", self.max_ee_step_m, 0.0, 0.05, lo_open=True)
        check_number("", "max_joint_step_rad", self.max_joint_step_rad, 0.0, 0.5, lo_open=True)
        check_number("", "init_qpos_noise_rad", self.init_qpos_noise_rad, 0.0, 0.2)
        check_number("", "ik_damping", self.ik_damping, 0.0, 1.0, lo_open=True)
        for name in ("distance_weight", "filament_penalty", "stem_penalty", "leaf_penalty", "success_bonus"):
            check_number("", name, getattr(self, name), 0.0, 1000.0)
        check_number("", "wind_force_n", self.wind_force_n, 0.0, 10.0)
        check_number("", "wind_tau_s", self.wind_tau_s, 0.0, 100.0, lo_open=True)
        if self.torch_threads is not None:
            check_number("", "torch_threads", self.torch_threads, 1, MAX_TORCH_THREADS, integer=True)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """A config from env keyword arguments; unknown names raise ValueError listing the valid ones."""
        valid = [f.name for f in fields(cls)]
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise ValueError(
                f"unknown SafflowerPick argument(s) {', '.join(unknown)}; valid arguments: {', '.join(valid)}"
            )
        return cls(**kwargs)

    def replace(self, **changes: Any) -> EnvConfig:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    @property
    def rig(self) -> Any:
        """The sensor rig of `cameras` (a `safflower_env.sensors.SensorRigConfig`; `SensorRigConfig.of`)."""
        return SensorRigConfig.of(self.cameras)

    @property
    def camera_count(self) -> int:
        """Number of fixed sensor cameras of the rig."""
        return len(self.rig.cameras)


# ----------------------------------------------------------------------------------------------- plant
def _plant_error(plant: Any, why: str) -> ValueError:
    small = isinstance(plant, (str, os.PathLike, int, float)) or plant is None
    shown = repr(plant) if small else f"<{type(plant).__name__}>"  # not a Plant's arrays
    return ValueError(f"plant={shown} is invalid; {why}".replace("\n", " "))


def _check_fixed_plant(plant: Any, shown: Any) -> Any:
    """`plant` (a `Plant`) when it can stand in the scene, else ValueError naming what is missing."""
    if len(plant.faces) == 0:
        raise _plant_error(shown, "the plant mesh has no faces")
    if not plant.heads:
        raise _plant_error(
            shown, "the plant has no flower head (no filament or fruit_ball faces); label the head faces"
        )
    if not any(h.harvestable for h in plant.heads):
        raise _plant_error(shown, f"none of the plant's {len(plant.heads)} heads is harvestable")
    return plant


def _file_versions(path: Path) -> tuple[tuple[str, int, int], ...]:
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    return tuple((p.name, p.stat().st_mtime_ns, p.stat().st_size) for p in files)


def _load_plant_path(plant: str | os.PathLike) -> Any:
    """The `Plant` at a mesh file or folder (`EnvConfig.plant`), loaded once per file version."""
    path = Path(plant).expanduser()
    if not path.exists():
        raise _plant_error(
            plant,
            f"give a preset name ({', '.join(repr(p) for p in PLANT_PRESET_NAMES)}), a PlantConfig, a Plant "
            f"(safflower_env.scene.plant_from_mesh) or the path of a labelled mesh file "
            f"({', '.join(PLANT_MESH_SUFFIXES)}) or folder; no such file or folder",
        )
    suffix = path.suffix.lower()
    if path.is_file() and suffix in _CLOUD_SUFFIXES:
        raise _plant_error(
            plant,
            f"{suffix} is a point-cloud format and the scene needs a surface: give a labelled mesh "
            f"({', '.join(PLANT_MESH_SUFFIXES)}) or a folder of organ meshes",
        )
    if path.is_file() and suffix not in PLANT_MESH_SUFFIXES:
        raise _plant_error(
            plant, f"unknown mesh type {suffix or '(none)'!r}; valid: {', '.join(PLANT_MESH_SUFFIXES)}"
        )
    key = (str(path.resolve()), _file_versions(path))
    if key in _plant_cache:
        return _plant_cache[key]

    try:
        loaded = load_plant(path) if (path / "plant.json").is_file() else plant_from_mesh(path)
    except Exception as exc:  # trimesh and the readers raise many types; the message names the file
        raise _plant_error(plant, f"could not load it as a plant ({type(exc).__name__}: {exc})") from None
    _check_fixed_plant(loaded, plant)
    while len(_plant_cache) >= _PLANT_CACHE_SIZE:
        _plant_cache.pop(next(iter(_plant_cache)))
    _plant_cache[key] = loaded
    return loaded


def plant_source(plant: Any) -> Any:
    """What an `EnvConfig.plant` value stands for: a `PlantConfig` to generate from, or one fixed `Plant`.

    Args:
        plant: a preset name, a `PlantConfig`, a `Plant`, or the path of a mesh file or folder.

    Returns:
        The preset's or given `PlantConfig`, the given `Plant`, or the `Plant` loaded from the path.

    Raises:
        ValueError: one line naming the value and what is wrong (unknown preset, missing or unreadable
            file, a point-cloud file, a plant without a harvestable head, another type).
    """
    if isinstance(plant, str) and plant in PLANT_PRESET_NAMES:
        return PRESETS[plant]
    if type(plant).__name__ == "PlantConfig":
        return plant
    if isinstance(plant, str) and not plant.strip():
        raise _plant_error(plant, f"valid preset names: {', '.join(repr(p) for p in PLANT_PRESET_NAMES)}")
    if isinstance(plant, (str, os.PathLike)):
        return _load_plant_path(plant)

    if isinstance(plant, Plant):
        return _check_fixed_plant(plant, plant)
    raise _plant_error(
        plant,
        f"give a preset name ({', '.join(repr(p) for p in PLANT_PRESET_NAMES)}), a "
        "safflower_env.plant.PlantConfig, a safflower_env.plant.Plant (safflower_env.scene.plant_from_mesh) "
        "or the path of a labelled mesh file or folder",
    )


def make_plant(source: Any, rng: np.random.Generator) -> Any:
    """A `Plant` of a `plant_source` result: the fixed `Plant` itself, else one generated with `rng`."""

    if isinstance(source, Plant):
        return source

    return generate_plant(source, rng)
