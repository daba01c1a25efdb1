"""`RendererCache`: renderers sharing one GL context draw exactly what separate `mujoco.Renderer`s draw."""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: selects headless EGL before mujoco loads)

# isort: split
import gymnasium as gym
import mujoco
import numpy as np

from safflower_env.sensors import RendererCache
from safflower_env.sensors.camera import close_all_renderers


def _plain_rgb_depth(model: mujoco.MjModel, data: mujoco.MjData, cam: int) -> tuple[np.ndarray, np.ndarray]:
    with mujoco.Renderer(model, 480, 640) as r:
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            r.scene.flags[flag] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        r.update_scene(data, camera=cam)
        rgb = r.render()
        r.enable_depth_rendering()
        return rgb, r.render()


def test_shared_context_renderers_match_plain_renderers_and_close_together():
    env = gym.make("SafflowerPick-v0", target_source="oracle", plant_bank_size=3).unwrapped
    entries = [env.bank_entry(i) for i in range(3)]
    cache = RendererCache(max_size=3)
    for e in entries:  # three render contexts in one GL context, each with its own offscreen buffer
        cache.get(e.model, 640, 480)
    for e in entries:
        cam = e.scene.id("camera", e.scene.sensor_cameras[0])
        r = cache.get(e.model, 640, 480)
        r.update_scene(e.data, camera=cam)
        rgb = r.render()
        r.enable_depth_rendering()
        depth = r.render()
        r.disable_depth_rendering()
        want_rgb, want_depth = _plain_rgb_depth(e.model, e.data, cam)
        np.testing.assert_array_equal(rgb, want_rgb)
        np.testing.assert_array_equal(depth, want_depth)
        assert r._mjr_context.shadowSize == 0 and e.model.vis.quality.shadowsize == 4096  # model restored
    close_all_renderers()
    assert len(cache) == 0 and cache._context is None
    env.close()


def test_a_sensor_scene_holds_every_geom_of_a_row_of_plants():
    """The sensor renderers' scenes are sized from the model (`scene_capacity`), not mujoco.Renderer's fixed
    10,000: a five-plant row with its rig renders with room to spare and no dropped geom."""
    from plant_fixtures import make_test_plant

    from safflower_env.scene import SceneConfig, build_scene
    from safflower_env.sensors import SensorRigConfig

    scene = build_scene(
        [make_test_plant(i) for i in range(5)], SceneConfig(layout="row", rig=SensorRigConfig.preset("rig3"))
    )
    m, d = scene.model, scene.data
    cache = RendererCache(max_size=1)
    r = cache.get(m, 160, 120)
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 1  # every group visible: the most geoms a scene can hold
    r.update_scene(d, camera=scene.id("camera", scene.sensor_cameras[0]), scene_option=opt)
    assert m.ngeom <= r.scene.ngeom < r.scene.maxgeom < 10_000  # a full scene would stop at maxgeom
    cache.close()


def test_plant_captures_share_one_gl_context_and_release_only_their_renderer():
    """The dataset's per-process cache: a plant's `close()` frees its render context, not the GL context;
    the next plant renders the same frames as with a cache of its own."""
    from safflower_env.plant import generate_plant
    from safflower_env.plant.config import PlantConfig
    from safflower_env.sensors.capture import PlantCapture

    pose = np.eye(4)
    pose[:3, 3] = (0.6, -0.2, 0.6)
    look = np.array([0.0, 0.0, 0.45]) - pose[:3, 3]
    z = look / np.linalg.norm(look)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    pose[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)  # OpenCV: x right, y down, z forward
    shared = RendererCache(max_size=2)
    for seed in (1, 2):
        plant = generate_plant(PlantConfig(), seed)
        first = PlantCapture(plant, width=160, height=120, renderer_cache=shared)
        got = first.render(pose[None])[0]
        first.close()
        assert len(shared) == 0 and shared._context is not None  # the GL context outlives the plant
        alone = PlantCapture(plant, width=160, height=120)
        want = alone.render(pose[None])[0]
        alone.close()
        for name in ("rgb", "depth", "label", "instance"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        assert (got.label >= 0).any()  # the plant is in view
    shared.close()


def test_one_pass_gives_the_geoms_and_depth_of_the_two_separate_passes():
    """`geoms_and_depth` reads one render's colour-id and depth buffers: what MuJoCo's Renderer gives in its
    depth pass and its segmentation pass, bit for bit, on a fixed and a wrist camera, at two sizes."""
    from safflower_env.sensors.camera import _OBJ_GEOM, _sensor_option, geoms_and_depth

    env = gym.make("SafflowerPick-v0", target_source="oracle", plant_bank_size=1, cameras="single_wrist")
    env.reset(seed=0)
    e = env.unwrapped.bank_entry(0)
    cache = RendererCache(max_size=2)
    for name in e.scene.sensor_cameras:
        for width, height in ((640, 480), (96, 64)):
            r = cache.get(e.model, width, height)
            r.update_scene(e.data, camera=e.scene.id("camera", name), scene_option=_sensor_option())
            r.enable_depth_rendering()
            depth = r.render().copy()
            r.disable_depth_rendering()
            r.enable_segmentation_rendering()
            seg = r.render().copy()
            r.disable_segmentation_rendering()
            geom, one_depth = geoms_and_depth(r)
            np.testing.assert_array_equal(one_depth, depth)
            np.testing.assert_array_equal(geom, np.where(seg[..., 1] == _OBJ_GEOM, seg[..., 0], -1))
            assert (geom >= 0).mean() > 0.2 and np.isfinite(depth).all()
    cache.close()
    env.close()
