"""Picking points from a labelled point cloud: the PointSafNet paper's centroid + OBB rule, per flower head.

The paper (PointSafNet, Agronomy 2025, §2.5) computes, for one head, the filament centroid P1 and the
fruit-ball centroid P2, the unit vector ê = (P1 - P2) / |P1 - P2|, an oriented bounding box (OBB) of the
fruit-ball points (convex hull, then PCA of the hull vertices, extents along the PCA axes) and the picking
point Pc = P2 + ½·L_min·ê with L_min the shortest OBB edge.

A plant carries several heads, so the labelled points are first split into heads: filament and fruit-ball
points are clustered separately (DBSCAN on a scipy k-d tree), every filament cluster is paired with the
fruit-ball cluster(s) it touches (smallest point-to-point gap at most `PickingConfig.max_pair_gap_m`; a tuft
touching several balls is split point by point to the nearest ball) and the rule runs per ball.

`variant="corrected"` fixes the paper rule's systematic offsets on our plants (measured in the report of
issue 5) and two head-separation failures:

1. ½·L_min along ê is the half height of the ball only when the shortest OBB edge IS the ball height; the
   reflexed outer bracts (labelled fruit ball) lengthen the box along the axis, and a ball taller than wide
   makes L_min its diameter. Corrected: the junction height along ê is the midpoint of the top of the ball
   points (their `top_quantile` projection on ê) and the base of the tuft (the `base_quantile` projection of
   the filament points within `base_radius_m` of the axis), i.e. where the two organs meet.
2. A single-view (RGB-D) cloud shows only the camera side of the head, so both centroids lie towards the
   camera (the visible half of a ball sampled uniformly per pixel has its centroid 2R/3 in front of the
   centre). Given the camera position (`view_point`), the corrected rule moves P2 back by
   `view_bias_ball`·R̂ and P1 by `view_bias_tuft`·R̂ along the viewing direction, R̂ = a typical ball radius
   (`view_ball_radius_m`) or one estimated from the spread of the points. A cloud fused from C cameras
   (the paper's multi-view capture) is the concatenation of C such views: its centroids lean towards
   v = sum_c w_c d_c / sum_c w_c, with d_c the unit direction to camera c and w_c = 1 / distance² (the
   camera's share of a small object's points); |v| < 1 where the cameras see the head from different
   sides. Given the (C, 3) camera centres the rule shifts by the same amounts along v (the sphere fit,
   point 3, and the hidden-top correction, point 5, are single-view only). Fused three-camera dev sets
   (seeds 8000-12000, noise off, 838 heads): within 5 mm 830 -> 837 of 838, median error 2.28 -> 0.69 mm;
   realistic noise (seeds 30000-32000, 530 heads): 501 -> 520 with true labels, 433 -> 467 end to end.
   Without `view_point` the direction towards the camera is estimated from the heads' fruit-ball caps
   (`perception.view_free`, `view_free`): in-domain end to end 30.89 -> 93.50 % of heads within 5 mm
   (96.75 % with the camera); a cloud whose balls are seen from all sides gets no estimate and no view
   correction.
3. The view shift assumes the whole camera-facing half of the ball is seen. On bloom heads the drooping
   florets (or a leaf, another head) often hide one SIDE of the ball, so its visible points and their
   centroid are lopsided across the view (tuning clouds, seeds 8000/9000: 5-8 mm sideways on every bloom
   head that missed 5 mm), and the axis through that centre tilts by 15-25 degrees. With a view point the
   corrected rule therefore
   fits a sphere (radius prior R̂, Huber-weighted, `ball_fit_*`) to the ball points and takes the ball
   centre's two image-plane components from the fit (the depth component stays the view-shifted
   centroid: depth noise acts along the view ray). The fit is used only where the ball points lie on a
   sphere (median absolute residual at most `ball_fit_max_residual_m`); noisy or bract-dominated balls
   keep the view-shifted centroid.
4. Head separation (corrected variant only; the paper variant keeps the plain clustering and pairing):
   ball pieces below `min_fruit_ball_points` that share a tuft with a larger ball join it (otherwise the
   tuft is split point by point between ball and pieces and most of its points are lost,
   `_absorb_small_balls`), large ball pieces whose shares of one tuft have one base join into one ball
   (a ball seen in two pieces was two heads with lopsided centres, `_join_ball_pieces`), and one ball
   cluster carrying the tufts of several heads (touching balls) is split among them
   (`_split_merged_balls`).
5. A camera below the ball's equator (looking up along the head axis, d·ê = -s < 0) never sees the top of
   the ball: for a sphere the highest visible point is on the silhouette, R̂·(1 - sqrt(1 - s²)) lower
   (2.6 mm at s = 0.65), and the tuft base seen beyond the junction is clipped to `junction_clip_m`, so the
   junction came out 4-5 mm low on such heads (own sets, seeds 21000-24000: 2 of 5 misses). The corrected
   rule adds that silhouette deficit to the visible top (`hidden_top_correction`, up to s =
   `hidden_top_max_s`).
6. Head separation by size (corrected variant only, `_join_by_size`): the fruit-ball-labelled points of
   one head (involucre and reflexed bracts) span at most 55 mm, those of two neighbouring heads together
   at least 61.7 mm (ground-truth instances of 23 dev sets, seeds 8000-13000, 21000-27000, 30000-39000;
   the plant generator keeps heads 60-70 mm apart). So ball clusters, and pieces of DBSCAN-noise ball
   points, of at least `min_fruit_ball_points` each join (nearest first) while their union is at most
   `max_head_extent_m` long, unless both carry a tuft of their own (different filament clusters) with
   bases `min_head_separation_m` or more apart (a tuft whose ball is hidden, on a neighbour's ball
   piece); and a ball cluster within `max_head_extent_m` is never split among tufts. Smaller pieces are
   left to the merges above: on realistic-noise clouds they are mostly stray or mislabelled points, and
   joining them cost 3-15 of 680 heads on dev sets 30000-34000 (realistic). On the 23 noise-off dev
   sets the >10 mm misses were mostly a sparse or occluded ball seen in pieces (each piece a lopsided
   head); with this rule 3344 -> 3346 of 3367 heads lie within 5 mm, misses beyond 10 mm 5 -> 3 and
   false picks 10 -> 1 (realistic dev sets unchanged: 655/680 with true labels, 646/680 end to end).
7. Head axis from the neck (`axis_neck_*`): the florets start along the head axis and droop or spread
   further out, so the centroid of the whole tuft lies off the axis on drooping tufts and tilted ê by
   20-42 degrees (4-8 mm sideways at the junction). ê is therefore taken from the ball centre to the
   view-shifted centroid of the filament points within `axis_neck_radius_m` of the ball centre (the
   whole tuft's when fewer than `axis_neck_min_points` are there). Against the true head axes of the 23
   noise-off dev sets (3367 heads) the mean axis error drops 6.25 -> 5.85 degrees and heads more than
   20 degrees off 29 -> 20; within 5 mm 3346 -> 3347; realistic dev sets 30000-34000: 655 -> 658 of 680
   with true labels, 646 -> 648 end to end (PointSafNet). A radius of 18 mm gave 3346 / 658 / 649,
   22 mm 3344 / 659 / 650; no view shift of the neck centroid 3346 / 650 (axis error 8.2 degrees).
8. Hidden neck (`base_fallback_radius_m`): seen from the side, the florets in front of the head often hide
   the neck and the top of the ball together, so fewer than `min_base_points` filament points lie within
   `base_radius_m` of the axis and the junction was the visible ball top alone, which lies below the
   neck (23 noise-off dev sets: the true junction 3.5 mm above it in the median, 9 mm at the 95th
   percentile; heads 4-9 mm too low, little tilt, e.g. 27000/00020, 32000/00004). The corrected rule takes
   the tuft base from the filament points within `base_fallback_radius_m` of the axis (the florets just
   around the neck). Within 5 mm 3347 -> 3350 of 3367 heads; realistic dev sets 30000-34000 unchanged
   (658/680 true labels, 648/680 end to end). 8 mm gave the same, 10 mm 3350 / 657 / 647. The remaining
   low heads have a tuft base 7-14 mm above the visible top that `junction_clip_m` bounds; a wider
   upper clip (7 mm) gained 2 noise-off heads but lost one end to end.
9. Clean clouds (`clean_cloud`, `surface_noise_ratio`): two refinements help on noise-free clouds and hurt
   under depth noise, so the rule applies them only where the surfaces look clean (the local thickness /
   width ratio of 10-point neighbourhoods: 0.07-0.31 on the 920 noise-off dev clouds, 0.52-0.65 on the
   200 realistic ones; threshold 0.42). (a) Ball pieces of as few as `clean_join_min_points` points join
   by size (point 6): on clean clouds a sparse ball seen in small pieces is one ball, under noise such
   pieces are mostly stray points (joining them cost 3-15 of 680 realistic dev heads). (b) Where the
   neck is in view (closest filament and fruit-ball points at most `neck_contact_max_gap_m` apart), the
   view-shifted centre of their contact is the junction when it lies more than `neck_contact_gate_m`
   from the rule's point; on the 23 noise-off dev sets this contact estimate (true instances) has its
   centre 2.6 mm in front of the junction along the view ray (the shift) and, after the shift, 1.2 mm
   median error where the organs come within 3 mm; but under realistic noise its closest points are
   noise (realistic dev sets, true labels: beyond 5 mm on 67 of the 464 heads whose organs come within
   3 mm).
   Within 5 mm on the 23 noise-off dev sets: 3350 -> 3353 with (a), 3355 with (a) and (b) (a 3 mm gate:
   3355 but 18 fewer heads within 3 mm; 5 mm: 3353); realistic dev sets unchanged (658/680 true labels,
   648/680 end to end), as every realistic cloud is judged noisy.
10. A learned per-head correction (`pick_model`, `perception.pick_model`): on random cultivars the rule
   misses tilted heads seen from the side or from below, big heads with long bracts and heads whose
   tuft hides one side of the ball (dev set seed 41000, true labels: 90.97 % within 5 mm, tilted 30-60
   degrees 81.25 %; with the TRUE axis put into the rule only 77 % of the heads: the lopsided ball
   centre, not the axis, is the cause). Geometric head models were tried first and lost: the axis as
   the normal of the widest margin between the filament and fruit-ball points (72.9 % on the same heads,
   true instances, against 90.6 %), and its average with the neck axis (86.2 %). The shipped model
   (`make pick-model`) is a seed ensemble of 5 MLPs (two tanh layers of 256 units; their mean) on 84
   features of the head's points in the head frame (the rule's axis and the view direction: no pose of the
   head in the world; per organ statistics, covariances, a coarse occupancy histogram, the ball cap's lean);
   it predicts the true point's offset from the rule's, the true axis and the expected error; trained on
   five training sets of its own with y-mirrored copies (seeds 44000, 46000, 47000 and 49000 random
   cultivars, 800 plants each, 45000 potted plants; 12,718 heads), chosen on development sets
   only. Within 5 mm, true labels, the rule -> the earlier ridge model (71 features, seeds 44000 400
   plants and 45000) -> the MLP
   (`bench/pick_model_dev.py`, `docs/results/pick_model_dev.json`): seed 41000 90.97 -> 94.05 -> 96.71 %
   (tilted 30-60 degrees 81.25 -> 86.11 -> 93.75 %), seed 42000 89.89 -> 92.69 -> 96.13 % (tilted
   83.24 -> 88.44 -> 93.06 %), in-domain seed 30000 97.30 -> 99.32 -> 99.32 %, shifted-like seed 43000
   79.69 -> 85.94 -> 92.19 %, overcast-like seed 43500 85.71 -> 82.86 -> 85.71 % (35 heads); noise-off
   and fused clouds keep the rule (the model does not apply). Refitted (the same command) on the rule
   with steps 11 and 12, the rule -> the MLP: seed 41000 91.38 -> 96.30 % (tilted 82.64 -> 93.06 %),
   seed 42000 90.32 -> 96.34 % (tilted 83.24 -> 93.64 %), seed 30000 97.30 -> 99.32 %, shifted-like
   84.38 -> 93.75 %, overcast-like 94.29 -> 94.29 %. That one net -> the shipped ensemble of 5 nets on
   five training sets (two more random-cultivar seeds): seed 41000 96.30 -> 97.13 % (tilted 93.06 -> 95.14
   %), seed 42000 96.34 -> 96.99 % (tilted 93.64 -> 94.80 %), seed 30000 99.32 -> 100.00 %, shifted-like
   93.75 -> 93.75 %, overcast-like 94.29 -> 91.43 % (one head of 35). Refitted (the same command) on the
   rule with point 13's thinning: seed 41000 97.13 % (tilted 95.14 %), seed 42000 96.77 % (tilted 94.22 %),
   seed 30000 100.00 %, shifted-like 95.31 %, overcast-like 94.29 %. An MLP on the ridge's 600 training
   plants was no better than the ridge (93.6-94.6 % on seed 41000's matched heads, ridge 94.6 %: it fits its
   training heads to 99.8 %); it wins with more heads (800 + 200 plants: 95.9 %, 1600 + 200: 97.3 %,
   same measure), while the ridge does not gain from them (94.0 %). Earlier: Huber weights and training
   sets of other cameras (640x400 at 0.8-1.5 m, 1024x768 at 0.3-0.6 m) did not help the ridge.
   The expected error sets the confidence (`pick_model_error_scale_mm`).
11. Big heads (`min_head_separation_m`, `join_one_neck`): the florets of big heads (shifted-like and
   overcast-like dev sets, random cultivars) spread their tuft over 20-30 mm, and their fruit-ball points
   (ball and long reflexed bracts) span 60-110 mm. With 15 mm between "different" tuft bases and one
   head's ball at most `max_head_extent_m` long, such a head was split into two balls (`_split_merged_balls`
   or never joined, `_join_by_size`), each with part of the tuft: two picks with lopsided centres, one of
   them a false pick. Two heads' necks lie at least 44.8 mm apart (true picking points of the 1400 clouds
   of the pick-model training sets, seeds 44000-46000), so tuft bases under 35 mm apart now count as one
   head, and two ball clusters whose tufts share such a base join whatever their size. Rule alone, true
   labels, within 5 mm (`bench/rule_dev.py`, dev sets only): overcast-like seed 43500 85.71 -> 88.57 %
   (false picks 5 -> 1), shifted-like seed 43000 79.69 -> 84.38 % (false picks 8 -> 0, duplicate picks
   of one head 8 -> 0), random cultivars seed 41000 90.97 -> 91.38 %, seed 42000 89.89 -> 90.32 %
   (false picks 8 -> 4; seed 41000: 6 -> 3); potted 30000 (97.30 %), fused 30500 (95.40 %), dense 43100
   and surface 43150 (100 %) unchanged; 384 of the 404 dev clouds keep bit-identical picks. Either alone
   gains less: 35 mm without the one-neck join 79.69 % on the shifted-like set; the join with 15 mm
   81.25 % there, 85.71 % overcast-like. 50 mm scored higher (overcast-like 91.43 %, random cultivars
   91.58 %) but lies above the 44.8 mm measured minimum, so it was not taken.
12. A tuftless neighbour merged in (`ball_trim_radius_m`, `ball_trim_min_fraction`): at close range
   (overcast-like dev set, 0.35-0.5 m) the long bracts of neighbouring big heads touch, and the ball of a
   head whose tuft is hidden joins the next head's ball cluster (40-60 % of its points); the pick's
   centre moved 8 mm towards it. A ball cluster longer than `max_head_extent_m` with a tuft now keeps only
   the points within 40 mm of the tuft base (`perception.heads._trim_far_ball_points`) when a third or
   more of its points lie beyond (a neighbour's ball, not a fringe of bract tips). Rule alone, true
   labels, within 5 mm (`bench/rule_dev.py`), on top of point 11: overcast-like 88.57 -> 94.29 % (tilted
   30-60 degrees 80.0 -> 93.3 %); every other dev set unchanged (6 of 404 clouds change at all). Without
   the fraction gate (every long ball trimmed): overcast-like the same, shifted-like +1 head, random
   cultivars -3 heads (4.4-5.0 -> 5.0-5.6 mm: bract tips trimmed); 35 mm instead of 40: shifted-like
   84.38 -> 82.81 %.
   Points 11 and 12 end to end (PointSafNet, `bench/rule_dev.py --weights pointsafnet`, rule alone): shifted-
   like 64.06 -> 65.62 % (false picks 23 -> 7), overcast-like 77.14 -> 82.86 % (10 -> 1), random cultivars
   87.47 -> 87.27 % (one head; false picks 17 -> 9), potted 95.95 % and fused 90.80 % unchanged.
   Without a camera (true labels, `--no-view-point`, the view estimate): overcast-like 80.00 -> 94.29 %,
   shifted-like 73.44 -> 76.56 %, cultivars 88.09 -> 87.89 % (one head), 79.78 -> 80.43 %; potted, fused,
   dense, surface unchanged. With the shipped learned correction (point 10, fitted before points 11-12):
   overcast-like 82.86 -> 88.57 %, cultivars seed 42000 92.69 -> 93.33 %, the rest unchanged.
13. Dense clouds (`thin_below_spacing_m`, `thin_voxel_m`): a close or high-resolution camera (1280x720 at
   0.3-0.5 m) sees a head with 0.2-0.6 mm between its points, 4-10 times finer than the 0.5-1 m, 640x480
   clouds the rule and the learned correction were built on (median head-point spacing 0.8-3.9 mm on the
   random-cultivar dev set). Such a cloud's surfaces look noise-free to point 9, its mislabelled speckles
   become DBSCAN clusters of their own, and its point counts leave the correction's training range. When
   the head points' median nearest-neighbour spacing is below 0.7 mm, every label's points are first
   thinned to the centroids of 1.2 mm voxels (`perception.heads.thin_dense`).
   Within 5 mm with the shipped correction (`docs/results/thin_dense_dev_*.json`: `bench/rule_dev.py` with
   `--set 'pick_model="shipped"'`, against `--set thin_voxel_m=null`), on dev sets of random cultivars
   seen by a 1280x720 camera at 0.3-0.5 m (seeds 53100, 240 plants, and 53000, 80 plants) and the
   overcast-like set 43500: end to end (`--weights pointsafnet`, the PointSafNet it was chosen with) 84.83
   -> 87.68 % (false picks 38 -> 33), 83.64 -> 85.45 % (6 -> 4) and 91.43 % (1 -> 0); with the PointSafNet
   fine-tuned on more plants after it (the JSONs as regenerated) 85.78 -> 87.20 % (27 -> 21), 90.91 ->
   89.09 % (5 -> 4) and 91.43 -> 88.57 % (1 -> 1); true labels 90.05 -> 90.52 % (false picks 12 -> 7),
   90.91 % and 91.43 -> 94.29 %. The potted (30000), random-cultivar (41000) and shifted-like (43000) dev
   sets score the same. Measured with the correction fitted before the thinning, the scripted harvest of
   development bank 0 (`single_wrist`, whose wrist camera sees some heads from close by) cut the same 212
   of 219 heads with and without it. Tried and not taken (with the correction fitted before the
   thinning): 1.5 mm voxels (seed 53100 end to end 85.78 % against 88.63 % with 1.2 mm), and two more
   training sets for the correction, close (seed 51000, 600 plants, 1280x720 at 0.3-0.55 m) and far
   (52000, 848x480, 70 degrees, 0.9-1.5 m): +3 heads on seed 53100 and +1 on the overcast-like set, but
   -3 on a far dev set (53500, 848x480 at 1.0-1.5 m) and -2 / -1 on the random-cultivar sets 41000 /
   42000 (true labels, `bench/pick_model_dev.py --models`). With the refitted correction the harvest of
   bank 0 still cut 212 of 219 heads; with the fine-tuned PointSafNet 211
   (`docs/results/diagnosis_harvest_misses_bank0_single_wrist.json`).

Pure numpy + scipy; never imports mujoco. Class ids are those of `perception.labels`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from perception.geometry import (
    OBB,
    dbscan,
    fit_sphere,
    fit_spheres,
    oriented_bounding_box,
    surface_noise_ratio,
)
from perception.geometry import UP as _UP
from perception.geometry import quantile as _quantile
from perception.geometry import unit as _unit
from perception.heads import is_clean as _is_clean
from perception.heads import separate as _separate
from perception.heads import thin_dense_spacings
from perception.heads import validate_cloud as _validate
from perception.labels import FILAMENT, FRUIT_BALL
from perception.pick_model import load_pick_model
from perception.picking_types import REASONS, VARIANTS, PickingConfig, PickResult
from perception.view_free import estimate_view_direction, far_view_point

__all__ = [
    "OBB",
    "REASONS",
    "VARIANTS",
    "PickResult",
    "PickingConfig",
    "dbscan",
    "find_picking_points",
    "fit_sphere",
    "head_point_sets",
    "oriented_bounding_box",
    "pick_head",
    "surface_noise_ratio",
]

logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------------------------
# Geometry helpers


# ----------------------------------------------------------------------------------------------------------
# The rule for one head


def _confidence(n_fil: int, n_ball: int, obb: OBB, cfg: PickingConfig, fit_ok: bool) -> float:
    """0..1: point counts relative to the minima, ball size within the expected range, tuft base found."""
    counts = min(1.0, n_fil / (3.0 * cfg.min_filament_points)) * min(
        1.0, n_ball / (3.0 * cfg.min_fruit_ball_points)
    )
    lo, hi = cfg.expected_ball_size_m
    biggest = float(obb.extents[0])
    size = (
        1.0
        if lo <= biggest <= hi
        else max(0.0, 1.0 - abs(np.log(max(biggest, 1e-6) / np.clip(biggest, lo, hi))))
    )
    flat = float(obb.extents[-1] / max(obb.extents[0], 1e-12))  # a ball seen from one side is ~0.3..1
    shape = min(1.0, flat / 0.25)
    conf = (0.5 + 0.5 * counts) * size * (0.5 + 0.5 * shape) * (1.0 if fit_ok else 0.8)
    return float(np.clip(conf, 0.0, 1.0))


def pick_head(
    filament: np.ndarray,
    fruit_ball: np.ndarray,
    cfg: PickingConfig | None = None,
    view_point: np.ndarray | None = None,
    *,
    clean: bool | None = None,
) -> PickResult:
    """Apply the picking rule to the points of ONE head.

    Args:
        filament: (Nf, 3) float metres, the head's filament points (may be empty).
        fruit_ball: (Nb, 3) float metres, the head's fruit-ball points (may be empty).
        cfg: configuration; default `PickingConfig()` (the paper's rule).
        view_point: (3,) camera centre in the cloud's frame, metres, for a single-view cloud, or (C, 3) the
            centres of the C cameras of a fused cloud; used by the corrected rule only (module docstring,
            point 2).
        clean: the cloud is noise-free (corrected rule, module docstring point 9); None uses
            `cfg.clean_cloud` (None there counts as False: one head is too little to judge the noise).

    Returns:
        A `PickResult`; never raises on degenerate geometry and never holds NaN.

    Raises:
        ValueError: a `view_point` of another shape than (3,) or (C, 3), or not finite (a caller bug).
    """
    cfg = PickingConfig() if cfg is None else cfg
    return _pick_head(filament, fruit_ball, cfg, _as_view_point(view_point), clean, None)


def _pick_head(
    filament: np.ndarray,
    fruit_ball: np.ndarray,
    cfg: PickingConfig,
    view_point: np.ndarray | None,
    clean: bool | None,
    sphere: tuple[np.ndarray, float, float] | None,
) -> PickResult:
    """`pick_head` with a checked `view_point` and, where the corrected rule fits a sphere to the ball, that
    fit when the caller has it already (`_sphere_fits`; None: fit here)."""
    fil = np.asarray(filament, dtype=np.float64).reshape(-1, 3)
    ball = np.asarray(fruit_ball, dtype=np.float64).reshape(-1, 3)
    n_f, n_b = len(fil), len(ball)
    p1 = fil.mean(axis=0) if n_f else np.zeros(3)
    p2 = ball.mean(axis=0) if n_b else np.zeros(3)
    obb = oriented_bounding_box(ball, center=p2) if n_b else None

    view = "none" if view_point is None or cfg.variant == "paper" else "camera"

    def fail(reason: str, point: np.ndarray, axis: np.ndarray = _UP) -> PickResult:
        return PickResult(
            ok=False,
            point=np.asarray(point, dtype=np.float64).copy(),
            axis=np.asarray(axis, dtype=np.float64).copy(),
            obb=obb,
            n_filament=n_f,
            n_fruit_ball=n_b,
            confidence=0.0,
            reason=reason,
            filament_centroid=p1,
            fruit_ball_centroid=p2,
            variant=cfg.variant,
            ball_center=p2,
            view=view,
        )

    e_hat = _unit(p1 - p2) if n_f and n_b else None
    bad = _degenerate(n_f, n_b, p1, p2, e_hat, obb, cfg)
    if bad is not None:
        return fail(*bad)
    assert obb is not None and e_hat is not None
    clean = bool(cfg.clean_cloud if clean is None else clean)
    point, center, e_hat, fit_ok, expected = _rule_point(
        p1, p2, fil, ball, obb, e_hat, cfg, view_point, clean, sphere
    )
    if not (np.all(np.isfinite(point)) and np.all(np.isfinite(e_hat))):  # pragma: no cover - guarded above
        return fail("degenerate_obb", p2)
    confidence = _confidence(n_f, n_b, obb, cfg, fit_ok)
    if expected is not None:
        confidence = confidence**cfg.pick_model_confidence_power * (
            0.5 + 0.5 * math.exp(-expected / cfg.pick_model_error_scale_mm)
        )
    return PickResult(
        ok=True,
        point=point,
        axis=e_hat,
        obb=obb,
        n_filament=n_f,
        n_fruit_ball=n_b,
        confidence=confidence,
        reason=None,
        filament_centroid=p1,
        fruit_ball_centroid=p2,
        variant=cfg.variant,
        ball_center=center,
        expected_error_mm=expected,
        view=view,
    )


def _degenerate(
    n_f: int,
    n_b: int,
    p1: np.ndarray,
    p2: np.ndarray,
    e_hat: np.ndarray | None,
    obb: OBB | None,
    cfg: PickingConfig,
) -> tuple[str, np.ndarray, np.ndarray] | None:
    """Why a head of `n_f` filament and `n_b` ball points (centroids p1, p2, unit axis `e_hat` from p2 to
    p1 or None) gets no usable point: (reason, the best-guess point (3,), the axis (3,)); None when the
    rule applies."""
    if n_f == 0 and n_b == 0:
        return "no_head_points", np.zeros(3), _UP
    if n_b == 0:
        return "unpaired", p1, _UP
    if n_f == 0:
        return "unpaired", p2, _UP
    if n_f < cfg.min_filament_points or n_b < cfg.min_fruit_ball_points:
        return "too_few_points", p2, _UP
    if e_hat is None:
        return "degenerate_axis", p2, _UP
    if obb is None or not obb.min_edge >= cfg.min_obb_extent_m:
        return "degenerate_obb", p2, e_hat
    return None


def _rule_point(
    p1: np.ndarray,
    p2: np.ndarray,
    fil: np.ndarray,
    ball: np.ndarray,
    obb: OBB,
    e_hat: np.ndarray,
    cfg: PickingConfig,
    view_point: np.ndarray | None,
    clean: bool,
    sphere: tuple[np.ndarray, float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, float | None]:
    """The rule on a usable head: (point (3,), ball centre (3,), axis (3,), tuft base found, the learned
    model's expected error in mm or None); `e_hat` (3,) the unit axis P1 - P2; `sphere` the ball's sphere
    fit when computed already."""
    if cfg.variant == "paper":
        return p2 + 0.5 * obb.min_edge * e_hat, p2, e_hat, True, None
    point, center, e_hat, fit_ok = _corrected_point(p1, p2, fil, ball, e_hat, cfg, view_point, sphere)
    if clean and cfg.neck_contact_max_gap_m is not None:
        point = _neck_contact(fil, ball, point, view_point, cfg)
    expected = None
    if cfg.pick_model is not None and not clean and view_point is not None and view_point.ndim == 1:
        model = load_pick_model(cfg.pick_model)
        feats = model.features(fil, ball, point, e_hat, center, view_point)
        if feats is not None:
            point, e_hat, expected = model.correct(*feats, point, cfg.pick_model_max_shift_m)
    return point, center, e_hat, fit_ok, expected


def _corrected_point(
    p1: np.ndarray,
    p2: np.ndarray,
    fil: np.ndarray,
    ball: np.ndarray,
    e_hat: np.ndarray,
    cfg: PickingConfig,
    view_point: np.ndarray | None,
    sphere: tuple[np.ndarray, float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Corrected rule: view-debiased centroids, junction between ball top and tuft base along ê (`sphere`:
    the ball's sphere fit when computed already, `_sphere_fits`).

    Returns:
        (picking point (3,), ball centre used (3,), axis ê (3,), whether the tuft base was found).
    """
    q1, q2, axis = p1, p2, e_hat
    v, d, radius, shifted, fits = _ball_view(p2, ball, cfg, view_point)
    if v is not None:
        q2 = shifted
        q1 = p1 - cfg.view_bias_tuft * radius * v
        if fits:
            q2 = _refine_across_view(ball, q2, radius, d, cfg, sphere)
        new_axis = _unit(q1 - q2)
        if new_axis is None:
            q1, q2 = p1, p2
        else:
            axis = new_axis
    if cfg.axis_neck_radius_m is not None:
        axis = _neck_axis(fil, q2, axis, radius, v, cfg)
    top = _quantile((ball - q2) @ axis, cfg.top_quantile)
    below = -float(d @ axis) if d is not None else 0.0
    if cfg.hidden_top_correction and 0.0 < below <= cfg.hidden_top_max_s:
        # camera below the ball's equator: the highest visible ball point lies on the silhouette, not on top
        top += radius * (1.0 - float(np.sqrt(1.0 - below**2)))
    rel = fil - q2
    along = rel @ axis
    radial = np.linalg.norm(rel - np.outer(along, axis), axis=1)
    near = radial <= cfg.base_radius_m
    if int(near.sum()) < cfg.min_base_points and cfg.base_fallback_radius_m is not None:
        near = radial <= cfg.base_fallback_radius_m  # neck hidden: the florets just around it (point 8)
    found = int(near.sum()) >= cfg.min_base_points
    height = top
    if found:
        base = _quantile(along[near], cfg.base_quantile)
        height = 0.5 * (top + float(np.clip(base, top - cfg.junction_clip_m, top + cfg.junction_clip_m)))
    return q2 + height * axis, q2, axis, found


def _ball_view(
    p2: np.ndarray, ball: np.ndarray, cfg: PickingConfig, view_point: np.ndarray | None
) -> tuple[np.ndarray | None, np.ndarray | None, float, np.ndarray, bool]:
    """The view of a ball of (Nb, 3) points with centroid `p2` (3,): (the mean view vector v, d or the
    point-weighted mean of the directions to several cameras, None without a view; d the unit view
    direction of a single-view cloud or None; the ball radius R̂, metres; the centroid moved
    `view_bias_ball`·R̂ away along v (`p2` without a view); whether the sphere fit refines it)."""
    radius = cfg.view_ball_radius_m if cfg.view_ball_radius_m is not None else 0.011
    v = None if view_point is None else _view_vector(view_point, p2)
    if v is None:
        return None, None, radius, p2, False
    d = v if view_point is not None and view_point.ndim == 1 else None
    u = _unit(v)
    if cfg.view_ball_radius_m is None and u is not None:
        # median distance from the centre of a uniform disc of radius R is R / sqrt(2)
        rel = ball - p2
        across = rel - np.outer(rel @ u, u)
        radius = float(np.sqrt(2.0) * np.median(np.linalg.norm(across, axis=1)))
    fits = d is not None and cfg.ball_fit and len(ball) >= cfg.min_ball_fit_points
    return v, d, radius, p2 - cfg.view_bias_ball * radius * v, fits


def _sphere_fits(
    balls: list[np.ndarray], n_filament: list[int], cfg: PickingConfig, view_point: np.ndarray | None
) -> list[tuple[np.ndarray, float, float] | None]:
    """The sphere fit (`fit_sphere`'s (centre, radius, residual)) that the corrected rule makes of each
    head's (Nb, 3) ball points, or None where it makes none, all fitted at once (`fit_spheres`); heads
    with fewer than `min_filament_points` filament points (`n_filament`) or `min_fruit_ball_points` ball
    points get None (the rule does not reach the fit)."""
    out: list[tuple[np.ndarray, float, float] | None] = [None] * len(balls)
    if cfg.variant != "corrected" or view_point is None:
        return out
    todo, starts, radii = [], [], []
    for i, (bp, n_f) in enumerate(zip(balls, n_filament)):
        if len(bp) < cfg.min_fruit_ball_points or n_f < cfg.min_filament_points:
            continue
        _, _, radius, shifted, fits = _ball_view(bp.mean(axis=0), bp, cfg, view_point)
        if fits:
            todo.append(i)
            starts.append(shifted)
            radii.append(radius)
    fitted = fit_spheres(
        [balls[i] for i in todo], starts, radii, cfg.ball_fit_radius_weight, cfg.ball_fit_huber_m
    )
    for i, fit in zip(todo, fitted):
        out[i] = fit
    return out


def _neck_axis(
    fil: np.ndarray, q2: np.ndarray, axis: np.ndarray, radius: float, d: np.ndarray | None, cfg: PickingConfig
) -> np.ndarray:
    """Head axis from the ball centre `q2` to the filament points near the neck (within
    `axis_neck_radius_m` of `q2`), their centroid view-shifted by `axis_neck_view_bias`·R̂ along `d`.

    Returns the whole-tuft `axis` when fewer than `axis_neck_min_points` points are near the neck or the
    new axis would point away from the tuft (negative dot product with `axis`).
    """
    near = np.linalg.norm(fil - q2, axis=1) <= cfg.axis_neck_radius_m
    if int(near.sum()) < cfg.axis_neck_min_points:
        return axis
    c = fil[near].mean(axis=0)
    if d is not None:
        c = c - cfg.axis_neck_view_bias * radius * d
    new = _unit(c - q2)
    return axis if new is None or new @ axis <= 0.0 else new


def _as_view_point(view_point: np.ndarray | None) -> np.ndarray | None:
    """`view_point` as float64 (3,) for one camera (a (1, 3) row included) or (C, 3) for C fused cameras.

    Raises:
        ValueError: another shape, or non-finite values.
    """
    if view_point is None:
        return None
    vp = np.asarray(view_point, dtype=np.float64)
    vp = vp[0] if vp.shape == (1, 3) else vp
    if (vp.shape != (3,) and (vp.ndim != 2 or vp.shape[1] != 3)) or not np.all(np.isfinite(vp)):
        raise ValueError(
            "view_point must be a finite (3,) camera position or (C, 3) positions of the cameras "
            f"fused into the cloud, got {view_point!r}"
        )
    return vp


def _view_vector(view_point: np.ndarray, p: np.ndarray) -> np.ndarray | None:
    """The view direction from `p` to a camera at `view_point` (3,), or for the cameras of a fused cloud
    ((C, 3)) the mean of their unit directions weighted by 1 / distance² (each camera's share of the points
    of a small object): the direction of the fused view bias, of length <= 1. None when degenerate."""
    if view_point.ndim == 1:
        return _unit(view_point - p)
    rel = view_point - p
    dist = np.linalg.norm(rel, axis=1)
    ok = dist > 1e-9
    if not ok.any():
        return None
    w = 1.0 / dist[ok] ** 2
    v = (rel[ok] / dist[ok, None] * w[:, None]).sum(axis=0) / w.sum()
    return v if np.all(np.isfinite(v)) else None


def _neck_contact(
    fil: np.ndarray, ball: np.ndarray, point: np.ndarray, view_point: np.ndarray | None, cfg: PickingConfig
) -> np.ndarray:
    """Clean clouds: `point`, or the view-shifted centre of the filament / fruit-ball contact where the neck
    is in view and the two disagree (module docstring, point 9)."""
    d_fil, _ = cKDTree(ball).query(fil, k=1)
    gap = float(d_fil.min())
    if gap > cfg.neck_contact_max_gap_m:
        return point
    d_ball, _ = cKDTree(fil).query(ball, k=1)
    band = cfg.neck_contact_band_m
    contact = np.vstack([fil[d_fil <= gap + band], ball[d_ball <= float(d_ball.min()) + band]]).mean(axis=0)
    if view_point is not None:
        v = _view_vector(view_point, contact)
        if v is not None:
            contact = contact - cfg.neck_contact_view_bias_m * v
    if np.linalg.norm(contact - point) <= cfg.neck_contact_gate_m:
        return point
    return contact


def _refine_across_view(
    ball: np.ndarray,
    q2: np.ndarray,
    radius: float,
    d: np.ndarray,
    cfg: PickingConfig,
    sphere: tuple[np.ndarray, float, float] | None = None,
) -> np.ndarray:
    """The view-shifted ball centre `q2` with its components across the view direction `d` from a fit
    (`sphere`: `fit_sphere(ball, q2, radius, ...)` when computed already).

    Returns `q2` unchanged when the sphere fit is poor (median residual above `ball_fit_max_residual_m`)
    or moves the centre more than `ball_fit_max_shift_m`.
    """
    if sphere is None:
        sphere = fit_sphere(ball, q2, radius, cfg.ball_fit_radius_weight, cfg.ball_fit_huber_m)
    c, _, resid = sphere
    delta = c - q2
    if not resid <= cfg.ball_fit_max_residual_m or not np.linalg.norm(delta) <= cfg.ball_fit_max_shift_m:
        return q2
    return q2 + delta - (delta @ d) * d


# ----------------------------------------------------------------------------------------------------------
# Whole cloud


def find_picking_points(
    points: np.ndarray,
    labels: np.ndarray,
    cfg: PickingConfig | None = None,
    view_point: np.ndarray | None = None,
) -> list[PickResult]:
    """Picking points of every flower head in a labelled cloud.

    Args:
        points: (M, 3) or (M, 6) float, xyz metres first (world or camera frame: the output is in the same
            frame); non-finite rows are ignored.
        labels: (M,) integer class ids (0 filament, 1 fruit_ball, 2 leaf, 3 stem; anything else is ignored).
        cfg: configuration; default `PickingConfig()` (the paper's rule).
        view_point: (3,) camera centre in the cloud's frame, metres, when the cloud is ONE camera's view,
            or (C, 3) the centres of the C cameras fused into it; the corrected rule then removes the view
            bias of the centroids (module docstring, point 2; ignored by the paper rule).

    Returns:
        One `PickResult` per fruit-ball cluster (its paired filament points, if any) plus one per filament
        tuft that touches no ball, usable heads first (by decreasing confidence). When the cloud holds no head
        at all, a single not-ok result whose `reason` says why ("empty_cloud", "no_head_points",
        "no_filament", "no_fruit_ball", "too_few_points").

    Raises:
        ValueError: wrong array shapes or dtypes (caller bugs).
    """
    cfg = PickingConfig() if cfg is None else cfg
    if not isinstance(cfg, PickingConfig):
        raise ValueError(f"cfg must be a PickingConfig or None, got {type(cfg).__name__}")
    xyz, lab = _validate(points, labels)
    xyz, lab, spacings = thin_dense_spacings(xyz, lab, cfg, (FILAMENT, FRUIT_BALL))
    view_point = _as_view_point(view_point)
    zero = np.zeros(3)

    def nothing(reason: str, point: np.ndarray = zero, n_f: int = 0, n_b: int = 0) -> list[PickResult]:
        return [PickResult(False, point.copy(), _UP.copy(), None, n_f, n_b, 0.0, reason, variant=cfg.variant)]

    if len(xyz) == 0:
        return nothing("empty_cloud")
    fil = xyz[lab == FILAMENT]
    ball = xyz[lab == FRUIT_BALL]
    if len(fil) == 0 and len(ball) == 0:
        return nothing("no_head_points")
    if len(fil) == 0 and len(ball) < cfg.min_fruit_ball_points:
        return nothing("no_filament", ball.mean(axis=0), 0, len(ball))
    if len(ball) == 0 and len(fil) < cfg.min_filament_points:
        return nothing("no_fruit_ball", fil.mean(axis=0), len(fil), 0)

    clean = _is_clean(xyz, cfg)
    fil_lab, owner, ball_lab = _separate(fil, ball, cfg, clean, spacings)
    n_balls = int(ball_lab.max()) + 1 if (ball_lab >= 0).any() else 0
    view, agreement = ("none" if view_point is None else "camera"), 1.0
    balls = [ball[ball_lab == b] for b in range(n_balls)]
    if view_point is None and cfg.variant == "corrected" and cfg.view_free:
        estimate = estimate_view_direction(balls)
        if estimate is not None:
            view_point, view, agreement = far_view_point(xyz, estimate), "estimated", estimate.agreement
            view_point = _as_view_point(view_point)

    tufts = [fil[owner == b] for b in range(n_balls)]
    spheres = _sphere_fits(balls, [len(t) for t in tufts], cfg, view_point)
    results: list[PickResult] = []
    for b in range(n_balls):
        res = _pick_head(tufts[b], balls[b], cfg, view_point, clean, spheres[b])
        if view == "estimated":  # `pick_head` says "camera" for any view point it is given
            res = replace(res, view=view, confidence=res.confidence * agreement if res.ok else 0.0)
        if res.reason == "unpaired" and len(fil) == 0:
            res = _with_reason(res, "no_filament")
        results.append(res)
    orphan = (owner < 0) & (fil_lab >= 0)
    for t in np.unique(fil_lab[orphan]):
        tuft = fil[orphan & (fil_lab == t)]
        if len(tuft) < cfg.min_filament_points:
            continue  # stray filament-labelled points: not a head
        res = pick_head(tuft, np.zeros((0, 3)), cfg)
        results.append(_with_reason(res, "no_fruit_ball" if len(ball) == 0 else "unpaired"))
    # drop ball clusters far below the minimum that have no tuft (stray mislabelled points)
    results = [r for r in results if r.ok or r.n_filament > 0 or r.n_fruit_ball >= cfg.min_fruit_ball_points]
    if not results:
        return nothing("too_few_points", zero, len(fil), len(ball))
    results.sort(key=lambda r: (not r.ok, -r.confidence))
    return results


def head_point_sets(
    points: np.ndarray, labels: np.ndarray, cfg: PickingConfig | None = None
) -> tuple[list[tuple[np.ndarray, np.ndarray]], bool]:
    """The (filament (Nf, 3), fruit-ball (Nb, 3)) points, metres, of every fruit-ball cluster that
    `find_picking_points` runs the rule on (same separation, same order), and whether the cloud counts as
    clean; for fitting models of single heads (`perception.fit_pick_model`).

    Args:
        points: (M, 3) or (M, 6) float, xyz metres first; labels: (M,) integer class ids.
        cfg: configuration; default `PickingConfig()`.
    """
    cfg = PickingConfig() if cfg is None else cfg
    xyz, lab = _validate(points, labels)
    xyz, lab, spacings = thin_dense_spacings(xyz, lab, cfg, (FILAMENT, FRUIT_BALL))
    fil, ball = xyz[lab == FILAMENT], xyz[lab == FRUIT_BALL]
    if len(fil) == 0 or len(ball) == 0:
        return [], False
    clean = _is_clean(xyz, cfg)
    _, owner, ball_lab = _separate(fil, ball, cfg, clean, spacings)
    n = int(ball_lab.max()) + 1 if (ball_lab >= 0).any() else 0
    return [(fil[owner == b], ball[ball_lab == b]) for b in range(n)], clean


def _with_reason(res: PickResult, reason: str) -> PickResult:
    return replace(res, reason=reason)
