"""`safflower view CLOUD`'s interactive 3-D web view of a cloud, its organs and its picking points (viser).

The cloud goes through the one perception pipeline (`perception.pipeline.perceive`: outlier filter ->
PointSafNet or the file's true labels -> picking rule -> stage estimate), then a `viser` server shows, in the
browser at ``http://HOST:PORT``:

- the cleaned cloud coloured by organ (`perception.labels.CLASS_COLORS`: orange filament, blue fruit ball,
  green leaf, brown stem), or in its own colours (the "colour by" control);
- per usable pick: the picking point (a black sphere, red when perceived as decayed), the head axis (a line
  from the point along the axis) and the fruit ball's OBB (wireframe);
- the camera(s) that captured the cloud (frusta at the view points, looking at the cloud).

Inputs: the files `safflower segment` reads (PLY, PCD, XYZ/TXT, with `--units` and `--camera` as there)
and the project's labelled `.npz` clouds (`safflower dataset`), whose true labels `--labels true` shows and
whose camera poses give the view points. ``--screenshot PNG`` renders the page once in headless Chromium
(the system's ``chromium``) and exits instead of serving; the README's picture and the slow test are made
that way.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from perception.frames import look_at, rotate_points
from perception.labels import CLASS_NAMES, label_colors
from perception.user_cloud import read_user_cloud
from perception.validate import check_labels, read_npz

SCREENSHOT_SIZE = (1280, 800)
"""Pixels (width, height) of `--screenshot` pictures."""
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
"""Executables tried for `--screenshot` (the first found on PATH)."""


@dataclass(frozen=True)
class ViewInput:
    """What the viewer shows: (M, 6) points (metres + rgb), true labels (M,) or None, (C, 3) view points or
    None, (C, 3, 3) camera-to-world rotations or None (unknown orientation: frusta look at the cloud), and
    whether the file had no colours."""

    points: np.ndarray
    labels: np.ndarray | None
    view_points: np.ndarray | None
    rotations: np.ndarray | None = None
    colourless: bool = False


def load_view_input(path: Path, units: str = "auto", camera: str | None = None) -> ViewInput:
    """Read a cloud file (see the module docstring); `camera` "X,Y,Z" overrides the file's view point,
    "none" drops it (`perception.user_cloud.read_user_cloud` estimates one for a cloud file without)."""
    path = Path(path)
    cloud = read_user_cloud(path, units, camera, "view")
    labels = cloud.file.labels
    if labels is not None:
        try:
            labels = check_labels(labels, len(cloud.points), f"{path}: labels")
        except ValueError:
            if path.suffix.lower() == ".npz":
                raise
            labels = None  # a user's file with labels of another class map: no true labels to show
    rotations = None
    if path.suffix.lower() == ".npz" and camera is None and cloud.viewpoint is not None:
        rotations = np.asarray(read_npz(path)["camera_poses"], float).reshape(-1, 4, 4)[:, :3, :3]
    return ViewInput(cloud.points, labels, cloud.viewpoint, rotations, cloud.file.rgb is None)


def turned_view(view: ViewInput, rot: np.ndarray) -> ViewInput:
    """`view` with its points, view points and camera rotations turned by `rot` (3, 3)."""
    views = None if view.view_points is None else view.view_points @ rot.T
    rotations = None if view.rotations is None else rot @ view.rotations
    return ViewInput(rotate_points(view.points, rot), view.labels, views, rotations, view.colourless)


def _quat_wxyz(rows: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of the rotation whose columns are the given unit axes (rows of `rows`)."""

    mat = np.asarray(rows, float).T.copy()
    if np.linalg.det(mat) < 0:
        mat[:, 2] *= -1.0  # a right-handed frame of the same box
    x, y, z, w = Rotation.from_matrix(mat).as_quat()
    return np.array([w, x, y, z])


