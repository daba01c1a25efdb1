"""The one sensing path shared by the dataset generator and the env: scene + cameras -> labelled cloud.

`capture_cloud(scene, rig, noise, rng)` renders the rig's sensor cameras (`render_frames`), applies the
stereo depth noise to each depth image before back-projection, fuses the cameras, crops to a box and keeps
plant-only points (`frames_to_cloud`). `PlantCapture` wraps one plant's scene, built once, and captures it
from arbitrary camera poses (the dataset's randomised views) by moving the scene's sensor cameras.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from safflower_env._headless import configure_headless_gl

configure_headless_gl()  # idempotent; also covers imports that bypass safflower_env/__init__.py

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from safflower_env.labels import stage_code  # noqa: E402
from safflower_env.plant.types import Plant  # noqa: E402
from safflower_env.scene import SceneConfig, build_scene  # noqa: E402
from safflower_env.sensors.camera import RendererCache, render_frames  # noqa: E402
from safflower_env.sensors.cloud import frames_to_cloud  # noqa: E402
from safflower_env.sensors.config import CameraConfig, SensorRigConfig  # noqa: E402
from safflower_env.sensors.noise import DepthNoiseConfig  # noqa: E402
from safflower_env.sensors.photometric import (  # noqa: E402
    CameraResponse,
    CameraResponseConfig,
    LightingConfig,
    apply_response,
    randomize_lights,
    sample_response,
)

__all__ = ["CapturedCloud", "PlantCapture", "capture_cloud", "plant_crop_box"]


@dataclass(frozen=True)
class CapturedCloud:
    """A labelled world-frame cloud with the poses of the cameras that saw it.

    Attributes:
        points: (M, 6) float32 world xyz (metres) + rgb (0..1), plant points only.
        labels: (M,) int64 organ class (0 filament, 1 fruit_ball, 2 leaf, 3 stem).
        instance: (M,) int64 head id, -1 for none.
        camera_index: (M,) int64 index of the camera each point came from.
        camera_poses: (C, 4, 4) float64 camera-to-world poses (OpenCV: x right, y down, z forward).
    """

    points: np.ndarray
    labels: np.ndarray
    instance: np.ndarray
    camera_index: np.ndarray
    camera_poses: np.ndarray


def capture_cloud(
    scene: object,
    rig: SensorRigConfig | None = None,
    noise: DepthNoiseConfig | None = None,
    rng: np.random.Generator | None = None,
    *,
    crop_box: tuple[np.ndarray, np.ndarray] | None = None,
    renderer_cache: object | None = None,
    plants: Sequence[int] | None = None,
    response: CameraResponse | None = None,
) -> CapturedCloud:
    """Render the sensor cameras of `scene` and turn the frames into one labelled plant cloud.

    Args:
        scene: a `safflower_env.scene.Scene` (its `data` holds the current state).
        rig: the rig the scene was built with (default `scene.config.rig`).
        noise: depth noise (None or an "off" config: exact depth).
        rng: generator for the noise (required when noise is on).
        crop_box: (lo (3,), hi (3,)) world box, metres, or None for no crop.
        renderer_cache: a `safflower_env.sensors.camera.RendererCache` to reuse renderers across calls.
        plants: keep only these plant indices (default all; `[0]` keeps the target plant of a row scene).
        response: camera colour response applied to every RGB image before back-projection (None: ideal).

    Returns:
        `CapturedCloud` with plant-only points from all cameras.
    """

    rig = scene.config.rig if rig is None else rig  # type: ignore[attr-defined]
    frames = render_frames(scene, rig, renderer_cache)
    if response is not None:
        noise_rng = rng if rng is not None else np.random.default_rng(0)
        frames = [replace(f, rgb=apply_response(f.rgb, response, noise_rng)) for f in frames]
    use_noise = noise if noise is not None and not noise.is_off else None
    cloud = frames_to_cloud(frames, crop_box=crop_box, noise=use_noise, rng=rng, plants=plants)
    return CapturedCloud(
        points=np.asarray(cloud.points, dtype=np.float32),
        labels=np.asarray(cloud.labels, dtype=np.int64),
        instance=np.asarray(cloud.instance, dtype=np.int64),
        camera_index=np.asarray(cloud.camera_index, dtype=np.int64),
        camera_poses=np.stack([np.asarray(f.cam_to_world, dtype=np.float64) for f in frames]),
    )


def plant_crop_box(scene: object, plant: int = 0, margin_m: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """World bounding box (lo (3,), hi (3,)) of plant `plant`'s mesh grown by `margin_m` metres."""
    p = scene.plants[plant]  # type: ignore[attr-defined]
    offset = np.asarray(scene.plant_positions[plant], dtype=np.float64)  # type: ignore[attr-defined]
    v = np.asarray(p.vertices, dtype=np.float64)
    return v.min(axis=0) + offset - margin_m, v.max(axis=0) + offset + margin_m


def _opencv_to_mujoco_quat(pose: np.ndarray) -> np.ndarray:
    """(4,) wxyz quaternion of a MuJoCo camera frame (x right, y up, -z forward) from an OpenCV pose."""
    r = pose[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, r.reshape(-1))
    return quat


