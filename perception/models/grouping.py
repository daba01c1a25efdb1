"""Point grouping for PointNet-family networks: farthest point sampling, ball query, k-NN, 3-NN interpolation.

Every function computes *indices* (no gradient is needed through index selection) and has two backends:

- ``"fast"``: CPU-side libraries (``fpsample`` exact FPS, ``scipy.spatial.cKDTree``) on the tensor's numpy
  view; used automatically for CPU tensors.
- ``"torch"``: plain torch (a sequential FPS loop, ``cdist`` + ``topk``); used automatically on GPU, and
  selectable on CPU for benchmarks with :func:`grouping_backend`.
- ``"reference"``: the yanx27 PointNet++ formulation in torch (FPS loop; ball query that sorts all N indices
  and keeps the first ``k`` inside the radius in index order; k-NN by a full sort), for benchmarks and checks.

Both backends select the same sets (up to exact distance ties):

- FPS starts from the point farthest from the cloud's centroid (order independent, so the networks are
  invariant to permutations of their input points; the reference implementation draws an unseeded random
  start).
- Ball query returns the *nearest* ``k`` points within ``radius`` (distance-sorted), padded with the nearest
  point (the centroid itself). The reference returns the first ``k`` in index order, which depends on point
  order; both agree exactly whenever the ball holds at most ``k`` points.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Literal

import fpsample
import numpy as np
import torch
from scipy.spatial import cKDTree

Backend = Literal["auto", "fast", "torch", "reference"]
_BACKENDS = ("auto", "fast", "torch", "reference")
_backend: Backend = "auto"


def set_grouping_backend(name: Backend) -> None:
    """Select the grouping backend: "auto" (fast on CPU, torch on GPU), "fast", "torch" or "reference"."""
    global _backend
    if name not in _BACKENDS:
        raise ValueError(f"grouping backend must be one of {_BACKENDS}, got {name!r}")
    _backend = name


def get_grouping_backend() -> Backend:
    """The globally selected grouping backend."""
    return _backend


@contextlib.contextmanager
def grouping_backend(name: Backend) -> Iterator[None]:
    """Context manager that selects a grouping backend and restores the previous one on exit."""
    previous = _backend
    set_grouping_backend(name)
    try:
        yield
    finally:
        set_grouping_backend(previous)


def _use_fast(t: torch.Tensor) -> bool:
    if _backend == "auto":
        return t.device.type == "cpu"
    if _backend == "fast":
        return True
    return False


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float32).contiguous().numpy()


def fps_start_index(xyz: torch.Tensor) -> torch.Tensor:
    """Index of each cloud's point farthest from its centroid.

    Args:
        xyz: (B, N, 3) coordinates.

    Returns:
        (B,) int64 start indices for farthest point sampling (independent of point order up to ties).
    """
    centre = xyz.mean(dim=1, keepdim=True)
    return ((xyz - centre) ** 2).sum(-1).argmax(dim=1)


def farthest_point_sample(xyz: torch.Tensor, npoint: int) -> torch.Tensor:
    """Farthest point sampling.

    Args:
        xyz: (B, N, 3) coordinates.
        npoint: number of samples S (clamped to N).

    Returns:
        (B, S) int64 indices on ``xyz.device``, in sampling order (the first is :func:`fps_start_index`).
    """
    b, n, _ = xyz.shape
    s = min(int(npoint), n)
    start = fps_start_index(xyz)
    if _use_fast(xyz):
        pts = _np(xyz)
        st = start.cpu().numpy()
        out = np.empty((b, s), dtype=np.int64)
        for i in range(b):
            out[i] = fpsample.fps_sampling(pts[i], s, start_idx=int(st[i])).astype(np.int64)
        return torch.from_numpy(out).to(xyz.device)
    return _fps_torch(xyz, s, start)


def _fps_torch(xyz: torch.Tensor, s: int, start: torch.Tensor) -> torch.Tensor:
    b, n, _ = xyz.shape
    idx = torch.zeros(b, s, dtype=torch.long, device=xyz.device)
    dist = torch.full((b, n), float("inf"), device=xyz.device, dtype=xyz.dtype)
    farthest = start
    batch = torch.arange(b, device=xyz.device)
    for i in range(s):
        idx[:, i] = farthest
        centroid = xyz[batch, farthest].unsqueeze(1)
        dist = torch.minimum(dist, ((xyz - centroid) ** 2).sum(-1))
        farthest = dist.argmax(dim=1)
    return idx


def ball_query(radius: float, k: int, xyz: torch.Tensor, new_xyz: torch.Tensor) -> torch.Tensor:
    """Nearest ``k`` points within ``radius`` of each query centre, padded with the nearest point.

    Args:
        radius: ball radius in the (normalised) coordinate units.
        k: neighbours per centre (clamped to N).
        xyz: (B, N, 3) points.
        new_xyz: (B, S, 3) query centres (normally a subset of ``xyz``).

    Returns:
        (B, S, k) int64 indices into ``xyz``, sorted by distance.
    """
    return ball_query_scales((radius,), (k,), xyz, new_xyz)[0]


def ball_query_scales(
    radii: Sequence[float], ks: Sequence[int], xyz: torch.Tensor, new_xyz: torch.Tensor
) -> list[torch.Tensor]:
    """:func:`ball_query` for several ``(radius, k)`` scales of the same points and centres (multi-scale
    grouping), sharing one k-d tree (fast backend) or one distance matrix (torch backend).

    Returns:
        One (B, S, k_j) int64 index tensor per scale, each exactly what ``ball_query(radii[j], ks[j], ...)``
        gives on its own.
    """
    b, n, _ = xyz.shape
    ks = [min(int(k), n) for k in ks]
    if _use_fast(xyz):
        pts, qs = _np(xyz), _np(new_xyz)
        outs = [np.empty((b, qs.shape[1], k), dtype=np.int64) for k in ks]
        for i in range(b):
            tree = cKDTree(pts[i])
            for out, radius, k in zip(outs, radii, ks):
                out[i] = _ball_query_tree(tree, qs[i], radius, k)
        return [torch.from_numpy(out).to(xyz.device) for out in outs]
    if _backend == "reference":
        return [_ball_query_reference(r, k, xyz, new_xyz) for r, k in zip(radii, ks)]
    d = torch.cdist(new_xyz, xyz)
    nearest = d.argmin(-1, keepdim=True)
    outs = []
    for radius, k in zip(radii, ks):
        vals, idx = d.masked_fill(d > radius * (1 + 1e-6), float("inf")).topk(k, dim=-1, largest=False)
        first = torch.where(torch.isinf(vals[..., :1]), nearest, idx[..., :1])
        outs.append(torch.where(torch.isinf(vals), first.expand_as(idx), idx))
    return outs


def _ball_query_tree(tree: cKDTree, queries: np.ndarray, radius: float, k: int) -> np.ndarray:
    """One cloud's ball query on its k-d tree: (S, k) int64 indices (see :func:`ball_query`)."""
    n = tree.n
    _, idx = tree.query(queries, k=k, distance_upper_bound=radius * (1 + 1e-6))
    idx = np.asarray(idx).reshape(len(queries), k)
    first = idx[:, :1]
    empty = first[:, 0] >= n  # no point within the radius: pad with the nearest point
    if empty.any():
        first = np.where(empty[:, None], tree.query(queries, k=1)[1].reshape(-1, 1), first)
    return np.where(idx >= n, first, idx)


