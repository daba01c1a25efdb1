"""The env's sensors: the sensor cameras' labelled cloud of the target plant, the fixed-size point-cloud
observation, and the one perception call (`perception.pipeline.perceive`) on a sensed cloud.

Sensor cameras are separate from the human render camera (`SafflowerPickEnv.render`). Every random draw
(depth noise, point sampling, preprocessing) comes from a generator the caller passes.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import resources
from typing import Any

import mujoco
import numpy as np
import scipy.linalg  # noqa: F401  loads scipy's own BLAS, so that `compute_threads` caps it too
from threadpoolctl import ThreadpoolController

from perception.picking_types import PickingConfig
from perception.pipeline import perceive
from safflower_env import _headless
from safflower_env.bank import TARGET_PLANT, BankEntry
from safflower_env.env_config import IMAGE_OBS_MODES, EnvConfig
from safflower_env.observation import ImageSpec
from safflower_env.sensors import RendererCache, frames_to_cloud, render_frames, render_images
from safflower_env.sensors.camera import moving_geoms, render_moving_frames, static_sensing
from safflower_env.sensors.capture import plant_crop_box
from safflower_env.sensors.noise import noise_config

__all__ = ["MIN_CLOUD_POINTS", "EnvSensors", "SceneSensing", "default_target_source", "shipped_weights_path"]

MIN_CLOUD_POINTS = 50
"""A sensed cloud with fewer plant points is not perceived (the perception target falls back)."""
SENSOR_RENDERERS = 4
"""Sensor renderers (one per bank scene, ~20 MiB each, sharing one GL context) kept by a point-cloud env;
older ones are re-created. Other envs render each scene's rest frames once and keep no renderer."""


def shipped_weights_path() -> str:
    """Path of the shipped PointSafNet weights `assets/weights/pointsafnet.pt` (it may not exist)."""
    return str(resources.files("assets") / "weights" / "pointsafnet.pt")


def default_target_source(weights: str | None) -> str:
    """The target source when none is given (`EnvConfig.target_source=None`, `safflower demo`), decided
    here only: "perception" with given `weights` or the shipped ones (`shipped_weights_path`), else
    "oracle" (the callers say so: the env warns, the demo notes it)."""
    shipped = resources.files("assets") / "weights" / "pointsafnet.pt"
    return "perception" if weights is not None or shipped.is_file() else "oracle"


_BLAS: Any = None
"""threadpoolctl's controller of the BLAS libraries (numpy's and scipy's OpenBLAS), made on first use."""


def _blas_controller() -> Any:
    global _BLAS
    if _BLAS is None:
        _BLAS = ThreadpoolController().select(user_api="blas")
    return _BLAS


@contextlib.contextmanager
def compute_threads(n: int | None) -> Iterator[None]:
    """Run the block with torch at `n` intra-op threads and the BLAS libraries (numpy's and scipy's: the
    picking rule's fits, the pick model's products) at `n` threads, restored after; None leaves both alone.

    Without the cap each BLAS library keeps a pool of one thread per core, woken by the picking stage's
    small products in every env process of a vector env (oversubscription); the targets of 40 v3 resets
    were the same to the bit with and without the cap. A child forked after torch was
    used stays at one thread (its inherited OpenMP team is gone)."""
    if n is None:
        yield
        return
    n = 1 if _headless.FORKED_AFTER_TORCH else n
    torch = sys.modules.get("torch")
    prev = None if torch is None else torch.get_num_threads()
    if prev is not None and prev != n:
        torch.set_num_threads(n)
    try:
        with _blas_controller().limit(limits=n):
            yield
    finally:
        if prev is not None and prev != n:
            torch.set_num_threads(prev)


@dataclass
class SceneSensing:
    """What the sensors keep of one bank scene (`EnvSensors.of`), made on first use.

    Attributes:
        scene: the scene it belongs to.
        crop: the target plant's crop box (lo (3,), hi (3,)), metres (`plant_crop_box`).
        frames: the rest frames (`EnvSensors.rest_frames`).
        static_frames: (which sensor cameras are static, the static scene's frames), or False when no camera
            qualifies (`EnvSensors.static_frames`).
    """

    scene: Any
    crop: Any = None
    frames: Any = None
    static_frames: Any = None


