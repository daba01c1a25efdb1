"""Render a scene's sensor cameras into labelled RGB-D frames with `mujoco.Renderer` (EGL when headless).

Two passes per camera on one reused renderer: colour (no shadows, reflections or skybox: cheaper and
closer to a sensor's colour stream), then one segmentation pass whose colour-id and depth buffers give the
geom per pixel and the metric depth (the z-buffer converted to metres along the optical axis as MuJoCo's
Renderer does; `geoms_and_depth`), mapped to organ class and head instance through `Scene.geom_organ` /
`Scene.geom_head`. Rendering happens only when `render_frames` is called.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import logging
import math
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from mujoco import gl_context

from safflower_env.labels import BACKGROUND, NO_INSTANCE
from safflower_env.sensors.config import SensorRigConfig

if TYPE_CHECKING:
    from safflower_env.scene.builder import Scene

logger = logging.getLogger(__name__)

_OBJ_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)
OPENCV_FROM_MUJOCO = np.diag([1.0, -1.0, -1.0])
"""MuJoCo cameras look along -z with +y up; OpenCV cameras look along +z with +y down."""


@dataclass(frozen=True)
class Frame:
    """One rendered RGB-D frame with per-pixel ground truth.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth: (H, W) float32 metric depth along the optical axis, metres; 0 = invalid (outside the camera's
            [min_range_m, max_range_m] or nothing hit).
        label: (H, W) int8 organ class per pixel (0 filament, 1 fruit_ball, 2 leaf, 3 stem), -1 background
            (floor, pot, arm, sky).
        instance: (H, W) int32 head id per pixel, -1 for none.
        plant: (H, W) int16 plant index per pixel, -1 for background.
        K: (3, 3) float64 intrinsics; pixel (u, v) = (column, row) index, pixel centres at integers.
        cam_to_world: (4, 4) float64 camera-to-world pose, OpenCV convention (x right, y down, z forward).
        camera: the MuJoCo camera name.
    """

    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    instance: np.ndarray
    plant: np.ndarray
    K: np.ndarray
    cam_to_world: np.ndarray
    camera: str
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def fx(self) -> float:
        """Horizontal focal length, pixels."""
        return float(self.K[0, 0])

    def derived(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """`make()`, computed on the first call for `key` and kept with the frame: for values that depend on
        the frame's images alone (the clean-depth terms of the noise model), which are not modified after
        rendering. `dataclasses.replace` gives a frame with nothing kept."""
        if key not in self._derived:
            self._derived[key] = make()
        return self._derived[key]


def scene_capacity(model: mujoco.MjModel) -> int:
    """Geoms an `MjvScene` of `model` needs room for: every geom and site, twice over, plus 500 for
    decorations. `mujoco.Renderer`'s fixed 10,000 costs ~25 ms per renderer to allocate (the largest part of
    making a sensor renderer for a new plant); a scene that is too small would drop geoms, never change
    the pixels of those it keeps."""
    return 2 * (model.ngeom + model.nsite) + 500


class _SharedContextRenderer(mujoco.Renderer):
    """A `mujoco.Renderer` that draws in an OpenGL context shared with the other renderers of its cache.

    Creating and destroying GL contexts leaks driver memory (~0.1-0.2 MiB per context with Mesa's
    llvmpipe) and costs 0.1-0.3 s; MuJoCo render contexts (`MjrContext`) created and freed in one GL
    context do not leak. This is `mujoco.Renderer.__init__` without its GL-context creation (the
    attribute names of mujoco >= 3.2); `close()` frees the `MjrContext` only.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, context: object) -> None:
        self._gl_context = None
        self._mjr_context = None
        self._width, self._height, self._model = width, height, model
        self._scene = mujoco.MjvScene(model=model, maxgeom=scene_capacity(model))
        self._scene_option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        context.make_current()
        self._mjr_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        self._gl_context = context
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)
        self._mjr_context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._depth_rendering = False
        self._segmentation_rendering = False

    def render(self, *, out: np.ndarray | None = None) -> np.ndarray:
        """`mujoco.Renderer.render`, after binding this renderer's own offscreen buffer (the GL context's
        bound framebuffer is that of whichever `MjrContext` was made or used last)."""
        if self._mjr_context is not None and self._gl_context is not None:
            self._gl_context.make_current()
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)
        return super().render(out=out)

    def close(self) -> None:
        """Free the `MjrContext` (the shared GL context belongs to the cache)."""
        if self._mjr_context is not None and self._gl_context is not None:
            with self._gl_context.as_current():
                self._mjr_context.free()
        self._mjr_context = None
        self._gl_context = None


