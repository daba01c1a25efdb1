"""RGB-D sensing: camera configs, rendering to labelled frames, and back-projection to labelled clouds.

Public API: `CameraConfig`, `SensorRigConfig`, `ring_cameras`, `Frame`, `RendererCache`, `render_frames`,
`LabelledCloud`, `frames_to_cloud`. The depth noise model lives in `safflower_env.sensors.noise`.
"""

from __future__ import annotations

from safflower_env.sensors.config import CameraConfig, SensorRigConfig, default_wrist_camera, ring_cameras

__all__ = ["CameraConfig", "SensorRigConfig", "default_wrist_camera", "ring_cameras"]
