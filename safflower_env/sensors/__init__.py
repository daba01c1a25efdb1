"""RGB-D sensing: camera configs, rendering to labelled frames, and back-projection to labelled clouds.

Public API: `CameraConfig`, `SensorRigConfig`, `ring_cameras`, `default_wrist_camera`, `Frame`,
`RendererCache`, `render_frames`, `LabelledCloud`, `frames_to_cloud`, `backproject`. The depth noise model
lives in `safflower_env.sensors.noise`.
"""

from __future__ import annotations

from safflower_env._headless import configure_headless_gl

# Before mujoco is imported: headless EGL when there is no display (also when this subpackage is imported
# without safflower_env/__init__.py having run).
configure_headless_gl()

from safflower_env.sensors.camera import (  # noqa: E402
    Frame,
    RendererCache,
    camera_intrinsics,
    camera_pose,
    render_frames,
    render_images,
)
from safflower_env.sensors.cloud import LabelledCloud, backproject, frames_to_cloud  # noqa: E402
from safflower_env.sensors.config import CameraConfig, SensorRigConfig, default_wrist_camera, ring_cameras  # noqa: E402

__all__ = [
    "CameraConfig",
    "Frame",
    "LabelledCloud",
    "RendererCache",
    "SensorRigConfig",
    "backproject",
    "camera_intrinsics",
    "camera_pose",
    "default_wrist_camera",
    "frames_to_cloud",
    "render_frames",
    "render_images",
    "ring_cameras",
]