class EnvSensors:
    """Sensor cameras, depth noise and perception of one env (renderers and network made on first use).

    Args:
        config: the env config (`noise`, `weights`, `picking_variant`, `torch_threads`, `pointcloud_points`,
            `plant_bank_size`, `obs_mode`).
        keep_renderers: keep the sensor renderers after the rest frames are rendered (a task that senses
            during episodes); point-cloud and image observation modes always keep them.
    """

    def __init__(self, config: EnvConfig, keep_renderers: bool = False) -> None:
        self.config = config
        self.keep_renderers = keep_renderers or config.obs_mode in ("pointcloud", *IMAGE_OBS_MODES)
        self.renderers: Any = None
        """Sensor renderers (`RendererCache`), created on first use."""
        self._segmenter: Any = None
        self._scenes: dict[int, SceneSensing] = {}

    def of(self, entry: BankEntry) -> SceneSensing:
        """The sensing state kept of bank entry `entry` (crop box, rest and static frames)."""
        kept = self._scenes.get(entry.index)
        if kept is None or kept.scene is not entry.scene:
            kept = self._scenes[entry.index] = SceneSensing(entry.scene)
        return kept

    def sense(
        self,
        entry: BankEntry,
        rng: np.random.Generator,
        timing: dict[str, float] | None = None,
        reuse: bool = False,
    ) -> Any:
        """The target plant's labelled cloud (`LabelledCloud`) from the sensor cameras, depth noise applied.

        With `reuse`, the bank entry's rest frames (`rest_frames`) are used: at reset the plant is at rest
        and the arm near home, so only the depth noise (drawn anew from `rng`) and the back-projection run.
        Without it, the current state is sensed (point-cloud observations during an episode): with
        `pointcloud_reuse_static`, from the static scene's frames (`static_frames`) and one depth pass of
        the moving geoms per fixed camera; else (or for a moving camera) by a full render.
        """

        t = time.perf_counter()
        kept = self.of(entry)
        if kept.crop is None:
            kept.crop = plant_crop_box(entry.scene, TARGET_PLANT)
        occluders = None
        if reuse:
            frames = self.rest_frames(entry)
        elif self.config.pointcloud_reuse_static and self.static_frames(entry) is not None:
            static, still = kept.static_frames
            frames, occluders = render_moving_frames(entry.scene, still, self.cache(), entry.data, static)
        else:
            frames = render_frames(entry.scene, None, self.cache(), data=entry.data)
        t1 = time.perf_counter()
        noise = noise_config(self.config.noise)
        cloud = frames_to_cloud(
            frames, crop_box=kept.crop, noise=None if noise.is_off else noise, rng=rng, occluders=occluders
        )
        if timing is not None:
            timing["render"] = t1 - t
            timing["cloud"] = time.perf_counter() - t1
        return cloud

    def static_frames(self, entry: BankEntry) -> Any:
        """`SceneSensing.static_frames`: (which sensor cameras are static, their frames of the scene without
        its moving geoms), rendered once per entry (`safflower_env.sensors.camera.static_sensing`); None when
        no camera qualifies (moving plant parts or lights, only moving cameras)."""
        kept = self.of(entry)
        if kept.static_frames is None:
            static = static_sensing(entry.scene)
            if static is None or not static.any():
                kept.static_frames = False
            else:
                rest = self._rest_data(entry)
                hide = moving_geoms(entry.model)
                frames = render_frames(entry.scene, None, self.cache(), data=rest, hide=hide)
                kept.static_frames = (static, frames)
        return kept.static_frames or None

    def cache(self) -> Any:
        """The sensor renderers: at most `SENSOR_RENDERERS` (~20 MiB each), least recently used closed
        first."""
        if self.renderers is None:
            self.renderers = RendererCache(max_size=min(self.config.plant_bank_size, SENSOR_RENDERERS))
        return self.renderers

    def rest_frames(self, entry: BankEntry) -> Any:
        """The sensor frames of `entry` at rest with the arm exactly at its home keyframe, rendered once.

        They depend on the bank entry alone (not on the reset seed, the arm's reset noise or earlier
        episodes), so a fresh env and a reused one given the same seed sense the same cloud. Envs that
        render nothing else (no point-cloud observations) then close their sensor renderer.
        """
        kept = self.of(entry)
        if kept.frames is None:
            kept.frames = render_frames(entry.scene, None, self.cache(), data=self._rest_data(entry))
            if not self.keep_renderers:
                self.renderers.close()
        return kept.frames

    @staticmethod
    def _rest_data(entry: BankEntry) -> mujoco.MjData:
        """A fresh `MjData` of `entry` at its home keyframe, kinematics current."""
        rest = mujoco.MjData(entry.model)
        if entry.arm.key_id >= 0:
            mujoco.mj_resetDataKeyframe(entry.model, rest, entry.arm.key_id)
        mujoco.mj_forward(entry.model, rest)
        return rest

    def observe_cloud(self, entry: BankEntry, rng: np.random.Generator, reuse: bool = False) -> np.ndarray:
        """The fixed-size (N, 6) float32 observed cloud, drawn from the sensed cloud with `rng`."""
        n = self.config.pointcloud_points
        cloud = self.sense(entry, rng, reuse=reuse)
        pts = np.asarray(cloud.points, dtype=np.float32)
        if len(pts) == 0:
            return np.zeros((n, 6), dtype=np.float32)
        idx = rng.choice(len(pts), size=n, replace=len(pts) < n)
        out = pts[idx].copy()
        np.clip(out[:, 3:], 0.0, 1.0, out=out[:, 3:])
        return out

    def observe_images(self, entry: BankEntry, spec: ImageSpec) -> dict[str, np.ndarray]:
        """The image observation (`ImageSpec` keys -> arrays, depth encoded as `spec.depth_dtype` says) of
        the current state of `entry`."""

        shots = render_images(
            entry.scene,
            self.cache(),
            spec.width,
            spec.height,
            rgb=spec.rgb,
            depth=spec.depth,
            data=entry.data,
        )
        out: dict[str, np.ndarray] = {}
        for i, (name, (rgb, depth)) in enumerate(zip(spec.names, shots)):
            if rgb is not None:
                out[f"{name}_rgb"] = rgb
            if depth is not None:
                out[f"{name}_depth"] = spec.encode_depth(i, depth)
        return out

    def segmenter(self) -> Any:
        """The configured segmentation network (None for `weights="ground_truth"`), loaded once."""
        weights = self.config.weights
        if weights == "ground_truth":
            return None
        if self._segmenter is None:
            votes = self.config.perception_votes
            from perception.segment import Segmenter  # heavy: torch, only when a network segments

            self._segmenter = Segmenter.from_weights(weights or shipped_weights_path(), votes=votes)
        return self._segmenter

    def perceive(
        self,
        entry: BankEntry,
        cloud: Any,
        rng: np.random.Generator,
        true_labels: bool = False,
        stage_reference: float | None = None,
    ) -> Any:
        """`perception.pipeline.perceive` on a sensed cloud: the one perception call of the project
        (`stage_reference`: the brightest tuft of an earlier perception of the plant, see `perceive`)."""

        segmenter = None if true_labels else self.segmenter()
        # All camera centres (one camera or a fused rig): the corrected rule removes the view bias.
        frames = self.of(entry).frames
        centres = np.stack([np.asarray(f.cam_to_world, dtype=np.float64)[:3, 3] for f in frames])
        with compute_threads(self.config.torch_threads):
            return perceive(
                cloud.points,
                segmenter,
                labels=cloud.labels if segmenter is None else None,
                view_points=centres,
                picking_config=PickingConfig(
                    variant=self.config.picking_variant, pick_model=self.config.pick_model
                ),
                rng=rng,
                stage_reference=stage_reference,
            )

    def close(self, scenes: bool = False) -> None:
        """Release the sensor renderers (the network stays loaded); `scenes`: also what is kept of each bank
        scene (the env's `close`, which drops its bank)."""
        if self.renderers is not None:
            self.renderers.close()
        self.renderers = None
        if scenes:
            self._scenes.clear()
