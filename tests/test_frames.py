"""perception.frames: a single depth view's camera centre from its pixel lattice."""

from __future__ import annotations

from importlib.util import module_from_spec, spec_from_file_location
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from perception.data import single_view, synthetic_plant
from perception.frames import estimate_camera_centre, lattice_score
from safflower_cli import main

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "raycast_source.py"


@pytest.fixture(scope="module")
def depth_view():
    """A ray-cast depth view (pixel lattice, Z^2 noise along its rays) of a generated plant and its camera."""
    from safflower_env.plant import generate_plant

    spec = spec_from_file_location("raycast_source", SCRIPT)
    mod = module_from_spec(spec)
    spec.loader.exec_module(mod)
    cloud = mod.raycast_cloud(generate_plant(None, 3), np.random.default_rng(3))
    return cloud["points"], cloud["camera_poses"][0, :3, 3]


def test_the_capturing_centre_scores_zero_and_is_found(depth_view):
    points, cam = depth_view
    assert lattice_score(points[:, :3], cam) == 0.0
    side = np.cross(cam - points[:, :3].mean(axis=0), [0.0, 0.0, 1.0])
    assert lattice_score(points[:, :3], cam + 0.05 * side / np.linalg.norm(side)) > 0.01  # 5 cm sideways
    centre, score = estimate_camera_centre(points[:, :3])
    assert centre is not None and score <= 0.03
    assert np.linalg.norm(centre - cam) < 0.1


def test_a_cloud_without_a_pixel_lattice_gets_no_centre():
    rng = np.random.default_rng(5)
    plant = synthetic_plant(rng, 20000)
    seen, *_ = single_view(
        plant.points, plant.labels, rng, return_view=True
    )  # hidden-point removal, no pixels
    centre, score = estimate_camera_centre(seen[:, :3])
    assert centre is None and score > 0.03


def test_segment_estimates_the_camera_of_a_depth_view_unless_told_not_to(depth_view, tmp_path, capsys):
    points, cam = depth_view
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(points[:, :3]))
    pc.point.colors = o3d.core.Tensor(points[:, 3:6])
    o3d.t.io.write_point_cloud(str(tmp_path / "view.ply"), pc)
    assert main(["segment", str(tmp_path / "view.ply"), "--out", str(tmp_path / "a"), "--votes", "1"]) == 0
    err = capsys.readouterr().err
    assert "estimated from the cloud's pixel lattice" in err and "no camera centre" not in err
    argv = [
        "segment",
        str(tmp_path / "view.ply"),
        "--out",
        str(tmp_path / "b"),
        "--votes",
        "1",
        "--camera",
        "none",
    ]
    assert main(argv) == 0
    assert "no camera centre" in capsys.readouterr().err


def test_segment_without_a_camera_estimates_the_view_unless_told_not_to(depth_view, tmp_path, capsys):
    """`--camera none`: the view is estimated from the heads (each pick says "estimated" or, where the gate
    refused the cloud, "none"); with `--no-view-estimate` every pick says "none" and the warning says why;
    `--pick-model none` is recorded in picks.json."""
    import json

    points, _ = depth_view
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(points[:, :3]))
    pc.point.colors = o3d.core.Tensor(points[:, 3:6])
    o3d.t.io.write_point_cloud(str(tmp_path / "view.ply"), pc)
    base = ["segment", str(tmp_path / "view.ply"), "--votes", "1", "--camera", "none"]
    views = {}
    for name, extra in (("estimate", []), ("off", ["--no-view-estimate", "--pick-model", "none"])):
        assert main([*base, "--out", str(tmp_path / name), *extra]) == 0
        err = capsys.readouterr().err
        picks = json.loads((tmp_path / name / "picks.json").read_text())
        views[name] = {p["view"] for p in picks["picks"]}
        if name == "off":
            assert "--no-view-estimate" in err and picks["pick_model"] is None
        else:
            assert "estimates the view" in err and picks["pick_model"] == "shipped"
    assert views["off"] == {"none"}
    assert views["estimate"] and views["estimate"] <= {"estimated", "none"}


def test_a_cloud_in_its_camera_frame_is_recognised_at_once(depth_view):
    """The origin is tried first: exactly (0, 0, 0) comes back, not a search's approximation of it."""
    points, cam = depth_view
    world_to_cam = np.linalg.inv(
        np.vstack([np.column_stack([np.eye(3), cam]), [0.0, 0.0, 0.0, 1.0]])
    )  # a pure translation: the camera at the origin
    local = points[:, :3] @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    centre, score = estimate_camera_centre(local)
    assert score == 0.0
    np.testing.assert_array_equal(centre, np.zeros(3))


def test_lattice_sample_keeps_small_clouds_and_draws_dense_ones_from_one_region():
    """At most `max_points` points, all when there are no more; the earlier uniform draw (the same rows)
    up to `region_points`; beyond, only points of the region nearest the cloud's central point."""
    from scipy.spatial import cKDTree

    from perception.frames import lattice_sample

    rng = np.random.default_rng(0)
    small = rng.random((500, 3))
    assert lattice_sample(small, 3000) is small
    mid = rng.random((8000, 3))
    expect = mid[np.random.default_rng(0).choice(8000, 3000, replace=False)]
    np.testing.assert_array_equal(lattice_sample(mid, 3000, region_points=10000), expect)
    big = rng.random((30000, 3))
    out = lattice_sample(big, 3000, region_points=10000)
    centre = big[np.argmin(((big - big.mean(axis=0)) ** 2).sum(axis=1))]
    region = {tuple(p) for p in big[cKDTree(big).query(centre, k=10000)[1]]}
    assert len(out) == 3000 and len({tuple(p) for p in out}) == 3000
    assert all(tuple(p) in region for p in out)


@pytest.fixture(scope="module")
def dense_view():
    """A close, high-resolution ray-cast view (1280 x 720 at 0.35-0.45 m: tens of thousands of points)."""
    from safflower_env.plant import generate_plant

    spec = spec_from_file_location("raycast_source", SCRIPT)
    mod = module_from_spec(spec)
    spec.loader.exec_module(mod)
    plant = generate_plant(None, 7)
    cloud = mod.raycast_cloud(plant, np.random.default_rng(7), 1280, 720, 70.0, (0.35, 0.45))
    return cloud["points"][:, :3], cloud["camera_poses"][0, :3, 3]


def test_the_centre_of_a_dense_view_is_found_from_a_region_not_from_a_uniform_draw(dense_view):
    """A uniform 3000 of a dense view leaves the sampled points pixels apart at random, and the lattice
    tells no centre; the region's sample (searched) and the fine sample (refined and judged) keep it."""
    points, cam = dense_view
    assert len(points) > 40000
    centre, score = estimate_camera_centre(points)
    assert centre is not None and np.linalg.norm(centre - cam) < 0.1
    uniform, _ = estimate_camera_centre(points, region_points=0)
    assert uniform is None or np.linalg.norm(uniform - cam) > 2 * np.linalg.norm(centre - cam)
