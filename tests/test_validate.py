"""One validation layer (`perception.validate`) behind every cloud and mesh entry point: millimetre inputs
are refused with one clear line instead of giving silently wrong answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.data import synthetic_cloud
from perception.validate import MAX_EXTENT_M, check_extent, check_labels, check_mesh, check_points, read_npz
from safflower_cli import main

MM = "millimetres"


@pytest.fixture(scope="module")
def cloud_m() -> tuple[np.ndarray, np.ndarray]:
    return synthetic_cloud(np.random.default_rng(0), 2000)


def _mm(points: np.ndarray) -> np.ndarray:
    out = points.copy()
    out[:, :3] *= 1000.0
    return out


def test_checks_accept_metres_and_refuse_millimetres(cloud_m):
    points, labels = cloud_m
    check_points(points)
    check_extent(np.array([[0, 0, 0], [MAX_EXTENT_M, 0, 0]]))
    with pytest.raises(ValueError, match=MM):
        check_points(_mm(points), "cloud.ply")
    with pytest.raises(ValueError, match="NaN"):
        check_points(np.full((3, 6), np.nan))
    with pytest.raises(ValueError, match="empty"):
        check_points(np.zeros((0, 6)))
    with pytest.raises(ValueError, match="class ids"):
        check_labels(labels + 10, len(labels))
    with pytest.raises(ValueError, match="scale=0.001"):
        check_mesh(np.array([[0, 0, 0], [0, 0, 600.0], [10, 0, 0]]), np.array([[0, 1, 2]]))


def test_load_cloud_refuses_millimetres(tmp_path: Path, cloud_m):
    from safflower_env.plant.io import load_cloud

    points, _ = cloud_m
    rows = _mm(points)
    rows[:, 3:] *= 255
    np.savetxt(tmp_path / "mm.txt", rows)
    with pytest.raises(ValueError, match=f"mm.txt.*{MM}"):
        load_cloud(tmp_path / "mm.txt")
    np.savetxt(tmp_path / "m.txt", np.hstack([points[:, :3], rows[:, 3:]]))
    assert load_cloud(tmp_path / "m.txt").points.shape == points.shape


def test_segmenter_and_preprocess_refuse_millimetres(cloud_m):
    from perception.models import build_model
    from perception.preprocess import preprocess
    from perception.segment import Segmenter

    points, _ = cloud_m
    seg = Segmenter(build_model("pointnet"), {"num_points": 64})
    assert seg.predict(points).shape == (len(points),)
    with pytest.raises(ValueError, match=MM):
        seg.predict(_mm(points))
    with pytest.raises(ValueError, match=MM):
        preprocess(_mm(points))


def test_find_picking_points_refuses_millimetres(cloud_m):
    from perception.picking import find_picking_points

    points, labels = cloud_m
    assert find_picking_points(points, labels)
    with pytest.raises(ValueError, match=MM):
        find_picking_points(_mm(points)[:, :3], labels)


def test_eval_picking_gt_labels_refuses_millimetres(tmp_path: Path, capsys):
    from test_picking_eval import write_cloud

    data = write_cloud(tmp_path / "d" / "test" / "00000.npz", np.random.default_rng(0))
    data["points"] = _mm(data["points"])
    np.savez(tmp_path / "d" / "test" / "00000.npz", **data)
    argv = ["eval-picking", "--data", tmp_path / "d", "--gt-labels", "--json", tmp_path / "o.json"]
    assert main(list(map(str, argv))) == 2
    err = capsys.readouterr().err.strip()
    assert MM in err and "00000.npz" in err and len(err.splitlines()) == 1


def test_plant_from_mesh_refuses_millimetres():
    from safflower_env.scene import plant_from_arrays

    v = np.array([[0, 0, 0], [5, 0, 0], [0, 5, 600], [30, 0, 500], [40, 10, 510], [30, 10, 520]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    with pytest.raises(ValueError, match="scale=0.001"):
        plant_from_arrays(v, f, np.array([3, 1]))


def test_read_npz_gives_one_clear_line(tmp_path: Path):
    (tmp_path / "random.npz").write_bytes(np.random.default_rng(0).bytes(512))
    np.savez(tmp_path / "ok.npz", a=np.arange(1000))
    (tmp_path / "cut.npz").write_bytes((tmp_path / "ok.npz").read_bytes()[:600])
    for name in ("random.npz", "cut.npz"):
        with pytest.raises(ValueError, match="unreadable .npz") as err:
            read_npz(tmp_path / name)
        assert "allow_pickle" not in str(err.value)
    assert read_npz(tmp_path / "ok.npz")["a"].shape == (1000,)
