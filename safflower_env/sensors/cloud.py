"""Back-project labelled RGB-D frames into one fused, cropped, plant-only world-frame point cloud.

Noise handling (when a depth noise model is given): the model is applied to each frame's full depth image
BEFORE back-projection, so flying pixels, dropout and disparity noise act on the real depth edges. A pixel
keeps its rendered labels. Background pixels (floor, pot, arm) are always dropped, even where a flying pixel
moved them next to the plant; plant pixels are kept with their noisy depth, dropped where the model
invalidated them. So noisy clouds hold the sensor's depth error on plant pixels, without background outliers.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safflower_env.labels import BACKGROUND
from safflower_env.sensors.camera import Frame
from safflower_env.sensors.noise import apply_depth_noise, clean_depth_terms


@dataclass(frozen=True)
class LabelledCloud:
    """A labelled world-frame point cloud.

    Attributes:
        points: (M, 6) float32 xyz (world, metres) + rgb (0..1).
        labels: (M,) int64 organ class (0 filament, 1 fruit_ball, 2 leaf, 3 stem).
        instance: (M,) int64 head id, -1 for none (stem, leaf).
        camera_index: (M,) int64 index of the frame each point came from.
        plant: (M,) int64 plant index (0 = the target plant).
    """

    points: np.ndarray
    labels: np.ndarray
    instance: np.ndarray
    camera_index: np.ndarray
    plant: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    @property
    def xyz(self) -> np.ndarray:
        """(M, 3) float32 world coordinates, metres."""
        return self.points[:, :3]


def backproject(
    depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """World points of the pixels with depth > 0 (and `mask`), in row-major pixel order.

    Args:
        depth: (H, W) depth along the optical axis, metres, 0 = invalid.
        K: (3, 3) intrinsics (pixel centres at integer (column, row) indices).
        cam_to_world: (4, 4) camera-to-world pose, OpenCV convention.
        mask: optional (H, W) bool selection.

    Returns:
        (N, 3) float64 world points, metres.
    """
    keep = depth > 0 if mask is None else (depth > 0) & mask
    v, u = np.nonzero(keep)
    return _backproject_pixels(depth, K, cam_to_world, v, u)


def _backproject_pixels(
    depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray, v: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """(N, 3) float64 world points of the pixels (row `v`, column `u`), metres (see `backproject`)."""
    return _backproject_z(depth[v, u], K, cam_to_world, v, u)


def _backproject_z(
    z: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray, v: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """(N, 3) float64 world points of the pixels (row `v`, column `u`) at depths `z` (N,), metres."""
    z = z.astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    cam = np.stack([x, y, z], axis=1)
    return cam @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]


def _crop_bounds(crop_box: object) -> tuple[np.ndarray, np.ndarray]:
    box = np.asarray(crop_box, dtype=np.float64)
    if box.shape != (2, 3):
        raise ValueError(f"crop_box must be (lo (3,), hi (3,)) in metres, got shape {box.shape}")
    if np.any(box[0] > box[1]):
        raise ValueError(f"crop_box lo must be <= hi on every axis, got lo={box[0]}, hi={box[1]}")
    return box[0], box[1]


def _plant_pixels(frame: Frame, plants: Sequence[int] | None) -> np.ndarray:
    """Row-major flat indices of the frame's non-background pixels (of `plants` only, when given)."""
    mask = frame.label != BACKGROUND
    if plants is not None:
        mask &= np.isin(frame.plant, np.asarray(plants))
    return np.flatnonzero(mask)


