"""A user's cloud file through `perception.pipeline.perceive`: reading it, and writing what
`safflower segment` writes.

`read_cloud` takes any format of `perception.cloud_io` (the one reader: PLY, PCD, text, dataset npz) and
`write_outputs` writes a labelled PLY of every input row (opens in CloudCompare / MeshLab; `status` says
which rows preprocessing dropped, those labelled from their nearest kept point), the picking points with
their axes and fruit-ball boxes as JSON, and a picture. Units: `units="auto"` takes a cloud spanning more
than 20 m for millimetres (with a note); "mm" / "m" say so explicitly; every output is in the file's units
and frame (a georeferenced cloud is centred in float64 for perception, `FAR_FROM_ORIGIN_M`, and given back).
The camera centre of a single-view cloud (`--camera X,Y,Z`, or a PCD's VIEWPOINT) lets the corrected rule
remove the view bias; without either `read_user_cloud` estimates it from a single depth view's pixel
lattice (`perception.frames.estimate_camera_centre`), and a cloud with none (fused, photogrammetry) falls
back to the uncorrected centroids (a warning says so).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from tqdm import tqdm

from perception.cloud_io import CloudFile, read_cloud_file
from perception.frames import estimate_camera_centre
from perception.labels import CLASS_COLORS, CLASS_NAMES, label_colors
from perception.picking import OBB, PickResult
from perception.pipeline import Perception
from perception.preprocess import POINT_STATUS
from perception.validate import MAX_EXTENT_M, check_points

__all__ = ["UserCloud", "read_cloud", "read_user_cloud", "write_outputs"]


OUTPUTS = ("labelled.ply", "picks.json", "segmentation.png")
"""Files `safflower segment` writes into --out."""


FAR_FROM_ORIGIN_M = 100.0
"""A cloud with a coordinate further than this from its file's origin (metres; georeferenced, e.g. UTM) is
centred in float64 before perception's float32 cast (float32 keeps ~8 µm at 100 m, 0.25 m at 4000 km);
`UserCloud.origin` holds the shift and every output is given back in the file's frame."""


@dataclass(frozen=True)
class UserCloud:
    """A user's cloud file ready for perception (`read_cloud`).

    Attributes:
        points: (M, 6) float32, xyz metres relative to `origin` + rgb 0..1 (grey 0.5 for a colourless file).
        origin: (3,) float64 metres, where the points' zero lies in the file's frame (zeros unless the cloud
            lies further than `FAR_FROM_ORIGIN_M` from the file's origin).
        units: the file's units, "m" or "mm".
        viewpoint: (C, 3) float64 camera centres, metres in the points' frame (minus `origin`), or None.
        colourless: the file has no colours.
        file: the file as read (`perception.cloud_io.CloudFile`: xyz in the file's units and frame).
        notes: what a user should know about the read (units guessed, colour range), one line each.
    """

    points: np.ndarray
    origin: np.ndarray
    units: str
    viewpoint: np.ndarray | None
    colourless: bool
    file: CloudFile
    notes: tuple[str, ...] = ()

    @property
    def per_metre(self) -> float:
        """The file's units per metre (1000 for millimetres)."""
        return 1000.0 if self.units == "mm" else 1.0

    def to_file(self, xyz: np.ndarray) -> np.ndarray:
        """(..., 3) metres in the points' frame -> float64 in the file's frame and units."""
        return (np.asarray(xyz, dtype=np.float64) + self.origin) * self.per_metre

    def from_file(self, xyz: np.ndarray) -> np.ndarray:
        """(..., 3) in the file's frame and units -> float64 metres in the points' frame."""
        return np.asarray(xyz, dtype=np.float64) / self.per_metre - self.origin


def read_cloud(path: str | Path, units: str = "auto") -> UserCloud:
    """A user's cloud file (any format of `perception.cloud_io.read_cloud_file`, the one reader) as a
    `UserCloud`: metres, centred in float64 when far from the origin (`FAR_FROM_ORIGIN_M`).

    Args:
        path: the file.
        units: "auto" (a cloud spanning more than 20 m is taken as millimetres, with a note), "m" or "mm".

    Raises:
        ValueError: an unreadable or invalid file, or `units` not one of auto, m, mm.
    """
    if units not in ("auto", "m", "mm"):
        raise ValueError(f"--units must be auto, m or mm, got {units!r}")
    cloud = read_cloud_file(path)
    notes = list(cloud.notes)
    extent = float(np.ptp(cloud.xyz, axis=0).max())
    found = "m"
    if units == "mm" or (units == "auto" and extent > MAX_EXTENT_M):
        found = "mm"
        if units == "auto":
            notes.append(
                f"{cloud.path} looks like millimetres (extent {extent:g}): read as millimetres, and every "
                "output is in millimetres; pass --units m to keep it as metres"
            )
    xyz = cloud.xyz * (0.001 if found == "mm" else 1.0)
    origin = np.zeros(3)
    if np.abs(xyz).max() > FAR_FROM_ORIGIN_M:
        origin = np.round((xyz.min(axis=0) + xyz.max(axis=0)) / 2)
    points = np.column_stack([xyz - origin, cloud.points()[:, 3:6]]).astype(np.float32)
    check_points(points, str(cloud.path))
    view = cloud.viewpoint
    view = None if view is None else view * (0.001 if found == "mm" else 1.0) - origin
    return UserCloud(points, origin, found, view, cloud.rgb is None, cloud, tuple(notes))


