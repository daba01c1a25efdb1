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
   true instances, against 90.6 %), and its average with the neck axis (86.2 %). A ridge regression on
   71 features of the head's points in the head frame (the rule's axis and the view direction: no pose
   of the head in the world) predicts the true point's offset from the rule's, the true axis and the
   expected error; trained on two training sets of its own (`make pick-model`; seeds 44000 random
   cultivars and 45000 potted plants, 2150 heads), chosen on development sets only. Within 5 mm, true
   labels, without -> with the model (`bench/pick_model_dev.py`): seed 41000 90.97 -> 94.05 % (tilted
   30-60 degrees 81.25 -> 86.11 %), seed 42000 89.89 -> 92.69 %, in-domain seed 30000 95.77 -> 98.94 %,
   shifted-like seed 43000 79.69 -> 85.94 %, overcast-like seed 43500 85.71 -> 82.86 % (35 heads: one
   head less); noise-off and fused clouds keep the rule (the model does not apply). A 2-layer MLP on the
   same features was no better (94.3 / 93.6 / 97.5 % on the first three, true instances), nor Huber
   weights, nor adding training sets of other cameras (640x400 at 0.8-1.5 m, 1024x768 at 0.3-0.6 m).
   The expected error sets the confidence (`pick_model_error_scale_mm`).

Pure numpy + scipy; never imports mujoco. Class ids are those of `perception.labels`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree

from perception.geometry import fit_sphere
from perception.geometry import median as _median
from perception.geometry import quantile as _quantile
from perception.geometry import unit as _unit
from perception.labels import FILAMENT, FRUIT_BALL
from perception.pick_model import head_features, load_pick_model
from perception.validate import check_choice, check_extent, check_flag, check_number
from perception.view_free import estimate_view_direction, far_view_point

