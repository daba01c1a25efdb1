"""An `EnvConfig` resolved once into the typed parts the env's pieces take.

The env keeps the flat, validated `EnvConfig` (every field a `gym.make` keyword argument) and resolves it
once, at construction, into `EnvParts`: the sensor rig (`SensorRigConfig.of`), the plant source (a
`PlantConfig` to generate from or one fixed `Plant`, a mesh path loaded once), the controller settings
(`ControlParts`, with its `IKConfig` and physics timestep) and the sensing settings (`SensingParts`). The
bank, the scene builder and the tasks are handed these parts instead of re-deriving them from the flat
fields. Each part is filled from the config's fields of the same names (no hand copies; a test checks that
every config field has one home).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from safflower_env.control import IKConfig
from safflower_env.env_config import EnvConfig, plant_source
from safflower_env.sensors.config import SensorRigConfig

__all__ = ["ENV_LEVEL_FIELDS", "ControlParts", "EnvParts", "SensingParts"]

ENV_LEVEL_FIELDS: tuple[str, ...] = (
    "obs_mode", "target_source", "reward_type", "tolerance", "scene", "wind", "plant_contact",
    "fruit_ball_collider", "render_mode", "render_width", "render_height", "plant_bank_size", "reachability",
    "bank_seed", "terminate_on_success", "distance_weight", "filament_penalty", "stem_penalty",
    "leaf_penalty", "success_bonus", "wind_force_n", "wind_tau_s",
)  # fmt: skip
"""`EnvConfig` fields the env, the scene options and the task read as they are (the reward's through
`ReachReward.from_config`, by name)."""


def _by_name(cls: type, cfg: EnvConfig, **resolved: Any) -> Any:
    """`cls` filled from `cfg`'s fields of the same names, plus the `resolved` ones."""
    names = [f.name for f in fields(cls) if f.name not in resolved]
    return cls(**{n: getattr(cfg, n) for n in names}, **resolved)


@dataclass(frozen=True)
class ControlParts:
    """How the arm is driven (the `EnvConfig` fields of the same names, and the IK they give).

    Attributes:
        control, controller, tool_orientation, control_hz, frame_skip, max_ee_step_m, max_joint_step_rad,
            init_qpos_noise_rad, ik_damping: as in `EnvConfig`.
        ik: the damped-least-squares IK settings (`ik_damping`).
    """

    control: str
    controller: str
    tool_orientation: str
    control_hz: float
    frame_skip: int
    max_ee_step_m: float
    max_joint_step_rad: float
    init_qpos_noise_rad: float
    ik_damping: float
    ik: IKConfig

    @property
    def physics_timestep_s(self) -> float:
        """The scene's physics timestep, `1 / (control_hz * frame_skip)` seconds."""
        return 1.0 / (self.control_hz * self.frame_skip)


@dataclass(frozen=True)
class SensingParts:
    """What the sensors see and how perception runs (the `EnvConfig` fields of the same names).

    Attributes:
        rig: the sensor rig of `cameras` (`SensorRigConfig.of`).
        cameras, noise, lighting, weights, perception_votes, perception_cache, picking_variant, pick_model,
            torch_threads, pointcloud_points, pointcloud_every_k, pointcloud_reuse_static, image_width,
            image_height, depth_dtype: as in `EnvConfig`.
    """

    rig: SensorRigConfig
    cameras: Any
    noise: str
    lighting: str
    weights: str | None
    perception_votes: int
    perception_cache: int
    picking_variant: str
    pick_model: str | None
    torch_threads: int | None
    pointcloud_points: int
    pointcloud_every_k: int
    pointcloud_reuse_static: bool
    image_width: int
    image_height: int
    depth_dtype: str


@dataclass(frozen=True, eq=False)
class EnvParts:
    """An `EnvConfig` resolved once (`EnvParts.of`).

    Attributes:
        config: the flat config it was resolved from.
        plant: the plant source: a `PlantConfig` each bank entry generates from, or one fixed `Plant`.
        control: the controller settings (`ControlParts`).
        sensing: the sensing settings and the rig (`SensingParts`).
    """

    config: EnvConfig
    plant: Any
    control: ControlParts
    sensing: SensingParts

    @classmethod
    def of(cls, cfg: EnvConfig) -> EnvParts:
        """Resolve `cfg` (a mesh path plant is loaded here, once per file version)."""
        return cls(
            config=cfg,
            plant=plant_source(cfg.plant),
            control=_by_name(ControlParts, cfg, ik=IKConfig(damping=cfg.ik_damping)),
            sensing=_by_name(SensingParts, cfg, rig=SensorRigConfig.of(cfg.cameras)),
        )

    @property
    def rig(self) -> SensorRigConfig:
        """The sensor rig (`sensing.rig`)."""
        return self.sensing.rig
