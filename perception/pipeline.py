"""One perception call for a cloud: preprocessing -> segmentation -> picking rule, and `safflower segment`.

`perceive(points, segmenter, view_points=...)` runs the paper's pipeline on one cloud (numpy, no MuJoCo):
radius outlier removal (`perception.preprocess`; the network samples its own N points), organ labels from a
`Segmenter` (or the given true labels), then `find_picking_points` with the corrected rule by default. It
returns a `Perception` with every intermediate and the seconds each stage took. It is the one wiring of the
pipeline: the env (`SafflowerPickEnv`, perception targets), `safflower eval-picking`, `safflower segment` and
the demo all call it, so the end-to-end picking figures measure exactly the env's path. Pass the centres of
ALL cameras of a fused cloud as `view_points` ((C, 3)); one camera's centre as (3,) or (1, 3).

`safflower segment CLOUD --out DIR` does the same for a user's file (any format of `perception.cloud_io`,
the one reader: PLY, PCD, text, dataset npz; `read_cloud`) and writes a labelled PLY of every input row
(opens in CloudCompare / MeshLab; `status` says which rows preprocessing dropped, those labelled from their
nearest kept point), the picking points with their axes and fruit-ball boxes as JSON, and a picture. Units:
`--units auto` takes a cloud spanning more than 20 m for millimetres (with a warning on stderr); `--units mm`
/ `m` say so explicitly; every output is in the file's units and frame (a georeferenced cloud is centred in
float64 for perception, `FAR_FROM_ORIGIN_M`, and given back). `--weights auto` takes the shipped xyz model
for a colourless cloud.
The camera centre of a single-view cloud (`--camera X,Y,Z`, or a PCD's VIEWPOINT) lets the corrected rule
remove the view bias; without either it is estimated from a single depth view's pixel lattice
(`perception.frames.estimate_camera_centre`), and a cloud with none (fused, photogrammetry) falls back to the
uncorrected centroids (a warning says so).
The networks and the rule work in a z-up frame (the training clouds': gravity along -z); `--up y` (or
`-y`, `x`, ...) names another up axis of the file (many photogrammetry and phone scans are y-up), and
`--up auto` takes the axis the network labels most confidently (`choose_up`). The cloud is turned into the
z-up frame for perception and every output is turned back: labelled PLY and picks stay in the file's frame.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from perception.cloud_io import CloudFile, read_cloud_file
from perception.frames import UP_AXES, estimate_camera_centre, rotate_points, up_rotation
from perception.labels import CLASS_NAMES, to_project_labels
from perception.picking import OBB, VARIANTS, PickingConfig, PickResult, find_picking_points
from perception.preprocess import PreprocessConfig, preprocess
from perception.stage import estimate_stages, tuft_masks, tuft_values
from perception.validate import MAX_EXTENT_M, check_labels, check_points

if TYPE_CHECKING:
    from perception.segment import Segmenter

# Samples voted over per cloud by the offline commands (`safflower segment`, `view`, `eval-seg`,
# `eval-picking`), chosen on seg_train's validation split (`bench/voting.py` -> docs/results/voting_val.json):
# voting mostly helps the points no single sample holds, and end-to-end picking; 4 costs 4 network passes.
# The env perceives with one (its reset budget; `EnvConfig.perception_votes`).
DEFAULT_VOTES = 4

__all__ = [
    "Perception",
    "choose_up",
    "perceive",
    "perceive_oriented",
    "read_cloud",
    "write_outputs",
]

OUTPUTS = ("labelled.ply", "picks.json", "segmentation.png")
"""Files `safflower segment` writes into --out."""

UP_CHOICES: tuple[str, ...] = ("auto", *UP_AXES)
"""Values of `--up`: an axis of `UP_AXES`, or "auto" (`choose_up`)."""


@dataclass(frozen=True)
class Perception:
    """What `perceive` found in one cloud.

    Attributes:
        points: (K, 6) float32, the cleaned cloud (xyz metres + rgb) the rule worked on.
        labels: (K,) int64 organ class per point (predicted, or the true labels given).
        kept_index: (K,) int64 rows of the input that survived the outlier filter.
        picks: one `PickResult` per head, usable ones first (by decreasing confidence).
        seconds: stage name -> wall seconds ("preprocessing", "network", "picking"; a stage that did not
            run is absent).
        view_points: (C, 3) float64 camera centres given to the rule (None: none given).
        failure: why no stage after preprocessing ran (e.g. the outlier filter removed every point), else
            None. Then `points` is empty and `picks` is [].
        perceived_stages: per pick, the stage estimate (`stages`).
        brightest_tuft: the median max(r, g, b) of the brightest tuft (`tuft_values`), None without one.
        model_labels: (K,) int64 the network's own class ids, when its class map (`model_classes`) is not
            the four organs (`labels` then holds the organs by name, other classes -1); else None.
        model_classes: that class map (names of ids 0..C-1), else None.
        status: (M,) uint8 per input row, what preprocessing did with it (an index into
            `perception.preprocess.POINT_STATUS`: kept, outlier, ground, not_sampled); None after a failure.
    """

    points: np.ndarray
    labels: np.ndarray
    kept_index: np.ndarray
    picks: list[PickResult]
    seconds: dict[str, float] = field(default_factory=dict)
    view_points: np.ndarray | None = None
    failure: str | None = None
    perceived_stages: tuple[str | None, ...] = ()
    brightest_tuft: float | None = None
    model_labels: np.ndarray | None = None
    model_classes: tuple[str, ...] | None = None
    status: np.ndarray | None = None

    @property
    def usable(self) -> list[PickResult]:
        """The picks with a usable picking point (`ok`), most confident first."""
        return [p for p in self.picks if p.ok]

    @property
    def reasons(self) -> list[str]:
        """Why heads gave no usable point: the distinct reasons of the other picks and `failure`, sorted."""
        out = {str(p.reason) for p in self.picks if not p.ok}
        return sorted(out | ({self.failure} if self.failure else set()))

    @property
    def stages(self) -> list[str | None]:
        """Per pick, the perceived growth stage (`perception.stage.estimate_stages`: "decayed" or None, not
        estimated); the env's target choice skips a pick whose perceived stage is not harvestable."""
        return list(self.perceived_stages) or [None] * len(self.picks)

    @property
    def reason(self) -> str | None:
        """None when at least one pick is usable, else one line saying why not."""
        if self.usable:
            return None
        if self.failure:
            return self.failure
        return "perception found no picking point: " + (", ".join(self.reasons) or "no head found")


