"""Tests of perception.picking: the paper's centroid + OBB rule, head separation, degenerate inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perception.geometry import fit_spheres, two_smallest_eigvals
from perception.picking import (
    REASONS,
    PickingConfig,
    PickResult,
    dbscan,
    find_picking_points,
    fit_sphere,
    head_point_sets,
    oriented_bounding_box,
    pick_head,
    surface_noise_ratio,
)
from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, STEM

CORRECTED = PickingConfig(variant="corrected", thin_voxel_m=None)
"""The corrected rule on the idealised synthetic heads below, which are as dense as a close camera's
(0.3-0.6 mm between points): without the dense-cloud thinning, so the rule's geometry is tested exactly; the
thinning has tests of its own (`test_dense_clouds_are_thinned_to_the_rules_density`)."""


def _rule(variant: str) -> PickingConfig:
    """The paper rule, or the corrected one as `CORRECTED`."""
    return CORRECTED if variant == "corrected" else PickingConfig(variant=variant)


def ellipsoid_surface(n: int, semi: tuple[float, float, float], rng: np.random.Generator) -> np.ndarray:
    """(2n, 3) points on an axis-aligned ellipsoid centred at 0, antithetic so the centroid is exactly 0."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v = np.vstack([v, -v])
    return v * np.asarray(semi)


def cone_tuft(
    n: int, base_z: float, length: float, half_angle: float, rng: np.random.Generator
) -> np.ndarray:
    """(2n, 3) points filling a cone along +z from (0, 0, base_z), xy-antithetic so its centroid is on z."""
    t = rng.uniform(0.0, 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    r = t * length * np.tan(half_angle)
    pts = np.stack([r * np.cos(phi), r * np.sin(phi), base_z + t * length], axis=1)
    mirrored = pts * np.array([-1.0, -1.0, 1.0])
    return np.vstack([pts, mirrored])


def synthetic_head(
    rng: np.random.Generator,
    semi: tuple[float, float, float] = (0.0128, 0.0124, 0.0108),
    rot: Rotation | None = None,
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0),
    n: int = 1500,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points (N,3), labels (N,), true junction (3,) = centre + c·axis, axis (3,)."""
    ball = ellipsoid_surface(n, semi, rng)
    tuft = cone_tuft(n, semi[2], 0.025, np.radians(35), rng)
    rot = Rotation.identity() if rot is None else rot
    pts = rot.apply(np.vstack([tuft, ball])) + np.asarray(centre)
    labels = np.r_[np.full(len(tuft), FILAMENT), np.full(len(ball), FRUIT_BALL)].astype(np.int64)
    axis = rot.apply([0.0, 0.0, 1.0])
    return pts, labels, np.asarray(centre) + semi[2] * axis, axis


def assert_sane(results: list[PickResult]) -> None:
    assert isinstance(results, list) and results
    for r in results:
        assert np.all(np.isfinite(r.point)) and r.point.shape == (3,)
        assert np.all(np.isfinite(r.axis)) and abs(np.linalg.norm(r.axis) - 1.0) < 1e-9
        assert 0.0 <= r.confidence <= 1.0
        assert (r.reason is None) == r.ok
        assert r.reason is None or r.reason in REASONS
        if r.obb is not None:
            assert np.all(np.isfinite(r.obb.extents)) and np.all(np.isfinite(r.obb.axes))


# ---------------------------------------------------------------------------------------- formula


def test_formula_closed_form_axis_aligned():
    """Ball wider than tall: L_min = 2c, so Pc = P2 + c·ê = top of the ball, exactly."""
    rng = np.random.default_rng(0)
    pts, labels, truth, axis = synthetic_head(rng)
    (res,) = find_picking_points(pts, labels)
    assert res.ok and res.reason is None and res.variant == "paper"
    np.testing.assert_allclose(res.fruit_ball_centroid, 0.0, atol=1e-12)
    np.testing.assert_allclose(res.filament_centroid[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(res.axis, axis, atol=1e-9)
    np.testing.assert_allclose(res.obb.extents, [0.0256, 0.0248, 0.0216], atol=3e-4)
    np.testing.assert_allclose(res.point, truth, atol=3e-4)
    assert res.n_filament + res.n_fruit_ball == len(pts)
    assert res.confidence > 0.9


def test_formula_closed_form_tilted_and_translated():
    rng = np.random.default_rng(1)
    rot = Rotation.from_euler("xyz", [35, -20, 70], degrees=True)
    pts, labels, truth, axis = synthetic_head(rng, rot=rot, centre=(0.3, -0.2, 0.9))
    for cfg in (None, CORRECTED):
        (res,) = find_picking_points(pts, labels, cfg)
        assert res.ok
        np.testing.assert_allclose(res.axis, axis, atol=1e-6)
        np.testing.assert_allclose(res.point, truth, atol=3e-4)
    # OBB axes are orthonormal and right-handed, the minor axis is the head axis
    obb = res.obb
    np.testing.assert_allclose(obb.axes @ obb.axes.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(obb.axes) > 0
    assert abs(obb.axes[2] @ axis) > 0.95  # PCA of random hull vertices: within ~15 degrees
    corners = obb.corners()
    local = (pts[labels == FRUIT_BALL] - obb.center) @ obb.axes.T
    assert np.all(np.abs(local) <= 0.5 * obb.extents + 1e-12)  # the box contains every ball point
    assert corners.shape == (8, 3)


def test_taller_than_wide_ball_paper_uses_radius_corrected_uses_height():
    """c > a: L_min = 2a, so the paper's Pc = centre + a·ê, short of the top by c - a; corrected: the top."""
    rng = np.random.default_rng(2)
    semi = (0.0100, 0.0100, 0.0130)
    pts, labels, truth, axis = synthetic_head(rng, semi=semi)
    (paper,) = find_picking_points(pts, labels)
    np.testing.assert_allclose(paper.point, [0.0, 0.0, 0.0100], atol=3e-4)
    (corr,) = find_picking_points(pts, labels, CORRECTED)
    np.testing.assert_allclose(corr.point, truth, atol=2e-4)


def front_view(
    points: np.ndarray, labels: np.ndarray, pixel: float = 0.0008
) -> tuple[np.ndarray, np.ndarray]:
    """What an orthographic depth camera on +x sees: the nearest point per (y, z) pixel."""
    cells = np.floor(points[:, 1:] / pixel).astype(np.int64)
    order = np.lexsort((-points[:, 0], cells[:, 1], cells[:, 0]))
    c = cells[order]
    first = np.r_[True, np.any(c[1:] != c[:-1], axis=1)]
    keep = order[first]
    return points[keep], labels[keep]


def test_single_view_bias_of_paper_rule_and_its_correction():
    """One camera on +x: both centroids move towards it; the corrected rule with the view point undoes it."""
    rng = np.random.default_rng(3)
    pts, labels, truth, _ = synthetic_head(rng, n=20000)
    pts, labels = front_view(pts, labels)
    (paper,) = find_picking_points(pts, labels)
    (blind,) = find_picking_points(pts, labels, dataclasses.replace(CORRECTED, view_free=False))
    (corr,) = find_picking_points(pts, labels, CORRECTED, view_point=np.array([0.5, 0.0, 0.0]))
    (free,) = find_picking_points(pts, labels, CORRECTED)  # no camera: the view estimated from the ball cap
    err = {
        k: float(np.linalg.norm(r.point - truth))
        for k, r in (("paper", paper), ("blind", blind), ("corr", corr), ("free", free))
    }
    assert paper.fruit_ball_centroid[0] > 0.006  # about 2R/3 towards the camera
    assert err["paper"] > 0.005 and err["blind"] > 0.004  # the bias is not a matter of the height rule
    assert err["corr"] < 0.0035 and err["corr"] < err["paper"] / 3, err  # factor fitted on renders
    assert (blind.view, corr.view, free.view) == ("none", "camera", "estimated")
    assert err["free"] < 0.0035 and err["free"] < err["blind"] / 3, err
    assert abs(corr.ball_center[0]) < 0.002 and corr.axis[2] > 0.98
    # the per-head radius estimate (instead of the fixed typical radius) works as well on a clean ball
    est_cfg = dataclasses.replace(CORRECTED, view_ball_radius_m=None)
    (est,) = find_picking_points(pts, labels, est_cfg, view_point=np.array([0.5, 0.0, 0.0]))
    assert np.linalg.norm(est.point - truth) < 0.0035
    with pytest.raises(ValueError, match="view_point"):
        find_picking_points(pts, labels, CORRECTED, view_point=np.array([0.5, 0.0]))


def test_fused_two_camera_bias_and_its_correction():
    """Two cameras (+x and +y) fused into one cloud: the centroids lean towards both; the corrected rule
    given both camera centres undoes it, as it does for one."""
    rng = np.random.default_rng(3)
    pts, labels, truth, _ = synthetic_head(rng, n=20000)
    turn = Rotation.from_euler("z", -90, degrees=True)  # the +y camera seen as a +x camera
    a_pts, a_lab = front_view(pts, labels)
    b_pts, b_lab = front_view(turn.apply(pts), labels)
    fused = np.vstack([a_pts, turn.inv().apply(b_pts)])
    fused_lab = np.r_[a_lab, b_lab]
    cams = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
    (blind,) = find_picking_points(fused, fused_lab, dataclasses.replace(CORRECTED, view_free=False))
    (corr,) = find_picking_points(fused, fused_lab, CORRECTED, view_point=cams)
    assert blind.fruit_ball_centroid[0] > 0.003 and blind.fruit_ball_centroid[1] > 0.003  # R/3 each way
    err_blind, err_corr = np.linalg.norm(blind.point - truth), np.linalg.norm(corr.point - truth)
    assert err_blind > 0.003 and err_corr < err_blind / 3, (err_blind, err_corr)
    assert np.linalg.norm(corr.ball_center[:2]) < 0.0015
    # one row of camera centres is one camera
    (one,) = find_picking_points(a_pts, a_lab, CORRECTED, view_point=cams[:1])
    (same,) = find_picking_points(a_pts, a_lab, CORRECTED, view_point=cams[0])
    np.testing.assert_allclose(one.point, same.point)
    for bad in (np.zeros((2, 2)), np.array([[np.nan, 0.0, 0.0], [0.0, 0.5, 0.0]])):
        with pytest.raises(ValueError, match="view_point"):
            find_picking_points(fused, fused_lab, CORRECTED, view_point=bad)


def test_head_axis_from_the_neck_tolerates_drooping_florets():
    """Florets start along the axis (+z) and droop to one side further out: the whole tuft's centroid is off
    the axis, the near-neck filament points are not."""
    rng = np.random.default_rng(11)
    semi = (0.012, 0.012, 0.011)
    ball = ellipsoid_surface(2000, semi, rng)
    neck = cone_tuft(800, semi[2], 0.006, np.radians(30), rng)
    t = rng.uniform(0.0, 1.0, 1500)
    droop = np.stack([0.010 + 0.02 * t, rng.normal(0.0, 0.002, len(t)), 0.018 - 0.004 * t], axis=1)
    fil = np.vstack([neck, droop])
    whole_cfg = dataclasses.replace(CORRECTED, axis_neck_radius_m=None)
    whole = pick_head(fil, ball, whole_cfg)
    neck_res = pick_head(fil, ball, CORRECTED)
    assert whole.ok and neck_res.ok
    assert np.degrees(np.arccos(whole.axis[2])) > 25
    assert np.degrees(np.arccos(neck_res.axis[2])) < 8
    assert np.linalg.norm(neck_res.point[:2]) < np.linalg.norm(whole.point[:2]) / 3
    # too few points near the neck: the whole tuft's axis
    few = dataclasses.replace(CORRECTED, axis_neck_min_points=100_000)
    np.testing.assert_allclose(pick_head(fil, ball, few).axis, whole.axis)


def test_hidden_top_correction_for_a_camera_below_the_equator():
    """Camera on +x, head axis tilted 50 degrees away from it (d·ê = -0.77): the top of the ball is behind
    its silhouette, so the visible top is R(1 - sqrt(1 - s²)) low; the correction restores the height."""
    view = np.array([0.5, 0.0, 0.0])
    errors = {}
    for deg in (-50, 20):
        rng = np.random.default_rng(21)
        rot = Rotation.from_euler("y", deg, degrees=True)
        pts, labels, truth, axis = synthetic_head(rng, semi=(0.012, 0.012, 0.012), rot=rot, n=20000)
        pts, labels = front_view(pts, labels)
        for on in (False, True):
            cfg = dataclasses.replace(CORRECTED, view_ball_radius_m=0.012, hidden_top_correction=on)
            (r,) = find_picking_points(pts, labels, cfg, view)
            errors[deg, on] = (r.point - truth) @ axis
            assert r.ok and np.linalg.norm(r.point - truth) < (0.005 if on else 0.006)
    assert errors[-50, False] < -0.0025, errors  # the junction comes out low without the correction
    assert abs(errors[-50, True]) < 0.001, errors
    assert errors[20, True] == errors[20, False]  # camera above the equator: nothing changes


def test_tuft_base_from_the_florets_around_a_hidden_neck():
    """Ball top and neck hidden (no filament point within `base_radius_m` of the axis, ball cut 5 mm below
    the junction): the junction is the visible top without the fallback, the midpoint of it and the
    florets around the neck with it."""
    rng = np.random.default_rng(5)
    ball = ellipsoid_surface(3000, (0.011, 0.011, 0.011), rng)
    ball = ball[ball[:, 2] <= 0.006]
    phi = rng.uniform(0.0, 2 * np.pi, 400)
    r = rng.uniform(0.0065, 0.0085, 400)
    fil = np.column_stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(0.011, 0.03, 400)])
    fil = np.vstack([fil, fil * [-1.0, -1.0, 1.0]])  # xy-antithetic: the axis stays on z
    off = dataclasses.replace(CORRECTED, base_fallback_radius_m=None)
    no_fallback, with_fallback = pick_head(fil, ball, off), pick_head(fil, ball, CORRECTED)
    assert no_fallback.ok and with_fallback.ok
    assert abs(no_fallback.point[2] - 0.006) < 0.0005
    assert 0.0075 < with_fallback.point[2] < 0.0095  # (6 + 11) / 2, the base clipped to top + 5 mm: 8.5
    narrow = dataclasses.replace(CORRECTED, base_fallback_radius_m=0.006)
    np.testing.assert_allclose(pick_head(fil, ball, narrow).point, no_fallback.point)


