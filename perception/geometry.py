"""Geometry primitives shared by the picking rule and the view estimate: unit vectors, bit-exact fast
median / quantile of small arrays, a robust sphere fit (of one point set or of a batch at once)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree

__all__ = [
    "OBB",
    "UP",
    "bounds",
    "dbscan",
    "fit_sphere",
    "fit_spheres",
    "frame_from_axis",
    "median",
    "organ_spacings",
    "oriented_bounding_box",
    "quantile",
    "spacing_below",
    "surface_noise_ratio",
    "two_smallest_eigvals",
    "unit",
]

UP = np.array([0.0, 0.0, 1.0])
"""+z, the up axis (heads point up when nothing says otherwise)."""


def unit(v: np.ndarray) -> np.ndarray | None:
    """`v` / |v|, or None when |v| is below 1e-9 or not finite."""
    x = np.asarray(v, dtype=np.float64).ravel()
    n = math.sqrt(float(x.dot(x)))  # np.linalg.norm(v), bit for bit, without its per-call overhead
    if not math.isfinite(n) or n < 1e-9:
        return None
    return v / n


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(`points.min(axis=0)`, `points.max(axis=0)`) of (N, C) `points` (N >= 1; C = 3 coordinates, or any
    other count), bit for bit (a minimum or maximum does not round), ~10x faster on a few thousand rows:
    numpy reduces an (N, 3) array along axis 0 three elements at a time, the contiguous (C, N) copy along
    its rows with SIMD."""
    cols = np.ascontiguousarray(np.asarray(points).T)
    return cols.min(axis=1), cols.max(axis=1)


def quantile(values: np.ndarray, q: float) -> float:
    """`np.quantile(values, q)` of 1-D finite `values` (N >= 1), bit for bit (numpy's default "linear"
    method), without np.quantile's per-call overhead (~20x a sort of a few hundred points)."""
    s = np.sort(values)
    pos = (len(s) - 1) * q
    if pos >= len(s) - 1:
        return float(s[-1])
    lo = math.floor(pos)
    a, b, g = float(s[lo]), float(s[lo + 1]), pos - lo
    diff = b - a
    return b - diff * (1 - g) if g >= 0.5 else a + diff * g  # numpy's _lerp


def median(values: np.ndarray) -> float:
    """`np.median(values)` of 1-D finite `values` (N >= 1), bit for bit, without its per-call overhead."""
    s = np.sort(values)
    h = len(s) // 2
    return float(s[h]) if len(s) % 2 else (float(s[h - 1]) + float(s[h])) / 2.0


def fit_sphere(
    points: np.ndarray,
    center: np.ndarray,
    radius: float,
    radius_weight: float = 1.0,
    huber_m: float = 0.002,
    iterations: int = 10,
) -> tuple[np.ndarray, float, float]:
    """Robust sphere fit: Gauss-Newton on the radial residuals |x - c| - r with Huber weights (IRLS).

    The radius is pulled towards its start value by a quadratic prior of weight `radius_weight` per point,
    so a cap (one camera's view of a ball) still gives a stable centre. `fit_spheres` of one point set.

    Args:
        points: (N, 3) float metres, N >= 4, finite.
        center: (3,) start centre, metres.
        radius: start and prior radius, metres (> 0).
        radius_weight: prior strength relative to one unit-weight residual, per point (>= 0).
        huber_m: Huber threshold, metres (> 0): residuals beyond it get weight huber_m / |residual|.
        iterations: most Gauss-Newton steps.

    Returns:
        (centre (3,) float64 metres, radius metres, median absolute residual metres); NaN-free when the
        input is (a non-finite solve returns the start centre and radius with an infinite residual).
    """
    return fit_spheres([points], [center], [radius], radius_weight, huber_m, iterations)[0]


_LHS_ROWS = np.array([0, 1, 2, 6, 1, 3, 4, 7, 2, 4, 5, 8, 6, 7, 8, 9])
"""Where `fit_spheres`' 14 sums put each entry of the (4, 4) normal matrix (row-major)."""
_PAIR_A = np.array([0, 0, 0, 1, 1, 2])
_PAIR_B = np.array([0, 1, 2, 1, 2, 2])
_RIDGE = 1e-12 * np.eye(4)