__all__ = [
    "OBB",
    "REASONS",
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

Variant = Literal["paper", "corrected"]
VARIANTS: tuple[str, ...] = ("paper", "corrected")

REASONS: dict[str, str] = {
    "empty_cloud": "the cloud has no (finite) points",
    "no_head_points": "no point is labelled filament or fruit ball",
    "no_filament": "no filament points in the cloud",
    "no_fruit_ball": "no fruit-ball points in the cloud",
    "unpaired": "a filament tuft touches no fruit ball, or a fruit ball no tuft",
    "too_few_points": "fewer filament or fruit-ball points than the configured minimum",
    "degenerate_obb": "the fruit-ball points are (nearly) coplanar or collinear: the OBB has a zero edge",
    "degenerate_axis": "filament and fruit-ball centroids coincide: no direction ê",
}
"""Every value `PickResult.reason` can take (besides None for a usable point), with its meaning."""

_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class PickingConfig:
    """Configuration of `find_picking_points`.

    Attributes:
        cluster_eps_m: DBSCAN neighbourhood radius, metres (0.0005..0.1). Widened automatically to
            `eps_spacing_factor` × the median nearest-neighbour spacing of the organ's points (sparse clouds).
        eps_spacing_factor: see `cluster_eps_m` (1..20).
        cluster_min_points: DBSCAN core-point threshold, neighbours within eps including the point (1..1000).
        max_pair_gap_m: a filament cluster pairs with a fruit-ball cluster when their closest points are at
            most this far apart, metres (0..0.2).
        merge_gap_m: fruit-ball fragments (and DBSCAN-noise ball points) paired with no tuft join the nearest
            ball that has one when at most this far from it, metres (0..0.1; 0 disables).
        min_filament_points: fewest filament points for a usable head (1..100_000).
        min_fruit_ball_points: fewest fruit-ball points for a usable head (4..100_000).
        min_obb_extent_m: a fruit-ball OBB with a shorter edge than this is degenerate, metres (0..0.05).
        variant: "paper" (the published rule, default) or "corrected" (see the module docstring).
        top_quantile: corrected rule: quantile (0.5..1) of the ball points' projections on ê taken as the top
            of the ball (1 = the highest point; slightly less is robust to depth noise).
        base_quantile: corrected rule: quantile (0..0.5) of the near-axis filament projections on ê taken as
            the base of the tuft.
        base_radius_m: corrected rule: filament points within this distance of the head axis form the tuft
            base, metres (0.001..0.05).
        min_base_points: corrected rule: fewest near-axis filament points to use the tuft base; with fewer,
            the junction is the top of the ball alone (1..10_000).
        base_fallback_radius_m: corrected rule: with fewer than `min_base_points` filament points within
            `base_radius_m` of the axis, those within this distance form the tuft base instead (module
            docstring, point 8), metres (0.001..0.05, at least `base_radius_m`), or None for the top of
            the ball alone.
        view_bias_ball: corrected rule with a view point: P2 is moved this many estimated ball radii away
            from the camera (0..2; 2/3 = the visible half of a sphere sampled uniformly per pixel).
        view_bias_tuft: the same for P1, in ball radii (0..2; 0.3 fitted on rendered clouds of plants).
        view_ball_radius_m: corrected rule with a view point: the ball radius R̂ of the view correction,
            metres (0.003..0.05), or None to estimate it per head from the spread of the ball points across
            the viewing direction (less robust: occluded balls look small, bracts make them look big).
            0.011 fitted on rendered clouds (the involucre is 19.5-29 mm wide).
        expected_ball_size_m: (min, max) plausible fruit-ball diameter/height, metres, used by the
            confidence (0 < min < max <= 0.2).
        ball_fit: corrected rule with a view point: refine the ball centre across the view by a sphere fit
            (see the module docstring, point 3); False keeps the view-shifted centroid.
        ball_fit_huber_m: Huber threshold of the sphere fit's radial residuals, metres (0.0002..0.01);
            bract points farther off the sphere are down-weighted.
        ball_fit_radius_weight: strength of the prior pulling the fitted radius to R̂, per point, relative to
            one residual (0..100; 0 = free radius, unstable on a small cap of the ball).
        ball_fit_max_residual_m: the fit is used only when the median absolute residual of the ball points
            is at most this, metres (0.0001..0.01).
        ball_fit_max_shift_m: a fit whose centre moves farther than this from the view-shifted centroid is
            rejected, metres (0.001..0.05).
        min_ball_fit_points: fewest ball points for the sphere fit (4..10_000).
        split_merged_balls: corrected rule: a fruit-ball cluster paired with tufts of several heads (balls of
            neighbouring heads touching, one DBSCAN cluster) is split among them (see `_split_merged_balls`);
            the paper variant keeps the plain head separation so that its numbers stay comparable.
        min_head_separation_m: tufts paired with one ball whose bases are farther apart than this belong to
            different heads, metres (0.005..0.1; a ball is 19.5-29 mm wide).
        min_ball_separation_m: a split is kept only when the centroids of the ball parts are at least this
            far apart, metres (0.005..0.1): two halves of ONE ball (a drooping floret cluster touching the
            ball side looks like a second tuft) lie about a radius apart, two touching balls a diameter.
            0.022: on 1719 heads (seeds 8000-13000, 21000-27000) the only splits with parts 20-22 mm apart
            were of one ball seen in two pieces (one miss, two false picks at 0.020).
        join_ball_pieces: corrected rule: fruit-ball clusters sharing one tuft base, at most `merge_gap_m`
            apart and together no larger than `expected_ball_size_m[1]` are pieces of one ball and join
            (see `_join_ball_pieces`); then pieces whose union fits in one head's ball join
            (`max_head_extent_m`, `_join_by_size`).
        hidden_top_correction: corrected rule with a view point: when the camera sees the head from below
            its equator (view direction d with d·ê = -s < 0), the highest visible ball point lies on the
            silhouette, R̂·(1 - sqrt(1 - s²)) below the top of the ball; add that back (module docstring,
            point 5). False keeps the visible top.
        hidden_top_max_s: the correction applies only for s up to this (0..1): a camera nearly on the head
            axis lies outside the rig's geometry (s <= 0.8 on rendered plants), where the deficit grows
            steeply to R̂ and a fused or multi-view cloud would be pushed a radius too high.
        junction_clip_m: corrected rule: the tuft base enters the junction height only within this distance
            of the ball top along ê, metres (0..0.05; bounds the damage of a drooping tuft).
        max_head_extent_m: corrected rule: ball clusters (and noise pieces) whose union has a longest OBB
            edge up to this are one head's ball and join (with `join_ball_pieces`); a ball cluster up to
            this long is not split among tufts (`split_merged_balls`), metres (0.02..0.2; module
            docstring, point 6: one head's ball points span <= 55 mm, two heads' >= 61.7 mm on our
            plants; lower it for touching heads).
        axis_neck_radius_m: corrected rule: the head axis ê points from the ball centre to the (view-shifted)
            centroid of the filament points within this distance of the ball centre, the florets' bases at
            the neck, instead of the whole tuft's (module docstring, point 7), metres (0.005..0.1; a ball
            radius is 10-14.5 mm), or None for the whole tuft.
        axis_neck_min_points: with fewer filament points near the neck than this, ê stays the whole tuft's
            (1..100_000).
        axis_neck_view_bias: with a view point, the near-neck centroid is moved this many ball radii R̂
            away from the camera, like P1 (`view_bias_tuft`) (0..2).
        clean_cloud: corrected rule: True for a noise-free cloud (rendered without depth noise, or a clean
            reconstruction), whose fine detail the rule may trust (module docstring, point 9); False never;
            None (default) decides per cloud from `surface_noise_ratio` (`find_picking_points` only;
            `pick_head` takes `clean=`).
        clean_noise_ratio: a cloud whose `surface_noise_ratio` is at most this is clean (0.01..1; 0.07-0.31
            noise-free, 0.52-0.65 with realistic depth noise on our dev clouds).
        clean_join_min_points: clean clouds: fewest points of a ball piece that may join another by size
            (`_join_by_size`; 1..100_000; noisy clouds use `min_fruit_ball_points`).
        neck_contact_max_gap_m: clean clouds: when the closest filament and fruit-ball points of a head are
            at most this far apart (the neck is in view), the centre of their contact is a second estimate
            of the junction, metres (0.0005..0.02), or None to skip it.
        neck_contact_band_m: the contact = the filament and fruit-ball points within this distance of the
            smallest gap between the two organs, metres (0..0.01).
        neck_contact_view_bias_m: with a view point, the contact centre is moved this far away from the
            camera (only the camera side of the neck is seen), metres (0..0.01; 2.6 mm measured).
        neck_contact_gate_m: the contact replaces the rule's point only when the two are farther apart than
            this, metres (0..0.05; where they agree the rule's point is the more precise one).
        pick_model: corrected rule, single-view cloud with a camera centre, not clean: the learned per-head
            correction of the point, the axis and the confidence (module docstring, point 10;
            `perception.pick_model`): "shipped" (`assets/weights/pick_model.json`), the path of a model
            JSON (`python -m safflower_cli.fit_pick_model`), or None (default: the geometric rule alone; off
            until its held-out figures are measured).
        pick_model_max_shift_m: the learned correction moves the point at most this far, metres (0..0.05).
        pick_model_error_scale_mm: with the model, the confidence is c^p·(0.5 + 0.5·exp(-e / this)), c the
            geometric confidence, p `pick_model_confidence_power`, e the model's expected error of the pick
            in mm (0.1..100). At least 0.5·c^p, so >= 0.35 wherever c >= 0.25 (p = 0.25); the least
            confident 10 % of the picks hold 16 of 32 misses on dev seed 41000 and 19 of 39 on seed 42000
            (true labels; c alone: 5 of 47, 12 of 52; `bench/pick_model_dev.py`).
        pick_model_confidence_power: p above (0..1; 1 = c as it is, smaller lets the expected error rank).
        view_free: corrected rule, no view point given: estimate the direction towards the camera from the
            heads' fruit-ball caps (`perception.view_free`) and correct as for a camera far along it; each
            such pick says so (`PickResult.view`) and its confidence is scaled by the heads' agreement. The
            estimate is refused (no view correction) on clouds that show the balls from all sides.
    """

    cluster_eps_m: float = 0.006
    eps_spacing_factor: float = 3.0
    cluster_min_points: int = 4
    max_pair_gap_m: float = 0.03
    merge_gap_m: float = 0.012
    min_filament_points: int = 10
    min_fruit_ball_points: int = 10
    min_obb_extent_m: float = 0.0005
    variant: Variant = "paper"
    top_quantile: float = 0.99
    base_quantile: float = 0.03
    base_radius_m: float = 0.006
    min_base_points: int = 5
    base_fallback_radius_m: float | None = 0.009
    view_bias_ball: float = 2.0 / 3.0
    view_bias_tuft: float = 0.3
    view_ball_radius_m: float | None = 0.011
    expected_ball_size_m: tuple[float, float] = (0.010, 0.045)
    ball_fit: bool = True
    ball_fit_huber_m: float = 0.002
    ball_fit_radius_weight: float = 1.0
    ball_fit_max_residual_m: float = 0.002
    ball_fit_max_shift_m: float = 0.015
    min_ball_fit_points: int = 8
    split_merged_balls: bool = True
    min_head_separation_m: float = 0.015
    min_ball_separation_m: float = 0.022
    join_ball_pieces: bool = True
    hidden_top_correction: bool = True
    hidden_top_max_s: float = 0.85
    junction_clip_m: float = 0.005
    max_head_extent_m: float = 0.058
    axis_neck_radius_m: float | None = 0.020
    axis_neck_min_points: int = 20
    axis_neck_view_bias: float = 0.3
    clean_cloud: bool | None = None
    clean_noise_ratio: float = 0.42
    clean_join_min_points: int = 2
    neck_contact_max_gap_m: float | None = 0.003
    neck_contact_band_m: float = 0.001
    neck_contact_view_bias_m: float = 0.0026
    neck_contact_gate_m: float = 0.004
    pick_model: str | None = None
    pick_model_max_shift_m: float = 0.015
    pick_model_error_scale_mm: float = 2.0
    pick_model_confidence_power: float = 0.25
    view_free: bool = True

    def __post_init__(self) -> None:
        check_number("PickingConfig", "cluster_eps_m", self.cluster_eps_m, 0.0005, 0.1)
        check_number("PickingConfig", "eps_spacing_factor", self.eps_spacing_factor, 1.0, 20.0)
        check_number("PickingConfig", "cluster_min_points", self.cluster_min_points, 1, 1000, integer=True)
        check_number("PickingConfig", "max_pair_gap_m", self.max_pair_gap_m, 0.0, 0.2)
        check_number("PickingConfig", "merge_gap_m", self.merge_gap_m, 0.0, 0.1)
        check_number(
            "PickingConfig", "min_filament_points", self.min_filament_points, 1, 100_000, integer=True
        )
        check_number(
            "PickingConfig", "min_fruit_ball_points", self.min_fruit_ball_points, 4, 100_000, integer=True
        )
        check_number("PickingConfig", "min_obb_extent_m", self.min_obb_extent_m, 0.0, 0.05)
        check_number("PickingConfig", "top_quantile", self.top_quantile, 0.5, 1.0)
        check_number("PickingConfig", "base_quantile", self.base_quantile, 0.0, 0.5)
        check_number("PickingConfig", "base_radius_m", self.base_radius_m, 0.001, 0.05)
        check_number("PickingConfig", "min_base_points", self.min_base_points, 1, 10_000, integer=True)
        if self.base_fallback_radius_m is not None:
            check_number(
                "PickingConfig",
                "base_fallback_radius_m",
                self.base_fallback_radius_m,
                self.base_radius_m,
                0.05,
            )
        check_number("PickingConfig", "view_bias_ball", self.view_bias_ball, 0.0, 2.0)
        check_number("PickingConfig", "view_bias_tuft", self.view_bias_tuft, 0.0, 2.0)
        if self.view_ball_radius_m is not None:
            check_number("PickingConfig", "view_ball_radius_m", self.view_ball_radius_m, 0.003, 0.05)
        check_flag("PickingConfig", "ball_fit", self.ball_fit)
        check_flag("PickingConfig", "view_free", self.view_free)
        check_number("PickingConfig", "ball_fit_huber_m", self.ball_fit_huber_m, 0.0002, 0.01)
        check_number("PickingConfig", "ball_fit_radius_weight", self.ball_fit_radius_weight, 0.0, 100.0)
        check_number("PickingConfig", "ball_fit_max_residual_m", self.ball_fit_max_residual_m, 0.0001, 0.01)
        check_number("PickingConfig", "ball_fit_max_shift_m", self.ball_fit_max_shift_m, 0.001, 0.05)
        check_number(
            "PickingConfig", "min_ball_fit_points", self.min_ball_fit_points, 4, 10_000, integer=True
        )
        check_flag("PickingConfig", "split_merged_balls", self.split_merged_balls)
        check_number("PickingConfig", "min_head_separation_m", self.min_head_separation_m, 0.005, 0.1)
        check_number("PickingConfig", "min_ball_separation_m", self.min_ball_separation_m, 0.005, 0.1)
        check_flag("PickingConfig", "join_ball_pieces", self.join_ball_pieces)
        check_flag("PickingConfig", "hidden_top_correction", self.hidden_top_correction)
        check_number("PickingConfig", "hidden_top_max_s", self.hidden_top_max_s, 0.0, 1.0)
        check_number("PickingConfig", "junction_clip_m", self.junction_clip_m, 0.0, 0.05)
        check_number("PickingConfig", "max_head_extent_m", self.max_head_extent_m, 0.02, 0.2)
        if self.axis_neck_radius_m is not None:
            check_number("PickingConfig", "axis_neck_radius_m", self.axis_neck_radius_m, 0.005, 0.1)
        check_number(
            "PickingConfig", "axis_neck_min_points", self.axis_neck_min_points, 1, 100_000, integer=True
        )
        check_number("PickingConfig", "axis_neck_view_bias", self.axis_neck_view_bias, 0.0, 2.0)
        check_flag("PickingConfig", "clean_cloud", self.clean_cloud, allow_none=True)
        check_number("PickingConfig", "clean_noise_ratio", self.clean_noise_ratio, 0.01, 1.0)
        check_number(
            "PickingConfig", "clean_join_min_points", self.clean_join_min_points, 1, 100_000, integer=True
        )
        if self.neck_contact_max_gap_m is not None:
            check_number("PickingConfig", "neck_contact_max_gap_m", self.neck_contact_max_gap_m, 0.0005, 0.02)
        check_number("PickingConfig", "neck_contact_band_m", self.neck_contact_band_m, 0.0, 0.01)
        check_number("PickingConfig", "neck_contact_view_bias_m", self.neck_contact_view_bias_m, 0.0, 0.01)
        check_number("PickingConfig", "neck_contact_gate_m", self.neck_contact_gate_m, 0.0, 0.05)
        if self.pick_model is not None and not (isinstance(self.pick_model, str) and self.pick_model):
            raise ValueError(
                f"PickingConfig.pick_model={self.pick_model!r} is invalid; valid values: 'shipped', the path "
                "of a model JSON, None"
            )
        check_number("PickingConfig", "pick_model_max_shift_m", self.pick_model_max_shift_m, 0.0, 0.05)
        check_number("PickingConfig", "pick_model_error_scale_mm", self.pick_model_error_scale_mm, 0.1, 100.0)
        check_number(
            "PickingConfig", "pick_model_confidence_power", self.pick_model_confidence_power, 0.0, 1.0
        )
        check_choice("PickingConfig", "variant", self.variant, VARIANTS)
        size = self.expected_ball_size_m
        if (
            not isinstance(size, tuple)
            or len(size) != 2
            or not all(isinstance(s, (int, float)) and np.isfinite(s) for s in size)
            or not 0.0 < size[0] < size[1] <= 0.2
        ):
            raise ValueError(
                f"PickingConfig.expected_ball_size_m must be a tuple (min, max) with 0 < min < max <= 0.2 m, "
                f"got {size!r}"
            )


@dataclass(frozen=True)
class OBB:
    """An oriented bounding box.

    Attributes:
        center: (3,) float64 metres, the box centre.
        axes: (3, 3) float64, rows are the unit box axes, longest extent first (PCA major, medium, minor).
        extents: (3,) float64 metres, full edge lengths along `axes`, descending.
    """

    center: np.ndarray
    axes: np.ndarray
    extents: np.ndarray

    @property
    def min_edge(self) -> float:
        """L_min, the shortest edge, metres."""
        return float(self.extents[-1])

    def corners(self) -> np.ndarray:
        """(8, 3) float64 corner positions, metres (bit i of the corner index = sign along axis i)."""
        signs = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=np.float64) * 2.0 - 1.0
        return self.center + (signs * (0.5 * self.extents)) @ self.axes