def test_fast_helpers_equal_numpy_bit_for_bit():
    from perception.geometry import median as _median
    from perception.geometry import quantile as _quantile
    from perception.heads import _voxel_index

    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 10, 11, 400, 1001):
        v = rng.normal(size=n) * 0.01
        assert _median(v) == float(np.median(v))
        for q in (0.0, 0.03, 0.5, 0.99, 1.0):
            assert _quantile(v, q) == float(np.quantile(v, q))
    pts = rng.uniform(-0.3, 0.3, (2000, 3))
    inverse, counts = _voxel_index(pts, 0.01)
    keys = np.floor((pts - pts.min(axis=0)) / 0.01).astype(np.int64)
    _, inv_ref, counts_ref = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    np.testing.assert_array_equal(inverse, inv_ref.ravel())
    np.testing.assert_array_equal(counts, counts_ref)


def test_surface_noise_ratio_tells_clean_from_noisy_surfaces():
    rng = np.random.default_rng(8)
    sphere = ellipsoid_surface(3000, (0.011, 0.011, 0.011), rng)
    plane = np.column_stack([rng.uniform(-0.05, 0.05, (4000, 2)), np.zeros(4000)])
    cfg = PickingConfig()
    for clean in (sphere, plane, sphere * 10.0):  # scale-free: a 10x larger ball looks as clean
        assert surface_noise_ratio(clean) < 0.3 < cfg.clean_noise_ratio
    for surf in (sphere, plane):
        noisy = surf + rng.normal(0.0, 0.0015, surf.shape)
        assert surface_noise_ratio(noisy) > cfg.clean_noise_ratio
    assert surface_noise_ratio(np.zeros((3, 3))) == 1.0  # too few points to judge: noisy


def test_closed_form_eigenvalues_match_numpy():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(3000, 10, 3)) * rng.uniform(1e-4, 1.0, (3000, 1, 3))  # flat to round, any scale
    pts -= pts.mean(axis=1, keepdims=True)
    cov = np.matmul(pts.transpose(0, 2, 1), pts) / 10
    cov = np.concatenate([cov, [np.eye(3), np.diag([2.0, 2.0, 1.0]), np.diag([1.0, 3.0, 3.0])]])
    low, mid = two_smallest_eigvals(cov)
    ref = np.linalg.eigvalsh(cov)
    top = ref[:, 2]
    np.testing.assert_array_less(np.abs(low - ref[:, 0]), 1e-12 * top + 1e-300)
    np.testing.assert_array_less(np.abs(mid - ref[:, 1]), 1e-12 * top + 1e-300)