def _ball_query_reference(radius: float, k: int, xyz: torch.Tensor, new_xyz: torch.Tensor) -> torch.Tensor:
    """yanx27 semantics: the first ``k`` in-ball indices in index order, padded with the first one."""
    b, n, _ = xyz.shape
    s = new_xyz.shape[1]
    d2 = ((new_xyz.unsqueeze(2) - xyz.unsqueeze(1)) ** 2).sum(-1)
    idx = torch.arange(n, device=xyz.device).view(1, 1, n).repeat(b, s, 1)
    idx[d2 > radius**2] = n
    idx = idx.sort(dim=-1)[0][..., :k]
    first = idx[..., :1].expand_as(idx)
    return torch.where(idx == n, first, idx)


def knn(k: int, xyz: torch.Tensor, new_xyz: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` nearest points of ``xyz`` to each query (the query itself included when it is in ``xyz``).

    Args:
        k: neighbours per query (clamped to N).
        xyz: (B, N, 3) points.
        new_xyz: (B, S, 3) queries; ``None`` queries ``xyz`` itself.

    Returns:
        ``(dist, idx)``: (B, S, k) Euclidean distances (differentiable w.r.t. the inputs) and int64 indices,
        sorted by distance.
    """
    q = xyz if new_xyz is None else new_xyz
    b, n, _ = xyz.shape
    k = min(int(k), n)
    if _use_fast(xyz):
        pts, qs = _np(xyz), _np(q)
        out = np.empty((b, qs.shape[1], k), dtype=np.int64)
        for i in range(b):
            _, idx = cKDTree(pts[i]).query(qs[i], k=k)
            out[i] = np.asarray(idx).reshape(qs.shape[1], k)
        idx_t = torch.from_numpy(out).to(xyz.device)
    elif _backend == "reference":
        idx_t = torch.cdist(q, xyz).sort(dim=-1)[1][..., :k]
    else:
        idx_t = torch.cdist(q, xyz).topk(k, dim=-1, largest=False)[1]
    dist = (index_points(xyz, idx_t) - q.unsqueeze(2)).norm(dim=-1)
    return dist, idx_t


def index_points(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of ``points`` per batch.

    Args:
        points: (B, N, C) values.
        idx: (B, ...) int64 indices into N.

    Returns:
        (B, ..., C) gathered values.
    """
    b, n, c = points.shape
    if b == 1:  # the same rows without the batch offsets
        return points[0].index_select(0, idx.reshape(-1)).reshape(*idx.shape, c)
    offset = torch.arange(b, device=idx.device).view(b, *([1] * (idx.ndim - 1))) * n
    rows = points.reshape(b * n, c).index_select(0, (idx + offset).reshape(-1))  # faster than gather on CPU
    return rows.reshape(*idx.shape, c)


def _knn_tree_distances(k: int, xyz: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`knn` on the fast backend with the k-d tree's own distances (float64, rounded to the input's
    dtype) in place of the gathered ones: the same indices, distances within float rounding, no gradient."""
    b, n, _ = xyz.shape
    k = min(int(k), n)
    pts, qs = _np(xyz), _np(q)
    dist = np.empty((b, qs.shape[1], k), dtype=np.float64)
    idx = np.empty((b, qs.shape[1], k), dtype=np.int64)
    for i in range(b):
        d, j = cKDTree(pts[i]).query(qs[i], k=k)
        dist[i], idx[i] = np.asarray(d).reshape(qs.shape[1], k), np.asarray(j).reshape(qs.shape[1], k)
    to = {"device": xyz.device, "dtype": xyz.dtype}
    return torch.from_numpy(dist).to(**to), torch.from_numpy(idx).to(xyz.device)


def three_nn_interpolate(
    xyz_to: torch.Tensor, xyz_from: torch.Tensor, feats_from: torch.Tensor, tree_distances: bool = False
) -> torch.Tensor:
    """Inverse-distance-weighted interpolation from the 3 nearest known points (PointNet++ FP layers).

    Args:
        xyz_to: (B, N, 3) points that receive features.
        xyz_from: (B, S, 3) points that carry features.
        feats_from: (B, S, C) their features.
        tree_distances: weight by the k-d tree's distances (fast backend only, no gradient through the
            weights either way): the inference forms' shortcut, the same neighbours and weights up to float
            rounding.

    Returns:
        (B, N, C) interpolated features (copied when S == 1).
    """
    s = xyz_from.shape[1]
    if s == 1:
        return feats_from.expand(-1, xyz_to.shape[1], -1)
    if tree_distances and _use_fast(xyz_from):
        dist, idx = _knn_tree_distances(3, xyz_from, xyz_to)
    else:
        dist, idx = knn(3, xyz_from, xyz_to)
    weight = 1.0 / (dist.detach() + 1e-8)
    weight = weight / weight.sum(-1, keepdim=True)
    return (index_points(feats_from, idx) * weight.unsqueeze(-1)).sum(dim=2)
