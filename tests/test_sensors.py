"""Tests of RGB-D rendering and labelled clouds (safflower_env.sensors.camera / cloud)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from plant_fixtures import make_test_plant

from safflower_env.labels import BACKGROUND, FILAMENT, FRUIT_BALL, NO_INSTANCE
from safflower_env.scene import SceneConfig, build_scene
from safflower_env.sensors import (
    CameraConfig,
    RendererCache,
    SensorRigConfig,
    frames_to_cloud,
    render_frames,
    ring_cameras,
)

TWO_CAMERAS = SensorRigConfig(cameras=ring_cameras(2, radius_m=0.5, height_m=0.75, target=(0.0, 0.0, 0.55),
                                                   first_azimuth_rad=-math.pi / 2))  # fmt: skip


def _generated_plant():
    """The procedural generator's default plant, or None while the generator is not in the tree."""
    try:
        from safflower_env.plant import generate_plant
    except ImportError:
        return None
    return generate_plant(rng=3)


@pytest.fixture(scope="module")
def cache():
    c = RendererCache()
    yield c
    c.close()


class _Surface:
    """Exact closest points on the plant mesh (world frame) with Open3D's raycasting scene."""

    def __init__(self, plant, offset):
        import open3d as o3d

        self._o3d = o3d
        self.plant = plant
        self.scene = o3d.t.geometry.RaycastingScene()
        verts = (plant.vertices.astype(np.float64) + offset).astype(np.float32)
        self.scene.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(plant.faces.astype(np.uint32)))

    def query(self, xyz):
        """Distance (N,) to the surface, and the label (N,) and instance (N,) of the nearest face."""
        ans = self.scene.compute_closest_points(
            self._o3d.core.Tensor(np.ascontiguousarray(xyz, dtype=np.float32))
        )
        face = ans["primitive_ids"].numpy().astype(np.int64)
        dist = np.linalg.norm(ans["points"].numpy() - xyz, axis=1)
        return (
            dist,
            self.plant.face_label[face].astype(np.int64),
            self.plant.face_instance[face].astype(np.int64),
        )


PLANTS = {"fixture": make_test_plant, "generated": _generated_plant}


@pytest.fixture(scope="module", params=list(PLANTS))
def two_view(request, cache):
    plant = PLANTS[request.param]()
    if plant is None:
        pytest.skip("safflower_env.plant.generate_plant not available yet")
    scene = build_scene(plant, SceneConfig(rig=TWO_CAMERAS))
    frames = render_frames(scene, None, cache)
    return scene, frames


def test_frames_have_the_documented_types_and_consistent_labels(two_view):
    scene, frames = two_view
    assert [f.camera for f in frames] == ["sensor0", "sensor1"]
    for f, cfg in zip(frames, scene.config.rig.cameras):
        h, w = cfg.height, cfg.width
        assert f.rgb.shape == (h, w, 3) and f.rgb.dtype == np.uint8
        assert f.depth.shape == (h, w) and f.depth.dtype == np.float32
        assert f.label.dtype == np.int8 and f.instance.dtype == np.int32
        np.testing.assert_allclose(f.K, cfg.intrinsics(), rtol=1e-6)
        # OpenCV pose: at the configured position, +z looking at the target.
        np.testing.assert_allclose(f.cam_to_world[:3, 3], cfg.position, atol=1e-9)
        fwd = np.subtract(cfg.target, cfg.position) / np.linalg.norm(np.subtract(cfg.target, cfg.position))
        np.testing.assert_allclose(f.cam_to_world[:3, 2], fwd, atol=1e-9)
        assert f.cam_to_world[:3, 1] @ [0, 0, 1] < 0  # image y points down
        valid = f.depth > 0
        assert np.all(f.depth[valid] >= cfg.min_range_m) and np.all(f.depth[valid] <= cfg.max_range_m)
        plant_px = f.label != BACKGROUND
        assert plant_px.sum() > 500
        head_px = np.isin(f.label, [FILAMENT, FRUIT_BALL])
        assert np.all(f.instance[head_px] >= 0) and np.all(f.instance[~head_px] == NO_INSTANCE)
        assert np.all(valid[plant_px])  # every plant pixel has a depth (noise off)
        assert set(np.unique(f.label[plant_px]).tolist()) <= {0, 1, 2, 3}


