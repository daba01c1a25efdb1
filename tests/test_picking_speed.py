"""Tests of the picking stage's faster helpers: each gives what the plain computation it replaces gives."""

from __future__ import annotations

import numpy as np
import pytest

from perception.geometry import spacing_below
from perception.heads import point_spacing


def _clouds() -> list[np.ndarray]:
    """Random clouds of 0 to 12000 points (the last one above the 5000 probes), a grid with tied spacings
    and a cloud of duplicated points."""
    rng = np.random.default_rng(0)
    out = [rng.uniform(-0.05, 0.05, size=(n, 3)) for n in (0, 1, 2, 3, 7, 40, 301, 2000, 12000)]
    grid = np.stack(np.meshgrid(*[np.arange(6) * 0.001] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    dup = np.repeat(rng.uniform(-0.02, 0.02, size=(50, 3)), 2, axis=0)
    return [*out, grid, dup, np.vstack([grid, rng.uniform(0, 0.005, size=(20, 3))])]


def test_spacing_below_decides_as_the_median_spacing():
    """`spacing_below(p, limit)` is `point_spacing(p) < limit` (False with fewer than 2 points), also for
    limits at, just below and just above the median spacing itself and at the middle probe distances of an
    even count (where the bounded count cannot decide and the exact median is taken)."""
    from scipy.spatial import cKDTree

    for pts in _clouds():
        spacing = point_spacing(pts)
        limits = [0.0, 0.0001, 0.0007, 0.002, 0.01, 1.0]
        if spacing is not None:
            limits += [spacing, np.nextafter(spacing, 0.0), np.nextafter(spacing, 1.0)]
            probe = pts if len(pts) <= 5000 else pts[:: int(np.ceil(len(pts) / 5000))]
            d = np.sort(cKDTree(pts).query(probe, k=[2])[0][:, 0])
            h = len(d) // 2
            limits += [
                float(d[h - 1]),
                float(d[h]),
                float(np.nextafter(d[h], 1.0)),
                0.5 * float(d[h - 1] + d[h]),
            ]
        for limit in limits:
            expected = spacing is not None and spacing < limit
            assert spacing_below(pts, limit) == expected, (len(pts), limit, spacing)


@pytest.mark.parametrize("n", [2, 5, 64])
def test_spacing_below_on_an_even_split(n):
    """Half the probes close together, half far apart: the two middle distances straddle the limit, and the
    exact median decides."""
    close = np.stack([np.arange(n) * 0.0001, np.zeros(n), np.zeros(n)], axis=1)
    far = np.stack([np.arange(n) * 0.01 + 1.0, np.zeros(n), np.zeros(n)], axis=1)
    pts = np.vstack([close, far])
    spacing = point_spacing(pts)
    assert spacing is not None
    for limit in (0.00005, 0.0005, 0.005, spacing, np.nextafter(spacing, 1.0), 0.02):
        assert spacing_below(pts, limit) == (spacing < limit)


def test_bounds_are_the_column_min_and_max():
    """`bounds(p)` is `(p.min(axis=0), p.max(axis=0))` bit for bit: floats, integers, a non-contiguous view,
    one row, other column counts, and NaN (which both propagate)."""
    from perception.geometry import bounds

    rng = np.random.default_rng(1)
    cloud = rng.normal(size=(3001, 6))
    cases = [
        cloud[:, :3],  # a strided view, as `points[:, :3]`
        np.ascontiguousarray(cloud[:, :3]),
        cloud,
        cloud[:1, :3],
        np.floor(cloud[:, :3] * 1000).astype(np.int64),
        np.array([[0.0, -0.0, 1.0], [-0.0, 0.0, -1.0]]),
    ]
    nan = cloud[:, :3].copy()
    nan[17, 1] = np.nan
    cases.append(nan)
    for p in cases:
        lo, hi = bounds(p)
        assert lo.dtype == p.dtype and hi.dtype == p.dtype
        np.testing.assert_array_equal(lo, p.min(axis=0))
        np.testing.assert_array_equal(hi, p.max(axis=0))
    with pytest.raises(ValueError):
        bounds(np.zeros((0, 3)))


def test_organ_spacings_are_the_union_decision_and_each_parts_spacing():
    """`organ_spacings(parts, limit)` is (`spacing_below(union, limit)`, [`point_spacing(part)`...]) from one
    tree per part: random parts, an empty part, a one-point part, points duplicated across parts, limits at
    the union's middle distances (the exact fallback); None above 5000 points or below 2."""
    from scipy.spatial import cKDTree

    from perception.geometry import organ_spacings

    rng = np.random.default_rng(2)
    shared = rng.uniform(0, 0.02, size=(30, 3))
    cases = [
        [rng.uniform(0, 0.03, size=(200, 3)), rng.uniform(0, 0.03, size=(500, 3))],
        [rng.uniform(0, 0.03, size=(301, 3)), np.zeros((0, 3))],
        [rng.uniform(0, 0.03, size=(1, 3)), rng.uniform(0, 0.03, size=(40, 3))],
        [np.vstack([shared, rng.uniform(0, 0.02, size=(9, 3))]), np.vstack([shared, shared[:3]])],
        [rng.uniform(0, 0.01, size=(2500, 3)), rng.uniform(0, 0.01, size=(2500, 3))],
    ]
    for parts in cases:
        union = np.vstack(parts)
        d = np.sort(cKDTree(union).query(union, k=[2])[0][:, 0])
        h = len(d) // 2
        for limit in (0.0, 0.0007, 0.002, float(d[h - 1]), float(d[h]), 0.5 * float(d[h - 1] + d[h]), 1.0):
            got = organ_spacings(parts, limit)
            assert got is not None
            assert got[0] == spacing_below(union, limit), (limit, [len(p) for p in parts])
            assert got[1] == [point_spacing(p) for p in parts]
    assert organ_spacings([rng.uniform(size=(3000, 3)), rng.uniform(size=(2001, 3))], 0.001) is None
    assert organ_spacings([rng.uniform(size=(1, 3)), np.zeros((0, 3))], 0.001) is None