def perceive(
    points: np.ndarray,
    segmenter: object | None = None,
    *,
    labels: np.ndarray | None = None,
    view_points: np.ndarray | None = None,
    variant: str = "corrected",
    picking_config: PickingConfig | None = None,
    preprocess_config: PreprocessConfig | None = None,
    rng: np.random.Generator | None = None,
    stage_reference: float | None = None,
    estimate_stage: bool = True,
) -> Perception:
    """Preprocess, segment and pick on one cloud.

    Args:
        points: (M, 6) xyz metres + rgb 0..1.
        segmenter: an object with `predict(points (K, 6), rng=...) -> (K,) labels` (a
            `perception.segment.Segmenter`; a model trained with another class map has its classes mapped
            to the four organs by name, others to -1); None uses `labels` (true labels, for scoring only).
        labels: (M,) true class ids, required when `segmenter` is None (ignored otherwise).
        view_points: (3,) camera centre of a one-camera cloud or (C, 3) centres of ALL cameras of a fused one,
            metres, in the cloud's frame (only the corrected rule uses them).
        variant: picking rule, "corrected" (default) or "paper"; ignored when `picking_config` is given.
        picking_config: the full picking configuration (default `PickingConfig(variant=variant)`).
        preprocess_config: outlier filter settings (default: the env's, random network sampling).
        rng: randomness of the preprocessing and the network's point sampling (None: seed 0).
        stage_reference: brightness of the brightest tuft seen earlier of the same plant
            (`Perception.brightest_tuft` of an earlier perception; see `perception.stage`), None: this
            cloud's.
        estimate_stage: run the stage model (`perception.stage`); False leaves every stage None (used
            while fitting that model).

    Returns:
        The `Perception`. When the outlier filter keeps no point, no exception: an empty result whose
        `failure` says so (the env then falls back; `safflower segment` reports it as an error).

    Raises:
        ValueError: an invalid cloud (shape, non-finite rows, colours), labels or view points.
    """
    pts = check_points(points, "points")
    if segmenter is None and labels is None:
        raise ValueError("perceive needs a segmenter or the true labels")
    true_labels = check_labels(labels, len(pts), "labels") if segmenter is None else None
    cfg = picking_config if picking_config is not None else PickingConfig(variant=variant)
    views = None if view_points is None else np.asarray(view_points, dtype=np.float64).reshape(-1, 3)
    rng = np.random.default_rng(0) if rng is None else rng
    seconds: dict[str, float] = {}
    model_labels, model_classes = None, None
    t = time.perf_counter()
    try:
        pre = preprocess(pts, preprocess_config or PreprocessConfig(sampling="random"), rng=rng)
    except ValueError as err:
        seconds["preprocessing"] = time.perf_counter() - t
        empty = np.zeros((0, 6), np.float32)
        none = np.zeros(0, np.int64)
        return Perception(empty, none, none, [], seconds, views, f"preprocessing failed: {err}")
    kept = np.asarray(pre.kept_index, dtype=np.int64)
    dense = np.asarray(pts, dtype=np.float32)[kept]
    seconds["preprocessing"] = time.perf_counter() - t
    t = time.perf_counter()
    if true_labels is not None:
        lab = np.asarray(true_labels, dtype=np.int64)[kept]
    else:
        lab = np.asarray(segmenter.predict(dense, rng=rng), dtype=np.int64)  # type: ignore[attr-defined]
        classes = tuple(getattr(segmenter, "classes", CLASS_NAMES))
        if classes != CLASS_NAMES:  # a model with its own class map: the organs by name for the rule
            model_labels, model_classes = lab, classes
            lab = to_project_labels(lab, classes)
    seconds["network"] = time.perf_counter() - t
    t = time.perf_counter()
    view = None if views is None else (views[0] if len(views) == 1 else views)
    picks = find_picking_points(dense[:, :3], lab, cfg, view_point=view)
    masks = tuft_masks(dense, lab, picks)  # each pick's tuft, found once for its brightness and its stage
    values = tuft_values(dense, lab, picks, masks)
    stages: tuple[str | None, ...] = ()
    if estimate_stage:
        stages = tuple(estimate_stages(dense, lab, picks, reference=stage_reference, masks=masks))
    seconds["picking"] = time.perf_counter() - t
    brightest = max(values.values()) if values else None
    return Perception(
        dense,
        lab,
        kept,
        picks,
        seconds,
        views,
        perceived_stages=stages,
        brightest_tuft=brightest,
        model_labels=model_labels,
        model_classes=model_classes,
        status=pre.status,
    )