def pick_record(p: PickResult) -> dict:
    """JSON-ready dict of one pick (in the units and frame of its coordinates: see `file_frame_pick`)."""
    rec = {
        "ok": bool(p.ok),
        "point": [float(v) for v in p.point],
        "axis": [float(v) for v in p.axis],
        "confidence": float(p.confidence),
        "reason": p.reason,
        "view": p.view,
        "n_filament": int(p.n_filament),
        "n_fruit_ball": int(p.n_fruit_ball),
    }
    if p.obb is not None:
        rec["fruit_ball_obb"] = {
            "center": [float(v) for v in p.obb.center],
            "axes": np.asarray(p.obb.axes, dtype=float).tolist(),
            "extents": [float(v) for v in p.obb.extents],
        }
    return rec


def file_frame_pick(pick: PickResult, cloud: UserCloud) -> PickResult:
    """`pick` (metres, the perceived cloud's frame) in the file's frame and units (`UserCloud.to_file`;
    float64, so a georeferenced cloud's picks keep their precision)."""
    obb = pick.obb
    if obb is not None:
        obb = OBB(center=cloud.to_file(obb.center), axes=obb.axes, extents=obb.extents * cloud.per_metre)
    f = cloud.to_file
    return replace(
        pick, point=f(pick.point), obb=obb, filament_centroid=f(pick.filament_centroid),
        fruit_ball_centroid=f(pick.fruit_ball_centroid), ball_center=f(pick.ball_center),
    )  # fmt: skip


def label_every_point(points: np.ndarray, result: Perception) -> tuple[np.ndarray, np.ndarray | None]:
    """Labels for every row of the cloud `result` was perceived on: its own for the kept rows, the nearest
    kept point's for the rows preprocessing dropped (outliers, ground, beyond the cap).

    Args:
        points: (M, >=3) the cloud given to `perceive` (same frame as `result.points`).

    Returns:
        ((M,) int64 organ labels, (M,) int64 model class ids or None: see `Perception.model_labels`).
    """
    m = len(points)
    dropped = np.ones(m, dtype=bool)
    dropped[result.kept_index] = False
    rows = np.flatnonzero(dropped)
    nearest = np.empty(m, dtype=np.int64)
    nearest[result.kept_index] = np.arange(len(result.kept_index))
    if len(rows):
        tree = cKDTree(np.asarray(result.points[:, :3], dtype=np.float64))
        nearest[rows] = tree.query(np.asarray(points[rows, :3], dtype=np.float64), k=1)[1]
    labels = result.labels[nearest]
    model = None if result.model_labels is None else result.model_labels[nearest]
    return labels, model


def write_outputs(
    out: Path, result: Perception, meta: dict, cloud: UserCloud | None = None
) -> dict[str, int]:
    """labelled.ply, picks.json and segmentation.png into `out`.

    With `cloud` (the `UserCloud` perceived), labelled.ply holds every row of the file in its order, its
    coordinates as read (file frame and units; double precision for a georeferenced cloud) and properties
    red green blue label status (`perception.preprocess.POINT_STATUS`: 0 kept, 1 outlier, 2 ground,
    3 not_sampled; the dropped rows labelled from their nearest kept point) [class: a model's own ids];
    picks.json's coordinates are in the file's frame and units. Without it, the perceived cloud as it is.

    Returns:
        point counts: "points" (rows written), "perceived" (kept rows), and per `POINT_STATUS` name.
    """
    import open3d as o3d  # heavy: only when the outputs are written

    out.mkdir(parents=True, exist_ok=True)
    if cloud is not None:
        xyz = cloud.file.xyz
        if not np.any(cloud.origin):
            xyz = xyz.astype(np.float32)
        rgb = cloud.points[:, 3:6]
        labels, model_labels = label_every_point(cloud.points, result)
        status = result.status if result.status is not None else np.zeros(len(xyz), np.uint8)
        picks = [file_frame_pick(p, cloud) for p in result.picks]
    else:
        xyz, rgb = result.points[:, :3].astype(np.float32), result.points[:, 3:6]
        labels, model_labels, status, picks = result.labels, result.model_labels, None, result.picks
    ply = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(xyz)))
    ply.point.colors = o3d.core.Tensor((np.asarray(rgb) * 255 + 0.5).astype(np.uint8))
    ply.point.label = o3d.core.Tensor(labels.astype(np.int32)[:, None])
    if status is not None:
        ply.point.status = o3d.core.Tensor(status.astype(np.uint8)[:, None])
    extra = {}
    if model_labels is not None and result.model_classes is not None:
        ply.point["class"] = o3d.core.Tensor(model_labels.astype(np.int32)[:, None])
        per = np.bincount(model_labels, minlength=len(result.model_classes))
        extra = {
            "model_classes": list(result.model_classes),
            "points_per_model_class": dict(zip(result.model_classes, per.tolist())),
        }
    o3d.t.io.write_point_cloud(str(out / "labelled.ply"), ply)
    counts = {"points": len(labels), "perceived": len(result.kept_index)}
    if status is not None:
        counts.update(zip(POINT_STATUS, np.bincount(status, minlength=len(POINT_STATUS)).tolist()))
    organs = labels[labels >= 0]  # -1: a class of the model's own map that is no organ
    per_class = np.bincount(organs, minlength=len(CLASS_NAMES))[: len(CLASS_NAMES)]
    summary = {
        **meta,
        "classes": list(CLASS_NAMES),
        "points_per_class": dict(zip(CLASS_NAMES, per_class.tolist())),
        "point_counts": counts,
        **extra,
        "picks": [pick_record(p) for p in picks],
        "seconds": {k: round(v, 4) for k, v in result.seconds.items()},
    }
    (out / "picks.json").write_text(json.dumps(summary, indent=2) + "\n")
    _picture(out / "segmentation.png", result)
    return counts