class PlantCapture:
    """One plant's scene, built once, captured from any camera poses.

    The scene is built with `cameras` fixed sensor cameras of the given resolution; `capture(poses, ...)`
    moves them (`model.cam_pos` / `cam_quat`), runs the kinematics and calls `capture_cloud`.

    Args:
        plant: the plant (plant 0 of a "potted" scene).
        cameras: number of cameras fused per capture.
        width, height: image size, pixels.
        hfov_deg: horizontal field of view, degrees (D435-class 87).
        crop_margin_m: margin of the crop box around the plant's mesh, metres.
        scene_config: optional `SceneConfig` (its rig is replaced).
        robot: the arm in the scene (`build_scene`'s default when None).
        renderer_cache: renderers to use (one GL context shared by many plants: a fresh GL context's first
            render context costs ~0.3 s on llvmpipe, the next ones ~15 ms); default a cache of its own,
            freed by `close()`. A given cache is not closed; this plant's renderer leaves it with `close()`.
    """

    def __init__(
        self,
        plant: Plant,
        cameras: int = 1,
        width: int = 640,
        height: int = 480,
        hfov_deg: float = 87.0,
        crop_margin_m: float = 0.05,
        scene_config: object | None = None,
        renderer_cache: object | None = None,
        robot: object | None = None,
    ) -> None:

        cam = CameraConfig(width=width, height=height, hfov_deg=hfov_deg)
        self.rig = SensorRigConfig(cameras=tuple(cam for _ in range(cameras)))
        base = SceneConfig() if scene_config is None else scene_config
        self.scene = build_scene(plant, replace(base, rig=self.rig), robot)  # type: ignore[arg-type]
        self.cam_ids = [self.scene.id("camera", n) for n in self.scene.sensor_cameras[:cameras]]
        self.crop_box = plant_crop_box(self.scene, 0, crop_margin_m)
        self._own_cache = renderer_cache is None
        self._cache = RendererCache() if renderer_cache is None else renderer_cache

    def look_at_target(self) -> np.ndarray:
        """(3,) world point the dataset's cameras look at: the centre of the plant's bounding box."""
        lo, hi = self.crop_box
        return (lo + hi) / 2.0

    def heads_world(self) -> dict[str, np.ndarray]:
        """Ground truth of plant 0's heads in the world frame (dataset keys)."""
        heads = self.scene.plants[0].heads
        offset = np.asarray(self.scene.plant_positions[0], dtype=np.float64)

        return {
            "picking_points": np.array(
                [np.asarray(h.picking_point) + offset for h in heads], np.float32
            ).reshape(-1, 3),
            "axes": np.array([h.axis for h in heads], dtype=np.float32).reshape(-1, 3),
            "stages": np.array([stage_code(h.stage) for h in heads], dtype=np.int64),
            "harvestable": np.array([h.harvestable for h in heads], dtype=bool),
            "head_ids": np.array([h.id for h in heads], dtype=np.int64),
        }

    def move_cameras(self, poses: np.ndarray) -> None:
        """Put the cameras at `poses` ((C, 4, 4) camera-to-world, OpenCV) and update the kinematics."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (len(self.cam_ids), 4, 4):
            raise ValueError(f"poses must have shape ({len(self.cam_ids)}, 4, 4), got {poses.shape}")
        model, data = self.scene.model, self.scene.data
        for cid, pose in zip(self.cam_ids, poses):
            model.cam_pos[cid] = pose[:3, 3]
            model.cam_quat[cid] = _opencv_to_mujoco_quat(pose)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)

    def render(self, poses: np.ndarray) -> list:
        """Labelled RGB-D frames (`safflower_env.sensors.camera.Frame`) from the cameras at `poses`."""

        self.move_cameras(poses)
        return render_frames(self.scene, self.rig, self._cache)

    def capture(
        self,
        poses: np.ndarray,
        noise: DepthNoiseConfig | None,
        rng: np.random.Generator | None,
        *,
        lighting: LightingConfig | None = None,
        response: CameraResponseConfig | CameraResponse | None = None,
    ) -> CapturedCloud:
        """One fused, cropped, plant-only cloud from the cameras at `poses` ((C, 4, 4), OpenCV).

        With `lighting` / `response`, the lights and the camera's colour response are drawn from `rng` first
        (required then); without them nothing extra is drawn, so the clouds of a seed stay the same. A
        drawn `CameraResponse` is used as it is (one response for the views of a fused capture).
        """
        if (lighting is not None or isinstance(response, CameraResponseConfig)) and rng is None:
            raise ValueError("lighting and response randomisation need an rng")
        if lighting is not None:
            randomize_lights(self.scene.model, lighting, rng)
        drawn = sample_response(response, rng) if isinstance(response, CameraResponseConfig) else response
        self.move_cameras(poses)
        return capture_cloud(
            self.scene,
            self.rig,
            noise,
            rng,
            crop_box=self.crop_box,
            renderer_cache=self._cache,
            plants=[0],
            response=drawn,
        )

    def close(self) -> None:
        """Free the renderers (of this plant only, when the cache was given)."""
        if self._own_cache:
            self._cache.close()
        else:
            self._cache.release(self.scene.model)