def _rotate_pick(pick: PickResult, rot: np.ndarray) -> PickResult:
    obb = pick.obb
    if obb is not None:
        obb = OBB(center=rot @ obb.center, axes=obb.axes @ rot.T, extents=obb.extents.copy())
    return replace(
        pick, point=rot @ pick.point, axis=rot @ pick.axis, obb=obb,
        filament_centroid=rot @ pick.filament_centroid, fruit_ball_centroid=rot @ pick.fruit_ball_centroid,
        ball_center=rot @ pick.ball_center,
    )  # fmt: skip


def rotate_perception(result: Perception, rot: np.ndarray) -> Perception:
    """`result` with its cloud, picks (points, axes, boxes, centroids) and view points turned by `rot`."""
    views = None if result.view_points is None else np.asarray(result.view_points) @ rot.T
    return replace(
        result, points=rotate_points(result.points, rot), picks=[_rotate_pick(p, rot) for p in result.picks],
        view_points=views,
    )  # fmt: skip


def choose_up(points: np.ndarray, segmenter: Segmenter, seed: int = 0) -> tuple[str, dict[str, float]]:
    """The up axis of a cloud of unknown orientation: the one (`UP_AXES`) under which `segmenter` labels it
    most confidently (`Segmenter.confidence`, the same network points for every axis).

    Measured (`bench/up_axis.py` -> docs/results/up_axis.json; 20 clouds per set, each written z-up, y-up
    and -x-up): right in 60 of 60 trials on the in-domain, ray-cast and dense clouds, 59 of 60 on the
    primitives, but 52 of 60 on the overcast and 43 of 60 on the shifted set, where the network is least
    sure of anything: name the axis (`--up y`) when it is known.

    Returns:
        (the chosen axis, axis -> mean top class probability).
    """
    scores = {
        up: segmenter.confidence(rotate_points(points, up_rotation(up)), np.random.default_rng(seed))
        for up in UP_AXES
    }
    return max(scores, key=scores.__getitem__), scores