def test_clean_clouds_take_the_junction_from_the_visible_neck():
    """A rule point far below the junction (`top_quantile` 0.5: the ball's middle) is replaced by the
    centre of the filament / fruit-ball contact on a clean cloud, kept on a noisy one or near agreement."""
    rng = np.random.default_rng(4)
    pts, labels, truth, _ = synthetic_head(rng, semi=(0.011, 0.011, 0.011), n=3000)
    fil, ball = pts[labels == FILAMENT], pts[labels == FRUIT_BALL]
    low = dataclasses.replace(CORRECTED, top_quantile=0.5, junction_clip_m=0.0)
    rule = pick_head(fil, ball, low, clean=False)
    contact = pick_head(fil, ball, low, clean=True)
    assert rule.ok and contact.ok
    assert np.linalg.norm(rule.point - truth) > 0.008
    assert np.linalg.norm(contact.point - truth) < 0.0015
    np.testing.assert_allclose(contact.axis, rule.axis)
    # the default clean_cloud=None means "not clean" for one head; True in the config turns it on
    np.testing.assert_allclose(pick_head(fil, ball, low).point, rule.point)
    on = dataclasses.replace(low, clean_cloud=True)
    np.testing.assert_allclose(pick_head(fil, ball, on).point, contact.point)
    # within the gate of the rule's point, or with the contact estimate off, the rule's point stays
    wide = dataclasses.replace(low, neck_contact_gate_m=0.05)
    np.testing.assert_allclose(pick_head(fil, ball, wide, clean=True).point, rule.point)
    off = dataclasses.replace(low, neck_contact_max_gap_m=None)
    np.testing.assert_allclose(pick_head(fil, ball, off, clean=True).point, rule.point)
    # whole-cloud entry: judged clean from the cloud itself; with depth-like noise, judged noisy
    (auto,) = find_picking_points(pts, labels, low)
    np.testing.assert_allclose(auto.point, contact.point)
    noisy_pts = pts + rng.normal(0.0, 0.0015, pts.shape)
    (noisy,) = find_picking_points(noisy_pts, labels, low)
    (forced,) = find_picking_points(noisy_pts, labels, dataclasses.replace(low, clean_cloud=False))
    np.testing.assert_allclose(noisy.point, forced.point)
    # the paper's rule never changes
    paper = PickingConfig()
    plain = pick_head(fil, ball, paper).point
    np.testing.assert_allclose(pick_head(fil, ball, paper, clean=True).point, plain)


def test_clean_clouds_join_small_ball_pieces_by_size():
    """A 5-point piece of the ball 15 mm off (beyond `merge_gap_m`) joins the head's ball on a clean cloud
    and is left out (too small to be a head, nor joined) on a noisy one."""
    rng = np.random.default_rng(9)
    pts, labels, _, _ = synthetic_head(rng, semi=(0.011, 0.011, 0.011), n=600)
    piece = np.array([0.026, 0.0, -0.004]) + rng.normal(0.0, 0.0008, (5, 3))
    pts = np.vstack([pts, piece])
    labels = np.r_[labels, np.full(5, FRUIT_BALL)]
    n_ball = int((labels == FRUIT_BALL).sum())
    clean = find_picking_points(pts, labels, dataclasses.replace(CORRECTED, clean_cloud=True))
    noisy = find_picking_points(pts, labels, dataclasses.replace(CORRECTED, clean_cloud=False))
    assert [r.n_fruit_ball for r in clean if r.ok] == [n_ball]
    assert [r.n_fruit_ball for r in noisy if r.ok] == [n_ball - 5]