def _picture(path: Path, result: Perception) -> None:
    import matplotlib  # figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # figures only

    xyz = result.points[:, :3]
    fig, axes = plt.subplots(1, 2, figsize=(10, 6))
    for ax, (u, v, name) in zip(axes, ((0, 2, "x-z"), (1, 2, "y-z"))):
        ax.scatter(xyz[:, u], xyz[:, v], c=label_colors(result.labels), s=1, linewidths=0)
        for p in result.picks:
            if p.ok:
                ax.scatter(p.point[u], p.point[v], marker="x", c="k", s=40)
                ax.plot(
                    [p.point[u], p.point[u] + 0.03 * p.axis[u]],
                    [p.point[v], p.point[v] + 0.03 * p.axis[v]],
                    "k-",
                )
        ax.set_aspect("equal")
        ax.set_title(f"{name} view (metres); x = picking point, line = axis", fontsize=9)
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=c, label=n) for n, c in zip(CLASS_NAMES, CLASS_COLORS)
    ]
    fig.legend(handles=handles, loc="lower center", ncol=4, frameon=False)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def parse_camera(text: str, scale: float = 1.0) -> np.ndarray:
    """The (3,) camera centre of a `--camera X,Y,Z` option, times `scale`."""
    try:
        cam = np.array([float(v) for v in str(text).split(",")])
    except ValueError:
        cam = np.zeros(0)
    if cam.shape != (3,) or not np.isfinite(cam).all():
        raise ValueError(f"--camera must be three numbers X,Y,Z, got {text!r}")
    return cam * scale


def read_user_cloud(
    path: str | Path, units: str, camera: str | None, command: str, progress: bool = True
) -> UserCloud:
    """`read_cloud` for a CLI command: its notes (units guessed, colour range, a centred far cloud) as
    warnings on stderr; a `--camera X,Y,Z` (in the file's frame and units) replaces its view points,
    `--camera none` drops them; without either, and without view points in the file (PCD VIEWPOINT, dataset
    npz), the camera centre of a single-view cloud is estimated from its pixel lattice
    (`perception.frames.estimate_camera_centre`; a progress bar on stderr unless not `progress`)."""
    cloud = read_cloud(path, units)
    for note in cloud.notes:
        print(f"safflower {command}: warning: {note}", file=sys.stderr)
    if np.any(cloud.origin):
        at = ",".join(f"{v:g}" for v in cloud.to_file(np.zeros(3)))
        print(
            f"safflower {command}: the cloud lies far from its file's origin: perceived relative to {at} "
            f"({cloud.units}), centred in float64; every output is in the file's frame",
            file=sys.stderr,
        )
    if camera is not None and camera.strip().lower() == "none":
        return replace(cloud, viewpoint=None)
    if camera is not None:
        return replace(cloud, viewpoint=cloud.from_file(parse_camera(camera))[None])
    if cloud.viewpoint is not None:
        return cloud
    desc = f"safflower {command}: camera centre search (--camera X,Y,Z or --camera none skips it)"
    with tqdm(total=1, desc=desc, file=sys.stderr, disable=not progress, leave=False) as bar:

        def step(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        view, _ = estimate_camera_centre(cloud.points[:, :3], progress=step)
    if view is not None:
        at = ",".join(f"{v:.4g}" for v in cloud.to_file(view))
        print(
            f"safflower {command}: the camera centre, estimated from the cloud's pixel lattice, is {at} "
            f"({cloud.units}; --camera X,Y,Z or --camera none to override)",
            file=sys.stderr,
        )
        view = np.asarray(view, dtype=np.float64)[None]
    return replace(cloud, viewpoint=view)