class RendererCache:
    """Keeps one `mujoco.Renderer` per (model, width, height) and reuses it across calls.

    The renderers of a cache share one OpenGL context (created on first use, ~0.1-0.3 s); rendering with a
    cached renderer costs only the passes. Least-recently used renderers beyond `max_size` are closed
    (their MuJoCo render contexts are freed; the GL context stays until `close()`). Each renderer's
    offscreen buffer is made
    exactly `width` x `height` (any size up to the GL limit works, whatever the model's `offwidth`);
    sensor renderers also get no shadow map (MuJoCo's default 4096^2 shadow map is 64 MiB of a ~95 MiB
    renderer; sensor passes render without shadows), so a sensor renderer costs ~20 MiB. Every live cache
    is closed before the process forks (`safflower_env._headless`): an OpenGL context inherited across
    fork deadlocks the child's driver.

    Args:
        max_size: most renderers kept alive at once (>= 1).
        sensor: sensor passes (no shadows, reflections or skybox); False keeps the model's visual settings
            (the env's `render()`).
    """

    def __init__(self, max_size: int = 8, *, sensor: bool = True) -> None:
        if max_size < 1:
            raise ValueError(f"RendererCache max_size must be >= 1, got {max_size}")
        self.max_size = max_size
        self.sensor = sensor
        self._items: OrderedDict[tuple[int, int, int], tuple[mujoco.MjModel, mujoco.Renderer]] = OrderedDict()
        self._context: object | None = None
        _LIVE_CACHES.add(self)

    def get(self, model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
        """The renderer for `model` at `width` x `height` pixels (created on first use)."""
        key = (id(model), int(width), int(height))
        item = self._items.get(key)
        if item is not None and item[0] is model:
            self._items.move_to_end(key)
            return item[1]
        if item is not None:  # a dead model's id was reused
            item[1].close()
        renderer = self._create(model, int(width), int(height))
        self._items[key] = (model, renderer)
        if len(self._items) > self.max_size:
            while len(self._items) > self.max_size:
                _, (_, old) = self._items.popitem(last=False)
                old.close()
            _trim_heap()
        return renderer

    def _create(self, model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
        """A new renderer with a `width` x `height` offscreen buffer (the model's settings are restored)."""
        vis = model.vis
        saved = (vis.global_.offwidth, vis.global_.offheight, vis.quality.shadowsize)
        vis.global_.offwidth, vis.global_.offheight = width, height
        if self.sensor:
            vis.quality.shadowsize = 0
        try:
            if self._context is None and gl_context.GLContext is not None:
                self._context = gl_context.GLContext(width, height)
            if self._context is None:  # a backend without GL contexts of its own
                renderer = mujoco.Renderer(model, height=height, width=width)
            else:
                renderer = _SharedContextRenderer(model, height, width, self._context)
        except mujoco.FatalError as err:
            raise RuntimeError(
                f"could not create an OpenGL context ({err}); on a machine without a display set "
                "MUJOCO_GL=egl (or osmesa) before mujoco is first imported, e.g. import safflower_env first"
            ) from err
        finally:
            vis.global_.offwidth, vis.global_.offheight, vis.quality.shadowsize = saved
        if self.sensor:
            for flag in (
                mujoco.mjtRndFlag.mjRND_SHADOW,
                mujoco.mjtRndFlag.mjRND_REFLECTION,
                mujoco.mjtRndFlag.mjRND_SKYBOX,
            ):
                renderer.scene.flags[flag] = False
        return renderer

    def release(self, model: mujoco.MjModel) -> None:
        """Close the renderers of `model` (the GL context stays for the next model)."""
        for key in [k for k, (m, _) in self._items.items() if m is model]:
            self._items.pop(key)[1].close()

    def close(self) -> None:
        """Close every renderer and the shared GL context (the cache stays usable)."""
        while self._items:
            _, (_, r) = self._items.popitem()
            r.close()
        if self._context is not None:
            self._context.free()
            self._context = None

    def __len__(self) -> int:
        return len(self._items)

    def __enter__(self) -> RendererCache:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _trim_heap() -> None:
    """Return freed heap memory to the OS (glibc `malloc_trim`; a no-op elsewhere). The GL driver frees an
    evicted render context in pieces that glibc would otherwise keep, and a cycling cache's RSS would creep
    up by ~2 % before levelling off."""
    trim = getattr(_libc(), "malloc_trim", None)
    if trim is not None:
        trim(0)


@functools.lru_cache(maxsize=1)
def _libc() -> object:
    try:
        return ctypes.CDLL(None)
    except OSError:
        return None


_LIVE_CACHES: weakref.WeakSet[RendererCache] = weakref.WeakSet()
"""Every `RendererCache` alive in this process (closed together before a fork)."""


def close_all_renderers() -> None:
    """Close the renderers of every live `RendererCache` (they re-create theirs on next use)."""
    for cache in list(_LIVE_CACHES):
        cache.close()


def _sensor_option() -> mujoco.MjvOption:
    """Visual groups 0-2 only (no collision geoms, no sites), no decorations."""
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
    opt.sitegroup[:] = 0
    opt.frame = mujoco.mjtFrame.mjFRAME_NONE
    opt.label = mujoco.mjtLabel.mjLABEL_NONE
    return opt


def camera_intrinsics(model: mujoco.MjModel, camera_id: int, width: int, height: int) -> np.ndarray:
    """(3, 3) intrinsics of a MuJoCo camera rendered at `width` x `height` (square pixels from `cam_fovy`)."""
    f = height / 2.0 / math.tan(math.radians(float(model.cam_fovy[camera_id])) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def camera_pose(data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """(4, 4) camera-to-world pose (OpenCV convention) of a camera from `data` (after kinematics)."""
    t = np.eye(4)
    t[:3, :3] = data.cam_xmat[camera_id].reshape(3, 3) @ OPENCV_FROM_MUJOCO
    t[:3, 3] = data.cam_xpos[camera_id]
    return t


def render_frames(
    scene: Scene,
    rig: SensorRigConfig | None = None,
    renderer_cache: RendererCache | None = None,
    *,
    data: mujoco.MjData | None = None,
    hide: np.ndarray | None = None,
) -> list[Frame]:
    """Render every sensor camera of `scene` into a labelled `Frame`.

    Args:
        scene: a built scene; its cameras are `scene.sensor_cameras` (fixed ones, then the wrist camera).
        rig: resolution and depth range per camera, in the scene's camera order (default `scene.config.rig`).
            Poses and fields of view come from the model (so cameras moved through `model.cam_pos` /
            `cam_quat` are honoured); K is computed from the model's `cam_fovy`.
        renderer_cache: renderers to reuse; without one a temporary renderer is created and closed (slow).
        data: state to render (default `scene.data`); kinematics must be current (after `mj_step` or
            `mj_forward` / `mj_kinematics` + `mj_camlight`).
        hide: optional (ngeom,) bool, geoms left out of every pass (e.g. `moving_geoms`: the static scene).

    Returns:
        One `Frame` per camera, in `rig.all_cameras` order.

    Raises:
        ValueError: if the rig's camera count differs from the scene's sensor cameras.
    """
    rig = scene.config.rig if rig is None else rig
    data = scene.data if data is None else data
    cams = rig.all_cameras
    if len(cams) != len(scene.sensor_cameras):
        raise ValueError(
            f"rig has {len(cams)} cameras but the scene has {len(scene.sensor_cameras)} sensor cameras "
            f"{scene.sensor_cameras}; pass the rig the scene was built with"
        )
    own_cache = renderer_cache is None
    cache = RendererCache() if own_cache else renderer_cache
    try:
        with _hidden(scene.model, hide):
            return [_render_frame(scene, cache, data, n, c) for n, c in zip(scene.sensor_cameras, cams)]
    finally:
        if own_cache:
            cache.close()


def _render_frame(scene: Scene, cache: RendererCache, data: mujoco.MjData, name: str, cfg: Any) -> Frame:
    """The colour pass and the segmentation + depth pass of one sensor camera (`cfg`: its `CameraConfig`)
    as a labelled `Frame`."""
    model = scene.model
    cid = scene.id("camera", name)
    r = cache.get(model, cfg.width, cfg.height)
    r.update_scene(data, camera=cid, scene_option=_sensor_option())
    rgb = r.render()
    geom, depth = geoms_and_depth(r)
    depth = np.where((depth >= cfg.min_range_m) & (depth <= cfg.max_range_m), depth, 0.0).astype(np.float32)
    luts = _label_luts(scene)
    return Frame(
        rgb=rgb,
        depth=depth,
        label=luts[0][geom],
        instance=luts[1][geom],
        plant=luts[2][geom],
        K=camera_intrinsics(model, cid, cfg.width, cfg.height),
        cam_to_world=camera_pose(data, cid),
        camera=name,
    )


def geoms_and_depth(r: mujoco.Renderer) -> tuple[np.ndarray, np.ndarray]:
    """`r`'s geom id per pixel ((H, W) int32, -1 where no geom is hit) and metric depth ((H, W) float32
    metres along the optical axis) from ONE render. MuJoCo's Renderer draws its depth pass with the
    segmentation flags on, so the two buffers of that one pass are what its separate depth and segmentation
    passes read, bit for bit (`tests/test_renderer_cache.py` compares); the conversions are those of
    `mujoco.Renderer.render`."""
    scene, ctx = r._scene, r._mjr_context  # noqa: SLF001  (the attribute names of mujoco >= 3.2)
    if ctx is None:
        raise RuntimeError("render cannot be called after close.")
    height, width = r._height, r._width  # noqa: SLF001
    flags = scene.flags.copy()
    try:
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        if r._gl_context:  # noqa: SLF001
            r._gl_context.make_current()  # noqa: SLF001
            if isinstance(r, _SharedContextRenderer):
                mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, ctx)
        rgb = np.empty((height, width, 3), dtype=np.uint8)
        depth = np.empty((height, width), dtype=np.float32)
        mujoco.mjr_render(r._rect, scene, ctx)  # noqa: SLF001
        mujoco.mjr_readPixels(rgb, depth, r._rect, ctx)  # noqa: SLF001
        # depth: the z-buffer (reversed Z) to metres, in float32 coefficients and float64 arithmetic
        extent = r._model.stat.extent  # noqa: SLF001
        zfar = np.float32(r._model.vis.map.zfar * extent)  # noqa: SLF001
        znear = np.float32(r._model.vis.map.znear * extent)  # noqa: SLF001
        z64 = depth.astype(np.float64)
        if scene.camera[0].orthographic:
            z64 = zfar - z64 * (zfar - znear)
        else:
            c_coef = -(zfar + znear) / (zfar - znear)
            d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
            c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
            d_coef = np.float32(-0.5) * d_coef
            z64 = d_coef / (z64 + c_coef)
        depth[:] = z64.astype(np.float32)
        # segmentation: colour-coded segment ids (0 = background) -> the geom drawn there, -1 for none
        segimage = rgb[:, :, 0].astype(np.int32)
        segimage |= rgb[:, :, 1].astype(np.int32) << 8
        segimage |= rgb[:, :, 2].astype(np.int32) << 16
        lut = np.full(scene.ngeom + 1, -1, dtype=np.int32)  # a segment id is at most ngeom
        for g in scene.geoms[: scene.ngeom]:
            if g.segid != -1 and g.objtype == _OBJ_GEOM:
                lut[g.segid + 1] = g.objid
        geom = lut[segimage]
        if r._gl_context:  # noqa: SLF001  (EGL / OSMesa / GLFW images come out upside down)
            geom, depth = np.flipud(geom).copy(), np.flipud(depth).copy()
        return geom, depth
    finally:
        np.copyto(scene.flags, flags)


def _label_luts(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geom id (-1 = none, the last entry) -> organ class, head instance and plant index lookup tables."""
    return (
        np.append(scene.geom_organ, BACKGROUND).astype(np.int8),
        np.append(scene.geom_head, NO_INSTANCE).astype(np.int32),
        np.append(scene.geom_plant, -1).astype(np.int16),
    )


_HIDDEN_GROUP = 5
"""A geom group no sensor pass shows (`_sensor_option` shows groups 0-2)."""


@contextlib.contextmanager
def _hidden(model: mujoco.MjModel, hide: np.ndarray | None) -> Iterator[None]:
    """Geoms of the (ngeom,) bool mask `hide` moved to a group the sensor passes skip, restored after."""
    if hide is None or not np.any(hide):
        yield
        return
    saved = model.geom_group.copy()
    model.geom_group[np.asarray(hide, dtype=bool)] = _HIDDEN_GROUP
    try:
        yield
    finally:
        model.geom_group[:] = saved


def moving_geoms(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom,) bool: geoms on bodies that can move (not welded to the world: the arm, detachable tufts)."""
    return model.body_weldid[model.geom_bodyid] != 0


def static_sensing(scene: Scene) -> np.ndarray | None:
    """Which sensor cameras see a scene whose image changes only where moving geoms cover it.

    That holds for a camera fixed in the world (`mjCAMLIGHT_FIXED` on a world-welded body) when no plant geom
    moves and every light is fixed in the world (sensor passes have no shadows or reflections). Such a
    camera's frame is the frame of the static scene (`render_frames(..., hide=moving_geoms(model))`) minus
    the pixels where a moving geom is nearer (`render_moving_frames`), bit for bit (a test compares).

    Returns:
        (n_cameras,) bool in `scene.sensor_cameras` order, or None when a plant geom or a light moves.
    """
    model = scene.model
    moving = moving_geoms(model)
    if np.any(moving & (np.asarray(scene.geom_organ) != BACKGROUND)):
        return None
    fixed = int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED)
    lights_fixed = (model.light_mode == fixed) & (model.body_weldid[model.light_bodyid] == 0)
    if not np.all(lights_fixed | ~model.light_active.astype(bool)):
        return None
    cams = np.array([scene.id("camera", n) for n in scene.sensor_cameras], dtype=np.int64)
    return (model.cam_mode[cams] == fixed) & (model.body_weldid[model.cam_bodyid[cams]] == 0)


def render_moving_frames(
    scene: Scene,
    static_frames: list[Frame],
    renderer_cache: RendererCache,
    data: mujoco.MjData,
    static: np.ndarray,
) -> tuple[list[Frame], list[np.ndarray | None]]:
    """The sensor frames of the current state, reusing the static scene's frames where nothing else changes.

    A camera with `static[i]` gets `static_frames[i]` and one depth pass of the moving geoms alone (the
    occluder depth, metres along the optical axis, large where none is hit; `frames_to_cloud` drops the
    pixels it covers); any other camera (a wrist camera) is rendered in full, with occluder None.

    Args:
        scene: the scene; `static_frames`: `render_frames(scene, ..., hide=moving_geoms(scene.model))`.
        renderer_cache: the sensor renderers; `data`: the state (kinematics current).
        static: `static_sensing(scene)`.
    """
    model = scene.model
    moving = moving_geoms(model)
    frames: list[Frame] = []
    occluders: list[np.ndarray | None] = []
    option = _sensor_option()
    for i, (name, cfg) in enumerate(zip(scene.sensor_cameras, scene.config.rig.all_cameras)):
        if not static[i]:
            frames.append(_render_frame(scene, renderer_cache, data, name, cfg))
            occluders.append(None)
            continue
        r = renderer_cache.get(model, cfg.width, cfg.height)
        with _hidden(model, ~moving):
            r.update_scene(data, camera=scene.id("camera", name), scene_option=option)
        r.enable_depth_rendering()
        depth = r.render()
        r.disable_depth_rendering()
        frames.append(static_frames[i])
        occluders.append(depth)
    return frames, occluders


def render_images(
    scene: Scene,
    renderer_cache: RendererCache,
    width: int,
    height: int,
    *,
    rgb: bool = True,
    depth: bool = True,
    data: mujoco.MjData | None = None,
) -> list[tuple[np.ndarray | None, np.ndarray | None]]:
    """Colour and depth images of every sensor camera at `width` x `height` (image observations).

    Only the passes asked for run (no segmentation pass); each camera keeps its vertical field of view
    (`model.cam_fovy`) and its rig's depth range.

    Returns:
        Per sensor camera (`scene.sensor_cameras` order): (rgb (H, W, 3) uint8 or None, depth (H, W, 1)
        float32 metres, 0 outside the camera's range, or None).
    """
    data = scene.data if data is None else data
    option = _sensor_option()
    r = renderer_cache.get(scene.model, width, height)
    out = []
    for name, cfg in zip(scene.sensor_cameras, scene.config.rig.all_cameras):
        r.update_scene(data, camera=scene.id("camera", name), scene_option=option)
        colour = r.render().copy() if rgb else None
        dist = None
        if depth:
            r.enable_depth_rendering()
            d = r.render()
            r.disable_depth_rendering()
            valid = (d >= cfg.min_range_m) & (d <= cfg.max_range_m)
            dist = np.where(valid, d, 0.0).astype(np.float32)[..., None]
        out.append((colour, dist))
    return out