def frames_to_cloud(
    frames: Sequence[Frame],
    crop_box: object | None = None,
    noise: object | None = None,
    rng: np.random.Generator | None = None,
    *,
    plants: Sequence[int] | None = None,
    occluders: Sequence[np.ndarray | None] | None = None,
    noise_draws: str = "image",
) -> LabelledCloud:
    """Fuse frames into one labelled plant-only cloud.

    Args:
        frames: rendered frames (`render_frames`).
        crop_box: optional workspace box (lo (3,), hi (3,)) world metres; points outside are dropped.
        noise: optional `safflower_env.sensors.noise.DepthNoiseConfig` applied to each depth image before
            back-projection (see the module docstring for what happens to labels).
        rng: generator for the noise (required when the noise model is not off).
        plants: keep only these plant indices (default all plants; `[0]` keeps the target plant).
        occluders: per frame None or an (H, W) depth, metres, of geoms not in the frame (the moving ones,
            `safflower_env.sensors.camera.render_moving_frames`): pixels whose clean depth is not nearer are
            hidden behind them and dropped (after the noise is drawn on the whole frame).
        noise_draws: "image" (default; the datasets) draws the noise of every pixel of each frame, "pixels"
            of the kept plant pixels alone (`apply_depth_noise`'s `draws`: the same model, another stream,
            ~4 ms less per 640 x 480 frame; the env's resets).

    Returns:
        `LabelledCloud` with points from all frames in frame order; background pixels are never included.
    """
    if occluders is not None and len(occluders) != len(frames):
        raise ValueError(f"frames_to_cloud: {len(occluders)} occluders for {len(frames)} frames")
    lo_hi = _crop_bounds(crop_box) if crop_box is not None else None
    plant_key = None if plants is None else tuple(int(p) for p in plants)
    parts: list[tuple[np.ndarray, ...]] = []
    for ci, f in enumerate(frames):
        # plant pixels (row-major flat indices) once per frame; then those with a depth, in the same order
        pixels = f.derived(("plant_pixels", plant_key), functools.partial(_plant_pixels, f, plants))
        if noise is not None:
            intrinsics = {"fy": float(f.K[1, 1]), "cx": float(f.K[0, 2]), "cy": float(f.K[1, 2])}
            terms = None
            if not noise.is_off:  # the draw-free terms once per frame: re-sensed frames only draw anew
                make = functools.partial(clean_depth_terms, f.depth, f.fx, noise, **intrinsics)
                terms = f.derived(("depth_noise", noise), make)
            # the noisy depth of the plant pixels only (the full image's values there, the same draws)
            z = apply_depth_noise(
                f.depth, f.fx, noise, rng, terms=terms, pixels=pixels, draws=noise_draws, **intrinsics
            )
        else:
            z = f.depth.reshape(-1)[pixels]
        if occluders is not None and occluders[ci] is not None:
            front = f.depth.reshape(-1)[pixels] < np.asarray(occluders[ci]).reshape(-1)[pixels]
            pixels, z = pixels[front], z[front]
        has_depth = z > 0
        keep = pixels[has_depth]
        v, u = np.divmod(keep, f.depth.shape[1])
        xyz = _backproject_z(z[has_depth], f.K, f.cam_to_world, v, u)
        rgb = f.rgb.reshape(-1, 3)[keep].astype(np.float32) / 255.0
        labels = f.label.reshape(-1)[keep].astype(np.int64)
        inst = f.instance.reshape(-1)[keep].astype(np.int64)
        plant = f.plant.reshape(-1)[keep].astype(np.int64)
        if lo_hi is not None:
            inside = np.all((xyz >= lo_hi[0]) & (xyz <= lo_hi[1]), axis=1)
            xyz, rgb, labels, inst, plant = (
                xyz[inside],
                rgb[inside],
                labels[inside],
                inst[inside],
                plant[inside],
            )
        parts.append((xyz, rgb, labels, inst, np.full(len(labels), ci, dtype=np.int64), plant))
    if not parts:
        raise ValueError("frames_to_cloud needs at least one frame")
    xyz, rgb, labels, inst, cam, plant = (np.concatenate(c) for c in zip(*parts))
    points = np.concatenate([xyz.astype(np.float32), rgb.astype(np.float32)], axis=1)
    return LabelledCloud(points=points, labels=labels, instance=inst, camera_index=cam, plant=plant)
