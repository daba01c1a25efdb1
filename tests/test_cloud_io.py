"""One cloud reader (`perception.cloud_io`) for every command and `load_cloud`: files read exactly or refused
(issue 30, items 1, 2, 4, 5, 6 and the reader conventions)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import open3d as o3d
import pytest

from perception.cloud_io import colour_scale, read_cloud_file
from perception.data import load_labelled_cloud, synthetic_cloud
from perception.user_cloud import read_cloud
from safflower_cli import build_parser, main
from safflower_env.plant.io import load_cloud

FAST = ["--votes", "1", "--seed", "0"]


@pytest.fixture(scope="module")
def cloud():
    points, labels = synthetic_cloud(np.random.default_rng(3), 6000)
    return points.astype(np.float64), labels


def _ascii_ply(path, rows, declared, label=False):
    head = f"ply\nformat ascii 1.0\nelement vertex {declared}\n"
    head += "".join(f"property float {c}\n" for c in "xyz")
    head += "".join(f"property uchar {c}\n" for c in ("red", "green", "blue"))
    head += "property int label\n" if label else ""
    path.write_text(head + "end_header\n" + "".join(r + "\n" for r in rows))


def _rows(points, labels=None):
    rgb = np.rint(points[:, 3:6] * 255).astype(int)
    out = [f"{x:.6f} {y:.6f} {z:.6f} {r} {g} {b}" for (x, y, z), (r, g, b) in zip(points[:, :3], rgb)]
    return out if labels is None else [f"{r} {int(k)}" for r, k in zip(out, labels)]


def _double_ply(path, xyz, rgb, **extra):
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(xyz, dtype=np.float64)))
    pc.point.colors = o3d.core.Tensor((rgb * 255 + 0.5).astype(np.uint8))
    for k, v in extra.items():
        pc.point[k] = o3d.core.Tensor(v)
    o3d.t.io.write_point_cloud(str(path), pc)


def _segment(capsys, cloud_path, out, *args):
    rc = main(["segment", str(cloud_path), "--out", str(out), *FAST, *args])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def _errors(path):
    """The message of each reader for `path` (None where it read the file)."""
    got = {}
    for name, read in (
        ("load_cloud", load_cloud),
        ("read_cloud", read_cloud),
        ("labelled", load_labelled_cloud),
    ):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                read(path)
            got[name] = None
        except ValueError as exc:
            got[name] = str(exc)
    return got


# ------------------------------------------------------------------------- item 1: exact or refused


def test_truncated_ragged_and_non_finite_files_are_refused_alike_everywhere(tmp_path, cloud, capsys):
    points, labels = cloud
    rows = _rows(points[:300], labels[:300])
    cases = {}
    _ascii_ply(tmp_path / "short.ply", rows[:200], 300, label=True)  # header says 300, body holds 200
    cases["short.ply"] = "ends early"
    bad = list(rows)
    for i in (20, 40, 41):  # three rows with inf / nan: every one counted
        bad[i] = bad[i].replace(bad[i].split()[0], ("inf", "nan", "-inf")[i % 3], 1)
    _ascii_ply(tmp_path / "inf.ply", bad, 300, label=True)
    cases["inf.ply"] = "3 rows with NaN or inf"
    ragged = list(rows)
    ragged[7] = " ".join(ragged[7].split()[:5])
    ragged[9] = " ".join(ragged[9].split()[:4])
    _ascii_ply(tmp_path / "ragged.ply", ragged, 300, label=True)
    cases["ragged.ply"] = "2 rows do not hold 7 values"
    (tmp_path / "inf.txt").write_text("\n".join(r for r in bad) + "\n")
    cases["inf.txt"] = "3 rows with NaN or inf"
    (tmp_path / "ragged.txt").write_text("\n".join(ragged) + "\n")
    cases["ragged.txt"] = "2 of 300 rows"
    for name, expected in cases.items():
        got = _errors(tmp_path / name)
        assert len(set(got.values())) == 1 and expected in got["load_cloud"], (name, got)
        rc, out, err = _segment(capsys, tmp_path / name, tmp_path / f"out_{name}", "--camera", "none")
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, (name, err)
        assert got["load_cloud"] in err
        assert not (tmp_path / f"out_{name}" / "labelled.ply").exists()


def test_truncated_pcd_is_refused_not_padded(tmp_path, cloud):
    points, _ = cloud
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(points[:100, :3].astype(np.float32)))
    o3d.t.io.write_point_cloud(str(tmp_path / "a.pcd"), pc, write_ascii=True)
    text = (tmp_path / "a.pcd").read_text().splitlines()
    (tmp_path / "short.pcd").write_text("\n".join(text[:-30]) + "\n")
    with pytest.raises(ValueError, match="says 100 points, the body holds 70"):
        read_cloud_file(tmp_path / "short.pcd")
    binary = tmp_path / "b.pcd"
    o3d.t.io.write_point_cloud(str(binary), pc)
    (tmp_path / "short_b.pcd").write_bytes(binary.read_bytes()[:-100])
    with pytest.raises(ValueError, match="PCD ends early"):
        read_cloud_file(tmp_path / "short_b.pcd")
    assert len(read_cloud_file(binary)) == 100


def test_one_file_gives_the_same_points_through_every_reader(tmp_path, cloud):
    points, labels = cloud
    _ascii_ply(tmp_path / "c.ply", _rows(points[:500], labels[:500]), 500, label=True)
    a = load_cloud(tmp_path / "c.ply").points
    b = read_cloud(tmp_path / "c.ply").points
    c, lab = load_labelled_cloud(tmp_path / "c.ply")
    assert np.array_equal(a, b) and np.array_equal(a, c) and np.array_equal(lab, labels[:500])


# ------------------------------------------------------------------------- segment, one baseline run


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, cloud):
    """`segment` on the metre cloud (double precision PLY, no camera, one vote): its picks.json."""
    points, _ = cloud
    tmp = tmp_path_factory.mktemp("base")
    _double_ply(tmp / "c.ply", points[:, :3], points[:, 3:6])
    assert main(["segment", str(tmp / "c.ply"), "--out", str(tmp / "out"), *FAST, "--camera", "none"]) == 0
    return json.loads((tmp / "out" / "picks.json").read_text())


def _points(summary):
    return np.array([p["point"] for p in summary["picks"]])


# ------------------------------------------------------------------------- item 2: georeferenced clouds


def test_georeferenced_cloud_is_centred_in_float64_and_answered_in_its_frame(
    tmp_path, cloud, baseline, capsys
):
    points, _ = cloud
    offset = np.array([500000.0, 4000000.0, 100.0])
    _double_ply(tmp_path / "utm.ply", points[:, :3] + offset, points[:, 3:6])
    rc, out, err = _segment(capsys, tmp_path / "utm.ply", tmp_path / "out", "--camera", "none")
    assert rc == 0, err
    summary = json.loads((tmp_path / "out" / "picks.json").read_text())
    got = _points(summary)
    assert len(got) == len(baseline["picks"]) > 0 and all(p["ok"] for p in summary["picks"][:1])
    np.testing.assert_allclose(got - offset, _points(baseline), atol=1e-4, rtol=0)  # 0.1 mm
    obb = np.array([p["fruit_ball_obb"]["center"] for p in summary["picks"]])
    np.testing.assert_allclose(
        obb - offset, [p["fruit_ball_obb"]["center"] for p in baseline["picks"]], atol=1e-4
    )
    ply = o3d.t.io.read_point_cloud(str(tmp_path / "out" / "labelled.ply"))
    xyz = ply.point.positions.numpy()
    assert xyz.dtype == np.float64 and len(np.unique(xyz[:, 0])) == len(np.unique(points[:, 0]))
    np.testing.assert_array_equal(xyz, points[:, :3] + offset)
    assert "far from its file's origin" in err
    user = read_cloud(tmp_path / "utm.ply")
    assert np.any(user.origin)
    np.testing.assert_allclose(user.to_file(user.points[:, :3]), points[:, :3] + offset, atol=1e-6, rtol=0)


# ------------------------------------------------------------------------- item 4: every point labelled


def test_segment_labels_every_input_row_with_a_status_and_a_stated_cap(tmp_path, cloud, capsys):
    points, _ = cloud
    rng = np.random.default_rng(0)
    far = np.column_stack([rng.uniform(2, 4, (40, 3)), np.full((40, 3), 0.5)])  # isolated: outliers
    rows = np.sort(rng.choice(len(points) + 40, 40, replace=False))
    cloud_in = np.empty((len(points) + 40, 6))
    mask = np.zeros(len(cloud_in), bool)
    mask[rows] = True
    cloud_in[mask], cloud_in[~mask] = far, points
    _double_ply(tmp_path / "c.ply", cloud_in[:, :3], cloud_in[:, 3:6])
    rc, out, err = _segment(
        capsys, tmp_path / "c.ply", tmp_path / "all", "--camera", "none", "--max-points", "0"
    )
    assert rc == 0, err
    report = json.loads(out)
    ply = o3d.t.io.read_point_cloud(str(tmp_path / "all" / "labelled.ply"))
    status, labels = ply.point.status.numpy().ravel(), ply.point.label.numpy().ravel()
    assert report["points"] == len(cloud_in) == len(labels) and set(np.unique(labels)) <= {0, 1, 2, 3}
    np.testing.assert_array_equal(ply.point.positions.numpy(), cloud_in[:, :3].astype(np.float32))
    assert np.all(status[rows] == 1)  # the outlier filter's drops, found by their input rows
    assert report["outlier"] == int((status == 1).sum()) and report["perceived"] == int((status == 0).sum())
    assert report["not_sampled"] == 0
    rc, out, err = _segment(
        capsys, tmp_path / "c.ply", tmp_path / "cap", "--camera", "none", "--max-points", "2000"
    )
    assert rc == 0, err
    report = json.loads(out)
    assert report["points"] == len(cloud_in) and report["not_sampled"] == len(cloud_in) - 2000
    assert "--max-points 2000" in err
    summary = json.loads((tmp_path / "cap" / "picks.json").read_text())
    assert summary["max_points"] == 2000 and sum(summary["points_per_class"].values()) == len(cloud_in)


# ------------------------------------------------------------------------- item 5: colour range per file


def test_colour_range_is_decided_from_all_values(tmp_path, cloud):
    points, _ = cloud
    rgb = points[:500, 3:6].copy()
    rgb[10, 0] = 1.2  # one value above 1 in a 0..1 file
    np.savetxt(tmp_path / "one.txt", np.column_stack([points[:500, :3], rgb]), fmt="%.6f")
    with pytest.warns(UserWarning, match="1 of 1500 colour values are above 1"):
        got = load_cloud(tmp_path / "one.txt").points[:, 3:6]
    np.testing.assert_allclose(got, np.minimum(rgb, 1.0), atol=1e-6)
    np.savetxt(tmp_path / "c255.txt", np.column_stack([points[:500, :3], np.rint(rgb * 200)]), fmt="%.6f")
    np.testing.assert_allclose(read_cloud_file(tmp_path / "c255.txt").rgb, np.rint(rgb * 200) / 255)
    _, note = colour_scale(np.array([[0.2, 0.5, 3.5], [0.1, 0.9, 7.5], [0.3, 0.3, 0.4]]), "f")
    assert note is not None and "ambiguous" in note  # floats, a third above 1: 0..255, said so
    rgb01, note = colour_scale(np.array([[0.0, 12.0, 255.0]]), "f")  # integer-valued: 0..255
    assert note is None and np.allclose(rgb01, [[0, 12 / 255, 1.0]])


# ------------------------------------------------------------------------- item 6: colourless clouds


def test_colourless_cloud_uses_the_xyz_model_and_weights_names_resolve(tmp_path, cloud, capsys):
    points, _ = cloud
    np.savetxt(tmp_path / "xyz.txt", points[:, :3], fmt="%.6f")
    rc, out, err = _segment(capsys, tmp_path / "xyz.txt", tmp_path / "out", "--camera", "none")
    assert rc == 0, err
    assert json.loads((tmp_path / "out" / "picks.json").read_text())["weights"] == "pointsafnet_xyz"
    assert "no colours" in err and "pointsafnet_xyz" in err
    rc, out, err = _segment(
        capsys, tmp_path / "xyz.txt", tmp_path / "rgb", "--camera", "none", "--weights", "pointsafnet"
    )
    assert rc == 0 and "--weights pointsafnet_xyz is the shipped xyz model" in err
    from perception.segment import resolve_weights, shipped_weight_names

    assert {"pointsafnet", "pointsafnet_xyz"} <= set(shipped_weight_names())
    assert resolve_weights("pointsafnet_xyz").name == "pointsafnet_xyz.pt"


# ------------------------------------------------------------------------- conventions


def test_text_header_millimetres_in_millimetres_out(tmp_path, cloud, baseline, capsys):
    points, _ = cloud
    mm = np.column_stack([points[:, :3] * 1000, np.rint(points[:, 3:6] * 255)])
    np.savetxt(tmp_path / "mm.txt", mm, fmt="%.4f", header="x y z r g b", comments="")
    assert open(tmp_path / "mm.txt").readline().strip() == "x y z r g b"
    rc, out, err = _segment(capsys, tmp_path / "mm.txt", tmp_path / "out", "--camera", "none")
    assert rc == 0, err
    assert "millimetres" in err and json.loads(out)["units"] == "mm"
    summary = json.loads((tmp_path / "out" / "picks.json").read_text())
    assert summary["units"] == "mm"
    np.testing.assert_allclose(_points(summary) / 1000, _points(baseline), atol=2e-4)
    ply = o3d.t.io.read_point_cloud(str(tmp_path / "out" / "labelled.ply"))
    np.testing.assert_allclose(ply.point.positions.numpy(), mm[:, :3], atol=1e-4)  # as written, %.4f


def test_segment_reads_a_dataset_npz_with_its_camera(tmp_path, cloud, capsys):
    points, labels = cloud
    pose = np.eye(4)
    pose[:3, 3] = [-0.6, 0.0, 0.5]
    np.savez(tmp_path / "c.npz", points=points.astype(np.float32), labels=labels, camera_poses=pose[None])
    rc, out, err = _segment(capsys, tmp_path / "c.npz", tmp_path / "out")
    assert rc == 0, err
    summary = json.loads((tmp_path / "out" / "picks.json").read_text())
    np.testing.assert_allclose(summary["camera"], [-0.6, 0.0, 0.5])


def test_negative_camera_value_parses():
    for argv in (["segment", "c.ply", "--out", "o"], ["view", "c.ply"]):
        args = build_parser(argv[0]).parse_args([*argv, "--camera", "-0.6,0,0.5"])
        assert args.camera == "-0.6,0,0.5"


def test_camera_search_reports_progress(cloud):
    from perception.frames import estimate_camera_centre

    calls = []
    estimate_camera_centre(
        cloud[0][:400, :3], directions=20, starts=2, max_evals=10, progress=lambda d, t: calls.append((d, t))
    )
    assert calls and [d for d, _ in calls] == list(range(1, len(calls) + 1)) and calls[-1][0] == calls[-1][1]


def test_eval_picking_on_user_clouds_says_what_it_needs(tmp_path, cloud, capsys):
    points, labels = cloud
    (tmp_path / "d" / "test").mkdir(parents=True)
    _ascii_ply(tmp_path / "d" / "test" / "a.ply", _rows(points[:50], labels[:50]), 50, label=True)
    rc = main(
        ["eval-picking", "--data", str(tmp_path / "d"), "--gt-labels", "--json", str(tmp_path / "j.json")]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "only `safflower dataset` npz" in err and len(err.strip().splitlines()) == 1
