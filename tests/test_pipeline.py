"""`perception.pipeline`: one perception call, and `safflower segment` on PLY, PCD and millimetre text."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import open3d as o3d
import pytest

from perception.data import synthetic_cloud
from perception.picking import PickingConfig, find_picking_points
from perception.pipeline import perceive
from perception.preprocess import PreprocessConfig, preprocess
from perception.user_cloud import read_cloud
from safflower_cli import main


@pytest.fixture(scope="module")
def cloud():
    return synthetic_cloud(np.random.default_rng(3), 6000)


def _write_pcd(path, points, viewpoint=None):
    o3d.t.io.write_point_cloud(str(path), _tensor_cloud(points))
    if viewpoint is not None:
        text = path.read_bytes().replace(
            b"VIEWPOINT 0 0 0 1 0 0 0", "VIEWPOINT {:g} {:g} {:g} 1 0 0 0".format(*viewpoint).encode()
        )
        path.write_bytes(text)


def test_perceive_with_true_labels_is_preprocess_then_the_rule(cloud):
    points, labels = cloud
    res = perceive(points, labels=labels, rng=np.random.default_rng(1))
    pre = preprocess(points, PreprocessConfig(sampling="random"), rng=np.random.default_rng(1))
    np.testing.assert_array_equal(res.kept_index, pre.kept_index)
    np.testing.assert_array_equal(res.labels, labels[pre.kept_index])
    ref = find_picking_points(
        points[pre.kept_index, :3], labels[pre.kept_index], PickingConfig(variant="corrected")
    )
    assert [p.point.tolist() for p in res.picks] == [p.point.tolist() for p in ref]
    assert set(res.seconds) == {"preprocessing", "network", "picking"}
    with pytest.raises(ValueError, match="segmenter or the true labels"):
        perceive(points)


def test_read_cloud_formats_units_and_viewpoint(tmp_path, cloud):
    points, _ = cloud
    _write_pcd(tmp_path / "c.pcd", points, viewpoint=(0.5, -0.2, 0.9))
    c = read_cloud(tmp_path / "c.pcd")
    np.testing.assert_allclose(c.points[:, :3], points[:, :3], atol=1e-6)
    np.testing.assert_allclose(c.viewpoint, [[0.5, -0.2, 0.9]])
    assert c.units == "m" and not c.notes and not np.any(c.origin)
    mm = np.column_stack([points[:, :3] * 1000, points[:, 3:6] * 255])
    np.savetxt(tmp_path / "c_mm.txt", mm, fmt="%.3f")
    c = read_cloud(tmp_path / "c_mm.txt")
    assert c.viewpoint is None and c.units == "mm" and "millimetres" in c.notes[0]
    np.testing.assert_allclose(c.points[:, :3], points[:, :3], atol=2e-6)
    np.testing.assert_allclose(c.points[:, 3:6], points[:, 3:6], atol=2e-3)
    np.testing.assert_allclose(c.to_file(c.points[:, :3]), c.file.xyz, atol=2e-3)
    with pytest.raises(ValueError, match="millimetres"):
        read_cloud(tmp_path / "c_mm.txt", units="m")


def test_segment_command_writes_labelled_ply_picks_and_picture(tmp_path, cloud, capsys):
    points, _ = cloud
    o3d.t.io.write_point_cloud(str(tmp_path / "c.ply"), _tensor_cloud(points))
    out = tmp_path / "out"
    assert main(["segment", str(tmp_path / "c.ply"), "--out", str(out), "--camera", "0.6,0,0.5"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["points"] > 0
    ply = o3d.t.io.read_point_cloud(str(out / "labelled.ply"))
    labels = ply.point.label.numpy().ravel()
    assert len(labels) == report["points"] and set(np.unique(labels)) <= {0, 1, 2, 3}
    summary = json.loads((out / "picks.json").read_text())
    assert summary["camera"] == [0.6, 0.0, 0.5] and summary["variant"] == "corrected"
    assert sum(summary["points_per_class"].values()) == report["points"]
    assert (out / "segmentation.png").stat().st_size > 0
    assert main(["segment", str(tmp_path / "c.ply"), "--out", str(out)]) == 2  # non-empty without --force
    assert "--force" in capsys.readouterr().err
    assert main(["segment", str(tmp_path / "c.ply"), "--out", str(out), "--camera", "1,2", "--force"]) == 2
    assert "--camera must be three numbers" in capsys.readouterr().err
    fixed = ["segment", str(tmp_path / "c.ply"), "--out", str(out), "--force", "--no-density-matching"]
    assert main(fixed) == 0 and (out / "picks.json").is_file()


def _tensor_cloud(points):
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(points[:, :3].astype(np.float32)))
    pc.point.colors = o3d.core.Tensor(points[:, 3:6].astype(np.float32))
    return pc


def test_perceive_passes_every_camera_centre_and_reports_a_filtered_out_cloud(cloud):
    points, labels = cloud
    centres = np.array([[0.6, 0.0, 0.5], [-0.3, 0.5, 0.5], [-0.3, -0.5, 0.5]])
    res = perceive(points, labels=labels, view_points=centres)
    ref = find_picking_points(
        points[res.kept_index, :3], labels[res.kept_index], PickingConfig(variant="corrected"), centres
    )
    assert [p.point.tolist() for p in res.picks] == [p.point.tolist() for p in ref]
    np.testing.assert_array_equal(res.view_points, centres)
    one = perceive(points, labels=labels, view_points=centres[0])
    assert one.view_points.shape == (1, 3) and one.failure is None
    assert res.usable == [p for p in res.picks if p.ok] and len(res.stages) == len(res.picks)
    # every point isolated: the outlier filter keeps none; a result that says so, no exception
    sparse = np.column_stack([np.arange(30)[:, None] * np.array([[0.5, 0.0, 0.0]]), np.full((30, 3), 0.5)])
    empty = perceive(sparse, labels=np.zeros(30, np.int64))
    assert empty.picks == [] and empty.failure.startswith("preprocessing failed")
    assert empty.reason == empty.failure and set(empty.seconds) == {"preprocessing"}


def _tufts(colours: np.ndarray, offsets_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
    """Tufts of 40 filament points (one colour each), centroids `offsets_m` above their ball centres."""
    from perception.labels import FILAMENT
    from perception.picking import PickResult

    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0, 0.5], [0.2, 0.0, 0.5], [0.0, 0.2, 0.5]])[: len(colours)]
    pts = np.concatenate(
        [
            np.hstack([c + rng.normal(0, 0.005, (40, 3)), np.tile(col, (40, 1))])
            for c, col in zip(centres, colours)
        ]
    )
    labels = np.full(len(pts), FILAMENT)
    picks = [
        PickResult(
            True,
            c,
            np.array([0, 0, 1.0]),
            None,
            40,
            40,
            0.9,
            None,
            filament_centroid=c,
            ball_center=c - np.array([0.0, 0.0, off]),
        )  # fmt: skip
        for c, off in zip(centres, offsets_m)
    ]
    return pts, labels, picks


def test_a_dark_tuft_beside_bright_ones_is_perceived_as_decayed() -> None:
    from perception.stage import estimate_stages

    colours = np.array([[0.95, 0.55, 0.1], [0.9, 0.3, 0.1], [0.4, 0.15, 0.1]])  # bloom, wilting, decayed
    pts, labels, picks = _tufts(colours, np.array([0.022, 0.021, 0.016]))
    assert estimate_stages(pts, labels, picks) == [None, None, "decayed"]
    # the same dark tuft alone, or without colour, gets no estimate
    assert estimate_stages(pts[80:], labels[80:], picks[2:]) == [None]
    assert estimate_stages(pts[80:, :3], labels[80:], picks[2:]) == [None]
    # ... but beside the brightest tuft seen earlier of the plant (a harvester's memory) it is flagged
    assert estimate_stages(pts[80:], labels[80:], picks[2:], reference=0.95) == ["decayed"]
    grey = pts.copy()
    grey[:, 3:6] = 0.5
    assert estimate_stages(grey, labels, picks) == [None, None, None]
    # a pick without fruit-ball points has no offset along its axis: no estimate
    picks[2] = dataclasses.replace(picks[2], n_fruit_ball=0)
    assert estimate_stages(pts, labels, picks)[2] is None


def test_up_rotations_are_exact_turns_onto_z():
    from perception.frames import UP_AXES, up_rotation

    for name, axis in UP_AXES.items():
        rot = up_rotation(name)
        np.testing.assert_array_equal(rot @ np.array(axis), [0.0, 0.0, 1.0])
        assert np.linalg.det(rot) == pytest.approx(1.0) and set(np.unique(rot)) <= {-1.0, 0.0, 1.0}
    with pytest.raises(ValueError, match="up axis must be one of z, -z, y, -y, x, -x"):
        up_rotation("w")


def test_a_y_up_file_is_perceived_as_its_z_up_twin_and_answered_in_its_own_frame(tmp_path, capsys):
    """The file's cloud is turned onto z-up for the network and the rule, and every output turned back:
    labels equal the z-up cloud's bit for bit, picks are the z-up picks in the file's frame, and
    `--up auto` finds y."""
    from perception.data import single_view, synthetic_plant
    from perception.frames import rotate_points, up_rotation
    from perception.pipeline import choose_up, perceive_oriented
    from perception.segment import Segmenter

    rng = np.random.default_rng(5)
    plant = synthetic_plant(rng, 20000)
    z_up, _, _, pose = single_view(plant.points, plant.labels, rng, return_view=True)
    cam = pose[:3, 3]
    to_file = up_rotation("y").T  # z-up -> a file whose up is +y
    y_up = rotate_points(z_up, to_file)
    seg = Segmenter.from_weights("pointsafnet", votes=1)
    ref, _, _ = perceive_oriented(z_up, seg, "z", view_points=cam, seed=3)
    got, up, scores = perceive_oriented(y_up, seg, "y", view_points=to_file @ cam, seed=3)
    assert up == "y" and scores is None
    np.testing.assert_array_equal(got.labels, ref.labels)
    np.testing.assert_allclose(got.points[:, :3], y_up[got.kept_index, :3], atol=1e-6)
    assert [p.ok for p in got.picks] == [p.ok for p in ref.picks] and any(p.ok for p in ref.picks)
    for g, r in zip(got.picks, ref.picks):
        np.testing.assert_allclose(g.point, to_file @ r.point, atol=1e-9)
        np.testing.assert_allclose(g.axis, to_file @ r.axis, atol=1e-9)
        if r.obb is not None:
            np.testing.assert_allclose(g.obb.center, to_file @ r.obb.center, atol=1e-9)
            np.testing.assert_allclose(g.obb.axes, r.obb.axes @ to_file.T, atol=1e-9)
    chosen, scores = choose_up(y_up, seg)
    assert chosen == "y" and set(scores) == {"z", "-z", "y", "-y", "x", "-x"}
    # The CLI: --up auto answers in the file's frame and records the axis and its scores.
    o3d.t.io.write_point_cloud(str(tmp_path / "y.ply"), _tensor_cloud(y_up))
    out = tmp_path / "out"
    cam_arg = ",".join(f"{v:.9f}" for v in to_file @ cam)
    argv = ["segment", str(tmp_path / "y.ply"), "--out", str(out), "--up", "auto", "--camera", cam_arg]
    assert main(argv) == 0
    summary = json.loads((out / "picks.json").read_text())
    assert summary["up"] == "y" and max(summary["up_confidence"], key=summary["up_confidence"].get) == "y"
    ok = [p for p in summary["picks"] if p["ok"]]
    assert ok and all(p["point"][1] > 0.3 for p in ok)  # heads high up the file's y axis, as the plant's
    capsys.readouterr()


def test_segment_remove_ground_drops_the_floor_of_a_scan(tmp_path, cloud, capsys):
    points, _ = cloud
    rng = np.random.default_rng(1)
    n = 3000
    r, a = 0.4 * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
    floor = np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, -0.05), np.full((n, 3), 0.3)])
    o3d.t.io.write_point_cloud(str(tmp_path / "scan.ply"), _tensor_cloud(np.vstack([points, floor])))
    counts = {}
    for flag in ([], ["--remove-ground"]):
        out = tmp_path / f"out{len(flag)}"
        assert main(["segment", str(tmp_path / "scan.ply"), "--out", str(out), "--votes", "1", *flag]) == 0
        summary = json.loads((out / "picks.json").read_text())
        assert summary["remove_ground"] is bool(flag)
        assert sum(summary["points_per_class"].values()) == len(points) + n  # every point labelled
        counts[bool(flag)] = summary["point_counts"]["perceived"]
    assert counts[False] - counts[True] > 2000 and 0.9 * len(points) <= counts[True] <= len(points) + 30
    capsys.readouterr()
