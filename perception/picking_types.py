"""The picking rule's configuration and result types: `PickingConfig`, `PickResult`, the variants and the
reasons a head has no usable point (`perception.picking` applies the rule)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from perception.geometry import OBB
from perception.validate import check_choice, check_flag, check_number

__all__ = ["REASONS", "VARIANTS", "PickResult", "PickingConfig", "Variant"]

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


_RANGES: dict[str, tuple[float, float, bool]] = {
    "cluster_eps_m": (0.0005, 0.1, False),
    "eps_spacing_factor": (1.0, 20.0, False),
    "cluster_min_points": (1, 1000, True),
    "max_pair_gap_m": (0.0, 0.2, False),
    "merge_gap_m": (0.0, 0.1, False),
    "min_filament_points": (1, 100_000, True),
    "min_fruit_ball_points": (4, 100_000, True),
    "min_obb_extent_m": (0.0, 0.05, False),
    "top_quantile": (0.5, 1.0, False),
    "base_quantile": (0.0, 0.5, False),
    "base_radius_m": (0.001, 0.05, False),
    "min_base_points": (1, 10_000, True),
    "view_bias_ball": (0.0, 2.0, False),
    "view_bias_tuft": (0.0, 2.0, False),
    "view_ball_radius_m": (0.003, 0.05, False),
    "ball_fit_huber_m": (0.0002, 0.01, False),
    "ball_fit_radius_weight": (0.0, 100.0, False),
    "ball_fit_max_residual_m": (0.0001, 0.01, False),
    "ball_fit_max_shift_m": (0.001, 0.05, False),
    "min_ball_fit_points": (4, 10_000, True),
    "min_head_separation_m": (0.005, 0.1, False),
    "min_ball_separation_m": (0.005, 0.1, False),
    "hidden_top_max_s": (0.0, 1.0, False),
    "junction_clip_m": (0.0, 0.05, False),
    "max_head_extent_m": (0.02, 0.2, False),
    "ball_trim_radius_m": (0.01, 0.2, False),
    "ball_trim_min_fraction": (0.0, 1.0, False),
    "axis_neck_radius_m": (0.005, 0.1, False),
    "axis_neck_min_points": (1, 100_000, True),
    "axis_neck_view_bias": (0.0, 2.0, False),
    "clean_noise_ratio": (0.01, 1.0, False),
    "clean_join_min_points": (1, 100_000, True),
    "neck_contact_max_gap_m": (0.0005, 0.02, False),
    "neck_contact_band_m": (0.0, 0.01, False),
    "neck_contact_view_bias_m": (0.0, 0.01, False),
    "neck_contact_gate_m": (0.0, 0.05, False),
    "thin_below_spacing_m": (0.0, 0.01, False),
    "thin_voxel_m": (0.0002, 0.01, False),
    "pick_model_max_shift_m": (0.0, 0.05, False),
    "pick_model_error_scale_mm": (0.1, 100.0, False),
    "pick_model_confidence_power": (0.0, 1.0, False),
}
"""`PickingConfig`'s numeric fields: (least, most, integer only); the ranges its docstring gives."""
_OPTIONAL = frozenset(
    {
        "ball_trim_radius_m",
        "view_ball_radius_m",
        "axis_neck_radius_m",
        "neck_contact_max_gap_m",
        "thin_voxel_m",
    }
)
"""Numeric fields that may be None (off / estimated)."""
_FLAGS: tuple[str, ...] = (
    "ball_fit",
    "view_free",
    "split_merged_balls",
    "join_ball_pieces",
    "join_one_neck",
    "hidden_top_correction",
)
"""`PickingConfig`'s boolean fields."""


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
            different heads, metres (0.005..0.1). 0.035: the necks (true picking points) of two heads of one
            cloud lie at least 44.8 mm apart on the 1400 clouds of the three pick-model training sets
            (seeds 44000-46000), which leaves ~10 mm for the error of two tuft-base estimates; the former
            0.015 (a ball width) split the big, bracted heads of other cultivars, whose florets spread
            their tuft bases 20-30 mm apart, into two heads (module docstring, point 11).
        min_ball_separation_m: a split is kept only when the centroids of the ball parts are at least this
            far apart, metres (0.005..0.1): two halves of ONE ball (a drooping floret cluster touching the
            ball side looks like a second tuft) lie about a radius apart, two touching balls a diameter.
            0.022: on 1719 heads (seeds 8000-13000, 21000-27000) the only splits with parts 20-22 mm apart
            were of one ball seen in two pieces (one miss, two false picks at 0.020).
        join_ball_pieces: corrected rule: fruit-ball clusters sharing one tuft base, at most `merge_gap_m`
            apart and together no larger than `expected_ball_size_m[1]` are pieces of one ball and join
            (see `_join_ball_pieces`); then pieces whose union fits in one head's ball join
            (`max_head_extent_m`, `_join_by_size`).
        join_one_neck: corrected rule, with `join_ball_pieces`: two ball clusters at most `max_pair_gap_m`
            apart whose tufts have bases closer than `min_head_separation_m` (one neck) join whatever the
            size of their union (a big head's ball with long bracts spans 60-110 mm and was left in two
            pieces by `max_head_extent_m`; module docstring, point 11).
        ball_trim_radius_m: corrected rule: a ball cluster longer than `max_head_extent_m` that carries a
            tuft keeps only its points within this distance of the tuft base when at least
            `ball_trim_min_fraction` of its points lie farther (the ball of a neighbour whose tuft is hidden,
            merged in through touching bracts); metres (0.01..0.2), None: never. 0.04: the biggest ball
            (29 mm wide, 27.3 mm high) lies within ~28 mm of its neck, a neighbour's neck at least 44.8 mm
            away; 0.035 lost one shifted-like dev head (module docstring, point 12).
        ball_trim_min_fraction: see `ball_trim_radius_m` (0..1): a neighbour's ball seen from the same
            distance holds about as many points as the head's own, bract tips a fringe (9-23 % on the
            cultivar dev heads it touched, where trimming them moved picks by 0.5-1 mm for nothing).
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
        thin_below_spacing_m: corrected rule: a cloud whose filament and fruit-ball points lie closer than
            this (median nearest-neighbour spacing, metres; 0..0.01) is thinned first (`thin_voxel_m`;
            `perception.picking`'s module docstring, point 13).
        thin_voxel_m: the thinning's voxel edge, metres (0.0002..0.01): each label's points become the
            centroids of their voxels; None never thins.
        pick_model: corrected rule, single-view cloud with a camera centre, not clean: the learned per-head
            correction of the point, the axis and the confidence (module docstring, point 10;
            `perception.pick_model`): "shipped" (default, `assets/weights/pick_model.json`), the path of a
            model JSON (`python -m safflower_cli.fit_pick_model`), or None (the geometric rule alone).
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
    min_head_separation_m: float = 0.035
    min_ball_separation_m: float = 0.022
    join_ball_pieces: bool = True
    join_one_neck: bool = True
    ball_trim_radius_m: float | None = 0.04
    ball_trim_min_fraction: float = 1.0 / 3.0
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
    thin_below_spacing_m: float = 0.0007
    thin_voxel_m: float | None = 0.0012
    pick_model: str | None = "shipped"
    pick_model_max_shift_m: float = 0.015
    pick_model_error_scale_mm: float = 2.0
    pick_model_confidence_power: float = 0.25
    view_free: bool = True

    def __post_init__(self) -> None:
        for name, (lo, hi, integer) in _RANGES.items():
            value = getattr(self, name)
            if value is not None or name not in _OPTIONAL:
                check_number("PickingConfig", name, value, lo, hi, integer=integer)
        if self.base_fallback_radius_m is not None:
            lo = self.base_radius_m
            check_number("PickingConfig", "base_fallback_radius_m", self.base_fallback_radius_m, lo, 0.05)
        for name in _FLAGS:
            check_flag("PickingConfig", name, getattr(self, name))
        check_flag("PickingConfig", "clean_cloud", self.clean_cloud, allow_none=True)
        if self.pick_model is not None and not (isinstance(self.pick_model, str) and self.pick_model):
            raise ValueError(
                f"PickingConfig.pick_model={self.pick_model!r} is invalid; valid values: 'shipped', the path "
                "of a model JSON, None"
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
