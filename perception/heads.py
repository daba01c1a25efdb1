"""Head separation of a labelled cloud: the filament tufts and fruit balls clustered (DBSCAN), paired
tuft-to-ball, fragments merged, small balls absorbed, touching heads split (`perception.picking`'s module
docstring, points 4, 6, 11 and 12), and the noise-free check (point 9)."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from perception.geometry import UP as _UP
from perception.geometry import (
    bounds,
    dbscan,
    organ_spacings,
    oriented_bounding_box,
    spacing_below,
    surface_noise_ratio,
)
from perception.geometry import median as _median
from perception.geometry import unit as _unit
from perception.picking_types import PickingConfig
from perception.validate import check_extent

__all__ = ["CLEAN_PROBES", "is_clean", "separate", "thin_dense", "thin_dense_spacings", "validate_cloud"]

logger = logging.getLogger(__name__)


def _cluster_eps(points: np.ndarray, cfg: PickingConfig) -> float:
    """DBSCAN radius for (N, 3) `points`, metres: `cluster_eps_m` widened to `eps_spacing_factor` × the
    median nearest-neighbour spacing (sparse clouds)."""
    return _eps_for(point_spacing(points), cfg)


def _eps_for(spacing: float | None, cfg: PickingConfig) -> float:
    """`_cluster_eps` of points whose `point_spacing` is `spacing` (None: fewer than 2 points)."""
    eps = cfg.cluster_eps_m
    if spacing is not None:
        eps = max(eps, cfg.eps_spacing_factor * spacing)
    return float(eps)


def point_spacing(points: np.ndarray) -> float | None:
    """Median nearest-neighbour distance of (N, 3) `points`, metres (at most 5000 evenly strided probes);
    None for N < 2."""
    n = len(points)
    if n < 2:
        return None
    probe = points if n <= 5000 else points[:: int(np.ceil(n / 5000))]
    dist, _ = cKDTree(points).query(probe, k=[2])  # the second nearest (the first is the point)
    return _median(dist[:, 0])


def _fits_in(points: np.ndarray, limit: float) -> bool:
    """Whether the longest edge of the OBB of (N, 3) `points` (`oriented_bounding_box`) is at most `limit`
    metres. Every OBB edge is at most the points' diameter, so a bounding-box diagonal below `limit`
    (by `_BOX_MARGIN_M`) decides without the hull."""
    lo, hi = bounds(points)
    span = hi - lo
    if math.sqrt(float(span @ span)) <= limit - _BOX_MARGIN_M:
        return True
    return bool(oriented_bounding_box(points).extents[0] <= limit)


def _ids(values: np.ndarray) -> np.ndarray:
    """The sorted distinct values of a 1-D int64 array of ids >= 0: `np.unique(values)`, without its
    per-call overhead on the short label arrays of one cloud (a bincount of the ids)."""
    return np.flatnonzero(np.bincount(values))


def _voxel_index(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxels of edge `voxel` (metres) holding (N, 3) `points`, N >= 1.

    Returns:
        (inverse (N,) int64 voxel id per point, counts (V,) points per voxel); voxel ids in lexicographic
        order of the integer (x, y, z) voxel keys, as `np.unique(keys, axis=0)` numbers them (the keys are
        encoded into one int64 first, which sorts the same and is several times faster).
    """
    keys = np.floor((points - bounds(points)[0]) / voxel).astype(np.int64)
    span = bounds(keys)[1] + 1
    if float(np.prod(span.astype(np.float64))) < 2.0**62:
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:  # pragma: no cover - a cloud too wide for one int64 key at this voxel size
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return inverse.ravel(), counts


def head_spacing(xyz: np.ndarray, lab: np.ndarray, head_ids: tuple[int, ...]) -> float | None:
    """`point_spacing` of the (M, 3) cloud's head points (labels (M,) in `head_ids`), metres."""
    return point_spacing(xyz[np.isin(lab, head_ids)])