def perceive_oriented(
    points: np.ndarray,
    segmenter: Segmenter,
    up: str = "z",
    *,
    view_points: np.ndarray | None = None,
    seed: int = 0,
    **kwargs: Any,
) -> tuple[Perception, str, dict[str, float] | None]:
    """`perceive` on a cloud whose up axis is `up` (`UP_CHOICES`; "auto": `choose_up`), in the file's frame.

    The cloud and `view_points` are turned into the z-up frame, perceived (`kwargs` go to `perceive`, with
    `rng=np.random.default_rng(seed)`), and the result is turned back.

    Returns:
        (the `Perception` in the cloud's own frame, the up axis used, the scores of "auto" or None).
    """
    scores = None
    if up == "auto":
        up, scores = choose_up(points, segmenter, seed)
    rng = np.random.default_rng(seed)
    if up == "z":
        return perceive(points, segmenter, view_points=view_points, rng=rng, **kwargs), up, scores
    rot = up_rotation(up)
    views = None if view_points is None else np.asarray(view_points, np.float64) @ rot.T
    seen = perceive(rotate_points(points, rot), segmenter, view_points=views, rng=rng, **kwargs)
    return rotate_perception(seen, rot.T), up, scores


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
    from scipy.spatial import cKDTree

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
    import open3d as o3d

    from perception.preprocess import POINT_STATUS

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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from perception.labels import CLASS_COLORS, label_colors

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
    from tqdm import tqdm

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


NEGATIVE_CAMERA = re.compile(r"^-\d+$|^-\d*\.\d+$|^-?[\d.eE+-]+(,[-+]?[\d.eE+-]+){2}$")
"""What argparse takes for a value rather than an option: its negative numbers, and `X,Y,Z` triples that start
with a minus (`--camera -0.6,0,0.5`)."""


def accept_negative_camera(parser: argparse.ArgumentParser) -> None:
    """Let `--camera -0.6,0,0.5` parse (argparse would take the value for an option; `--camera=-0.6,...`
    works either way)."""
    parser._negative_number_matcher = NEGATIVE_CAMERA  # argparse's own hook for values that start with '-'


def add_segmenter_arguments(parser: argparse.ArgumentParser) -> None:
    """`--no-density-matching` and `--votes`, for every command that segments with a checkpoint
    (`perception.segment.Segmenter`)."""
    parser.add_argument(
        "--no-density-matching",
        action="store_true",
        help="always N network points (default: as many as bring a sparse cloud to the training samples' "
        "density, when the checkpoint records it; perception.data.density_matched_sample)",
    )
    parser.add_argument(
        "--votes",
        type=int,
        default=DEFAULT_VOTES,
        help=f"samples of each cloud the network labels, class probabilities summed (default "
        f"{DEFAULT_VOTES}; 1: one pass, as the env perceives)",
    )


