"""Offline evaluation of picking points on a labelled dataset split (`safflower eval-picking`).

For every cloud `DIR/<split>/NNNNN.npz` (keys as in docs/ARCHITECTURE.md "Labelled cloud") the env's own
perception call, `perception.pipeline.perceive`, runs: the radius outlier filter (`perception.preprocess`,
the env's settings), labels either from the file (`--gt-labels`, isolates the geometric rule) or from a
segmentation network (`--weights W`, end to end), then `perception.picking.find_picking_points` with the
centres of all the cloud's cameras; the predicted points are matched to the ground-truth picking points of
the cloud. So the end-to-end figures measure exactly the path of `SafflowerPick-v0`'s perception targets.

Definitions (also written into the JSON under "definitions"):
- visible head: at least `--min-visible-points` (20) filament AND fruit-ball points carry its instance id;
  ground truth (`n_gt`) = harvestable visible heads; `not_visible` = harvestable heads below that count.
- matching: per cloud, Hungarian assignment (scipy `linear_sum_assignment`) of the usable predictions to ALL
  heads with any filament or fruit-ball point in the cloud, harvestable or not, visible or not, on Euclidean
  distance; a pair counts only within `--gate-mm` (20 mm).
- success_rate = harvestable visible heads whose matched prediction lies within `--tolerance-mm` / n_gt;
  `success_rate_at` the same at 3, 5 and 10 mm. Error statistics are over matched harvestable heads.
- false_picks: usable predictions matched to no head; false_pick_rate = false_picks / n_pred. A prediction
  on a NON-harvestable head (e.g. a decayed one) is not a false pick: the rule has no stage information;
  such picks are counted in `picks_on_non_harvestable` (a stage classifier would have to reject them).
  Picks on heads below the visibility threshold are counted in `picks_on_barely_visible`.
- per_stage: the same statistics over the visible heads of each stage, harvestable or not.
- confidence_calibration: the usable picks that are false picks or matched to a visible harvestable head
  (picks on other heads left out), a miss when a false pick or farther than `--tolerance-mm` from its head;
  sorted by `PickResult.confidence`, the share of all misses among the least confident 10 % of them (ties
  broken by the order of the picks), and the miss rate per confidence decile (least confident first).
- view point: the centres of the cameras of a cloud (`camera_poses` (C, 4, 4): one camera, or C fused) are
  passed to the rule (`--no-view-point` turns it off); only the corrected variant uses them.
- preprocessing: the radius outlier filter runs before labelling and picking, as in the env; the rule and
  the saved labels see the cleaned cloud (saved `labels` are -1 on removed points). The network's point
  sampling of cloud i draws from `np.random.default_rng([--seed, i])`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

from perception.cli_common import SPLITS
from perception.cloud_io import CLOUD_FILE_SUFFIXES
from perception.frames import estimate_camera_centre, rotate_points, up_rotation
from perception.labels import CLASS_NAMES, FILAMENT, FRUIT_BALL, STAGES
from perception.picking import PickingConfig, PickResult
from perception.pipeline import Perception, perceive
from perception.validate import check_complete, check_labels, check_points, read_npz

__all__ = [
    "CloudRecord",
    "THRESHOLDS_MM",
    "evaluate_clouds",
    "list_split",
    "match_points",
    "summarise",
    "turn_cloud",
    "visible_heads",
]

logger = logging.getLogger(__name__)

DEFINITIONS = __doc__.split('Definitions (also written into the JSON under "definitions"):')[1].strip()
"""The metrics' definitions (this module's docstring from "Definitions"), written into every summary."""

THRESHOLDS_MM: tuple[float, ...] = (3.0, 5.0, 10.0)
REQUIRED_KEYS: tuple[str, ...] = ("points", "instance", "picking_points", "stages", "harvestable", "head_ids")

LabelFn = Callable[[np.ndarray], np.ndarray]


@dataclass
class CloudRecord:
    """Evaluation of one cloud.

    Attributes:
        name: file stem.
        points: (M, 6) float32 cloud.
        labels: (M,) int64 labels used for picking.
        results: every `PickResult` of the cloud.
        gt_points: (K, 3) float64 true picking points of all heads in the file.
        gt_axes: (K, 3) float64 true head axes (zeros if the file has none).
        stages: (K,) int64 stage codes.
        harvestable: (K,) bool.
        visible: (K,) bool.
        match: (K,) int64 index into the usable predictions matched within the gate, -1 if none.
        error: (K, 3) float64 predicted - true, metres (NaN where unmatched).
        pred_match: (P,) int64 head row matched to each usable prediction, -1 if none.
        view_point_used: whether the camera centre(s) were passed to the picking rule.
        present: (K,) bool, the head has at least one filament or fruit-ball point in the cloud.
        kept_index: (M,) int64 rows of the file's cloud that survived the outlier filter (`points` are them).
        n_input: number of points in the file's cloud.
    """

    name: str
    points: np.ndarray
    labels: np.ndarray
    results: list[PickResult]
    gt_points: np.ndarray
    gt_axes: np.ndarray
    stages: np.ndarray
    harvestable: np.ndarray
    visible: np.ndarray
    match: np.ndarray
    error: np.ndarray
    pred_match: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    view_point_used: bool = False
    present: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    kept_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    n_input: int = 0

    @property
    def usable(self) -> list[PickResult]:
        return [r for r in self.results if r.ok]


# ---------------------------------------------------------------------------------------------- data


def list_split(data: Path | str, split: str) -> list[Path]:
    """Sorted `.npz` files of `data/split`; FileNotFoundError with a hint when there are none."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    folder = Path(data) / split
    check_complete(data)
    if not folder.is_dir():
        raise FileNotFoundError(f"no split folder {folder} (make one with `safflower dataset --out {data}`)")
    files = sorted(folder.glob("*.npz"))
    if not files:
        others = [f for f in folder.iterdir() if f.suffix.lower() in CLOUD_FILE_SUFFIXES]
        if others:
            raise ValueError(
                f"{folder} holds {len(others)} cloud files but no .npz: eval-picking scores against the "
                "per-head picking points that only `safflower dataset` npz files hold (score these clouds' "
                "labels with eval-seg, or segment one with `safflower segment`)"
            )
        raise FileNotFoundError(f"no .npz clouds in {folder}")
    return files