def _solve_active(lhs: np.ndarray, rhs: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(H, 4) solutions of the (H, 4, 4) systems `lhs` x = `rhs` (H, 4) where `active` (H,), NaN elsewhere
    and where a system is singular."""
    if active.all():
        try:
            return np.linalg.solve(lhs, rhs[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            pass
    steps = np.full(rhs.shape, np.nan)
    for i in np.flatnonzero(active):
        try:
            steps[i] = np.linalg.solve(lhs[i], rhs[i])
        except np.linalg.LinAlgError:
            pass  # singular: this set stops where it is
    return steps


def fit_spheres(
    points: list[np.ndarray],
    centers: list[np.ndarray],
    radii: list[float],
    radius_weight: float = 1.0,
    huber_m: float = 0.002,
    iterations: int = 10,
) -> list[tuple[np.ndarray, float, float]]:
    """`fit_sphere` of H point sets at once (one set of numpy calls per Gauss-Newton step for all of them;
    each set's steps stop on their own). A set's fit does not depend on the others in the batch.

    Args:
        points: H arrays (N_h, 3) float metres, N_h >= 1, finite; centers: H start centres (3,), metres;
            radii: H start and prior radii, metres (> 0); the rest as `fit_sphere`.

    Returns:
        H (centre (3,), radius, median absolute residual) as `fit_sphere` returns them.
    """
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points]
    h = len(sets)
    if h == 0:
        return []
    sizes = np.array([len(p) for p in sets])
    xt = np.concatenate(sets).T.copy()  # (3, N): one contiguous row per coordinate
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    seg = np.repeat(np.arange(h), sizes)
    c0 = np.asarray(centers, dtype=np.float64).reshape(h, 3)
    r0 = np.asarray(radii, dtype=np.float64).reshape(h)
    ct, r = c0.T.copy(), r0.copy()  # centres as (3, H)
    prior = radius_weight * sizes.astype(np.float64)
    active = np.ones(h, dtype=bool)
    # per point: w u_a u_b (6), w u (3), w, w u res (3), w res; u = d / |d| is minus the residual's
    # derivative by the centre (by the radius: -1), so their sums are the normal equations J^T W J, -J^T W res
    terms = np.empty((14, xt.shape[1]))
    for _ in range(iterations):
        d = xt - ct.take(seg, axis=1)  # take: the fast gather
        n = (d * d).sum(axis=0)  # np.linalg.norm(d, axis=1) per point, bit for bit
        np.sqrt(n, out=n)
        np.maximum(n, 1e-12, out=n)
        res = n - r.take(seg)
        w = huber_m / np.maximum(np.abs(res), huber_m)  # Huber: 1 within huber_m (h / h is exactly 1)
        u = d / n
        wu = terms[6:9]
        np.multiply(u, w, out=wu)
        np.multiply(u.take(_PAIR_A, axis=0), wu.take(_PAIR_B, axis=0), out=terms[:6])
        terms[9] = w
        np.multiply(wu, res, out=terms[10:13])
        np.multiply(w, res, out=terms[13])
        tot = np.add.reduceat(terms, starts, axis=1)  # (14, H)
        lhs = tot.take(_LHS_ROWS, axis=0).T.reshape(h, 4, 4)
        lhs[:, 3, 3] += prior
        lhs += _RIDGE
        rhs = tot[10:14].T.copy()
        rhs[:, 3] -= prior * (r - r0)
        steps = _solve_active(lhs, rhs, active)
        ok = active & np.isfinite(steps).all(axis=1)
        if ok.all():
            ct += steps[:, :3].T
            r += steps[:, 3]
        else:
            ct[:, ok] += steps[ok, :3].T
            r[ok] += steps[ok, 3]
        active = ok & (np.sqrt((steps * steps).sum(axis=1)) >= 1e-7)
        if not active.any():
            break
    c = ct.T
    out = []
    for i, p in enumerate(sets):
        if not (np.all(np.isfinite(c[i])) and np.isfinite(r[i])):
            out.append((c0[i].copy(), float(r0[i]), float("inf")))
            continue
        resid = median(np.abs(np.linalg.norm(p - c[i], axis=1) - r[i]))
        out.append((c[i].copy(), float(r[i]), resid))
    return out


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


def frame_from_axis(axis: np.ndarray) -> np.ndarray:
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
    i, j = pairs.T.copy() if len(pairs) else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    # gathers with take: the same values as fancy indexing, cheaper
    counts = (
        w + np.bincount(i, weights=w.take(j), minlength=n) + np.bincount(j, weights=w.take(i), minlength=n)
    )
    core = counts >= min_points
    core_i, core_j = core.take(i), core.take(j)
    both = core_i & core_j
    graph = coo_matrix((np.ones(int(both.sum())), (i[both], j[both])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    labels[core] = comp[core]
    # border points: non-core points within eps of a core point take that point's cluster
    for a, b, core_a, core_b in ((i, j, core_i, core_j), (j, i, core_j, core_i)):
        sel = core_a & ~core_b & (labels.take(b) < 0)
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
    low, mid = two_smallest_eigvals(np.matmul(nb.transpose(0, 2, 1), nb) / k)
    ratio = np.sqrt(np.maximum(low, 0.0) / np.maximum(mid, 1e-30))
    return median(ratio)


def two_smallest_eigvals(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def spacing_below(points: np.ndarray, limit: float) -> bool:
    """Whether the median nearest-neighbour spacing of (N, 3) `points` (`perception.heads.point_spacing`)
    is below `limit` metres (False for N < 2): the same decision as that comparison, from the probes'
    neighbours within 2 × `limit` + 1 µm only (a bounded k-d tree query, which prunes most of the search
    where the points lie farther apart); the exact median only where the count of probes with a neighbour
    closer than `limit` leaves it open (an even count of probes, half of them)."""
    n = len(points)
    if n < 2:
        return False
    probe = points if n <= 5000 else points[:: int(np.ceil(n / 5000))]
    tree = cKDTree(points)
    dist, _ = tree.query(probe, k=[2], distance_upper_bound=2.0 * limit + 1e-6)
    m, below = len(probe), int(np.count_nonzero(dist[:, 0] < limit))
    half = m // 2
    if m % 2:
        return below > half  # the median is the (half + 1)-th smallest distance
    if below != half:  # both middle distances on one side of the limit
        return below > half
    dist, _ = tree.query(probe, k=[2])
    return median(dist[:, 0]) < limit


def organ_spacings(parts: list[np.ndarray], limit: float) -> tuple[bool, list[float | None]] | None:
    """(`spacing_below` of the union of the (N_i, 3) point sets `parts` at `limit` metres, the median
    nearest-neighbour spacing of each part, `perception.heads.point_spacing`), the same values, from one
    k-d tree per part; None (nothing computed) when the parts hold more than 5000 points together (the
    spacing's probes are then strided) or fewer than 2.

    A point's nearest other point in the union is the nearer of its nearest other point in its own part
    (the exact query each part's spacing makes anyway) and its nearest point in the other parts, which the
    decision needs only within 2 × `limit` + 1 µm (bounded queries; exact ones where `spacing_below`'s count
    leaves it open)."""
    m = sum(len(p) for p in parts)
    if m > 5000 or m < 2:
        return None
    trees = [cKDTree(p) if len(p) else None for p in parts]
    own = [t.query(p, k=[2])[0][:, 0] if t is not None else np.zeros(0) for t, p in zip(trees, parts)]
    spacings = [median(d) if len(d) >= 2 else None for d in own]

    def union(bound: float) -> np.ndarray:
        near = []
        for i, (p, d) in enumerate(zip(parts, own)):
            d = d.copy()
            for j, t in enumerate(trees):
                if j != i and t is not None and len(p):
                    np.minimum(d, t.query(p, k=1, distance_upper_bound=bound)[0], out=d)
            near.append(d)
        return np.concatenate(near)

    below, half = int(np.count_nonzero(union(2.0 * limit + 1e-6) < limit)), m // 2
    if m % 2 or below != half:
        return below > half, spacings  # as `spacing_below`
    return median(union(np.inf)) < limit, spacings