@dataclass(frozen=True)
class PickResult:
    """The picking point of one flower head (or why there is none).

    Attributes:
        ok: True when `point` is a usable picking point.
        point: (3,) float64 metres, the picking point (when not ok: the best available guess, e.g. the
            fruit-ball or filament centroid, never NaN).
        axis: (3,) float64 unit approach axis ê, from the fruit ball towards the filaments (+z when unknown).
        obb: the fruit-ball OBB, or None when there are no fruit-ball points.
        n_filament: filament points assigned to this head.
        n_fruit_ball: fruit-ball points assigned to this head.
        confidence: 0..1, from the point counts and the shape sanity of the ball (0 when not ok).
        reason: None when ok, else a key of `REASONS`.
        filament_centroid: (3,) float64 metres, P1 (NaN-free; zeros when there are no filament points).
        fruit_ball_centroid: (3,) float64 metres, P2 (zeros when there are no fruit-ball points).
        variant: "paper" or "corrected", the rule that produced `point`.
        ball_center: (3,) float64 metres, the ball centre the point was built from (P2 for the paper rule and
            for the corrected rule without a view point; P2 moved away from the camera with one).
        expected_error_mm: the learned model's expected distance of `point` from the true picking point, mm
            (`PickingConfig.pick_model`), or None where the model did not apply.
        view: where the rule's view direction came from: "camera" (a view point was given), "estimated"
            (from the heads' fruit-ball caps, `PickingConfig.view_free`) or "none" (no view correction).
    """

    ok: bool
    point: np.ndarray
    axis: np.ndarray
    obb: OBB | None
    n_filament: int
    n_fruit_ball: int
    confidence: float
    reason: str | None
    filament_centroid: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fruit_ball_centroid: np.ndarray = field(default_factory=lambda: np.zeros(3))
    variant: str = "paper"
    ball_center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    expected_error_mm: float | None = None
    view: str = "none"