def _load(path: Path, rot: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """A labelled cloud file, checked; with `rot` (3, 3) its frame quantities turned by it (`turn_cloud`)."""
    data = read_npz(path)
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ValueError(f"{path}: missing keys {missing} (a labelled cloud needs {list(REQUIRED_KEYS)})")
    data["points"] = check_points(data["points"], f"{path}: points")
    if "labels" in data:
        data["labels"] = check_labels(data["labels"], len(data["points"]), f"{path}: labels")
    return data if rot is None else turn_cloud(data, rot)


def turn_cloud(data: dict[str, np.ndarray], rot: np.ndarray) -> dict[str, np.ndarray]:
    """A labelled cloud's frame quantities turned by `rot` (3, 3): `points` xyz, `picking_points`, head
    `axes` and `camera_poses` (C, 4, 4) (in place; returns `data`). Labels and ids do not change."""
    data["points"] = rotate_points(data["points"], rot)
    for key in ("picking_points", "axes"):
        if key in data:
            data[key] = np.asarray(data[key], dtype=np.float64).reshape(-1, 3) @ rot.T
    if "camera_poses" in data:
        poses = np.asarray(data["camera_poses"], dtype=np.float64).reshape(-1, 4, 4).copy()
        poses[:, :3, :] = rot @ poses[:, :3, :]  # [R | t] -> [rot R | rot t]
        data["camera_poses"] = poses
    return data


def visible_heads(
    labels: np.ndarray, instance: np.ndarray, head_ids: np.ndarray, min_points: int = 20
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which heads are visible in a cloud.

    Args:
        labels: (M,) int class ids (ground truth).
        instance: (M,) int head instance ids (-1 for none).
        head_ids: (K,) instance id of each ground-truth head row.
        min_points: fewest filament and fewest fruit-ball points for a visible head.

    Returns:
        visible (K,) bool, filament counts (K,) int64, fruit-ball counts (K,) int64.
    """
    head_ids = np.asarray(head_ids, dtype=np.int64)
    inst = np.asarray(instance, dtype=np.int64)
    lab = np.asarray(labels)
    n_f = np.zeros(len(head_ids), np.int64)
    n_b = np.zeros(len(head_ids), np.int64)
    if len(head_ids):
        lookup = {int(h): i for i, h in enumerate(head_ids)}
        for cls, out in ((FILAMENT, n_f), (FRUIT_BALL, n_b)):
            ids, counts = np.unique(inst[(lab == cls) & (inst >= 0)], return_counts=True)
            for h, c in zip(ids, counts):
                if int(h) in lookup:
                    out[lookup[int(h)]] = c
    return (n_f >= min_points) & (n_b >= min_points), n_f, n_b


def match_points(pred: np.ndarray, gt: np.ndarray, gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian matching of predicted to true points on Euclidean distance.

    Args:
        pred: (P, 3) predicted points, metres.
        gt: (G, 3) true points, metres.
        gate_m: pairs farther apart than this are not matched, metres.

    Returns:
        gt_match (G,) int64 index of the matched prediction or -1, pred_match (P,) int64 index or -1.
    """
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, 3)
    gt_match = np.full(len(gt), -1, np.int64)
    pred_match = np.full(len(pred), -1, np.int64)
    if len(pred) == 0 or len(gt) == 0:
        return gt_match, pred_match
    dist = np.linalg.norm(gt[:, None, :] - pred[None, :, :], axis=2)
    cost = np.minimum(dist, 2.0 * gate_m)  # far pairs cost the same: they never steal a close match
    rows, cols = linear_sum_assignment(cost)
    keep = dist[rows, cols] <= gate_m
    gt_match[rows[keep]] = cols[keep]
    pred_match[cols[keep]] = rows[keep]
    return gt_match, pred_match


# ---------------------------------------------------------------------------------------------- eval


class _LabelFnSegmenter:
    """A `label_fn` (points -> labels) with the `predict(points, rng=...)` interface `perceive` calls."""

    def __init__(self, label_fn: LabelFn) -> None:
        self._fn = label_fn

    def predict(self, points: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        return np.asarray(self._fn(points), dtype=np.int64)


def evaluate_clouds(
    files: Sequence[Path],
    cfg: PickingConfig,
    label_fn: LabelFn | None = None,
    gate_mm: float = 20.0,
    min_visible_points: int = 20,
    use_view_point: bool = True,
    *,
    estimate_view_point: bool = False,
    segmenter: object | None = None,
    seed: int = 0,
    progress: bool = False,
    up: str = "z",
) -> list[CloudRecord]:
    """Perceive (`perception.pipeline.perceive`: outlier filter, labels, rule), then match every cloud.

    Args:
        files: dataset `.npz` paths.
        cfg: picking configuration.
        label_fn: (K, 6) cleaned points -> (K,) labels; None (and no `segmenter`) uses the file's
            ground-truth labels.
        gate_mm: matching gate, millimetres.
        min_visible_points: see `visible_heads`.
        use_view_point: pass the centres of all the cloud's cameras (`camera_poses` (C, 4, 4)) to the picking
            rule, (1, 3) for one camera, (C, 3) for C fused (only the corrected rule uses them).
        estimate_view_point: instead, estimate one camera centre from each cloud's pixel lattice
            (`perception.frames.estimate_camera_centre`; none where the cloud has no lattice).
        segmenter: an object with `predict(points, rng=...)` (a `perception.segment.Segmenter`); overrides
            `label_fn`.
        seed: cloud i's preprocessing and network sampling draw from `np.random.default_rng([seed, i])`.
        progress: a progress bar (tqdm) over the clouds.
        up: the files' up axis (`perception.frames.UP_AXES`): each cloud, with its picking points, head axes
            and camera poses, is turned z-up as it is read.

    Returns:
        One `CloudRecord` per file, in order.
    """
    if segmenter is None and label_fn is not None:
        segmenter = _LabelFnSegmenter(label_fn)
    records = []
    rot = None if up == "z" else up_rotation(up)
    if progress:
        files = tqdm(files, desc="eval-picking", unit="cloud", mininterval=1.0, delay=1.0)
    for i, path in enumerate(files):
        data = _load(path, rot)
        points = np.asarray(data["points"], dtype=np.float32)
        if segmenter is None and "labels" not in data:
            raise ValueError(f"{path}: no 'labels' array for --gt-labels")
        views = _view_points(data, points, use_view_point, estimate_view_point)
        seen = perceive(
            points,
            segmenter,
            labels=data.get("labels") if segmenter is None else None,
            view_points=views,
            picking_config=cfg,
            rng=np.random.default_rng([seed, i]),
        )
        if seen.failure:
            logger.warning("%s: %s", path.name, seen.failure)
        records.append(_record(path, data, points, seen, views, gate_mm, min_visible_points))
    return records


def _view_points(
    data: dict[str, np.ndarray], points: np.ndarray, use_view_point: bool, estimate_view_point: bool
) -> np.ndarray | None:
    """The camera centres (C, 3) given to the rule: the file's (`camera_poses`), one estimated from the
    cloud's pixel lattice, or None."""
    poses = np.asarray(data.get("camera_poses", np.zeros((0, 4, 4))), dtype=np.float64).reshape(-1, 4, 4)
    views = poses[:, :3, 3] if use_view_point and len(poses) >= 1 else None
    if estimate_view_point:
        centre, _ = estimate_camera_centre(points[:, :3])
        views = None if centre is None else centre[None]
    return views


def _record(
    path: Path,
    data: dict[str, np.ndarray],
    points: np.ndarray,
    seen: Perception,
    views: np.ndarray | None,
    gate_mm: float,
    min_visible_points: int,
) -> CloudRecord:
    """One perceived cloud matched to its heads' true picking points (`match_points`, within `gate_mm`)."""
    results = seen.picks
    full = np.full(len(points), -1, np.int64)  # labels per input row, -1 where the filter removed it
    full[seen.kept_index] = seen.labels
    gt_labels = np.asarray(data["labels"], dtype=np.int64) if "labels" in data else full
    gt = np.asarray(data["picking_points"], dtype=np.float64).reshape(-1, 3)
    k = len(gt)
    axes = np.asarray(data["axes"], dtype=np.float64).reshape(-1, 3) if "axes" in data else np.zeros((k, 3))
    visible, n_f, n_b = visible_heads(gt_labels, data["instance"], data["head_ids"], min_visible_points)
    usable = seen.usable
    pred = np.array([r.point for r in usable]).reshape(-1, 3)
    vis_rows = np.flatnonzero(n_f + n_b > 0)  # matched against every head seen at all
    gm, pm = match_points(pred, gt[vis_rows], gate_mm / 1000.0)
    match = np.full(k, -1, np.int64)
    match[vis_rows] = gm
    present = np.zeros(k, bool)
    present[vis_rows] = True
    pred_match = np.full(len(pm), -1, np.int64)
    pred_match[pm >= 0] = vis_rows[pm[pm >= 0]]
    error = np.full((k, 3), np.nan)
    hit = match >= 0
    error[hit] = pred[match[hit]] - gt[hit]
    record = CloudRecord(
        name=path.stem,
        points=seen.points,
        labels=seen.labels,
        results=results,
        gt_points=gt,
        gt_axes=axes,
        stages=np.asarray(data["stages"], dtype=np.int64).reshape(-1),
        harvestable=np.asarray(data["harvestable"], dtype=bool).reshape(-1),
        visible=visible,
        match=match,
        error=error,
        pred_match=np.asarray(pred_match, dtype=np.int64),
        view_point_used=views is not None,
        present=present,
        kept_index=seen.kept_index,
        n_input=len(points),
    )
    logger.debug("%s: %d heads, %d visible, %d usable picks", path.name, k, int(visible.sum()), len(usable))
    return record


def _none_if_nan(x: float) -> float | None:
    return None if not np.isfinite(x) else round(float(x), 4)


def _stats(errors: np.ndarray, axes: np.ndarray, n_gt: int, tolerance_mm: float) -> dict:
    """Statistics of (n_matched, 3) errors in metres for n_gt heads."""
    err_mm = errors * 1000.0
    norm = np.linalg.norm(err_mm, axis=1)
    rate = lambda t: _none_if_nan(float((norm <= t).sum()) / n_gt) if n_gt else None  # noqa: E731
    out: dict = {
        "n_gt": int(n_gt),
        "n_matched": int(len(norm)),
        "success_rate": rate(tolerance_mm),
        "success_rate_at": {f"{t:g}mm": rate(t) for t in THRESHOLDS_MM},
    }
    if len(norm):
        along = np.einsum("ij,ij->i", err_mm, axes) if len(axes) else np.zeros(0)
        radial = np.linalg.norm(err_mm - along[:, None] * axes, axis=1) if len(axes) else np.zeros(0)
        out |= {
            "mean_abs_error_mm": {c: _none_if_nan(np.abs(err_mm[:, i]).mean()) for i, c in enumerate("xyz")},
            "mean_error_mm": {c: _none_if_nan(err_mm[:, i].mean()) for i, c in enumerate("xyz")},
            "mean_error_norm_mm": _none_if_nan(norm.mean()),
            "median_error_mm": _none_if_nan(np.median(norm)),
            "p90_error_mm": _none_if_nan(np.percentile(norm, 90)),
            "mean_offset_along_axis_mm": _none_if_nan(along.mean()) if len(along) else None,
            "mean_radial_offset_mm": _none_if_nan(radial.mean()) if len(radial) else None,
        }
    else:
        out |= {
            "mean_abs_error_mm": {c: None for c in "xyz"},
            "mean_error_mm": {c: None for c in "xyz"},
            "mean_error_norm_mm": None,
            "median_error_mm": None,
            "p90_error_mm": None,
            "mean_offset_along_axis_mm": None,
            "mean_radial_offset_mm": None,
        }
    return out


def summarise(records: Sequence[CloudRecord], tolerance_mm: float = 5.0) -> dict:
    """The JSON summary (keys documented in the module docstring) of evaluated clouds."""
    if not records:
        raise ValueError("no clouds to summarise")

    def gather(select: Callable[[CloudRecord], np.ndarray]) -> tuple[np.ndarray, np.ndarray, int]:
        errs, axes, n = [], [], 0
        for r in records:
            rows = select(r)
            n += int(rows.sum())
            hit = rows & (r.match >= 0)
            errs.append(r.error[hit])
            axes.append(r.gt_axes[hit])
        return np.concatenate(errs).reshape(-1, 3), np.concatenate(axes).reshape(-1, 3), n

    err, ax, n_gt = gather(lambda r: r.visible & r.harvestable)
    summary = _stats(err, ax, n_gt, tolerance_mm)
    n_pred = sum(len(r.usable) for r in records)
    false_picks = sum(int((r.pred_match < 0).sum()) for r in records)
    on_non_harvestable = sum(
        int(((r.pred_match >= 0) & ~r.harvestable[np.maximum(r.pred_match, 0)]).sum())
        for r in records
        if len(r.pred_match)
    )
    on_barely_visible = sum(
        int(((r.pred_match >= 0) & ~r.visible[np.maximum(r.pred_match, 0)]).sum())
        for r in records
        if len(r.pred_match)
    )
    reasons: dict[str, int] = {}
    for r in records:
        for res in r.results:
            if not res.ok:
                reasons[res.reason] = reasons.get(res.reason, 0) + 1
    summary |= {
        "n_clouds": len(records),
        "n_clouds_with_view_point": int(sum(r.view_point_used for r in records)),
        "n_pred": int(n_pred),
        "false_picks": int(false_picks),
        "false_pick_rate": _none_if_nan(false_picks / n_pred) if n_pred else None,
        "picks_on_non_harvestable": int(on_non_harvestable),
        "picks_on_barely_visible": int(on_barely_visible),
        "not_visible": int(sum(int((r.harvestable & ~r.visible).sum()) for r in records)),
        "n_heads_total": int(sum(len(r.gt_points) for r in records)),
        "n_harvestable_total": int(sum(int(r.harvestable.sum()) for r in records)),
        "failed_head_reasons": dict(sorted(reasons.items())),
    }
    per_stage = {}
    for code, stage in enumerate(STAGES):
        err, ax, n = gather(lambda r, c=code: r.visible & (r.stages == c))
        st = _stats(err, ax, n, tolerance_mm)
        st["n_harvestable"] = int(
            sum(int((r.visible & r.harvestable & (r.stages == code)).sum()) for r in records)
        )
        st["not_visible"] = int(sum(int((~r.visible & (r.stages == code)).sum()) for r in records))
        per_stage[stage] = st
    summary["per_stage"] = per_stage
    summary["confidence_calibration"] = _calibration(records, tolerance_mm)
    return summary


def _calibration(records: Sequence[CloudRecord], tolerance_mm: float) -> dict:
    """How the misses spread over the picks' confidence (module docstring, confidence_calibration)."""
    conf, miss = [], []
    for r in records:
        for i, pick in enumerate(r.usable):
            k = int(r.pred_match[i]) if i < len(r.pred_match) else -1
            if k >= 0 and not (r.visible[k] and r.harvestable[k]):
                continue
            conf.append(float(pick.confidence))
            miss.append(k < 0 or not float(np.linalg.norm(r.error[k])) * 1000.0 <= tolerance_mm)
    c, m = np.asarray(conf), np.asarray(miss, dtype=bool)
    order = np.argsort(c, kind="stable")
    n_low = int(np.ceil(0.1 * len(c)))
    low = int(m[order[:n_low]].sum())
    deciles = [round(float(part.mean()), 4) for part in np.array_split(m[order], 10) if len(part)]
    return {
        "n_picks": int(len(c)),
        "n_misses": int(m.sum()),
        "least_confident_10pct_picks": n_low,
        "misses_in_least_confident_10pct": low,
        "share_of_misses_in_least_confident_10pct": round(low / int(m.sum()), 4) if m.any() else None,
        "miss_rate_by_confidence_decile": deciles,
    }


# ---------------------------------------------------------------------------------------------- output


def save_predictions(folder: Path, records: Sequence[CloudRecord]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for r in records:
        res = r.results
        usable_index = np.cumsum([x.ok for x in res]) - 1
        matched = np.array(
            [r.pred_match[usable_index[i]] if x.ok else -1 for i, x in enumerate(res)], dtype=np.int64
        ).reshape(-1)
        labels = np.full(r.n_input, -1, np.int64)  # per input row; -1: removed by the outlier filter
        labels[r.kept_index] = r.labels
        np.savez_compressed(
            folder / f"{r.name}.npz",
            labels=labels,
            kept_index=r.kept_index,
            picking_points=np.array([x.point for x in r.usable]).reshape(-1, 3),
            axes=np.array([x.axis for x in r.usable]).reshape(-1, 3),
            confidence=np.array([x.confidence for x in r.usable], dtype=np.float64),
            all_points=np.array([x.point for x in res]).reshape(-1, 3),
            all_ok=np.array([x.ok for x in res], dtype=bool),
            all_reasons=np.array([x.reason or "" for x in res], dtype="<U32"),
            obb_centers=np.array([x.obb.center if x.obb else np.zeros(3) for x in res]).reshape(-1, 3),
            obb_axes=np.array([x.obb.axes if x.obb else np.eye(3) for x in res]).reshape(-1, 3, 3),
            obb_extents=np.array([x.obb.extents if x.obb else np.zeros(3) for x in res]).reshape(-1, 3),
            matched_head_row=matched,
        )


_CLASS_COLOURS = np.array([[0.95, 0.55, 0.1], [0.1, 0.7, 0.8], [0.1, 0.45, 0.1], [0.55, 0.45, 0.3]])
_EDGES = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]


def draw_png(path: Path, records: Sequence[CloudRecord], n_clouds: int = 3) -> None:
    import matplotlib  # heavy: figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: figures only
    from matplotlib.lines import Line2D  # heavy: figures only

    chosen = [r for r in records if (r.visible & r.harvestable).any()][:n_clouds] or list(records[:n_clouds])
    fig = plt.figure(figsize=(10, 4.6 * len(chosen)))
    for row, rec in enumerate(chosen):
        heads = np.flatnonzero(rec.visible & rec.harvestable)
        focus = rec.gt_points[heads[0]] if len(heads) else rec.points[:, :3].mean(axis=0)
        for col, zoom in enumerate((False, True)):
            ax = fig.add_subplot(len(chosen), 2, 2 * row + col + 1, projection="3d")
            xyz = rec.points[:, :3]
            lab = rec.labels
            sel = np.ones(len(xyz), bool)
            if zoom:
                sel = np.all(np.abs(xyz - focus) <= 0.04, axis=1)
            idx = np.flatnonzero(sel & (lab >= 0) & (lab < len(CLASS_NAMES)))
            idx = idx[:: max(1, len(idx) // 15000)]
            ax.scatter(
                *xyz[idx].T, c=_CLASS_COLOURS[lab[idx]], s=10 if zoom else 1.5, alpha=0.8, linewidths=0
            )
            gt = rec.gt_points[rec.visible]
            near = np.all(np.abs(gt - focus) <= 0.04, axis=1) if zoom else np.ones(len(gt), bool)
            ax.scatter(*gt[near].T, marker="o", s=60, facecolors="none", edgecolors="blue", linewidths=1.4)
            for res in rec.results:
                if zoom and not np.all(np.abs(res.point - focus) <= 0.03):
                    continue
                if res.obb is not None and res.n_fruit_ball:
                    c = res.obb.corners()
                    for i, j in _EDGES:
                        ax.plot(*np.stack([c[i], c[j]]).T, color="grey", lw=0.6)
                if res.ok:
                    ax.scatter(*res.point, marker="x", s=60, color="red", linewidths=1.8)
            if zoom:
                for k in range(3):
                    getattr(ax, f"set_{'xyz'[k]}lim")(focus[k] - 0.04, focus[k] + 0.04)
            else:
                lo, hi = xyz.min(axis=0), xyz.max(axis=0)
                mid, half = (lo + hi) / 2, float((hi - lo).max()) / 2
                for k in range(3):
                    getattr(ax, f"set_{'xyz'[k]}lim")(mid[k] - half, mid[k] + half)
            ax.set_title(
                f"{rec.name}" + (" (zoom on a harvestable head, ±40 mm)" if zoom else ""), fontsize=9
            )
            ax.tick_params(labelsize=6)
    handles = [
        Line2D([], [], ls="", marker="o", color=_CLASS_COLOURS[i], label=n) for i, n in enumerate(CLASS_NAMES)
    ]
    handles += [
        Line2D([], [], ls="", marker="o", mfc="none", mec="blue", label="true picking point"),
        Line2D([], [], ls="", marker="x", color="red", label="predicted picking point"),
        Line2D([], [], color="grey", label="fruit-ball OBB"),
    ]
    fig.legend(handles=handles, loc="upper center", ncol=4, fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