def test_rendered_labels_agree_with_mesh_labels(two_view):
    scene, frames = two_view
    cloud = frames_to_cloud(frames)
    assert len(cloud) > 1000
    _, label, inst = _Surface(scene.plants[0], scene.plant_positions[0]).query(cloud.xyz)
    label_agree = np.mean(label == cloud.labels)
    inst_agree = np.mean(inst == cloud.instance)
    # Acceptance bar 99 %; noise-off rendering is exact, so in practice every pixel agrees.
    assert label_agree >= 0.995, label_agree
    assert inst_agree >= 0.995, inst_agree


def test_fused_two_camera_cloud_lies_on_the_plant_surface(two_view):
    scene, frames = two_view
    cloud = frames_to_cloud(frames)
    assert set(np.unique(cloud.camera_index).tolist()) == {0, 1}
    dist, _, _ = _Surface(scene.plants[0], scene.plant_positions[0]).query(cloud.xyz)
    assert np.median(dist) < 0.002, np.median(dist)  # the acceptance bar
    for ci in (0, 1):
        # Exact depth and intrinsics: far below a pixel's footprint (~2 mm at 0.6 m); half a pixel of
        # principal-point error would show up as ~1 mm here.
        assert np.median(dist[cloud.camera_index == ci]) < 1e-4
    assert cloud.points.dtype == np.float32 and cloud.points.shape[1] == 6
    assert cloud.labels.dtype == np.int64 and cloud.instance.dtype == np.int64
    assert np.all((cloud.points[:, 3:] >= 0) & (cloud.points[:, 3:] <= 1))
    assert BACKGROUND not in cloud.labels


def test_depth_is_metric_and_backprojection_is_exact(cache):
    # A camera 1.2 m above an empty patch of floor, looking straight down: depth is 1.2 m everywhere.
    down = CameraConfig(width=160, height=120, position=(1.5, 1.5, 1.2), target=(1.5, 1.5, 0.0), up=(0, 1, 0))
    scene = build_scene(make_test_plant(), SceneConfig(rig=SensorRigConfig(cameras=(down,))))
    (frame,) = render_frames(scene, None, cache)
    assert np.all(frame.depth > 0)
    np.testing.assert_allclose(frame.depth, 1.2, atol=1e-4)
    from safflower_env.sensors import backproject

    pts = backproject(frame.depth, frame.K, frame.cam_to_world)
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-4)
    half_width = 1.2 * math.tan(math.radians(down.hfov_deg) / 2)
    # Pixel centres span the field of view less half a pixel on each side.
    assert pts[:, 0].max() - pts[:, 0].min() == pytest.approx(2 * half_width * (159 / 160), rel=1e-3)
    # The floor is background: no cloud points.
    assert len(frames_to_cloud([frame])) == 0


def test_crop_box_and_plant_filter(cache):
    plants = [make_test_plant(i) for i in range(3)]
    scene = build_scene(plants, SceneConfig(layout="row", rig=SensorRigConfig.preset("single")))
    frames = render_frames(scene, None, cache)
    cloud = frames_to_cloud(frames)
    assert set(np.unique(cloud.plant).tolist()) == {0, 1, 2}
    target = frames_to_cloud(frames, plants=[0])
    assert set(np.unique(target.plant).tolist()) == {0} and 0 < len(target) < len(cloud)
    lo, hi = np.array([-0.05, -0.05, 0.0]), np.array([0.05, 0.05, 0.62])
    cropped = frames_to_cloud(frames, crop_box=(lo, hi))
    assert 0 < len(cropped) < len(cloud)
    assert np.all((cropped.xyz >= lo - 1e-6) & (cropped.xyz <= hi + 1e-6))
    with pytest.raises(ValueError, match="crop_box"):
        frames_to_cloud(frames, crop_box=np.zeros(3))


def test_noise_is_applied_before_backprojection_and_seeded(two_view):
    noise_mod = pytest.importorskip("safflower_env.sensors.noise")
    scene, frames = two_view
    cfg = noise_mod.DepthNoiseConfig.realistic()
    a = frames_to_cloud(frames, noise=cfg, rng=np.random.default_rng(5))
    b = frames_to_cloud(frames, noise=cfg, rng=np.random.default_rng(5))
    clean = frames_to_cloud(frames)
    np.testing.assert_array_equal(a.points, b.points)
    assert 0 < len(a) <= len(clean)
    assert not np.array_equal(a.points[:, :3], clean.points[: len(a), :3])
    assert BACKGROUND not in a.labels


