"""`safflower view`: the 3-D web viewer (viser), its inputs, and its page in a real headless browser."""

from __future__ import annotations

import shutil
import socket
from pathlib import Path

import numpy as np
import pytest

from perception.data import synthetic_cloud
from perception.labels import CLASS_COLORS, FILAMENT, FRUIT_BALL
from perception.viewer import _quat_wxyz, load_view_input
from safflower_cli import main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def labelled_npz(tmp_path_factory) -> Path:
    """A labelled cloud in the dataset's npz layout, seen from one camera 0.6 m away."""
    points, labels = synthetic_cloud(np.random.default_rng(3), 6000)
    pose = np.eye(4)
    pose[:3, 3] = points[:, :3].mean(axis=0) + np.array([0.6, 0.0, 0.1])
    path = tmp_path_factory.mktemp("view") / "cloud.npz"
    np.savez(path, points=points.astype(np.float32), labels=labels, camera_poses=pose[None])
    return path


def test_npz_input_carries_labels_and_camera_and_files_without_them_say_so(labelled_npz, tmp_path) -> None:
    view = load_view_input(labelled_npz)
    assert view.labels is not None and view.points.shape == (len(view.labels), 6)
    assert view.view_points.shape == (1, 3) and view.rotations.shape == (1, 3, 3)
    moved = load_view_input(labelled_npz, camera="1,2,3")
    np.testing.assert_array_equal(moved.view_points, [[1.0, 2.0, 3.0]])
    bad = tmp_path / "bad.npz"
    np.savez(bad, xyz=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="'points' array"):
        load_view_input(bad)
    # a PLY without labels cannot be shown with --labels true: one line, exit 2
    ply = tmp_path / "cloud.xyz"
    np.savetxt(ply, view.points[:, :3])
    assert main(["view", str(ply), "--labels", "true", "--screenshot", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()


def test_box_rotation_is_proper_and_maps_the_box_axes() -> None:
    from scipy.spatial.transform import Rotation

    rows = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # a left-handed set of box axes
    w, x, y, z = _quat_wxyz(rows)
    mat = Rotation.from_quat([x, y, z, w]).as_matrix()
    assert np.isclose(np.linalg.det(mat), 1.0)
    np.testing.assert_allclose(mat[:, 0], rows[0], atol=1e-12)
    np.testing.assert_allclose(mat[:, 1], rows[1], atol=1e-12)


def test_an_existing_screenshot_is_kept_without_force(labelled_npz, tmp_path, capsys) -> None:
    shot = tmp_path / "view.png"
    shot.write_bytes(b"keep")
    assert main(["view", str(labelled_npz), "--labels", "true", "--screenshot", str(shot)]) == 2
    assert "--force" in capsys.readouterr().err and shot.read_bytes() == b"keep"


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs chromium (make test-slow installs it)")
def test_the_viewer_page_renders_the_organs_in_headless_chromium(labelled_npz, tmp_path, capsys) -> None:
    import imageio.v2 as imageio

    shot = tmp_path / "view.png"
    argv = [
        "view",
        str(labelled_npz),
        "--labels",
        "true",
        "--screenshot",
        str(shot),
        "--port",
        str(_free_port()),
    ]
    assert main(argv) == 0
    assert '"picks": ' in capsys.readouterr().out
    img = imageio.imread(shot)[..., :3].astype(np.int32)
    assert img.shape[:2] == (800, 1280)

    def pixels_near(colour: tuple[float, float, float]) -> int:
        ref = (np.asarray(colour) * 255).astype(np.int32)
        return int((np.abs(img - ref).max(axis=-1) < 40).sum())

    # the browser drew the cloud in the organ colours (WebGL through SwiftShader), not a blank page
    assert pixels_near(CLASS_COLORS[FILAMENT]) > 50
    assert pixels_near(CLASS_COLORS[FRUIT_BALL]) > 50


def test_a_turned_view_keeps_points_cameras_and_labels_together(labelled_npz) -> None:
    """`--up`: the viewer shows a file of another up axis in the z-up frame, cameras turned with it."""
    from perception.frames import up_rotation
    from perception.viewer import turned_view

    view = load_view_input(labelled_npz)
    rot = up_rotation("-y")
    turned = turned_view(view, rot)
    np.testing.assert_allclose(turned.points[:, :3], view.points[:, :3] @ rot.T, atol=1e-6)
    np.testing.assert_array_equal(turned.points[:, 3:], view.points[:, 3:])
    np.testing.assert_array_equal(turned.labels, view.labels)
    np.testing.assert_allclose(turned.view_points, view.view_points @ rot.T)
    np.testing.assert_allclose(turned.rotations, rot @ view.rotations)
