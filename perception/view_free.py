"""Which side of the heads a single-view cloud was seen from, without a camera centre.

A depth camera sees one cap of each fruit ball: the cap's centroid lies in front of the ball's centre, towards
the camera (2R/3 for the visible half of a sphere sampled uniformly per pixel). A robust sphere fit of one
head's ball points (`perception.geometry.fit_sphere`) therefore gives a direction to the camera from the
centre to the centroid; one head's is noisy (bracts and the tuft hide parts of the cap, a few dozen points),
so the cloud's view direction is the robust (Cauchy-weighted) mean of all heads' directions, each weighted by
its point count. The picking rule (`perception.picking`, module docstring point 2) needs only the direction
from a head to the camera: the estimate stands in for a camera far along it.

A cloud that shows its balls from all sides (whole-surface samples) has caps whose centroid sits at the
fitted centre: the estimate is refused when the heads' median offset of the centroid from the centre is below
`min_offset_ratio` of the radius, or when their directions disagree (`min_agreement`, the length of their
weighted mean unit vector), and the rule then applies no view correction, as without a camera before. The
gate is a trade-off: photogrammetry-like clouds seen from many sides but not all round pass it (dense 12-view
dev clouds, seed 43100: 95.8 % of heads within 5 mm with the estimate against 100 % without), and a
stricter gate refuses the big sparsely seen heads that gain most (offset 0.25 / agreement 0.5: shifted-like
dev clouds 46.9 % against 73.4 %). Turn it off with `PickingConfig.view_free=False` for a cloud known to be
seen from all sides.

Chosen on development sets only (true labels, `bench/view_free_dev.py`; seeds 30000, 41000, 43000, 43500 for
single views, 30500 fused, 43100 dense, 43150 surface), never on a test set.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perception.geometry import fit_sphere, unit

__all__ = ["ViewEstimate", "estimate_view_direction", "far_view_point"]

FAR_VIEW_DISTANCE_M = 100.0
"""How far along the estimated direction the stand-in camera sits, metres: far enough that the direction from
every head to it is the estimated one (an orthographic view; a finite guess of the distance scored worse on
the development sets: 0.5 m 85.4 %, 1.5 m 86.2 %, 100 m 88.1 % of heads within 5 mm, seed 41000)."""


@dataclass(frozen=True)
class ViewEstimate:
    """A view direction estimated from the heads' fruit-ball caps.

    Attributes:
        direction: (3,) float64 unit vector from the heads towards the camera.
        agreement: 0..1, the length of the heads' weighted mean unit direction (1: all agree).
        offset_ratio: the weighted median of |centroid - fitted centre| / fitted radius over the heads (about
            2/3 for one-sided caps, about 0 for balls seen all round).
        heads: how many heads voted.
    """

    direction: np.ndarray
    agreement: float
    offset_ratio: float
    heads: int


def _head_direction(ball: np.ndarray, radius_m: float) -> tuple[np.ndarray | None, float]:
    """(unit direction from the fitted ball centre to the cap's centroid or None, offset / radius)."""
    mean = ball.mean(axis=0)
    centre, radius, _ = fit_sphere(ball, mean, radius_m)
    offset = mean - centre
    direction = unit(offset)
    ratio = float(np.linalg.norm(offset) / radius) if radius > 1e-6 else 0.0
    return direction, ratio


def estimate_view_direction(
    balls: Sequence[np.ndarray],
    *,
    radius_m: float = 0.011,
    min_ball_points: int = 15,
    min_offset_ratio: float = 0.15,
    min_agreement: float = 0.3,
    kernel_rad: float = 0.35,
    iterations: int = 10,
) -> ViewEstimate | None:
    """The direction towards the camera of a single-view cloud from its heads' fruit-ball points, or None.

    Args:
        balls: the (Nb, 3) float fruit-ball points, metres, of each head (one array per head).
        radius_m: start and prior radius of each ball's sphere fit, metres.
        min_ball_points: heads with fewer ball points do not vote.
        min_offset_ratio: refuse when the heads' median centroid offset is below this share of the radius
            (balls seen from all sides: no one view).
        min_agreement: refuse when the length of the heads' weighted mean unit direction is below this.
        kernel_rad: the Cauchy width of the robust mean, radians: a head whose direction is this far from the
            mean counts half.
        iterations: robust-mean reweighting rounds.

    Returns:
        A `ViewEstimate`, or None when no head has `min_ball_points` or the estimate is refused.
    """
    dirs, weights, ratios = [], [], []
    for ball in balls:
        pts = np.asarray(ball, dtype=np.float64).reshape(-1, 3)
        if len(pts) < min_ball_points:
            continue
        direction, ratio = _head_direction(pts, radius_m)
        if direction is None:
            continue
        dirs.append(direction)
        weights.append(float(len(pts)))
        ratios.append(ratio)
    if not dirs:
        return None
    d, w = np.asarray(dirs), np.asarray(weights)
    mean = unit(w @ d)
    if mean is None:
        return None
    for _ in range(iterations):
        angle = np.arccos(np.clip(d @ mean, -1.0, 1.0))
        new = unit((w / (1.0 + (angle / kernel_rad) ** 2)) @ d)
        if new is None:
            return None
        mean = new
    agreement = float(np.linalg.norm(w @ d) / w.sum())
    order = np.argsort(ratios)
    cum = np.cumsum(w[order])
    offset = float(np.asarray(ratios)[order][np.searchsorted(cum, 0.5 * cum[-1])])
    if offset < min_offset_ratio or agreement < min_agreement:
        return None
    return ViewEstimate(direction=mean, agreement=agreement, offset_ratio=offset, heads=len(dirs))


def far_view_point(points: np.ndarray, estimate: ViewEstimate) -> np.ndarray:
    """(3,) a stand-in camera centre `FAR_VIEW_DISTANCE_M` along the estimated direction from the centroid of
    `points` ((K, 3) metres): the picking rule reads only the direction from a head to it."""
    return (
        np.asarray(points, dtype=np.float64).reshape(-1, 3).mean(axis=0)
        + FAR_VIEW_DISTANCE_M * estimate.direction
    )