def test_plant_pixel_noise_draws_are_seeded_and_keep_the_image_draws_statistics(two_view):
    """noise_draws="pixels" (the noise of the plant pixels only): seeded, another stream, and about the
    same share of plant pixels kept and the same depth error as the image-wide draws."""
    noise_mod = pytest.importorskip("safflower_env.sensors.noise")
    scene, frames = two_view
    cfg = noise_mod.DepthNoiseConfig.realistic()
    a = frames_to_cloud(frames, noise=cfg, rng=np.random.default_rng(5), noise_draws="pixels")
    b = frames_to_cloud(frames, noise=cfg, rng=np.random.default_rng(5), noise_draws="pixels")
    image = frames_to_cloud(frames, noise=cfg, rng=np.random.default_rng(5))
    clean = frames_to_cloud(frames)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, image.points) and BACKGROUND not in a.labels
    assert abs(len(a) - len(image)) <= 0.05 * len(clean)
    with pytest.raises(ValueError, match="draws"):
        frames_to_cloud(frames, noise=cfg, rng=np.random.default_rng(5), noise_draws="plant")


def test_noise_error_grows_with_distance(cache):
    noise_mod = pytest.importorskip("safflower_env.sensors.noise")
    cfg = dataclasses.replace(noise_mod.DepthNoiseConfig.realistic(), quantization_m=0.0)
    errors = []
    for height in (0.6, 1.2):
        down = CameraConfig(
            width=160, height=120, position=(1.5, 1.5, height), target=(1.5, 1.5, 0.0), up=(0, 1, 0)
        )
        scene = build_scene(make_test_plant(), SceneConfig(rig=SensorRigConfig(cameras=(down,))))
        (frame,) = render_frames(scene, None, cache)
        noisy = noise_mod.apply_depth_noise(frame.depth, frame.fx, cfg, np.random.default_rng(0))
        ok = noisy > 0
        errors.append(np.sqrt(np.mean((noisy[ok] - frame.depth[ok]) ** 2)))
    # Stereo: RMS error ~ Z^2, so doubling the distance quadruples it (within sampling error).
    assert 3.0 < errors[1] / errors[0] < 5.0, errors


def test_wrist_camera_follows_the_arm(cache):
    scene = build_scene(make_test_plant(), SceneConfig(rig=SensorRigConfig.preset("single_wrist")))
    assert scene.sensor_cameras == ("sensor0", scene.robot.names.wrist_camera)
    before = render_frames(scene, None, cache)[1]
    assert before.rgb.shape == (240, 424, 3)
    import mujoco

    scene.data.qpos[scene.arm_qpos_adr[0]] += 0.3
    mujoco.mj_forward(scene.model, scene.data)
    after = render_frames(scene, None, cache)[1]
    assert np.linalg.norm(after.cam_to_world[:3, 3] - before.cam_to_world[:3, 3]) > 0.05
    flange = scene.data.xpos[scene.id("body", scene.robot.names.flange_body)]
    assert np.linalg.norm(after.cam_to_world[:3, 3] - flange) < 0.1
    scene.reset()


def test_moved_model_camera_is_honoured(cache):
    scene = build_scene(make_test_plant())
    cid = scene.id("camera", "sensor0")
    import mujoco

    scene.model.cam_pos[cid] += [0.0, 0.0, 0.1]
    mujoco.mj_forward(scene.model, scene.data)
    (frame,) = render_frames(scene, None, cache)
    np.testing.assert_allclose(
        frame.cam_to_world[:3, 3], np.add(scene.config.rig.cameras[0].position, [0, 0, 0.1])
    )


def test_renderer_cache_reuses_and_evicts():
    scene = build_scene(make_test_plant())
    with RendererCache(max_size=1) as cache:
        r = cache.get(scene.model, 64, 48)
        assert cache.get(scene.model, 64, 48) is r
        r2 = cache.get(scene.model, 32, 24)
        assert r2 is not r and len(cache) == 1
    assert len(cache) == 0


def test_rig_mismatch_and_config_validation():
    scene = build_scene(make_test_plant())
    with pytest.raises(ValueError, match="sensor cameras"):
        render_frames(scene, SensorRigConfig.preset("rig3"))
    with pytest.raises(ValueError, match="hfov_deg"):
        CameraConfig(hfov_deg=200)
    with pytest.raises(ValueError, match="target must differ"):
        CameraConfig(position=(0, 0, 1), target=(0, 0, 1))
    with pytest.raises(ValueError, match="unknown rig preset"):
        SensorRigConfig.preset("rig5")
    assert CameraConfig(fx=400.0).focal_px == 400.0
    assert CameraConfig().focal_px == pytest.approx(320 / math.tan(math.radians(43.5)))