# ----------------------------------------------------------------------------------------------------------
# Geometry helpers


def oriented_bounding_box(points: np.ndarray, center: np.ndarray | None = None) -> OBB:
    """The paper's OBB: convex hull of `points`, PCA of the hull vertices, extents along the PCA axes.

    Falls back to PCA of all points when the hull cannot be built (fewer than 4 points, coplanar or
    collinear points); then the box has (near-)zero edges, which the caller treats as degenerate.

    Args:
        points: (N, 3) float metres, N >= 1, finite.
        center: (3,) origin of the PCA (the paper takes the point centroid); default the point centroid.

    Returns:
        The box; `axes` rows sorted by decreasing extent.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        raise ValueError("oriented_bounding_box needs at least one point")
    origin = pts.mean(axis=0) if center is None else np.asarray(center, dtype=np.float64)
    verts = pts
    if len(pts) >= 4:
        try:
            verts = pts[ConvexHull(pts).vertices]
        except (QhullError, ValueError):
            verts = pts  # coplanar / collinear: PCA on all points
    rel = verts - origin
    if len(verts) >= 2:
        cov = rel.T @ rel / len(verts)
        _, vecs = np.linalg.eigh(cov)
        axes = vecs.T[::-1].copy()  # rows, descending variance
    else:
        axes = np.eye(3)
    proj = rel @ axes.T  # (n, 3)
    lo, hi = proj.min(axis=0), proj.max(axis=0)
    extents = hi - lo
    order = np.argsort(-extents, kind="stable")
    axes, lo, hi, extents = axes[order], lo[order], hi[order], extents[order]
    # right-handed frame (sign of an eigenvector is arbitrary)
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
        lo[2], hi[2] = -hi[2], -lo[2]
    box_center = origin + (0.5 * (lo + hi)) @ axes
    return OBB(center=box_center, axes=axes, extents=extents)


def _frame_from_axis(axis: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose rows are an orthonormal frame with the third row equal to `axis` (unit)."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def dbscan(points: np.ndarray, eps: float, min_points: int, weights: np.ndarray | None = None) -> np.ndarray:
    """DBSCAN clustering on a scipy k-d tree.

    Args:
        points: (N, 3) float metres.
        eps: neighbourhood radius, metres.
        min_points: a point is a core point when the (weighted) count of points within eps, itself
            included, reaches this.
        weights: (N,) positive counts per point (for voxel representatives); default all ones.

    Returns:
        (N,) int64 cluster ids 0..K-1 in order of decreasing size, -1 for noise.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    tree = cKDTree(pts)
    pairs = tree.query_pairs(eps, output_type="ndarray")
    i, j = (pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    counts = w + np.bincount(i, weights=w[j], minlength=n) + np.bincount(j, weights=w[i], minlength=n)
    core = counts >= min_points
    both = core[i] & core[j]
    graph = coo_matrix((np.ones(int(both.sum())), (i[both], j[both])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    labels[core] = comp[core]
    # border points: non-core points within eps of a core point take that point's cluster
    for a, b in ((i, j), (j, i)):
        sel = core[a] & ~core[b] & (labels[b] < 0)
        labels[b[sel]] = labels[a[sel]]
    # renumber by decreasing weighted size
    valid = labels >= 0
    if not valid.any():
        return labels
    uniq, inv = np.unique(labels[valid], return_inverse=True)
    sizes = np.bincount(inv, weights=w[valid])
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(uniq))
    labels[valid] = rank[inv]
    return labels


def _cluster_eps(points: np.ndarray, cfg: PickingConfig) -> float:
    """DBSCAN radius for (N, 3) `points`, metres: `cluster_eps_m` widened to `eps_spacing_factor` × the
    median nearest-neighbour spacing (sparse clouds)."""
    n = len(points)
    eps = cfg.cluster_eps_m
    if n >= 2:
        probe = points if n <= 5000 else points[:: int(np.ceil(n / 5000))]
        dist, _ = cKDTree(points).query(probe, k=2)
        spacing = _median(dist[:, 1])
        eps = max(eps, cfg.eps_spacing_factor * spacing)
    return float(eps)


def _voxel_index(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxels of edge `voxel` (metres) holding (N, 3) `points`, N >= 1.

    Returns:
        (inverse (N,) int64 voxel id per point, counts (V,) points per voxel); voxel ids in lexicographic
        order of the integer (x, y, z) voxel keys, as `np.unique(keys, axis=0)` numbers them (the keys are
        encoded into one int64 first, which sorts the same and is several times faster).
    """
    keys = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
    span = keys.max(axis=0) + 1
    if float(np.prod(span.astype(np.float64))) < 2.0**62:
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:  # pragma: no cover - a cloud too wide for one int64 key at this voxel size
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return inverse.ravel(), counts


def _cluster(points: np.ndarray, cfg: PickingConfig, eps: float | None = None) -> np.ndarray:
    """DBSCAN with the config's eps (widened on sparse clouds), run on voxel centroids of eps/3.

    Voxel thinning bounds the number of neighbour pairs on dense clouds; every voxel centroid carries its
    point count as DBSCAN weight, and each point takes its voxel's cluster. `eps`: `_cluster_eps(points,
    cfg)` when the caller has it already.
    """
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    eps = _cluster_eps(points, cfg) if eps is None else eps
    inverse, counts = _voxel_index(points, eps / 3.0)
    # per-voxel sums in point order (the same sums as np.add.at, without its per-element overhead)
    sums = [np.bincount(inverse, weights=points[:, i], minlength=len(counts)) for i in range(3)]
    centroids = np.stack(sums, axis=1) / counts[:, None]
    rep_labels = dbscan(centroids, eps, cfg.cluster_min_points, weights=counts)
    return rep_labels[inverse]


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
    view_point = _as_view_point(view_point)
    fil = np.asarray(filament, dtype=np.float64).reshape(-1, 3)
    ball = np.asarray(fruit_ball, dtype=np.float64).reshape(-1, 3)
    n_f, n_b = len(fil), len(ball)
    p1 = fil.mean(axis=0) if n_f else np.zeros(3)
    p2 = ball.mean(axis=0) if n_b else np.zeros(3)
    obb = oriented_bounding_box(ball, center=p2) if n_b else None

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
        )

    if n_f == 0 and n_b == 0:
        return fail("no_head_points", np.zeros(3))
    if n_b == 0:
        return fail("unpaired", p1)
    if n_f == 0:
        return fail("unpaired", p2)
    if n_f < cfg.min_filament_points or n_b < cfg.min_fruit_ball_points:
        return fail("too_few_points", p2)
    e_hat = _unit(p1 - p2)
    if e_hat is None:
        return fail("degenerate_axis", p2)
    assert obb is not None
    if not obb.min_edge >= cfg.min_obb_extent_m:
        return fail("degenerate_obb", p2, e_hat)

    fit_ok = True
    center = p2
    expected = None
    clean = bool(cfg.clean_cloud if clean is None else clean)
    if cfg.variant == "paper":
        point = p2 + 0.5 * obb.min_edge * e_hat
    else:
        point, center, e_hat, fit_ok = _corrected_point(p1, p2, fil, ball, e_hat, cfg, view_point)
        if clean and cfg.neck_contact_max_gap_m is not None:
            point = _neck_contact(fil, ball, point, view_point, cfg)
        if cfg.pick_model is not None and not clean and view_point is not None and view_point.ndim == 1:
            feats = head_features(fil, ball, point, e_hat, center, view_point)
            if feats is not None:
                model = load_pick_model(cfg.pick_model)
                point, e_hat, expected = model.correct(*feats, point, cfg.pick_model_max_shift_m)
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
        view="none" if view_point is None or cfg.variant == "paper" else "camera",
    )


def _corrected_point(
    p1: np.ndarray,
    p2: np.ndarray,
    fil: np.ndarray,
    ball: np.ndarray,
    e_hat: np.ndarray,
    cfg: PickingConfig,
    view_point: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Corrected rule: view-debiased centroids, junction between ball top and tuft base along ê.

    Returns:
        (picking point (3,), ball centre used (3,), axis ê (3,), whether the tuft base was found).
    """
    q1, q2, axis = p1, p2, e_hat
    radius = cfg.view_ball_radius_m if cfg.view_ball_radius_m is not None else 0.011
    d = None  # unit view direction of a single-view cloud
    v = None  # mean view vector: d, or the point-weighted mean of the directions to several cameras
    if view_point is not None:
        v = _view_vector(view_point, p2)
        if v is not None:
            d = v if view_point.ndim == 1 else None
            u = _unit(v)
            if cfg.view_ball_radius_m is None and u is not None:
                # median distance from the centre of a uniform disc of radius R is R / sqrt(2)
                rel = ball - p2
                across = rel - np.outer(rel @ u, u)
                radius = float(np.sqrt(2.0) * np.median(np.linalg.norm(across, axis=1)))
            q2 = p2 - cfg.view_bias_ball * radius * v
            q1 = p1 - cfg.view_bias_tuft * radius * v
            if d is not None and cfg.ball_fit and len(ball) >= cfg.min_ball_fit_points:
                q2 = _refine_across_view(ball, q2, radius, d, cfg)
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


def surface_noise_ratio(points: np.ndarray, k: int = 10, max_probe: int = 1000) -> float:
    """How noisy a cloud's surfaces look, scale-free: the median over points of sqrt(λ_min / λ_mid) of the
    covariance of each point's `k` nearest neighbours (local thickness / local width), over at most
    `max_probe` evenly strided points. 0.07-0.31 on our noise-free rendered clouds, 0.52-0.65 with the
    realistic depth-noise model (1120 dev clouds); 1.0 (noisy) for fewer than `k` points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < k:
        return 1.0
    probe = pts if len(pts) <= max_probe else pts[:: int(np.ceil(len(pts) / max_probe))]
    _, idx = cKDTree(pts).query(probe, k=k)
    nbrs = pts[idx]
    nb = nbrs - nbrs.mean(axis=1, keepdims=True)
    low, mid = _two_smallest_eigvals(np.matmul(nb.transpose(0, 2, 1), nb) / k)
    ratio = np.sqrt(np.maximum(low, 0.0) / np.maximum(mid, 1e-30))
    return _median(ratio)


def _two_smallest_eigvals(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and middle eigenvalues of (P, 3, 3) symmetric matrices, in closed form (the trigonometric
    solution of the characteristic cubic; ~6x faster than `np.linalg.eigvalsh` on a thousand 3x3 matrices).
    Equal to eigvalsh within ~1e-14 of the largest eigenvalue, ~1e-8 of it near a repeated root."""
    q = (a[:, 0, 0] + a[:, 1, 1] + a[:, 2, 2]) / 3.0
    off = a[:, 0, 1] ** 2 + a[:, 0, 2] ** 2 + a[:, 1, 2] ** 2
    d0, d1, d2 = a[:, 0, 0] - q, a[:, 1, 1] - q, a[:, 2, 2] - q
    p = np.sqrt((d0**2 + d1**2 + d2**2 + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    # det((A - qI) / p) / 2, the cosine of three times the angle of the largest root
    det = d0 * (d1 * d2 - a[:, 1, 2] ** 2) - a[:, 0, 1] * (a[:, 0, 1] * d2 - a[:, 1, 2] * a[:, 0, 2])
    det += a[:, 0, 2] * (a[:, 0, 1] * a[:, 1, 2] - d1 * a[:, 0, 2])
    phi = np.arccos(np.clip(det / (2.0 * safe**3), -1.0, 1.0)) / 3.0
    high = q + 2.0 * p * np.cos(phi)
    low = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return low, 3.0 * q - high - low


def _refine_across_view(
    ball: np.ndarray, q2: np.ndarray, radius: float, d: np.ndarray, cfg: PickingConfig
) -> np.ndarray:
    """The view-shifted ball centre `q2` with its components across the view direction `d` from a fit.

    Returns `q2` unchanged when the sphere fit is poor (median residual above `ball_fit_max_residual_m`)
    or moves the centre more than `ball_fit_max_shift_m`.
    """
    c, _, resid = fit_sphere(ball, q2, radius, cfg.ball_fit_radius_weight, cfg.ball_fit_huber_m)
    delta = c - q2
    if not resid <= cfg.ball_fit_max_residual_m or not np.linalg.norm(delta) <= cfg.ball_fit_max_shift_m:
        return q2
    return q2 + delta - (delta @ d) * d


# ----------------------------------------------------------------------------------------------------------
# Whole cloud


def _validate(points: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(points)
    lab = np.asarray(labels)
    if pts.ndim != 2 or pts.shape[1] not in (3, 6):
        raise ValueError(f"points must have shape (M, 3) or (M, 6) (xyz metres [+ rgb]), got {pts.shape}")
    if not np.issubdtype(pts.dtype, np.floating) and not np.issubdtype(pts.dtype, np.integer):
        raise ValueError(f"points must be a float array, got dtype {pts.dtype}")
    if lab.ndim != 1 or len(lab) != len(pts):
        raise ValueError(f"labels must have shape ({len(pts)},) to match points, got {lab.shape}")
    if lab.dtype == np.bool_ or not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(
            f"labels must be an integer array of class ids (0 filament, 1 fruit_ball, ...), got {lab.dtype}"
        )
    xyz = pts[:, :3].astype(np.float64)
    finite = np.isfinite(xyz).all(axis=1)
    if not finite.all():
        logger.debug("dropping %d non-finite points", int((~finite).sum()))
    check_extent(xyz[finite], "points")
    return xyz[finite], lab[finite]


def _pair(
    fil: np.ndarray, fil_lab: np.ndarray, ball: np.ndarray, ball_lab: np.ndarray, gap: float, slack: float
) -> np.ndarray:
    """(Nf,) ball-cluster id per filament point (-1: unpaired).

    Each filament cluster goes to the ball with the smallest point-to-point gap (at most `gap`). A cluster
    that touches several balls about equally closely (gaps within `slack` of the smallest: merged tufts of
    neighbouring heads) is split point by point to the nearest of those balls. DBSCAN-noise filament points
    join their nearest ball when within `gap`.
    """
    owner = np.full(len(fil), -1, dtype=np.int64)
    valid_ball = ball_lab >= 0
    if not valid_ball.any() or len(fil) == 0:
        return owner
    ball_ids = ball_lab[valid_ball]
    ball_pts = ball[valid_ball]
    dist, idx = cKDTree(ball_pts).query(fil, k=1)
    nearest = ball_ids[idx]
    noise = (fil_lab < 0) & (dist <= gap)
    owner[noise] = nearest[noise]
    trees: dict[int, cKDTree] = {}
    for t in np.unique(fil_lab[fil_lab >= 0]):
        members = np.flatnonzero(fil_lab == t)
        d_min = float(dist[members].min())
        if d_min > gap:
            continue
        candidates = np.unique(nearest[members][dist[members] <= min(gap, d_min + slack)])
        if len(candidates) == 1:
            owner[members] = candidates[0]
            continue
        per_ball = []
        for b in candidates:
            if b not in trees:
                trees[int(b)] = cKDTree(ball_pts[ball_ids == b])
            per_ball.append(trees[int(b)].query(fil[members], k=1)[0])
        owner[members] = candidates[np.argmin(np.stack(per_ball), axis=0)]
    return owner


def _merge_fragments(ball: np.ndarray, ball_lab: np.ndarray, owner: np.ndarray, gap: float) -> np.ndarray:
    """Fruit-ball clusters and noise points with no tuft join the nearest ball WITH a tuft within `gap`.

    On sparse single-view clouds a ball breaks into pieces (bract tips, parts split by an occluding leaf);
    only the piece the tuft touches gets paired, the others would shift nothing but be lost.
    """
    paired = np.unique(owner[owner >= 0])
    if len(paired) == 0 or gap <= 0:
        return ball_lab
    in_paired = np.isin(ball_lab, paired)
    loose = ~in_paired
    if not loose.any():
        return ball_lab
    dist, idx = cKDTree(ball[in_paired]).query(ball[loose], k=1)
    target = ball_lab[in_paired][idx]
    out = ball_lab.copy()
    loose_idx = np.flatnonzero(loose)
    loose_lab = ball_lab[loose]
    for c in np.unique(loose_lab):
        members = loose_lab == c
        if c < 0:  # noise points: one by one
            ok = members & (dist <= gap)
            out[loose_idx[ok]] = target[ok]
            continue
        best = int(np.argmin(np.where(members, dist, np.inf)))
        if dist[best] <= gap:
            out[loose_idx[members]] = target[best]
    return out


def _absorb_small_balls(
    fil_lab: np.ndarray, owner: np.ndarray, ball: np.ndarray, ball_lab: np.ndarray, cfg: PickingConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Fruit-ball pieces below `min_fruit_ball_points` that share a tuft with a larger ball join it.

    A ball broken into a main part and a few small pieces (depth noise, a leaf across it) lets a tuft that
    touches them all be split point by point among them (`_pair`); the pieces, too small for a head, would
    take those filament points with them. A piece within `merge_gap_m` of a larger ball that holds points
    of the same tuft (filament cluster) gives its ball and filament points to that ball.

    Returns:
        (owner (Nf,), ball_lab (Nb,)).
    """
    valid = ball_lab >= 0
    if not valid.any() or cfg.merge_gap_m <= 0:
        return owner, ball_lab
    sizes = np.bincount(ball_lab[valid])
    small = np.flatnonzero((sizes > 0) & (sizes < cfg.min_fruit_ball_points))
    if len(small) == 0:
        return owner, ball_lab
    owner, ball_lab = owner.copy(), ball_lab.copy()
    for b in small:
        tufts = np.unique(fil_lab[(owner == b) & (fil_lab >= 0)])
        if len(tufts) == 0:
            continue
        partners = np.unique(owner[np.isin(fil_lab, tufts) & (owner >= 0) & (owner != b)])
        partners = partners[sizes[partners] >= cfg.min_fruit_ball_points]
        if len(partners) == 0:
            continue
        members = ball_lab == b
        in_partner = np.isin(ball_lab, partners)
        dist, idx = cKDTree(ball[in_partner]).query(ball[members], k=1)
        best = int(np.argmin(dist))
        if dist[best] <= cfg.merge_gap_m:
            target = ball_lab[in_partner][idx[best]]
            ball_lab[members] = target
            owner[owner == b] = target
    return owner, ball_lab


_TUFT_BASE_BAND_M = 0.004
"""A tuft's base: its points within this distance of its smallest gap to the ball, metres."""


def _tuft_base(tuft: np.ndarray, ball_tree: cKDTree) -> np.ndarray:
    """(3,) base of a tuft (M, 3) on a ball given by its k-d tree: the mean of its points nearest the ball."""
    dist, _ = ball_tree.query(tuft, k=1)
    return tuft[dist <= dist.min() + _TUFT_BASE_BAND_M].mean(axis=0)


def _join_ball_pieces(
    fil: np.ndarray,
    fil_lab: np.ndarray,
    owner: np.ndarray,
    ball: np.ndarray,
    ball_lab: np.ndarray,
    cfg: PickingConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Fruit-ball clusters that are pieces of ONE ball sharing one tuft join into one ball.

    A ball seen in several large pieces (florets or a leaf across it, the hidden junction between them)
    gives DBSCAN clusters each above `min_fruit_ball_points`; `_pair` then splits the tuft that touches
    them point by point, and each piece becomes a head of its own with a lopsided centre. Two ball clusters
    join when a filament cluster is split between them, the bases of its two parts (the points nearest
    each ball) are closer than `min_head_separation_m` (one tuft base, not the tufts of two heads),
    their closest points are at most `merge_gap_m` apart and the joined ball is no larger than
    `expected_ball_size_m[1]`.

    Returns:
        (owner (Nf,), ball_lab (Nb,)).
    """
    if cfg.merge_gap_m <= 0 or not (owner >= 0).any():
        return owner, ball_lab
    owner, ball_lab = owner.copy(), ball_lab.copy()
    trees: dict[int, cKDTree] = {}

    def tree(b: int) -> cKDTree:
        if b not in trees:
            trees[b] = cKDTree(ball[ball_lab == b])
        return trees[b]

    for t in np.unique(fil_lab[fil_lab >= 0]):
        in_t = fil_lab == t
        balls = [int(b) for b in np.unique(owner[in_t & (owner >= 0)])]
        for i, b in enumerate(balls):
            for c in balls[i + 1 :]:
                if b == c or not ((ball_lab == b).any() and (ball_lab == c).any()):
                    continue
                bases = []
                for x in (b, c):
                    bases.append(_tuft_base(fil[in_t & (owner == x)], tree(x)))
                if not np.linalg.norm(bases[0] - bases[1]) < cfg.min_head_separation_m:
                    continue
                gap, _ = tree(b).query(ball[ball_lab == c], k=1)
                if not gap.min() <= cfg.merge_gap_m:
                    continue
                union = ball[(ball_lab == b) | (ball_lab == c)]
                if oriented_bounding_box(union).extents[0] > cfg.expected_ball_size_m[1]:
                    continue
                ball_lab[ball_lab == c] = b
                owner[owner == c] = b
                trees.pop(b, None)
                trees.pop(c, None)
                balls = [b if x == c else x for x in balls]
    return owner, ball_lab


def _join_by_size(
    fil: np.ndarray,
    fil_lab: np.ndarray,
    owner: np.ndarray,
    ball: np.ndarray,
    ball_lab: np.ndarray,
    cfg: PickingConfig,
    clean: bool = False,
    eps: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fruit-ball pieces that together fit in one head's ball join into one ball (module docstring, 6).

    DBSCAN-noise ball points are first grouped into pieces (connected at the clustering radius). Then,
    nearest pair first, two ball clusters (or noise pieces) at most `max_pair_gap_m` apart, each of at
    least `min_fruit_ball_points` points (`clean_join_min_points` on a clean cloud, point 9), join when
    the longest OBB edge of their union is at most `max_head_extent_m`, unless both carry
    `min_filament_points` filament points of different filament clusters whose bases (the points nearest
    each ball, within 4 mm of the smallest gap) are at least `min_head_separation_m` apart (a tuft of a
    head whose own ball is hidden). Filament points go with their ball; noise pieces that join nothing
    stay noise.

    Args:
        fil: (Nf, 3) filament points, metres; fil_lab: (Nf,) their clusters (-1 noise).
        owner: (Nf,) ball id per filament point (-1 none).
        ball: (Nb, 3) fruit-ball points, metres; ball_lab: (Nb,) their clusters (-1 noise).
        cfg: configuration.
        clean: the cloud is noise-free (module docstring, point 9).
        eps: `_cluster_eps(ball, cfg)` when the caller has it already.

    Returns:
        (owner (Nf,), ball_lab (Nb,)).
    """
    owner, ball_lab = owner.copy(), ball_lab.copy()
    if len(ball) == 0:
        return owner, ball_lab
    noise = np.flatnonzero(ball_lab < 0)
    first_piece = int(ball_lab.max()) + 1
    if len(noise):
        eps = _cluster_eps(ball, cfg) if eps is None else eps
        pairs = cKDTree(ball[noise]).query_pairs(eps, output_type="ndarray")
        graph = coo_matrix(
            (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs) else ([], ([], [])),
            shape=(len(noise), len(noise)),
        )
        _, comp = connected_components(graph, directed=False)
        ball_lab[noise] = first_piece + comp
    sizes = dict(zip(*[x.tolist() for x in np.unique(ball_lab, return_counts=True)]))
    min_pts = cfg.clean_join_min_points if clean else cfg.min_fruit_ball_points
    ids = [b for b in sizes if sizes[b] >= min_pts]
    trees = {b: cKDTree(ball[ball_lab == b]) for b in ids}
    cache: dict[tuple[int, int], float] = {}

    def base(b: int) -> np.ndarray | None:
        """Tuft base of ball b, None when it carries fewer than `min_filament_points` filament points."""
        part = fil[owner == b]
        if len(part) < cfg.min_filament_points:
            return None
        return _tuft_base(part, trees[b])

    def joinable_gap(b: int, c: int) -> float:
        """Gap between balls b and c, metres, when they may join; inf when not."""
        key = (min(b, c), max(b, c))
        if key not in cache:
            cache[key] = np.inf
            gap = float(trees[b].query(ball[ball_lab == c], k=1)[0].min())
            if gap <= cfg.max_pair_gap_m:
                base_b, base_c = base(b), base(c)
                tufts_b = fil_lab[(owner == b) & (fil_lab >= 0)]
                tufts_c = fil_lab[(owner == c) & (fil_lab >= 0)]
                two_heads = (
                    base_b is not None
                    and base_c is not None
                    and len(np.intersect1d(tufts_b, tufts_c)) == 0
                    and np.linalg.norm(base_b - base_c) >= cfg.min_head_separation_m
                )
                union = ball[(ball_lab == b) | (ball_lab == c)]
                if not two_heads and oriented_bounding_box(union).extents[0] <= cfg.max_head_extent_m:
                    cache[key] = gap
        return cache[key]

    while len(ids) > 1:
        best, pair = np.inf, None
        for i, b in enumerate(ids):
            for c in ids[i + 1 :]:
                gap = joinable_gap(b, c)
                if gap < best:
                    best, pair = gap, (b, c)
        if pair is None:
            break
        b, c = pair
        if b >= first_piece or (c < first_piece and sizes[c] > sizes[b]):
            b, c = c, b  # keep the id of a real cluster, the larger one
        ball_lab[ball_lab == c] = b
        owner[owner == c] = b
        sizes[b] += sizes.pop(c)
        ids.remove(c)
        trees[b] = cKDTree(ball[ball_lab == b])
        cache = {k: v for k, v in cache.items() if b not in k and c not in k}
    ball_lab[ball_lab >= first_piece] = -1
    return owner, ball_lab


def _split_merged_balls(
    fil: np.ndarray,
    fil_lab: np.ndarray,
    owner: np.ndarray,
    ball: np.ndarray,
    ball_lab: np.ndarray,
    cfg: PickingConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Split fruit-ball clusters that carry the tufts of several heads.

    Tufts (filament clusters of at least `min_filament_points`) paired with one ball are grouped by their
    bases (the tuft points closest to the ball, within 4 mm of the smallest gap): bases closer than
    `min_head_separation_m` belong to one head. With two or more heads, each head's ball centre is seeded
    one typical radius below its base (away from the tuft centroid) and the ball points are assigned by
    3 rounds of k-means; a split leaving a part below `min_fruit_ball_points`, or parts whose centroids
    are closer than `min_ball_separation_m`, is not made, and a ball cluster no longer than
    `max_head_extent_m` (it fits in one head's ball) is not split at all.

    Returns:
        (owner (Nf,), ball_lab (Nb,)) with new ball ids for the split-off parts.
    """
    owner, ball_lab = owner.copy(), ball_lab.copy()
    radius = cfg.view_ball_radius_m if cfg.view_ball_radius_m is not None else 0.011
    next_id = int(ball_lab.max()) + 1 if len(ball_lab) else 0
    for b in np.unique(owner[owner >= 0]):
        in_b = owner == b
        tufts = [t for t in np.unique(fil_lab[in_b & (fil_lab >= 0)]) if (in_b & (fil_lab == t)).sum() >= 1]
        tufts = [t for t in tufts if int((in_b & (fil_lab == t)).sum()) >= cfg.min_filament_points]
        bmask = ball_lab == b
        if len(tufts) < 2 or int(bmask.sum()) < 2 * cfg.min_fruit_ball_points:
            continue
        bpts = ball[bmask]
        if oriented_bounding_box(bpts).extents[0] <= cfg.max_head_extent_m:
            continue  # fits in one head's ball: one head, whatever its tufts look like
        tree = cKDTree(bpts)
        bases, tops = [], []
        for t in tufts:
            tp = fil[in_b & (fil_lab == t)]
            bases.append(_tuft_base(tp, tree))
            tops.append(tp.mean(axis=0))
        bases_a = np.array(bases)
        close = np.linalg.norm(bases_a[:, None] - bases_a[None], axis=2) < cfg.min_head_separation_m
        n_groups, group = connected_components(coo_matrix(close), directed=False)
        if n_groups < 2:
            continue
        centres = []
        for g in range(n_groups):
            base = bases_a[group == g].mean(axis=0)
            down = _unit(base - np.mean([tops[i] for i in np.flatnonzero(group == g)], axis=0))
            centres.append(base + radius * (down if down is not None else -_UP))
        centres_a = np.array(centres)
        for _ in range(3):
            assign = np.argmin(np.linalg.norm(bpts[:, None] - centres_a[None], axis=2), axis=1)
            for g in range(n_groups):
                if (assign == g).any():
                    centres_a[g] = bpts[assign == g].mean(axis=0)
        counts = np.bincount(assign, minlength=n_groups)
        if counts.min() < cfg.min_fruit_ball_points:
            continue
        gaps = np.linalg.norm(centres_a[:, None] - centres_a[None], axis=2) + np.eye(n_groups)
        if gaps.min() < cfg.min_ball_separation_m:
            continue
        new_ids = np.array([b] + list(range(next_id, next_id + n_groups - 1)))
        next_id += n_groups - 1
        ball_lab[np.flatnonzero(bmask)] = new_ids[assign]
        for i, t in enumerate(tufts):
            owner[in_b & (fil_lab == t)] = new_ids[group[i]]
        rest = np.flatnonzero(in_b & ~np.isin(fil_lab, tufts))  # noise and small clusters: nearest part
        if len(rest):
            _, idx = tree.query(fil[rest], k=1)
            owner[rest] = new_ids[assign[idx]]
    return owner, ball_lab


CLEAN_PROBES = 250
"""Points `_is_clean` probes for `surface_noise_ratio` (a quarter of its default 1000, a quarter of the k-NN
queries): on the 80 dev clouds of `data/dev_val_realistic` and `data/dev_val_off` (seed 1000, split val)
the ratio moves by at most 0.058 (realistic 0.518-0.659, noise-free 0.085-0.284 against the 0.42
threshold), and every cloud keeps its verdict."""


def _is_clean(xyz: np.ndarray, cfg: PickingConfig) -> bool:
    """Whether the corrected rule treats the (M, 3) cloud as noise-free (module docstring, point 9)."""
    if cfg.variant != "corrected":
        return False
    if cfg.clean_cloud is not None:
        return bool(cfg.clean_cloud)
    return bool(surface_noise_ratio(xyz, max_probe=CLEAN_PROBES) <= cfg.clean_noise_ratio)


def _separate(
    fil: np.ndarray, ball: np.ndarray, cfg: PickingConfig, clean: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Head separation: (filament clusters (Nf,), ball id per filament point (Nf,), ball clusters (Nb,)) of
    (Nf, 3) filament and (Nb, 3) fruit-ball points (module docstring, points 4 and 6); -1: none."""
    fil_lab = _cluster(fil, cfg)
    ball_eps = _cluster_eps(ball, cfg)
    ball_lab = _cluster(ball, cfg, ball_eps)
    owner = _pair(fil, fil_lab, ball, ball_lab, cfg.max_pair_gap_m, cfg.cluster_eps_m)
    ball_lab = _merge_fragments(ball, ball_lab, owner, cfg.merge_gap_m)
    if cfg.variant == "corrected":
        owner, ball_lab = _absorb_small_balls(fil_lab, owner, ball, ball_lab, cfg)
        if cfg.join_ball_pieces:
            owner, ball_lab = _join_ball_pieces(fil, fil_lab, owner, ball, ball_lab, cfg)
            owner, ball_lab = _join_by_size(fil, fil_lab, owner, ball, ball_lab, cfg, clean, ball_eps)
        if cfg.split_merged_balls:
            owner, ball_lab = _split_merged_balls(fil, fil_lab, owner, ball, ball_lab, cfg)
    return fil_lab, owner, ball_lab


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
    fil_lab, owner, ball_lab = _separate(fil, ball, cfg, clean)
    n_balls = int(ball_lab.max()) + 1 if (ball_lab >= 0).any() else 0
    view, agreement = ("none" if view_point is None else "camera"), 1.0
    if view_point is None and cfg.variant == "corrected" and cfg.view_free:
        estimate = estimate_view_direction([ball[ball_lab == b] for b in range(n_balls)])
        if estimate is not None:
            view_point, view, agreement = far_view_point(xyz, estimate), "estimated", estimate.agreement

    results: list[PickResult] = []
    for b in range(n_balls):
        res = pick_head(fil[owner == b], ball[ball_lab == b], cfg, view_point, clean=clean)
        res = replace(res, view=view, confidence=res.confidence * agreement)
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
    fil, ball = xyz[lab == FILAMENT], xyz[lab == FRUIT_BALL]
    if len(fil) == 0 or len(ball) == 0:
        return [], False
    clean = _is_clean(xyz, cfg)
    _, owner, ball_lab = _separate(fil, ball, cfg, clean)
    n = int(ball_lab.max()) + 1 if (ball_lab >= 0).any() else 0
    return [(fil[owner == b], ball[ball_lab == b]) for b in range(n)], clean


def _with_reason(res: PickResult, reason: str) -> PickResult:
    return replace(res, reason=reason)