def build_scene(server: object, view: ViewInput, seen: object, show_truth: bool) -> None:
    """Add the cloud, picks, axes, boxes and cameras of one perception to a `viser.ViserServer`."""

    pts = np.asarray(seen.points, dtype=np.float32)  # type: ignore[attr-defined]
    labels = np.asarray(seen.labels, dtype=np.int64)  # type: ignore[attr-defined]
    organ = (label_colors(labels) * 255).astype(np.uint8)
    own = (np.clip(pts[:, 3:6], 0, 1) * 255).astype(np.uint8)
    scene = server.scene  # type: ignore[attr-defined]
    gui = server.gui  # type: ignore[attr-defined]
    size = float(max(np.ptp(pts[:, :3], axis=0).max(), 0.05)) * 0.006
    cloud = scene.add_point_cloud("/cloud", points=pts[:, :3], colors=organ, point_size=size)
    title = "true organs" if show_truth else "predicted organs"
    colour_by = gui.add_dropdown("colour by", (title, "own colours"), initial_value=title)

    @colour_by.on_update
    def _(_event: object) -> None:
        cloud.colors = organ if colour_by.value == title else own

    counts = np.bincount(labels[labels >= 0], minlength=len(CLASS_NAMES))
    legend = " · ".join(f"{n}: {c}" for n, c in zip(CLASS_NAMES, counts.tolist()))
    gui.add_markdown(f"**{len(pts)} points** ({title})  \n{legend}  \n"
                     "orange filament, blue fruit ball, green leaf, brown stem")  # fmt: skip
    stages = seen.stages  # type: ignore[attr-defined]
    for i, (pick, stage) in enumerate(zip(seen.picks, stages)):  # type: ignore[attr-defined]
        if not pick.ok:
            continue
        p = np.asarray(pick.point, float)
        colour = (220, 30, 30) if stage == "decayed" else (10, 10, 10)
        scene.add_icosphere(f"/picks/{i}/point", radius=0.004, color=colour, position=p)
        tip = p + 0.04 * np.asarray(pick.axis, float)
        scene.add_line_segments(f"/picks/{i}/axis", points=np.stack([p, tip])[None], colors=colour,
                                thickness=0.0015)  # fmt: skip
        if pick.obb is not None:
            box = pick.obb
            scene.add_box(f"/picks/{i}/obb", color=(30, 90, 230), dimensions=box.extents, wireframe=True,
                          wxyz=_quat_wxyz(box.axes), position=box.center)  # fmt: skip
    centre = pts[:, :3].mean(axis=0)
    views = view.view_points
    if views is not None:
        for c, eye in enumerate(np.asarray(views, float).reshape(-1, 3)):
            rot = view.rotations[c] if view.rotations is not None else look_at(eye, centre)[:3, :3]
            x, y, z, w = Rotation.from_matrix(rot).as_quat()
            scene.add_camera_frustum(f"/cameras/{c}", fov=np.deg2rad(58.0), aspect=4 / 3, scale=0.05,
                                     thickness=0.002, color=(90, 90, 90), wxyz=(w, x, y, z),
                                     position=eye)  # fmt: skip
    extent = float(np.ptp(pts[:, :3], axis=0).max())
    if views is None:
        eye = centre + np.array([1.2, -1.2, 0.6]) * max(extent, 0.2)
    else:  # behind and above the (first) capturing camera, so that its frustum is in view
        first = np.asarray(views, float).reshape(-1, 3)[0]
        eye = centre + 1.25 * (first - centre) + np.array([0.0, 0.0, 0.3 * max(extent, 0.2)])
    server.initial_camera.position = tuple(float(v) for v in eye)  # type: ignore[attr-defined]
    server.initial_camera.look_at = tuple(float(v) for v in centre)  # type: ignore[attr-defined]
    server.initial_camera.up = (0.0, 0.0, 1.0)  # type: ignore[attr-defined]


def chromium_executable() -> str:
    """The headless browser for `--screenshot` (raises FileNotFoundError with the install hint)."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    raise FileNotFoundError(
        "no chromium on PATH for --screenshot; install it with: sudo apt-get install chromium"
    )


def screenshot(url: str, out: Path, wait_ms: int = 12000, size: tuple[int, int] = SCREENSHOT_SIZE) -> None:
    """Render `url` once in headless Chromium (software WebGL) into the PNG `out`."""
    browser = chromium_executable()
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader", "--hide-scrollbars", f"--window-size={size[0]},{size[1]}",
        f"--virtual-time-budget={int(wait_ms)}", f"--screenshot={out}", url,
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=max(60, 4 * wait_ms // 1000))
    if done.returncode != 0 or not out.is_file():
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise OSError(f"chromium could not take the screenshot (exit {done.returncode}): {tail}")
