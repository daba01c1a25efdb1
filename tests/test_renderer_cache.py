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