def thin_dense(
    xyz: np.ndarray, lab: np.ndarray, cfg: PickingConfig, head_ids: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """The (M, 3) cloud and its (M,) labels thinned to voxel centroids of `cfg.thin_voxel_m` per label when
    its head points are denser than `cfg.thin_below_spacing_m` (close or high-resolution cameras), so that
    the rule sees the point density it was built for; unchanged otherwise (`perception.picking`'s module
    docstring, point 13). Centroids in voxel order per label, labels ascending."""
    return thin_dense_spacings(xyz, lab, cfg, head_ids)[:2]


def thin_dense_spacings(
    xyz: np.ndarray, lab: np.ndarray, cfg: PickingConfig, head_ids: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray, list[float | None] | None]:
    """`thin_dense`, and where the cloud stays as it is and the test computed them (`organ_spacings`), the
    `point_spacing` of each label of `head_ids` (in that order; None: not computed) for `separate`."""
    if cfg.variant != "corrected" or cfg.thin_voxel_m is None:
        return xyz, lab, None
    parts = [xyz[lab == c] for c in head_ids]
    shared = organ_spacings(parts, cfg.thin_below_spacing_m)
    if shared is not None and not shared[0]:
        return xyz, lab, shared[1]
    if shared is None and not spacing_below(xyz[np.isin(lab, head_ids)], cfg.thin_below_spacing_m):
        return xyz, lab, None  # `head_spacing` at least the threshold (or fewer than 2 head points)
    pts, labs = [], []
    for c in np.unique(lab):
        p = xyz[lab == c]
        inverse, counts = _voxel_index(p, cfg.thin_voxel_m)
        sums = [np.bincount(inverse, weights=p[:, i], minlength=len(counts)) for i in range(3)]
        pts.append(np.stack(sums, axis=1) / counts[:, None])
        labs.append(np.full(len(counts), c, dtype=lab.dtype))
    return np.concatenate(pts), np.concatenate(labs), None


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


def validate_cloud(points: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    if np.isfinite(xyz).all():  # the usual case: no copies (and no per-row test)
        check_extent(xyz, "points")
        return xyz, lab
    finite = np.isfinite(xyz).all(axis=1)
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
    for t in _ids(fil_lab[fil_lab >= 0]):
        members = np.flatnonzero(fil_lab == t)
        d_min = float(dist[members].min())
        if d_min > gap:
            continue
        candidates = _ids(nearest[members][dist[members] <= min(gap, d_min + slack)])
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
    paired = _ids(owner[owner >= 0])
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
        tufts = _ids(fil_lab[(owner == b) & (fil_lab >= 0)])
        if len(tufts) == 0:
            continue
        partners = _ids(owner[np.isin(fil_lab, tufts) & (owner >= 0) & (owner != b)])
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

    for t in _ids(fil_lab[fil_lab >= 0]):
        in_t = fil_lab == t
        balls = [int(b) for b in _ids(owner[in_t & (owner >= 0)])]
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
                if not _fits_in(union, cfg.expected_ball_size_m[1]):
                    continue
                ball_lab[ball_lab == c] = b
                owner[owner == c] = b
                trees.pop(b, None)
                trees.pop(c, None)
                balls = [b if x == c else x for x in balls]
    return owner, ball_lab


def _label_noise_pieces(
    ball: np.ndarray, ball_lab: np.ndarray, first: int, cfg: PickingConfig, eps: float | None
) -> None:
    """Give the DBSCAN-noise ball points (label -1) piece ids `first`, `first + 1`, ... in place: the pieces
    connected at the clustering radius (`eps`, or `_cluster_eps(ball, cfg)` when None)."""
    noise = np.flatnonzero(ball_lab < 0)
    if not len(noise):
        return
    eps = _cluster_eps(ball, cfg) if eps is None else eps
    ball_lab[noise] = first + _pieces(ball[noise], eps)


_FEW_POINTS = 32
"""`_pieces` of at most this many points skips the k-d tree and the sparse graph (a few noise points per
cloud is the usual case, whose tree and graph cost ~0.2 ms)."""


def _pieces(points: np.ndarray, eps: float) -> np.ndarray:
    """(N,) int64 connected components of (N, 3) `points` linked within `eps` metres (`cKDTree.query_pairs`'
    test: squared distance at most eps²), numbered in the order of their first point as
    `scipy.sparse.csgraph.connected_components` numbers them."""
    n = len(points)
    if n > _FEW_POINTS:
        pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")
        graph = coo_matrix(
            (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs) else ([], ([], [])), shape=(n, n)
        )
        return connected_components(graph, directed=False)[1].astype(np.int64)
    diff = points[:, None, :] - points[None, :, :]
    near = (diff * diff).sum(axis=2) <= eps * eps
    comp = np.full(n, -1, dtype=np.int64)
    count = 0
    for v in range(n):
        if comp[v] >= 0:
            continue
        comp[v] = count
        stack = [v]
        while stack:
            u = stack.pop()
            new = np.flatnonzero(near[u] & (comp < 0))
            comp[new] = count
            stack.extend(new.tolist())
        count += 1
    return comp


def _nearest_pair(ids: list[int], gap: Callable[[int, int], float]) -> tuple[int, int] | None:
    """The pair of `ids` with the smallest finite `gap(b, c)` (the first in order on ties), or None."""
    best, pair = np.inf, None
    for i, b in enumerate(ids):
        for c in ids[i + 1 :]:
            g = gap(b, c)
            if g < best:
                best, pair = g, (b, c)
    return pair


_BOX_MARGIN_M = 1e-9
"""`_join_by_size` skips the point-to-point gap of two ball clusters whose bounding boxes lie more than
`max_pair_gap_m` plus this apart (metres; rounding), a lower bound of that gap."""


def _box_gap(box_b: tuple[np.ndarray, np.ndarray], box_c: tuple[np.ndarray, np.ndarray]) -> float:
    """Distance between two axis-aligned boxes (lo (3,), hi (3,)), metres; 0 when they overlap: a lower
    bound of the gap between any points inside them."""
    (lo_b, hi_b), (lo_c, hi_c) = box_b, box_c
    apart = np.maximum(np.maximum(lo_c - hi_b, lo_b - hi_c), 0.0)
    return float(np.sqrt(apart @ apart))


def _tuft_relation(
    base_b: np.ndarray | None,
    base_c: np.ndarray | None,
    tufts_b: np.ndarray,
    tufts_c: np.ndarray,
    cfg: PickingConfig,
) -> tuple[bool, bool]:
    """(two heads, one neck) of two ball clusters from their tuft bases ((3,) metres, None without a tuft)
    and filament cluster ids: two heads when both have a tuft, of no shared filament cluster, with bases at
    least `min_head_separation_m` apart; one neck (`join_one_neck`) when the bases are closer than that."""
    if base_b is None or base_c is None:
        return False, False
    apart = float(np.linalg.norm(base_b - base_c))
    two_heads = len(np.intersect1d(tufts_b, tufts_c)) == 0 and apart >= cfg.min_head_separation_m
    return two_heads, bool(cfg.join_one_neck and apart < cfg.min_head_separation_m)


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
    head whose own ball is hidden). With `join_one_neck` two such clusters whose tuft bases are closer
    than `min_head_separation_m` (one neck: a big head's ball in two pieces, each with part of its tuft)
    join whatever the size of their union (module docstring, point 11). Filament points go with their
    ball; noise pieces that join nothing stay noise.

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
    first_piece = int(ball_lab.max()) + 1
    _label_noise_pieces(ball, ball_lab, first_piece, cfg, eps)
    sizes = dict(zip(*[x.tolist() for x in np.unique(ball_lab, return_counts=True)]))
    min_pts = cfg.clean_join_min_points if clean else cfg.min_fruit_ball_points
    ids = [b for b in sizes if sizes[b] >= min_pts]
    trees: dict[int, cKDTree] = {}  # built when first needed
    boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    cache: dict[tuple[int, int], float] = {}

    def tree(b: int) -> cKDTree:
        if b not in trees:
            trees[b] = cKDTree(ball[ball_lab == b])
        return trees[b]

    def box(b: int) -> tuple[np.ndarray, np.ndarray]:
        if b not in boxes:
            pts = ball[ball_lab == b]
            boxes[b] = bounds(pts)
        return boxes[b]

    def base(b: int) -> np.ndarray | None:
        """Tuft base of ball b, None when it carries fewer than `min_filament_points` filament points."""
        part = fil[owner == b]
        if len(part) < cfg.min_filament_points:
            return None
        return _tuft_base(part, tree(b))

    def joinable_gap(b: int, c: int) -> float:
        """Gap between balls b and c, metres, when they may join; inf when not."""
        key = (min(b, c), max(b, c))
        if key not in cache:
            cache[key] = np.inf
            if _box_gap(box(b), box(c)) > cfg.max_pair_gap_m + _BOX_MARGIN_M:
                return np.inf  # their bounding boxes already lie farther apart than any joinable gap
            gap = float(tree(b).query(ball[ball_lab == c], k=1)[0].min())
            if gap <= cfg.max_pair_gap_m:
                two_heads, one_neck = _tuft_relation(
                    base(b),
                    base(c),
                    fil_lab[(owner == b) & (fil_lab >= 0)],
                    fil_lab[(owner == c) & (fil_lab >= 0)],
                    cfg,
                )
                union = ball[(ball_lab == b) | (ball_lab == c)]
                if one_neck or (not two_heads and _fits_in(union, cfg.max_head_extent_m)):
                    cache[key] = gap
        return cache[key]

    while len(ids) > 1:
        pair = _nearest_pair(ids, joinable_gap)
        if pair is None:
            break
        b, c = pair
        if b >= first_piece or (c < first_piece and sizes[c] > sizes[b]):
            b, c = c, b  # keep the id of a real cluster, the larger one
        ball_lab[ball_lab == c] = b
        owner[owner == c] = b
        sizes[b] += sizes.pop(c)
        ids.remove(c)
        for known in (trees, boxes):
            known.pop(b, None)
            known.pop(c, None)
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
    for b in _ids(owner[owner >= 0]):
        in_b = owner == b
        tufts = [t for t in _ids(fil_lab[in_b & (fil_lab >= 0)]) if (in_b & (fil_lab == t)).sum() >= 1]
        tufts = [t for t in tufts if int((in_b & (fil_lab == t)).sum()) >= cfg.min_filament_points]
        bmask = ball_lab == b
        if len(tufts) < 2 or int(bmask.sum()) < 2 * cfg.min_fruit_ball_points:
            continue
        bpts = ball[bmask]
        if _fits_in(bpts, cfg.max_head_extent_m):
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


def _trim_far_ball_points(
    fil: np.ndarray, owner: np.ndarray, ball: np.ndarray, ball_lab: np.ndarray, cfg: PickingConfig
) -> np.ndarray:
    """Ball clusters longer than `max_head_extent_m` that carry a tuft keep only their points within
    `ball_trim_radius_m` of the tuft base (the ball of a tuftless neighbour merged in, long bracts, stray
    points); the rest become DBSCAN noise (-1). Returns ball_lab (Nb,)."""
    if cfg.ball_trim_radius_m is None:
        return ball_lab
    out = ball_lab.copy()
    diagonal = _box_diagonals(ball, ball_lab)
    for b in _ids(owner[owner >= 0]):
        if diagonal.get(int(b), np.inf) <= cfg.max_head_extent_m - _BOX_MARGIN_M:
            continue  # the box diagonal bounds the longest OBB edge from above (below: the exact test)
        bmask = ball_lab == b
        part = fil[owner == b]
        if len(part) < cfg.min_filament_points or int(bmask.sum()) < cfg.min_fruit_ball_points:
            continue
        bpts = ball[bmask]
        # the box diagonal bounds the longest OBB edge from above: most balls skip the OBB
        lo, hi = bounds(bpts)
        if float(np.linalg.norm(hi - lo)) <= cfg.max_head_extent_m:
            continue
        if oriented_bounding_box(bpts).extents[0] <= cfg.max_head_extent_m:
            continue
        base = _tuft_base(part, cKDTree(bpts))
        far = np.linalg.norm(bpts - base, axis=1) > cfg.ball_trim_radius_m
        if far.mean() >= cfg.ball_trim_min_fraction and int((~far).sum()) >= cfg.min_fruit_ball_points:
            out[np.flatnonzero(bmask)[far]] = -1
    return out


def _box_diagonals(ball: np.ndarray, ball_lab: np.ndarray) -> dict[int, float]:
    """{ball id: the diagonal of its points' axis-aligned bounding box, metres} of (Nb, 3) `ball` points
    clustered as `ball_lab` (Nb,) (-1 ignored), all in one pass (a sort and two segment reductions)."""
    valid = ball_lab >= 0
    if not valid.any():
        return {}
    labs = ball_lab[valid]
    order = np.argsort(labs, kind="stable")
    labs, pts = labs[order], ball[valid][order]
    starts = np.flatnonzero(np.r_[True, labs[1:] != labs[:-1]])
    span = np.maximum.reduceat(pts, starts, axis=0) - np.minimum.reduceat(pts, starts, axis=0)
    return dict(zip(labs[starts].tolist(), np.sqrt((span * span).sum(axis=1)).tolist()))


CLEAN_PROBES = 250
"""Points `is_clean` probes for `surface_noise_ratio` (a quarter of its default 1000, a quarter of the k-NN
queries): on the 80 dev clouds of `data/dev_val_realistic` and `data/dev_val_off` (seed 1000, split val)
the ratio moves by at most 0.058 (realistic 0.518-0.659, noise-free 0.085-0.284 against the 0.42
threshold), and every cloud keeps its verdict."""


def is_clean(xyz: np.ndarray, cfg: PickingConfig) -> bool:
    """Whether the corrected rule treats the (M, 3) cloud as noise-free (module docstring, point 9)."""
    if cfg.variant != "corrected":
        return False
    if cfg.clean_cloud is not None:
        return bool(cfg.clean_cloud)
    return bool(surface_noise_ratio(xyz, max_probe=CLEAN_PROBES) <= cfg.clean_noise_ratio)


def separate(
    fil: np.ndarray,
    ball: np.ndarray,
    cfg: PickingConfig,
    clean: bool,
    spacings: list[float | None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Head separation: (filament clusters (Nf,), ball id per filament point (Nf,), ball clusters (Nb,)) of
    (Nf, 3) filament and (Nb, 3) fruit-ball points (module docstring, points 4 and 6); -1: none.
    `spacings`: their (`point_spacing(fil)`, `point_spacing(ball)`) when the caller has them already
    (`thin_dense_spacings`)."""
    if spacings is None:
        fil_lab = _cluster(fil, cfg)
        ball_eps = _cluster_eps(ball, cfg)
    else:
        fil_lab = _cluster(fil, cfg, _eps_for(spacings[0], cfg))
        ball_eps = _eps_for(spacings[1], cfg)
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
        ball_lab = _trim_far_ball_points(fil, owner, ball, ball_lab, cfg)
    return fil_lab, owner, ball_lab