def add_dataset_up_argument(parser: argparse.ArgumentParser) -> None:
    """`--up` for the commands that score a labelled dataset (`eval-seg`, `eval-picking`): one fixed axis,
    every cloud (and its picking points, head axes and camera poses) turned z-up as it is read."""
    parser.add_argument(
        "--up", choices=tuple(UP_AXES), default="z",
        help="the dataset's up axis (default z, as `safflower dataset` writes); each cloud is turned z-up "
        "before it is scored (labels unchanged; saved predictions and figures in that frame)",
    )  # fmt: skip


def add_user_cloud_arguments(parser: argparse.ArgumentParser) -> None:
    """`--up` and `--remove-ground`, for the commands that read a user's cloud (`segment`, `view`)."""
    parser.add_argument(
        "--up", choices=UP_CHOICES, default="z",
        help="the file's up axis (default z; many photogrammetry and phone scans are y-up); auto: the axis "
        "the network labels most confidently (6 extra network passes)",
    )  # fmt: skip
    parser.add_argument(
        "--remove-ground", action="store_true",
        help="drop the floor or table a scanned plant stands on (the largest near-horizontal plane under "
        "it, Open3D RANSAC) before perception",
    )  # fmt: skip


def check_votes(args: argparse.Namespace) -> None:
    """Refuse a `--votes` below 1 (one line naming the flag)."""
    if args.votes < 1:
        raise ValueError(f"--votes must be >= 1, got {args.votes}")


def segmenter_from_args(args: argparse.Namespace, colourless: bool = False) -> Segmenter:
    """The `Segmenter` of `--weights` (`auto`: the shipped model that fits a cloud with or without colours,
    `perception.segment.auto_weights`) with the options of `add_segmenter_arguments`."""
    check_votes(args)
    from perception.segment import Segmenter

    weights = args.weights
    if str(weights) == "auto":
        from perception.segment import auto_weights

        weights = auto_weights(weights, colourless)
    return Segmenter.from_weights(
        weights,
        density_matching=not args.no_density_matching,
        votes=args.votes,
    )


WEIGHTS_HELP = (
    "a checkpoint file (RUN/best.pt) or shipped weights by name (those in assets/weights: pointsafnet, "
    "pointsafnet_xyz, pointnet2, ...)"
)
"""The help of every command's `--weights` (`add_weights_argument`)."""


def add_weights_argument(parser: argparse.ArgumentParser, auto: bool = True) -> None:
    """`--weights` of the commands that segment one user cloud (`segment`, `view`): a checkpoint or shipped
    weights by name; with `auto` the default picks pointsafnet, or pointsafnet_xyz for a colourless cloud."""
    parser.add_argument(
        "--weights",
        default="auto" if auto else "pointsafnet",
        help=WEIGHTS_HELP + ("; default auto: pointsafnet, or pointsafnet_xyz for a cloud without colours"
                             if auto else "; default pointsafnet"),
    )  # fmt: skip


