"""Tests of the paper's preprocessing (perception/preprocess.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from perception.preprocess import PreprocessConfig, preprocess


def surface_cloud(rng: np.random.Generator, m: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """A dense 0.2 m x 0.2 m sheet plus a 0.3 m vertical rod; labels: 2 sheet, 3 rod."""
    sheet = np.column_stack([rng.uniform(-0.1, 0.1, m), rng.uniform(-0.1, 0.1, m), np.zeros(m)])
    k = m // 10
    rod = np.column_stack([rng.normal(0, 0.002, k), rng.normal(0, 0.002, k), rng.uniform(0.01, 0.3, k)])
    xyz = np.vstack([sheet, rod])
    rgb = rng.random((len(xyz), 3))
    labels = np.concatenate([np.full(m, 2), np.full(k, 3)]).astype(np.int64)
    return np.hstack([xyz, rgb]).astype(np.float32), labels


def with_outliers(cloud: np.ndarray, labels: np.ndarray, rng: np.random.Generator, n: int = 60):
    xyz = rng.uniform(-0.5, 0.5, (n, 3)) + np.array([0.0, 0.0, 0.8])  # sparse, far from the plant
    out = np.hstack([xyz, rng.random((n, 3))]).astype(np.float32)
    return (
        np.vstack([cloud, out]),
        np.concatenate([labels, np.full(n, 0)]),
        np.arange(len(cloud), len(cloud) + n),
    )


def test_outliers_removed_surface_kept() -> None:
    rng = np.random.default_rng(0)
    cloud, labels = surface_cloud(rng)
    cloud, labels, outlier_rows = with_outliers(cloud, labels, rng)
    res = preprocess(cloud, PreprocessConfig(), np.random.default_rng(1), labels=labels)
    assert not np.isin(outlier_rows, res.kept_index).any()
    assert not np.isin(res.index, outlier_rows).any()
    assert res.kept_index.size >= 0.97 * (len(cloud) - len(outlier_rows))
    assert np.all(np.diff(res.kept_index) > 0)


def test_output_shapes_and_labels_follow_points() -> None:
    rng = np.random.default_rng(2)
    cloud, labels = surface_cloud(rng)
    res = preprocess(cloud, PreprocessConfig(num_points=512), np.random.default_rng(3), labels=labels)
    assert res.points.shape == (512, 6) and res.points.dtype == np.float32
    assert res.index.dtype == np.int64 and res.labels is not None and res.labels.dtype == np.int64
    np.testing.assert_array_equal(res.points, cloud[res.index])
    np.testing.assert_array_equal(res.labels, labels[res.index])
    # the rod (label 3) stands above the sheet (label 2)
    assert np.all(res.points[res.labels == 3, 2] > 0.005)
    assert np.all(np.abs(res.points[res.labels == 2, 2]) < 1e-6)
    assert len(np.unique(res.index)) == 512
    assert np.isin(res.index, res.kept_index).all()
    assert preprocess(cloud, PreprocessConfig(num_points=64)).labels is None


def test_fps_spreads_points_more_than_random() -> None:
    cloud, _ = surface_cloud(np.random.default_rng(4))

    def min_spacing(sampling: str) -> float:
        res = preprocess(cloud, PreprocessConfig(num_points=256, sampling=sampling), np.random.default_rng(5))
        d, _ = cKDTree(res.points[:, :3]).query(res.points[:, :3], k=2)
        return float(d[:, 1].min())

    assert min_spacing("fps") > 3 * min_spacing("random")


def test_random_downsample_fraction_and_cap() -> None:
    cloud, _ = surface_cloud(np.random.default_rng(6))
    res = preprocess(
        cloud, PreprocessConfig(downsample_fraction=0.25, min_neighbors=0), np.random.default_rng(7)
    )
    assert res.kept_index.size == int(np.ceil(0.25 * len(cloud)))
    res = preprocess(cloud, PreprocessConfig(max_points=3000, min_neighbors=0), np.random.default_rng(7))
    assert res.kept_index.size == 3000


def test_fewer_points_than_n_sample_with_replacement() -> None:
    rng = np.random.default_rng(8)
    cloud = np.hstack([rng.uniform(0, 0.02, (300, 3)), rng.random((300, 3))]).astype(np.float32)
    res = preprocess(cloud, PreprocessConfig(num_points=1024), np.random.default_rng(9))
    assert res.index.shape == (1024,)
    assert set(res.index.tolist()) == set(res.kept_index.tolist())


def test_deterministic_for_seed() -> None:
    cloud, labels = surface_cloud(np.random.default_rng(10))
    cfg = PreprocessConfig(downsample_fraction=0.5)
    a = preprocess(cloud, cfg, np.random.default_rng(11), labels)
    b = preprocess(cloud, cfg, np.random.default_rng(11), labels)
    c = preprocess(cloud, cfg, np.random.default_rng(12), labels)
    np.testing.assert_array_equal(a.index, b.index)
    np.testing.assert_array_equal(a.kept_index, b.kept_index)
    assert not np.array_equal(a.index, c.index)


def test_bad_input_raises_clear_errors() -> None:
    good, labels = surface_cloud(np.random.default_rng(13), m=2000)
    with pytest.raises(ValueError, match="empty"):
        preprocess(np.zeros((0, 6), np.float32))
    with pytest.raises(ValueError, match=r"\(M, 6\)"):
        preprocess(good[:, :3])
    nan = good.copy()
    nan[5, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        preprocess(nan)
    with pytest.raises(ValueError, match="255"):
        preprocess(np.hstack([good[:, :3], good[:, 3:] * 255]))
    with pytest.raises(ValueError, match="labels"):
        preprocess(good, labels=labels[:-1])
    sparse = np.hstack([np.arange(50)[:, None] * np.full((1, 3), 0.1), np.zeros((50, 3))]).astype(np.float32)
    with pytest.raises(ValueError, match="radius_m"):
        preprocess(sparse)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="downsample_fraction"):
        PreprocessConfig(downsample_fraction=0.0)
    with pytest.raises(ValueError, match="radius_m"):
        PreprocessConfig(radius_m=-0.01)
    with pytest.raises(ValueError, match="num_points"):
        PreprocessConfig(num_points=0)
    with pytest.raises(ValueError, match="sampling"):
        PreprocessConfig(sampling="grid")
    with pytest.raises(ValueError, match="max_points"):
        PreprocessConfig(max_points=0)


def test_user_reconstructed_cloud_file(tmp_path) -> None:
    """A photogrammetry-like cloud (surface sample, jitter, floating outliers) from a paper-style TXT."""
    from safflower_env.plant import generate_plant
    from safflower_env.plant.io import load_cloud, sample_surface

    rng = np.random.default_rng(14)
    plant = generate_plant(None, 0)
    pts, labels, _ = sample_surface(plant, 60_000, rng)
    pts[:, :3] += rng.normal(0, 0.001, (len(pts), 3))  # ~1 mm reconstruction error
    lo, hi = pts[:, :3].min(0), pts[:, :3].max(0)
    floaters = rng.uniform(lo - 0.1, hi + 0.1, (200, 3))
    rows = np.vstack(
        [
            np.column_stack([pts[:, :3], np.round(pts[:, 3:] * 255), labels]),
            np.column_stack([floaters, np.full((200, 3), 128.0), np.zeros(200)]),
        ]
    )
    path = tmp_path / "plant.txt"
    np.savetxt(path, rows, fmt="%.5f %.5f %.5f %d %d %d %d")
    cloud = load_cloud(path)
    res = preprocess(
        cloud.points, PreprocessConfig(downsample_fraction=0.5), np.random.default_rng(15), cloud.labels
    )
    floater_rows = np.arange(len(pts), len(pts) + 200)
    removed = ~np.isin(floater_rows, res.kept_index)
    # floaters that happen to land inside the canopy may keep neighbours; nearly all others go
    assert removed.mean() > 0.9
    assert res.points.shape == (1024, 6) and set(np.unique(res.labels)) == {0, 1, 2, 3}


def _plant_on_a_floor(rng: np.random.Generator, tilt_deg: float = 0.0) -> tuple[np.ndarray, int]:
    """A primitives plant (z up) on a floor disc 5 cm below its base, tilted by `tilt_deg` about x."""
    from perception.data import synthetic_cloud

    plant, _ = synthetic_cloud(rng, 6000)
    n = 3000
    r, a = 0.4 * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
    floor = np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, -0.05) + rng.normal(0, 0.002, n)])
    t = np.radians(tilt_deg)
    rot = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    floor = floor @ rot.T
    rgb = np.full((n, 3), 0.3)
    return np.vstack([plant, np.column_stack([floor, rgb]).astype(np.float32)]), len(plant)


def test_ground_plane_mask_drops_the_floor_and_keeps_a_plant_without_one() -> None:
    from perception.preprocess import ground_plane_mask

    scan, n_plant = _plant_on_a_floor(np.random.default_rng(2))
    keep, found = ground_plane_mask(scan[:, :3])
    assert found
    assert keep[:n_plant].mean() > 0.99 and keep[n_plant:].mean() < 0.02
    # Deterministic for a seed; no floor: nothing dropped; a steep "floor" (a wall) is no ground.
    again, _ = ground_plane_mask(scan[:, :3])
    np.testing.assert_array_equal(keep, again)
    alone, found_alone = ground_plane_mask(scan[:n_plant, :3])
    assert not found_alone and alone.all()
    wall, _ = _plant_on_a_floor(np.random.default_rng(2), tilt_deg=60.0)
    assert not ground_plane_mask(wall[:, :3])[1]


def test_preprocess_remove_ground_keeps_rows_of_the_input() -> None:
    scan, n_plant = _plant_on_a_floor(np.random.default_rng(3))
    off = preprocess(scan, PreprocessConfig(sampling="random"), rng=np.random.default_rng(0))
    on = preprocess(
        scan, PreprocessConfig(sampling="random", remove_ground=True), rng=np.random.default_rng(0)
    )
    assert np.count_nonzero(off.kept_index >= n_plant) > 2000  # most of the floor passes the outlier filter
    assert np.count_nonzero(on.kept_index >= n_plant) < 60 and np.all(np.diff(on.kept_index) > 0)
    assert np.isin(on.index, on.kept_index).all()
    with pytest.raises(ValueError, match="ground_max_tilt_deg"):
        PreprocessConfig(ground_max_tilt_deg=60.0)