def test_fit_sphere_on_a_cap_with_outliers():
    """A 60-degree cap of a 12 mm sphere: the fit finds the centre; bract-like outliers barely move it."""
    rng = np.random.default_rng(11)
    centre, radius = np.array([0.1, -0.2, 0.7]), 0.012
    v = rng.normal(size=(400, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    cap = centre + radius * v[v[:, 0] > 0.5]  # the side facing +x only
    start = centre + np.array([0.004, 0.003, -0.002])
    c, r, resid = fit_sphere(cap, start, radius)
    assert np.linalg.norm(c - centre) < 1e-6 and abs(r - radius) < 1e-6 and resid < 1e-6
    c, r, _ = fit_sphere(cap, start, 0.011)  # a wrong radius prior: the centre slides along the cap's axis
    assert np.linalg.norm(c - centre) < 0.0015 and np.linalg.norm(c[1:] - centre[1:]) < 3e-4
    spikes = centre + radius * 1.8 * np.repeat([[0.0, 1.0, 0.0], [0.0, 0.7, -0.7]], 5, axis=0)
    pts = np.vstack([cap, spikes])  # 10 points 10 mm off the surface
    c, r, resid = fit_sphere(pts, start, radius)
    assert np.linalg.norm(c - centre) < 0.0015 and resid < 1e-3
    assert np.linalg.norm(pts.mean(axis=0) - centre) > 0.008
    # degenerate input never gives NaN
    c, r, resid = fit_sphere(np.zeros((5, 3)), np.zeros(3), 0.01)
    assert np.all(np.isfinite(c)) and np.isfinite(r)


def test_fits_in_is_the_obb_length_test():
    """`heads._fits_in` (the box-diagonal shortcut, else the OBB) answers as the OBB's longest edge does,
    for elongated tilted sets whose edge lies below, near and above the limit."""
    from perception.heads import _fits_in

    rng = np.random.default_rng(26)
    for _ in range(200):
        pts = rng.normal(size=(int(rng.integers(4, 300)), 3)) * rng.uniform(0.002, 0.03, size=3)
        pts = Rotation.random(random_state=rng).apply(pts)
        edge = oriented_bounding_box(pts).extents[0]
        for limit in (0.5 * edge, edge * (1 - 1e-12), edge, 1.2 * edge, 2.0 * edge):
            assert _fits_in(pts, limit) == (edge <= limit)


def test_ids_are_np_unique_of_non_negative_ids():
    from perception.heads import _ids

    rng = np.random.default_rng(25)
    for n, top in ((0, 1), (1, 1), (50, 3), (400, 60)):
        x = rng.integers(0, top, size=n)
        np.testing.assert_array_equal(_ids(x), np.unique(x))
        assert _ids(x).dtype == np.unique(x).dtype


def test_box_diagonals_per_ball():
    """`heads._box_diagonals`: each ball cluster's bounding-box diagonal, as its own points' `np.ptp` give
    it, in one pass over interleaved clusters; noise points (-1) are left out."""
    from perception.heads import _box_diagonals

    rng = np.random.default_rng(23)
    ball = rng.normal(scale=0.01, size=(300, 3))
    lab = rng.choice([-1, 0, 2, 5], size=300)
    got = _box_diagonals(ball, lab)
    assert sorted(got) == [0, 2, 5]
    for b, diag in got.items():
        assert diag == pytest.approx(float(np.linalg.norm(np.ptp(ball[lab == b], axis=0))), rel=1e-15)
    assert _box_diagonals(ball, np.full(300, -1)) == {}


def test_pieces_of_few_points_are_the_sparse_graph_components():
    """`heads._pieces` on a few points (no tree, no sparse graph) gives scipy's components of the
    `query_pairs` graph, numbered alike, also with pairs exactly `eps` apart (a lattice of eps steps)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    from perception.heads import _pieces

    rng = np.random.default_rng(24)
    eps = 0.006
    for trial in range(300):
        n = int(rng.integers(1, 33))
        if trial % 2:
            pts = rng.uniform(0.0, 0.03, size=(n, 3))
        else:
            pts = 0.1 + rng.integers(0, 5, size=(n, 3)) * eps
        pairs = cKDTree(pts).query_pairs(eps, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        np.testing.assert_array_equal(_pieces(pts, eps), connected_components(graph, directed=False)[1])
    many = rng.uniform(0.0, 0.05, size=(200, 3))  # the tree path
    pairs = cKDTree(many).query_pairs(eps, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(200, 200))
    np.testing.assert_array_equal(_pieces(many, eps), connected_components(graph, directed=False)[1])


def _fit_sphere_loop(x, c, r0, radius_weight=1.0, huber_m=0.002, iterations=10):
    """The sphere fit's Gauss-Newton / IRLS steps written out plainly (the full Jacobian, one solve per step):
    the reference of `fit_spheres`."""
    c, r = np.array(c, dtype=np.float64), float(r0)
    for _ in range(iterations):
        d = x - c
        n = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        res = n - r
        w = huber_m / np.maximum(np.abs(res), huber_m)
        jac = np.hstack([-d / n[:, None], -np.ones((len(x), 1))])
        lhs = jac.T @ (jac * w[:, None]) + 1e-12 * np.eye(4)
        rhs = -(jac * w[:, None]).T @ res
        lhs[3, 3] += radius_weight * len(x)
        rhs[3] -= radius_weight * len(x) * (r - r0)
        step = np.linalg.solve(lhs, rhs)
        c, r = c + step[:3], r + step[3]
        if np.linalg.norm(step) < 1e-7:
            break
    return c, r, float(np.median(np.abs(np.linalg.norm(x - c, axis=1) - r)))


def test_fit_spheres_batch_matches_each_set_alone():
    """Caps of three spheres of other sizes and point counts fitted in one batch: each result is that set's
    own fit (`fit_sphere`, the plain loop) and does not depend on the other sets (a degenerate one too)."""
    rng = np.random.default_rng(21)
    sets, starts, radii = [], [], []
    for centre, radius, n in (
        ((0.1, 0.0, 0.6), 0.012, 300),
        ((-0.2, 0.1, 0.8), 0.009, 40),
        ((0, 0, 1), 0.014, 900),
    ):
        v = rng.normal(size=(n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        cap = (
            np.asarray(centre)
            + radius * v[v[:, 2] > 0.2]
            + rng.normal(0, 3e-4, size=(int((v[:, 2] > 0.2).sum()), 3))
        )
        sets.append(cap)
        starts.append(cap.mean(axis=0) - np.array([0.0, 0.0, 0.004]))
        radii.append(0.011)
    batch = fit_spheres(sets, starts, radii, 1.0, 0.002)
    for (c, r, resid), x, c0, r0 in zip(batch, sets, starts, radii):
        rc, rr, rres = _fit_sphere_loop(x, c0, r0)
        np.testing.assert_allclose(c, rc, rtol=0, atol=1e-12)
        assert abs(r - rr) < 1e-12 and abs(resid - rres) < 1e-12
        alone = fit_sphere(x, c0, r0)
        np.testing.assert_array_equal(alone[0], c)
        assert alone[1:] == (r, resid)
    # a degenerate set in the batch: finite, and the others unchanged
    mixed = fit_spheres(
        [sets[0], np.zeros((5, 3)), sets[2]], [starts[0], np.zeros(3), starts[2]], [0.011] * 3
    )
    assert all(np.all(np.isfinite(c)) and np.isfinite(r) for c, r, _ in mixed)
    for got, want in zip((mixed[0], mixed[2]), (batch[0], batch[2])):
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:] == want[1:]
    assert fit_spheres([], [], []) == []


def test_a_cloud_of_heads_gets_the_picks_of_each_head_alone():
    """`find_picking_points` fits the balls of all heads at once (`fit_spheres`): each pick is the one
    `pick_head` gives that head's points alone, the sphere fit, the learned correction and the confidence
    included (three tilted heads seen from +x, realistic-noise branch)."""
    rng = np.random.default_rng(22)
    parts = [
        synthetic_head(rng, rot=Rotation.from_euler("x", a, degrees=True), centre=(0, 0.07 * i, 0), n=6000)
        for i, a in enumerate((-25, 10, 35))
    ]
    pts, labels = front_view(np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
    cam = np.array([0.5, 0.07, 0.05])
    cfg = dataclasses.replace(CORRECTED, clean_cloud=False)
    picks = find_picking_points(pts, labels, cfg, view_point=cam)
    assert len(picks) == 3 and all(p.ok and p.expected_error_mm is not None for p in picks)
    heads, clean = head_point_sets(pts, labels, cfg)
    alone = sorted((pick_head(f, b, cfg, cam, clean=clean) for f, b in heads), key=lambda r: -r.confidence)
    for got, want in zip(picks, alone):
        for key in ("point", "axis", "ball_center"):
            np.testing.assert_allclose(getattr(got, key), getattr(want, key), rtol=0, atol=1e-12)
        assert got.confidence == pytest.approx(want.confidence, abs=1e-12)
        assert got.expected_error_mm == pytest.approx(want.expected_error_mm, abs=1e-9)
        assert (got.n_filament, got.n_fruit_ball) == (want.n_filament, want.n_fruit_ball)


def test_corrected_rule_ball_fit_on_a_ball_hidden_on_one_side():
    """Single view from +x with the -y half of the ball hidden (drooping florets on bloom heads): the view
    shift alone leaves the ball centre ~R/2 sideways and tilts the axis; the sphere fit removes it."""
    rng = np.random.default_rng(12)
    pts, labels, truth, _ = synthetic_head(rng, semi=(0.012, 0.012, 0.012), n=20000)
    pts, labels = front_view(pts, labels)
    keep = (labels != FRUIT_BALL) | (pts[:, 1] > -0.004)
    pts, labels = pts[keep], labels[keep]
    view = np.array([0.5, 0.0, 0.0])
    # the whole tuft's axis (axis_neck_radius_m=None) isolates the fit's effect on the centre and the axis
    plain_cfg = dataclasses.replace(CORRECTED, ball_fit=False, axis_neck_radius_m=None)
    (plain,) = find_picking_points(pts, labels, plain_cfg, view)
    (fitted,) = find_picking_points(pts, labels, CORRECTED, view_point=view)
    side_plain = abs(plain.point[1] - truth[1])  # across the view: what the fit is for
    side_fit = abs(fitted.point[1] - truth[1])
    assert abs(plain.ball_center[1]) > 0.0025 and side_plain > 0.0012, side_plain
    assert abs(fitted.ball_center[1]) < 0.001 and side_fit < 0.0005 and side_fit < side_plain / 3, side_fit
    assert abs(fitted.axis[1]) < abs(plain.axis[1]) / 3
    # depth (x) component of the centre is the view-shifted centroid's, not the fit's
    assert fitted.ball_center[0] == pytest.approx(plain.ball_center[0], abs=1e-4)
    # a ball whose points do not lie on a sphere (depth noise) keeps the view-shifted centroid
    noisy = pts.copy()
    is_ball = labels == FRUIT_BALL
    noisy[is_ball, 0] += rng.normal(0.0, 0.006, int(is_ball.sum()))
    (np_plain,) = find_picking_points(noisy, labels, dataclasses.replace(CORRECTED, ball_fit=False), view)
    (np_fit,) = find_picking_points(noisy, labels, CORRECTED, view_point=view)
    np.testing.assert_allclose(np_fit.point, np_plain.point, atol=1e-12)


def test_obb_of_a_box_and_fallback_on_planar_points():
    rng = np.random.default_rng(5)
    grid = np.linspace(-1.0, 1.0, 9)
    box = np.array(np.meshgrid(grid, grid, grid)).reshape(3, -1).T * [0.03, 0.02, 0.01]  # lattice: exact PCA
    box = Rotation.from_euler("z", 40, degrees=True).apply(box) + rng.uniform(-1, 1, 3)
    obb = oriented_bounding_box(box)
    np.testing.assert_allclose(obb.extents, [0.06, 0.04, 0.02], atol=1e-9)
    planar = box * [1.0, 1.0, 0.0]  # hull fails: PCA on all points, zero third edge
    obb = oriented_bounding_box(planar)
    assert obb.extents[2] == pytest.approx(0.0, abs=1e-12) and np.all(np.isfinite(obb.axes))
    one = oriented_bounding_box(np.ones((1, 3)))
    np.testing.assert_allclose(one.extents, 0.0)


# ---------------------------------------------------------------------------------------- degenerate


def _head_cloud() -> tuple[np.ndarray, np.ndarray]:
    pts, labels, _, _ = synthetic_head(np.random.default_rng(6), n=200)
    return pts, labels


@pytest.mark.parametrize("variant", ["paper", "corrected"])
@pytest.mark.parametrize(
    "case, expected",
    [
        ("empty", {"empty_cloud"}),
        ("only_leaves", {"no_head_points"}),
        ("one_filament_point", {"too_few_points"}),
        ("only_fruit_ball", {"no_filament"}),
        ("only_filament", {"no_fruit_ball"}),
        ("coplanar_ball", {"degenerate_obb"}),
        ("collinear_ball", {"degenerate_obb"}),
        # coincident ball points: thinned to one point (the default config), no ball to pair with
        ("identical_ball", {"degenerate_obb", "degenerate_axis", "unpaired"}),
        ("coincident_centroids", {"degenerate_axis"}),
        ("few_of_both", {"too_few_points"}),
        ("nan_only", {"empty_cloud"}),
    ],
)
def test_degenerate_inputs_give_a_reason_not_an_exception(case, expected, variant):
    rng = np.random.default_rng(7)
    pts, labels = _head_cloud()
    ball = pts[labels == FRUIT_BALL]
    fil = pts[labels == FILAMENT]
    leaves = rng.uniform(-0.1, 0.1, size=(300, 3))
    if case == "empty":
        p, lab = np.zeros((0, 3)), np.zeros(0, np.int64)
    elif case == "only_leaves":
        p, lab = leaves, rng.choice([LEAF, STEM], size=300)
    elif case == "one_filament_point":
        p, lab = np.vstack([ball, [[0.0, 0.0, 0.012]]]), np.r_[np.full(len(ball), FRUIT_BALL), FILAMENT]
    elif case == "only_fruit_ball":
        p, lab = ball, np.full(len(ball), FRUIT_BALL)
    elif case == "only_filament":
        p, lab = fil, np.full(len(fil), FILAMENT)
    elif case in ("coplanar_ball", "collinear_ball", "identical_ball"):
        flat = ball.copy()
        flat[:, 2] = 0.0
        if case == "collinear_ball":
            flat[:, 1] = 0.0
        if case == "identical_ball":
            flat[:] = [0.0, 0.0, 0.0]
        p, lab = np.vstack([fil, flat]), np.r_[np.full(len(fil), FILAMENT), np.full(len(ball), FRUIT_BALL)]
    elif case == "coincident_centroids":
        # a filament ring around the ball's equator: both centroids at the origin
        phi = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        ring = np.stack([0.016 * np.cos(phi), 0.016 * np.sin(phi), np.zeros_like(phi)], axis=1)
        p, lab = np.vstack([ring, ball]), np.r_[np.full(60, FILAMENT), np.full(len(ball), FRUIT_BALL)]
    elif case == "few_of_both":
        p, lab = np.vstack([fil[:5], ball[:5]]), np.r_[np.full(5, FILAMENT), np.full(5, FRUIT_BALL)]
    else:  # nan_only
        p, lab = np.full((10, 3), np.nan), np.zeros(10, np.int64)
    res = find_picking_points(p, lab, PickingConfig(variant=variant))
    assert_sane(res)
    assert not any(r.ok for r in res)
    assert {r.reason for r in res} <= expected, [r.reason for r in res]


def test_unpaired_tuft_and_ball_are_reported():
    rng = np.random.default_rng(8)
    pts, labels, truth, _ = synthetic_head(rng)
    far_tuft = cone_tuft(100, 0.0, 0.02, 0.5, rng) + [0.3, 0.0, 0.0]
    lone_ball = ellipsoid_surface(200, (0.012, 0.012, 0.01), rng) + [0.0, 0.3, 0.0]
    p = np.vstack([pts, far_tuft, lone_ball])
    lab = np.r_[labels, np.full(len(far_tuft), FILAMENT), np.full(len(lone_ball), FRUIT_BALL)]
    res = find_picking_points(p, lab)
    assert_sane(res)
    assert res[0].ok and np.linalg.norm(res[0].point - truth) < 3e-4
    assert sorted(r.reason for r in res[1:]) == ["unpaired", "unpaired"]


def test_nan_rows_are_ignored_and_rgb_columns_accepted():
    pts, labels = _head_cloud()
    (ref,) = find_picking_points(pts, labels)
    rgb = np.random.default_rng(9).uniform(0, 1, size=(len(pts), 3))
    p6 = np.hstack([pts, rgb]).astype(np.float32)
    p6 = np.vstack([p6, np.full((3, 6), np.nan, np.float32)])
    (res,) = find_picking_points(p6, np.r_[labels, [0, 1, 2]])
    np.testing.assert_allclose(res.point, ref.point, atol=1e-6)  # float32 round-off only


@pytest.mark.parametrize(
    "points, labels, match",
    [
        (np.zeros((5, 4)), np.zeros(5, np.int64), "shape"),
        (np.zeros(5), np.zeros(5, np.int64), "shape"),
        (np.zeros((5, 3)), np.zeros(4, np.int64), "labels must have shape"),
        (np.zeros((5, 3)), np.zeros((5, 1), np.int64), "labels must have shape"),
        (np.zeros((5, 3)), np.zeros(5, np.float32), "integer"),
        (np.zeros((5, 3)), np.zeros(5, bool), "integer"),
        (np.array([["a", "b", "c"]]), np.zeros(1, np.int64), "float"),
    ],
)
def test_caller_bugs_raise_value_error(points, labels, match):
    with pytest.raises(ValueError, match=match):
        find_picking_points(points, labels)


def test_config_validation_names_the_field():
    for kwargs, name in [
        ({"cluster_eps_m": 0.0}, "cluster_eps_m"),
        ({"cluster_min_points": 0}, "cluster_min_points"),
        ({"cluster_min_points": 2.5}, "cluster_min_points"),
        ({"max_pair_gap_m": -1.0}, "max_pair_gap_m"),
        ({"min_fruit_ball_points": 3}, "min_fruit_ball_points"),
        ({"variant": "fancy"}, "variant"),
        ({"top_quantile": 0.2}, "top_quantile"),
        ({"base_radius_m": 0.0}, "base_radius_m"),
        ({"view_bias_ball": -1.0}, "view_bias_ball"),
        ({"view_ball_radius_m": 0.5}, "view_ball_radius_m"),
        ({"expected_ball_size_m": (0.04, 0.01)}, "expected_ball_size_m"),
        ({"min_filament_points": True}, "min_filament_points"),
        ({"ball_fit": 1}, "ball_fit"),
        ({"ball_fit_huber_m": 0.0}, "ball_fit_huber_m"),
        ({"ball_fit_radius_weight": -1.0}, "ball_fit_radius_weight"),
        ({"ball_fit_max_residual_m": 1.0}, "ball_fit_max_residual_m"),
        ({"ball_fit_max_shift_m": 0.0}, "ball_fit_max_shift_m"),
        ({"min_ball_fit_points": 2}, "min_ball_fit_points"),
        ({"split_merged_balls": "yes"}, "split_merged_balls"),
        ({"min_head_separation_m": 0.5}, "min_head_separation_m"),
        ({"min_ball_separation_m": 0.0}, "min_ball_separation_m"),
        ({"hidden_top_correction": None}, "hidden_top_correction"),
        ({"junction_clip_m": -0.001}, "junction_clip_m"),
        ({"base_fallback_radius_m": 0.003}, "base_fallback_radius_m"),
        ({"hidden_top_max_s": 1.5}, "hidden_top_max_s"),
        ({"join_ball_pieces": 0}, "join_ball_pieces"),
        ({"join_one_neck": "yes"}, "join_one_neck"),
        ({"ball_trim_radius_m": 0.005}, "ball_trim_radius_m"),
        ({"ball_trim_min_fraction": 1.5}, "ball_trim_min_fraction"),
        ({"min_head_separation_m": 0.004}, "min_head_separation_m"),
        ({"max_head_extent_m": 0.01}, "max_head_extent_m"),
        ({"axis_neck_radius_m": 0.001}, "axis_neck_radius_m"),
        ({"axis_neck_min_points": 0}, "axis_neck_min_points"),
        ({"axis_neck_view_bias": 3.0}, "axis_neck_view_bias"),
        ({"clean_cloud": "auto"}, "clean_cloud"),
        ({"clean_noise_ratio": 0.0}, "clean_noise_ratio"),
        ({"clean_join_min_points": 0}, "clean_join_min_points"),
        ({"neck_contact_max_gap_m": 0.1}, "neck_contact_max_gap_m"),
        ({"neck_contact_band_m": -0.001}, "neck_contact_band_m"),
        ({"neck_contact_view_bias_m": 0.02}, "neck_contact_view_bias_m"),
        ({"neck_contact_gate_m": 0.1}, "neck_contact_gate_m"),
    ]:
        with pytest.raises(ValueError, match=name):
            PickingConfig(**kwargs)
    with pytest.raises(dataclasses.FrozenInstanceError):
        PickingConfig().variant = "corrected"  # type: ignore[misc]
    with pytest.raises(ValueError, match="PickingConfig"):
        find_picking_points(np.zeros((1, 3)), np.zeros(1, np.int64), cfg={"variant": "paper"})  # type: ignore


# ---------------------------------------------------------------------------------------- multi-head


def three_heads(rng: np.random.Generator, spacing: float = 0.045):
    clouds, truths = [], []
    specs = [
        ((0.0, 0.0, 0.8), Rotation.identity()),
        ((spacing, 0.0, 0.78), Rotation.from_euler("y", 30, degrees=True)),
        ((0.0, spacing, 0.82), Rotation.from_euler("x", -25, degrees=True)),
    ]
    for centre, rot in specs:
        pts, labels, truth, _ = synthetic_head(rng, rot=rot, centre=centre, n=600)
        clouds.append((pts, labels))
        truths.append(truth)
    stem = np.stack([np.zeros(200), np.zeros(200), np.linspace(0.0, 0.75, 200)], axis=1)
    pts = np.vstack([c[0] for c in clouds] + [stem])
    labels = np.concatenate([c[1] for c in clouds] + [np.full(200, STEM)])
    return pts, labels, np.array(truths)


def test_touching_balls_of_two_heads_are_split_by_the_corrected_rule():
    """Two heads 22 mm apart: their balls form ONE DBSCAN cluster, their narrow tufts two. The paper variant
    keeps the plain head separation (one merged head); the corrected one splits the ball between the tufts
    once the cluster is longer than `max_head_extent_m` (by default 58 mm: this 47.6 mm cluster fits in one
    head's ball and stays one head; our generator keeps heads 60-70 mm apart)."""
    rng = np.random.default_rng(13)
    semi = (0.0128, 0.0124, 0.0108)
    pts, labels, truths = [], [], []
    for x in (0.0, 0.022):
        ball = ellipsoid_surface(800, semi, rng) + [x, 0.0, 0.8]
        tuft = cone_tuft(400, semi[2], 0.02, np.radians(12), rng) + [x, 0.0, 0.8]
        pts += [tuft, ball]
        labels += [np.full(len(tuft), FILAMENT), np.full(len(ball), FRUIT_BALL)]
        truths.append([x, 0.0, 0.8 + semi[2]])
    pts, labels, truths = np.vstack(pts), np.concatenate(labels), np.array(truths)
    paper = [r for r in find_picking_points(pts, labels) if r.ok]
    assert len(paper) == 1 and paper[0].n_fruit_ball == 3200  # merged: one head
    assert len([r for r in find_picking_points(pts, labels, CORRECTED) if r.ok]) == 1
    # heads this close (22 mm) lie below the default extent and neck separation (35 mm): narrow both
    close_heads = dataclasses.replace(CORRECTED, max_head_extent_m=0.04, min_head_separation_m=0.015)
    corr = [r for r in find_picking_points(pts, labels, close_heads) if r.ok]
    assert len(corr) == 2
    got = np.array(sorted((r.point for r in corr), key=lambda p: p[0]))
    np.testing.assert_allclose(got, truths, atol=0.0015)
    assert sorted(r.n_filament for r in corr) == [800, 800]
    assert all(abs(r.n_fruit_ball - 1600) < 250 for r in corr)
    # one head whose tuft DBSCAN splits in two (bases at one neck) is NOT split
    one_ball = ellipsoid_surface(800, semi, rng)
    halves = cone_tuft(400, semi[2], 0.02, np.radians(40), rng)
    halves = halves[np.abs(halves[:, 0]) > 0.004]  # a gap through the tuft: two filament clusters
    pts1 = np.vstack([halves, one_ball])
    lab1 = np.r_[np.full(len(halves), FILAMENT), np.full(len(one_ball), FRUIT_BALL)].astype(np.int64)
    assert len([r for r in find_picking_points(pts1, lab1, close_heads) if r.ok]) == 1


def test_small_ball_pieces_sharing_a_tuft_join_the_ball():
    """A ball piece of 6 points (below min_fruit_ball_points) 8 mm off the ball, touching the tuft: the tuft
    is split point by point between ball and piece; the corrected rule gives the piece and its filament
    points back to the ball."""
    rng = np.random.default_rng(14)
    pts, labels, truth, _ = synthetic_head(rng, n=1500)
    ball = pts[labels == FRUIT_BALL]
    spot = np.array([0.006, 0.0, 0.018])  # on the tuft, beyond DBSCAN eps from the ball
    assert 0.007 < np.min(np.linalg.norm(ball - spot, axis=1)) < 0.011
    piece = spot + rng.uniform(-0.0005, 0.0005, (6, 3))
    pts = np.vstack([pts, piece])
    labels = np.r_[labels, np.full(6, FRUIT_BALL)].astype(np.int64)
    n_fil = int((labels == FILAMENT).sum())
    paper = find_picking_points(pts, labels)
    assert paper[0].ok and paper[0].n_filament < n_fil  # plain separation: the piece takes tuft points
    (corr,) = find_picking_points(pts, labels, CORRECTED)
    assert corr.ok and corr.n_filament == n_fil and corr.n_fruit_ball == len(ball) + 6
    assert np.linalg.norm(corr.point - truth) < 0.0015


def test_ball_seen_in_two_pieces_under_one_tuft_is_one_head():
    """An 8 mm band across the ball hidden (a leaf): two large ball pieces share the tuft; the corrected
    rule joins them into one head at the junction, the paper rule keeps two lopsided heads."""
    rng = np.random.default_rng(31)
    pts, labels, truth, _ = synthetic_head(rng, n=600)
    keep = (labels != FRUIT_BALL) | (np.abs(pts[:, 1]) > 0.004)
    pts, labels = pts[keep], labels[keep]
    # whole-tuft axis: the neck axis makes one lopsided piece less wrong and would blur the comparison
    apart_cfg = dataclasses.replace(CORRECTED, join_ball_pieces=False, axis_neck_radius_m=None)
    apart = find_picking_points(pts, labels, apart_cfg)
    assert len([r for r in apart if r.ok]) == 2
    assert all(np.linalg.norm(r.point - truth) > 0.005 for r in apart)
    res = find_picking_points(pts, labels, CORRECTED)
    assert_sane(res)
    assert len(res) == 1 and res[0].ok and res[0].n_fruit_ball == int((labels == FRUIT_BALL).sum())
    assert np.linalg.norm(res[0].point - truth) < 0.002
    assert len([r for r in find_picking_points(pts, labels) if r.ok]) == 2  # paper variant unchanged


def test_ball_in_pieces_far_apart_joins_by_size_but_not_a_neighbours_tuft():
    """A sparse ball seen as two pieces 14 mm apart (a band across it hidden), beyond `merge_gap_m`: the
    tuft is split point by point between them and the plain separation makes two lopsided heads. The
    corrected rule joins the pieces (their union fits in one head's ball). A second tuft with its own base
    ~37 mm away (beyond `min_head_separation_m`) that touches only one piece (its own ball hidden) keeps
    that piece: two strong, distinct tufts with bases apart are two heads."""
    rng = np.random.default_rng(41)
    pts, labels, truth, _ = synthetic_head(rng, n=300)
    ball = pts[labels == FRUIT_BALL]
    keep = (labels == FILAMENT) | (np.abs(pts[:, 0]) > 0.007)
    pts, labels = pts[keep], labels[keep]
    assert len([r for r in find_picking_points(pts, labels) if r.ok]) == 2
    res = find_picking_points(pts, labels, CORRECTED)
    assert_sane(res)
    ok = [r for r in res if r.ok]
    assert len(ok) == 1 and ok[0].n_fruit_ball == int((labels == FRUIT_BALL).sum()) < len(ball)
    assert np.linalg.norm(ok[0].point - truth) < 0.003
    # only the -x piece with the -x half of the tuft, and a tuft of another head on the +x piece
    half = (labels == FRUIT_BALL) | (pts[:, 0] < -0.006)
    other = cone_tuft(150, 0.0, 0.02, np.radians(20), rng) + [0.03, 0.0, 0.006]
    pts2 = np.vstack([pts[half], other])
    lab2 = np.r_[labels[half], np.full(len(other), FILAMENT)].astype(np.int64)
    ok2 = [r for r in find_picking_points(pts2, lab2, CORRECTED) if r.ok]
    assert len(ok2) == 2
    no_veto = dataclasses.replace(CORRECTED, min_head_separation_m=0.1)  # bases never "apart"
    assert len([r for r in find_picking_points(pts2, lab2, no_veto) if r.ok]) == 1


def big_bracted_head(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A big head seen sparsely: ball (semi-axes 13.5, 13.5, 12 mm, 500 points), 12 reflexed bracts 30 mm
    long (fruit-ball labelled, 300 points: the ball's points span 87 mm, beyond `max_head_extent_m`) and a
    wide tuft (55 degrees, 600 points); (ball + bract points (Nb, 3), tuft points (Nf, 3), true junction)."""
    semi = (0.0135, 0.0135, 0.012)
    ball = ellipsoid_surface(250, semi, rng)
    ang = np.repeat(np.linspace(0.0, 2 * np.pi, 12, endpoint=False), 25)
    t = np.tile(np.linspace(0.0, 1.0, 25), 12)
    rad = semi[0] + 0.030 * t
    bracts = np.stack([rad * np.cos(ang), rad * np.sin(ang), -0.004 - 0.012 * t], axis=1)
    tuft = cone_tuft(300, semi[2], 0.03, np.radians(55), rng)
    return np.vstack([ball, bracts]), tuft, np.array([0.0, 0.0, semi[2]])


def _cloud(tuft: np.ndarray, ball: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    labels = np.r_[np.full(len(tuft), FILAMENT), np.full(len(ball), FRUIT_BALL)].astype(np.int64)
    return np.vstack([tuft, ball]), labels


def test_big_sparse_head_in_two_pieces_is_one_pick():
    """A band across a big bracted head hidden: ball and tuft each fall into two clusters, one tuft half on
    each ball half, and the union (87 mm) is longer than one head's ball by `max_head_extent_m`. The old
    separation (no one-neck join, 15 mm neck separation) made two lopsided heads 16 mm off; the tuft bases
    lie at one neck, so the corrected rule joins the halves: one pick at the junction."""
    ball, tuft, truth = big_bracted_head(np.random.default_rng(5))
    pts, labels = _cloud(tuft[np.abs(tuft[:, 1]) > 0.005], ball[np.abs(ball[:, 1]) > 0.005])
    assert np.ptp(pts[labels == FRUIT_BALL], axis=0).max() > CORRECTED.max_head_extent_m
    old = dataclasses.replace(CORRECTED, join_one_neck=False, min_head_separation_m=0.015)
    before = [r for r in find_picking_points(pts, labels, old) if r.ok]
    assert len(before) == 2 and all(np.linalg.norm(r.point - truth) > 0.01 for r in before)
    res = find_picking_points(pts, labels, CORRECTED)
    assert_sane(res)
    ok = [r for r in res if r.ok]
    assert len(ok) == 1 and ok[0].n_fruit_ball == int((labels == FRUIT_BALL).sum())
    assert ok[0].n_filament >= 0.95 * int((labels == FILAMENT).sum())  # stray tips stay DBSCAN noise
    assert np.linalg.norm(ok[0].point - truth) < 0.002
    # the join alone does it here (15 mm separation); without it the halves stay two heads
    alone = dataclasses.replace(CORRECTED, min_head_separation_m=0.015)
    assert len([r for r in find_picking_points(pts, labels, alone) if r.ok]) == 1
    no_join = dataclasses.replace(CORRECTED, join_one_neck=False)
    assert len([r for r in find_picking_points(pts, labels, no_join) if r.ok]) == 2


def test_big_head_whose_tuft_splits_is_not_split_into_two_heads():
    """One big bracted ball (one DBSCAN cluster, 87 mm long) whose wide tuft falls into two clusters with
    bases ~20 mm apart: at 15 mm neck separation `_split_merged_balls` cut the ball into two heads
    (9-19 mm off); at the default 35 mm (below the 44.8 mm between two heads' necks) it is one head."""
    ball, tuft, truth = big_bracted_head(np.random.default_rng(5))
    pts, labels = _cloud(tuft[np.abs(tuft[:, 0]) > 0.008], ball)
    narrow = dataclasses.replace(CORRECTED, min_head_separation_m=0.015)
    before = [r for r in find_picking_points(pts, labels, narrow) if r.ok]
    assert len(before) == 2 and all(np.linalg.norm(r.point - truth) > 0.005 for r in before)
    ok = [r for r in find_picking_points(pts, labels, CORRECTED) if r.ok]
    assert len(ok) == 1 and ok[0].n_fruit_ball == len(ball)
    assert np.linalg.norm(ok[0].point - truth) < 0.002


def test_tuftless_neighbour_merged_into_a_big_head_is_trimmed_off():
    """Two big bracted heads 55 mm apart whose bracts touch (one DBSCAN ball cluster, 1600 points); the
    second head's tuft is hidden. Without the trim its ball drags the head's centre towards it; with
    `ball_trim_radius_m` only the points within 40 mm of the tuft base stay, and the pick moves onto the
    junction. A big head alone (only bract tips beyond 40 mm: 13.5 % < `ball_trim_min_fraction`) keeps
    every point and its pick bit for bit."""
    rng = np.random.default_rng(7)
    ball, tuft, truth = big_bracted_head(rng)
    ball2, _, _ = big_bracted_head(rng)
    pts, labels = _cloud(tuft, np.vstack([ball, ball2 + [0.055, 0.0, -0.005]]))
    off = dataclasses.replace(CORRECTED, ball_trim_radius_m=None)
    (before,) = [r for r in find_picking_points(pts, labels, off) if r.ok]
    assert before.n_fruit_ball == 1600 and np.linalg.norm(before.point - truth) > 0.0015
    res = find_picking_points(pts, labels, CORRECTED)
    assert_sane(res)
    (after,) = [r for r in res if r.ok]
    assert 600 < after.n_fruit_ball < len(ball)  # the neighbour and some own bract tips left out
    assert np.linalg.norm(after.point - truth) < 0.0005
    alone_pts, alone_lab = _cloud(tuft, ball)
    (a,) = find_picking_points(alone_pts, alone_lab, CORRECTED)
    (b,) = find_picking_points(alone_pts, alone_lab, off)
    assert a.n_fruit_ball == b.n_fruit_ball == len(ball) and np.array_equal(a.point, b.point)


def test_new_separation_is_bit_identical_where_it_does_not_trigger():
    """Clouds whose heads are neither big nor in pieces (three heads 45 mm apart, two heads 60 mm apart)
    give exactly the picks of the former separation (15 mm neck separation, no one-neck join, no trim)."""
    rng = np.random.default_rng(10)
    a, la, _, _ = synthetic_head(rng, n=600)
    b, lb, _, _ = synthetic_head(rng, centre=(0.06, 0.0, 0.0), n=600)
    old = dataclasses.replace(
        CORRECTED, join_one_neck=False, min_head_separation_m=0.015, ball_trim_radius_m=None
    )
    for pts, labels in (three_heads(rng)[:2], (np.vstack([a, b]), np.r_[la, lb])):
        new_res = find_picking_points(pts, labels, CORRECTED)
        old_res = find_picking_points(pts, labels, old)
        assert len(new_res) == len(old_res) >= 2
        for x, y in zip(new_res, old_res):
            assert x.ok == y.ok and np.array_equal(x.point, y.point) and np.array_equal(x.axis, y.axis)
            assert x.n_filament == y.n_filament and x.n_fruit_ball == y.n_fruit_ball


@pytest.mark.parametrize("variant", ["paper", "corrected"])
def test_three_heads_are_separated(variant):
    rng = np.random.default_rng(10)
    pts, labels, truths = three_heads(rng)
    perm = rng.permutation(len(pts))
    res = find_picking_points(pts[perm], labels[perm], _rule(variant))
    assert_sane(res)
    ok = [r for r in res if r.ok]
    assert len(ok) == 3 == len(res)
    found = np.array([r.point for r in ok])
    dist = np.linalg.norm(found[:, None] - truths[None], axis=2)
    assert np.all(dist.min(axis=0) < 5e-4) and len(set(dist.argmin(axis=1))) == 3
    assert sum(r.n_filament + r.n_fruit_ball for r in ok) == int(
        np.isin(labels, [FILAMENT, FRUIT_BALL]).sum()
    )


def test_touching_tufts_are_split_between_their_balls():
    """Tufts 30 mm apart merge into one filament cluster; each point goes to its nearest ball."""
    rng = np.random.default_rng(11)
    a, la, ta, _ = synthetic_head(rng, n=600)
    b, lb, tb, _ = synthetic_head(rng, centre=(0.032, 0.0, 0.0), n=600)
    res = find_picking_points(np.vstack([a, b]), np.r_[la, lb])
    ok = [r for r in res if r.ok]
    assert len(ok) == 2
    found = np.array(sorted((r.point for r in ok), key=lambda p: p[0]))
    # the split cuts the tufts' overlapping florets, which moves P1 (and ê) a little: a few mm at most
    assert np.linalg.norm(found[0] - ta) < 2e-3 and np.linalg.norm(found[1] - tb) < 2e-3


def test_deterministic_and_order_invariant():
    rng = np.random.default_rng(12)
    pts, labels, _ = three_heads(rng)
    r1 = find_picking_points(pts, labels, CORRECTED)
    r2 = find_picking_points(pts, labels, CORRECTED)
    assert [r.point.tolist() for r in r1] == [r.point.tolist() for r in r2]
    perm = rng.permutation(len(pts))
    r3 = find_picking_points(pts[perm], labels[perm], CORRECTED)
    key = lambda rs: sorted(tuple(np.round(r.point, 9)) for r in rs)  # noqa: E731
    assert key(r1) == key(r3)


def test_sparse_clouds_widen_eps():
    """A 10x sparser sampling (~6 mm spacing) still gives three whole heads, not fragments."""
    rng = np.random.default_rng(13)
    pts, labels, truths = three_heads(rng)
    keep = np.arange(len(pts)) % 10 == 0
    res = find_picking_points(
        pts[keep], labels[keep], PickingConfig(min_filament_points=10, min_fruit_ball_points=10)
    )
    ok = [r for r in res if r.ok]
    assert len(ok) == 3
    found = np.array([r.point for r in ok])
    dist = np.linalg.norm(found[:, None] - truths[None], axis=2)
    assert np.all(dist.min(axis=0) < 3e-3)


def test_dbscan_two_blobs_and_noise():
    rng = np.random.default_rng(14)
    a = rng.normal(scale=0.002, size=(300, 3))
    b = rng.normal(scale=0.002, size=(100, 3)) + 0.05
    noise = np.array([[0.5, 0.5, 0.5], [-0.5, 0.0, 0.0]])
    lab = dbscan(np.vstack([a, b, noise]), eps=0.003, min_points=4)
    assert set(lab[:300]) == {0} and set(lab[300:400]) == {1} and list(lab[400:]) == [-1, -1]
    assert dbscan(np.zeros((0, 3)), 0.01, 3).shape == (0,)


def test_pick_head_direct():
    rng = np.random.default_rng(15)
    pts, labels, truth, _ = synthetic_head(rng)
    res = pick_head(pts[labels == FILAMENT], pts[labels == FRUIT_BALL])
    assert res.ok and np.linalg.norm(res.point - truth) < 3e-4
    res = pick_head(np.zeros((0, 3)), np.zeros((0, 3)))
    assert not res.ok and res.reason == "no_head_points" and np.all(np.isfinite(res.point))


# ---------------------------------------------------------------------------------------- generated plants


def _plant_surface_errors(seeds: range, density_per_m2: float = 1.5e6) -> dict[str, list[float]]:
    """Picking errors (metres) per harvestable head on surface samples of generated plants, GT labels."""
    trimesh = pytest.importorskip("trimesh")
    plant_mod = pytest.importorskip("safflower_env.plant")
    from scipy.optimize import linear_sum_assignment

    errors: dict[str, list[float]] = {"paper": [], "corrected": []}
    for seed in seeds:
        plant = plant_mod.generate_plant(rng=seed)
        mesh = trimesh.Trimesh(plant.vertices, plant.faces, process=False)
        pts, face = trimesh.sample.sample_surface(mesh, int(mesh.area * density_per_m2), seed=seed)
        labels = plant.face_label[face].astype(np.int64)
        truth = np.array([h.picking_point for h in plant.heads])
        for variant in errors:
            res = [r for r in find_picking_points(pts, labels, _rule(variant)) if r.ok]
            pred = np.array([r.point for r in res]).reshape(-1, 3)
            dist = np.linalg.norm(truth[:, None] - pred[None], axis=2)
            rows, cols = linear_sum_assignment(np.minimum(dist, 0.05))
            matched = dict(zip(rows, dist[rows, cols]))
            errors[variant] += [matched.get(k, np.inf) for k, h in enumerate(plant.heads) if h.harvestable]
    return errors


def test_rule_on_generated_plants_with_full_coverage():
    """Surface samples of 12 generated plants (all-round coverage, like photogrammetry), GT labels."""
    errors = _plant_surface_errors(range(12))
    paper = np.array(errors["paper"])
    corrected = np.array(errors["corrected"])
    assert len(paper) >= 30
    assert np.mean(corrected <= 0.005) >= 0.99 and np.median(corrected) < 0.0015
    assert np.mean(paper <= 0.005) >= 0.9 and np.median(paper) < 0.002


def _cap(
    rng: np.random.Generator, centre: np.ndarray, radius: float, toward: np.ndarray, n: int
) -> np.ndarray:
    """`n` points of the half of a sphere that faces `toward`, uniform per projected area (one depth view)."""
    toward = toward / np.linalg.norm(toward)
    u = np.cross(toward, [0.0, 0.0, 1.0] if abs(toward[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(toward, u)
    r, phi = radius * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
    depth = np.sqrt(radius**2 - r**2)
    return centre + np.outer(r * np.cos(phi), u) + np.outer(r * np.sin(phi), v) + np.outer(depth, toward)


def test_view_direction_from_ball_caps_and_refused_all_round():
    """Heads seen from one side give the camera's direction; balls seen all round give no estimate."""
    from perception.view_free import estimate_view_direction

    rng = np.random.default_rng(5)
    toward = np.array([0.6, -0.3, 0.4])
    toward /= np.linalg.norm(toward)
    centres = [np.array([0.0, 0.0, 0.5]), np.array([0.1, 0.05, 0.45]), np.array([-0.08, 0.1, 0.55])]
    caps = [_cap(rng, c, 0.011, toward, 120) + rng.normal(0, 3e-4, (120, 3)) for c in centres]
    est = estimate_view_direction(caps)
    assert est is not None and est.heads == 3 and est.agreement > 0.9
    assert np.degrees(np.arccos(est.direction @ toward)) < 8.0
    assert 0.4 < est.offset_ratio < 0.9  # 2/3 for an ideal half sphere
    # one head flipped by a bad fit counts little against two good ones
    caps[2] = _cap(rng, centres[2], 0.011, -toward, 60)
    est = estimate_view_direction(caps)
    assert est is not None and np.degrees(np.arccos(est.direction @ toward)) < 10.0
    # whole spheres (a cloud seen from all sides): the centroids sit at the centres
    spheres = [np.vstack([_cap(rng, c, 0.011, s * toward, 150) for s in (1, -1)]) for c in centres]
    assert estimate_view_direction(spheres) is None
    assert estimate_view_direction([caps[0][:10]]) is None  # too few points to vote


def test_dense_clouds_are_thinned_to_the_rules_density():
    """A cloud 10x denser than the rule's (a close, high-resolution camera) is thinned per label to voxel
    centroids before the rule; the picks then agree with those on the sparse cloud of the same heads, and
    a cloud at the rule's density is passed through untouched (the same arrays)."""
    from perception.heads import head_spacing, thin_dense

    heads = (FILAMENT, FRUIT_BALL)
    poses = [
        ((0.0, 0.0, 0.8), Rotation.identity()),
        ((0.045, 0.0, 0.78), Rotation.from_euler("y", 30, degrees=True)),
        ((0.0, 0.045, 0.82), Rotation.from_euler("x", -25, degrees=True)),
    ]

    def cloud(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng(seed)
        parts = [synthetic_head(rng, rot=rot, centre=centre, n=n) for centre, rot in poses]
        return (
            np.vstack([p[0] for p in parts]),
            np.concatenate([p[1] for p in parts]),
            np.array([p[2] for p in parts]),
        )

    sparse, sparse_lab, truths = cloud(150, 12)
    default = PickingConfig(variant="corrected")
    assert head_spacing(sparse, sparse_lab, heads) > default.thin_below_spacing_m
    assert thin_dense(sparse, sparse_lab, default, heads)[0] is sparse
    dense, dense_lab, _ = cloud(8000, 13)
    assert head_spacing(dense, dense_lab, heads) < default.thin_below_spacing_m
    thin, thin_lab = thin_dense(dense, dense_lab, default, heads)
    for c in heads:
        n_in, n_out = int((dense_lab == c).sum()), int((thin_lab == c).sum())
        assert 0 < n_out < n_in / 3
        # every centroid lies inside its label's bounding box, and the voxels hold distinct centroids
        assert np.all(thin[thin_lab == c].min(axis=0) >= dense[dense_lab == c].min(axis=0))
        assert np.all(thin[thin_lab == c].max(axis=0) <= dense[dense_lab == c].max(axis=0))
    assert head_spacing(thin, thin_lab, heads) > 0.5 * default.thin_voxel_m
    # the order of the input points does not matter (voxel order), to rounding
    perm = np.random.default_rng(14).permutation(len(dense))
    thin2, lab2 = thin_dense(dense[perm], dense_lab[perm], default, heads)
    assert np.array_equal(lab2, thin_lab) and np.allclose(thin2, thin, rtol=0, atol=1e-12)
    # off: never thinned
    off = dataclasses.replace(default, thin_voxel_m=None)
    assert thin_dense(dense, dense_lab, off, heads)[0] is dense
    picks = [r for r in find_picking_points(dense, dense_lab, default) if r.ok]
    assert len(picks) == 3
    for r in picks:
        assert np.linalg.norm(truths - r.point, axis=1).min() < 0.002