def add_max_points_argument(parser: argparse.ArgumentParser) -> None:
    """`--max-points` of the commands that perceive a user's cloud."""
    parser.add_argument(
        "--max-points", type=int, default=PreprocessConfig().max_points,
        help="perceive at most this many points, a random subset (default "
        f"{PreprocessConfig().max_points}; 0: all): every other point is labelled from its nearest perceived "
        "point",
    )  # fmt: skip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower segment`."""
    parser.add_argument(
        "cloud",
        type=Path,
        help="point cloud file: .ply, .pcd, .xyz, .txt, .csv, .pts (x y z [r g b ...]), .npz",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    add_weights_argument(parser)
    parser.add_argument(
        "--camera",
        help="camera centre X,Y,Z in the cloud's frame and units (single-view clouds); default: the file's "
        "(PCD VIEWPOINT, dataset npz camera poses) or one estimated from a single depth view's pixel "
        "lattice; none: no camera",
    )
    accept_negative_camera(parser)
    parser.add_argument(
        "--units", choices=("auto", "m", "mm"), default="auto",
        help="units of the file (default auto: a cloud spanning more than 20 units is millimetres, with a "
        "warning); every output is in the file's units and frame",
    )  # fmt: skip
    add_user_cloud_arguments(parser)
    add_max_points_argument(parser)
    parser.add_argument(
        "--variant", choices=VARIANTS, default="corrected", help="picking rule (default corrected)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the network's point sampling")
    parser.add_argument("--force", action="store_true", help="replace the outputs of a non-empty --out")
    add_segmenter_arguments(parser)


def user_preprocess_config(args: argparse.Namespace) -> PreprocessConfig:
    """`perceive`'s preprocessing for a user's cloud: its default, with `--remove-ground` and
    `--max-points` (0: no cap)."""
    cap = getattr(args, "max_points", PreprocessConfig().max_points)
    if cap is not None and cap < 0:
        raise ValueError(f"--max-points must be >= 0 (0: all points), got {cap}")
    return PreprocessConfig(sampling="random", remove_ground=bool(args.remove_ground), max_points=cap or None)


def run(args: argparse.Namespace) -> int:
    """Run `safflower segment`; prints one JSON object on stdout (the picks, in the file's units)."""
    from perception.segment import auto_weights
    from perception.validate import check_out_dir

    out = check_out_dir(args.out, args.force, OUTPUTS, inputs=(args.cloud,))
    pre = user_preprocess_config(args)
    check_votes(args)
    cloud = read_user_cloud(args.cloud, args.units, args.camera, "segment", not args.no_progress)
    weights = auto_weights(args.weights, cloud.colourless)
    if cloud.colourless:
        advice = (
            "" if weights == "pointsafnet_xyz" else "; --weights pointsafnet_xyz is the shipped xyz model"
        )
        print(
            f"safflower segment: {args.cloud} has no colours: segmenting with {weights}{advice}",
            file=sys.stderr,
        )
    if pre.max_points is not None and len(cloud.points) > pre.max_points:
        print(
            f"safflower segment: {len(cloud.points)} points, more than --max-points {pre.max_points}: "
            f"perceiving a random {pre.max_points}, every other point labelled from its nearest perceived "
            "point (--max-points 0: all)",
            file=sys.stderr,
        )
    if cloud.viewpoint is None and args.variant == "corrected":
        print(
            "safflower segment: warning: no camera centre (--camera X,Y,Z, a PCD VIEWPOINT, or a single "
            "depth view to estimate it from): the corrected rule cannot remove the single-view bias (errors "
            "grow by ~5 mm on single-view clouds)",
            file=sys.stderr,
        )
    segmenter = segmenter_from_args(args, cloud.colourless)
    result, up, scores = perceive_oriented(
        cloud.points, segmenter, args.up, view_points=cloud.viewpoint, variant=args.variant, seed=args.seed,
        preprocess_config=pre,
    )  # fmt: skip
    if result.failure:
        raise ValueError(f"{args.cloud}: {result.failure}")
    camera = None
    if cloud.viewpoint is not None:
        cams = cloud.to_file(cloud.viewpoint).tolist()
        camera = cams[0] if len(cams) == 1 else cams
    meta = {"cloud": str(args.cloud), "units": cloud.units, "up": up,
            "remove_ground": bool(args.remove_ground), "weights": str(weights), "variant": args.variant,
            "camera": camera, "max_points": pre.max_points}  # fmt: skip
    if np.any(cloud.origin):
        meta["perceived_relative_to"] = cloud.to_file(np.zeros(3)).tolist()
    if scores is not None:
        meta["up_confidence"] = {k: round(v, 4) for k, v in scores.items()}
    counts = write_outputs(out, result, meta, cloud)
    picks = [pick_record(file_frame_pick(p, cloud)) for p in result.picks if p.ok]
    print(json.dumps({"out": str(out), "units": cloud.units, **counts, "picks": picks}))
    return 0
