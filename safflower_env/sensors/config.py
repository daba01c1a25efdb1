"""Sensor configuration: RGB-D cameras (D435-class defaults) and camera rigs.

Pure dataclasses + numpy (no mujoco import), so the scene builder can read them to place cameras.
World frame: metres, x/y origin at the target plant's stem, z = 0 on the floor, +z up; the arm stands on the
-x side by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from perception.validate import check_choice, check_number, check_vec3
from safflower_env.plant.geometry import quat_from_matrix

CameraMount = Literal["world", "wrist"]
RigPreset = Literal["single", "rig3", "single_wrist", "rig3_wrist"]
RIG_PRESETS: tuple[str, ...] = ("single", "rig3", "single_wrist", "rig3_wrist")
MAX_RING_CAMERAS = 3
"""Most fixed cameras a camera count gives (`SensorRigConfig.of`)."""

DEFAULT_TARGET: tuple[float, float, float] = (0.0, 0.0, 0.55)
"""Default look-at point, metres: above the pot (0.15 m) at mid-canopy height of a potted plant."""


@dataclass(frozen=True)
class CameraConfig:
    """One pinhole RGB-D camera (square pixels, principal point at the image centre).

    Attributes:
        width: image width, pixels (16..4096; D435 depth 640 default).
        height: image height, pixels (16..4096).
        hfov_deg: horizontal field of view, degrees (10..150; D435 depth ~87).
        fx: focal length in pixels; overrides `hfov_deg` when given (> 0).
        min_range_m: nearest valid depth, metres (D435 ~0.1 at 640x480).
        max_range_m: farthest valid depth, metres (> min_range_m; 3 m default).
        position: camera centre, metres (world frame; the flange frame for `mount="wrist"`).
        target: look-at point in the same frame, metres (must differ from `position`).
        up: approximate up direction of the image in the same frame (not parallel to the view direction).
        mount: "world" (fixed sensor) or "wrist" (rigidly on the arm's tool flange).
    """

    width: int = 640
    height: int = 480
    hfov_deg: float = 87.0
    fx: float | None = None
    min_range_m: float = 0.1
    max_range_m: float = 3.0
    position: tuple[float, float, float] = (0.55, -0.3, 0.85)
    target: tuple[float, float, float] = DEFAULT_TARGET
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    mount: CameraMount = "world"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            check_number("CameraConfig", name, getattr(self, name), 16, 4096, integer=True)
        check_number("CameraConfig", "hfov_deg", self.hfov_deg, 10.0, 150.0)
        if self.fx is not None and not (math.isfinite(self.fx) and self.fx > 0):
            raise ValueError(
                f"CameraConfig.fx must be a positive focal length in pixels or None, got {self.fx!r}"
            )
        if not 0.0 < self.min_range_m < self.max_range_m <= 100.0:
            raise ValueError(
                "CameraConfig needs 0 < min_range_m < max_range_m <= 100 metres, got "
                f"{self.min_range_m!r}, {self.max_range_m!r}"
            )
        for name in ("position", "target", "up"):
            check_vec3("CameraConfig", name, getattr(self, name))
        check_choice("CameraConfig", "mount", self.mount, ("world", "wrist"))
        view = np.subtract(self.target, self.position)
        if np.linalg.norm(view) < 1e-6:
            raise ValueError("CameraConfig.target must differ from CameraConfig.position")
        if np.linalg.norm(np.cross(view / np.linalg.norm(view), self.up)) < 1e-3:
            raise ValueError(
                "CameraConfig.up must not be parallel to the viewing direction (target - position)"
            )

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (fx = fy)."""
        if self.fx is not None:
            return float(self.fx)
        return self.width / 2.0 / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view, degrees (what MuJoCo's camera `fovy` takes)."""
        return math.degrees(2.0 * math.atan(self.height / 2.0 / self.focal_px))

    def intrinsics(self) -> np.ndarray:
        """(3, 3) float64 pinhole matrix K; pixel (u, v) = column, row index, pixel centres at integers."""
        f = self.focal_px
        return np.array(
            [[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]]
        )

    def rotation_mujoco(self) -> np.ndarray:
        """(3, 3) rotation of the MuJoCo camera frame (x right, y up, view along -z) in its parent frame."""
        forward = np.subtract(self.target, self.position).astype(np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return np.stack([right, up, -forward], axis=1)

    def quat_mujoco(self) -> np.ndarray:
        """(4,) unit quaternion (w, x, y, z) of `rotation_mujoco()`."""
        return quat_from_matrix(self.rotation_mujoco())


def ring_cameras(
    count: int,
    radius_m: float = 0.6,
    height_m: float = 0.85,
    target: tuple[float, float, float] = DEFAULT_TARGET,
    first_azimuth_rad: float = 0.0,
    **camera_kwargs: object,
) -> tuple[CameraConfig, ...]:
    """`count` fixed cameras evenly spaced on a horizontal circle around the plant, all looking at `target`.

    Args:
        count: number of cameras (>= 1).
        radius_m: horizontal distance from the plant axis, metres.
        height_m: camera height above the floor, metres.
        target: common look-at point, metres.
        first_azimuth_rad: azimuth of the first camera about +z from +x, radians (the arm stands at pi).
        **camera_kwargs: further `CameraConfig` fields (resolution, hfov_deg, ...).
    """
    if count < 1:
        raise ValueError(f"ring_cameras count must be >= 1, got {count}")
    if radius_m <= 0:
        raise ValueError(f"ring_cameras radius_m must be > 0 metres, got {radius_m}")
    cams = []
    for i in range(count):
        az = first_azimuth_rad + 2.0 * math.pi * i / count
        pos = (target[0] + radius_m * math.cos(az), target[1] + radius_m * math.sin(az), height_m)
        cams.append(CameraConfig(position=pos, target=target, **camera_kwargs))  # type: ignore[arg-type]
    return tuple(cams)


def default_wrist_camera() -> CameraConfig:
    """A close-range (D405-class) camera on the tool flange, 6 cm off the tool axis, looking along it.

    Flange frame: +z is the tool axis; the camera sits at y = +0.06 m, z = 0.03 m and looks at a point 0.3 m
    ahead on the axis, image up = flange +y. D405-class range 0.07-0.5 m, HFOV ~87 deg.
    """
    return CameraConfig(
        width=424,
        height=240,
        hfov_deg=87.0,
        min_range_m=0.07,
        max_range_m=0.5,
        position=(0.0, 0.06, 0.03),
        target=(0.0, 0.0, 0.3),
        up=(0.0, 1.0, 0.0),
        mount="wrist",
    )


def _default_cameras() -> tuple[CameraConfig, ...]:
    return (CameraConfig(),)


@dataclass(frozen=True)
class SensorRigConfig:
    """The set of sensor cameras in a scene.

    Attributes:
        cameras: fixed (world-mounted) cameras, in render order (`sensor0`, `sensor1`, ...).
        wrist_camera: optional camera on the tool flange (`mount="wrist"`), rendered after the fixed ones.
    """

    cameras: tuple[CameraConfig, ...] = field(default_factory=_default_cameras)
    wrist_camera: CameraConfig | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.cameras, tuple) or not all(isinstance(c, CameraConfig) for c in self.cameras):
            raise ValueError("SensorRigConfig.cameras must be a tuple of CameraConfig")
        if any(c.mount != "world" for c in self.cameras):
            raise ValueError(
                "SensorRigConfig.cameras must all have mount='world'; use wrist_camera for the arm"
            )
        if self.wrist_camera is not None and self.wrist_camera.mount != "wrist":
            raise ValueError("SensorRigConfig.wrist_camera must have mount='wrist'")
        if not self.cameras and self.wrist_camera is None:
            raise ValueError("SensorRigConfig needs at least one camera")

    @classmethod
    def preset(cls, name: str) -> SensorRigConfig:
        """A named rig: "single" (one D435 beside the plant), "rig3" (three fixed cameras 120 deg apart
        around the plant, the paper's proposal), "single_wrist" / "rig3_wrist" (plus the wrist camera)."""
        if name not in RIG_PRESETS:
            raise ValueError(f"unknown rig preset {name!r}; valid presets: {', '.join(RIG_PRESETS)}")
        # rig3: azimuths 0, 120, 240 deg; the arm stands at 180 deg, 60 deg from the nearest camera.
        cams = ring_cameras(3) if name.startswith("rig3") else _default_cameras()
        wrist = default_wrist_camera() if name.endswith("_wrist") else None
        return cls(cameras=cams, wrist_camera=wrist)

    @classmethod
    def of(cls, cameras: object) -> SensorRigConfig:
        """The rig of a `cameras=` value (the env's): a rig as given, a preset name (`preset`), or a count
        1..3 of fixed cameras on a ring around the plant (1: the "single" preset). The one place that
        checks, counts and builds it: ValueError naming the value and what is valid otherwise."""
        if isinstance(cameras, SensorRigConfig):
            return cameras
        if isinstance(cameras, str):
            check_choice("", "cameras", cameras, RIG_PRESETS)
            return cls.preset(cameras)
        if isinstance(cameras, bool) or not isinstance(cameras, int):
            raise ValueError(
                f"cameras={cameras!r} is invalid; give a preset name ({', '.join(RIG_PRESETS)}), "
                f"a camera count 1..{MAX_RING_CAMERAS} or a SensorRigConfig"
            )
        check_number("", "cameras", cameras, 1, MAX_RING_CAMERAS, integer=True)
        return cls.preset("single") if cameras == 1 else cls(cameras=ring_cameras(cameras))

    @property
    def all_cameras(self) -> tuple[CameraConfig, ...]:
        """Fixed cameras followed by the wrist camera (if any): the order of `render_frames` output."""
        return self.cameras + ((self.wrist_camera,) if self.wrist_camera is not None else ())
