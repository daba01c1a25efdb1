"""One perception call for a cloud: preprocessing -> segmentation -> picking rule.

`perceive(points, segmenter, view_points=...)` runs the paper's pipeline on one cloud (numpy, no MuJoCo):
radius outlier removal (`perception.preprocess`; the network samples its own N points), organ labels from a
`Segmenter` (or the given true labels), then `find_picking_points` with the corrected rule by default. It
returns a `Perception` with every intermediate and the seconds each stage took. It is the one wiring of the
pipeline: the env (`SafflowerPickEnv`, perception targets), `safflower eval-picking`, `safflower segment` and
the demo all call it, so the end-to-end picking figures measure exactly the env's path. Pass the centres of
ALL cameras of a fused cloud as `view_points` ((C, 3)); one camera's centre as (3,) or (1, 3).

A user's cloud file (`safflower segment`, `safflower view`) is read and its outputs written by
`perception.user_cloud`.
The networks and the rule work in a z-up frame (the training clouds': gravity along -z); `perceive_oriented`
turns a cloud with another up axis (`--up y`, ...) into it and every output back; `choose_up` takes the axis
the network labels most confidently (`--up auto`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from perception.frames import UP_AXES, rotate_points, up_rotation
from perception.labels import CLASS_NAMES, to_project_labels
from perception.picking import OBB, PickingConfig, PickResult, find_picking_points
from perception.preprocess import PreprocessConfig, preprocess
from perception.stage import estimate_stages, tuft_masks, tuft_values
from perception.validate import check_labels, check_points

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
]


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
    model_labels: np.ndarray | None = None
    model_classes: tuple[str, ...] | None = None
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
        lab, model_labels, model_classes = _network_labels(segmenter, dense, rng)
    seconds["network"] = time.perf_counter() - t
    t = time.perf_counter()
    view = None if views is None else (views[0] if len(views) == 1 else views)
    picks = find_picking_points(dense[:, :3], lab, cfg, view_point=view)
    stages, brightest = _stages(dense, lab, picks, estimate_stage, stage_reference)
    seconds["picking"] = time.perf_counter() - t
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


def _network_labels(
    segmenter: object, dense: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray | None, tuple[str, ...] | None]:
    """(the four organs' labels (K,), the model's own labels or None, its class names or None) of the
    cleaned cloud `dense` (K, 6): a model with its own class map has its classes mapped by name."""
    lab = np.asarray(segmenter.predict(dense, rng=rng), dtype=np.int64)  # type: ignore[attr-defined]
    classes = tuple(getattr(segmenter, "classes", CLASS_NAMES))
    if classes == CLASS_NAMES:
        return lab, None, None
    return to_project_labels(lab, classes), lab, classes


def _stages(
    dense: np.ndarray,
    lab: np.ndarray,
    picks: list[PickResult],
    estimate_stage: bool,
    reference: float | None,
) -> tuple[tuple[str | None, ...], float | None]:
    """(each pick's perceived stage, or () when not `estimate_stage`; the brightest tuft's brightness or
    None): each pick's tuft is found once for both."""
    masks = tuft_masks(dense, lab, picks)
    values = tuft_values(dense, lab, picks, masks)
    stages: tuple[str | None, ...] = ()
    if estimate_stage:
        stages = tuple(estimate_stages(dense, lab, picks, reference=reference, masks=masks))
    return stages, (max(values.values()) if values else None)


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
