"""Fast (fpsample / cKDTree) grouping selects the same sets as plain torch and reference implementations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.models import grouping as g


def _cloud(b=2, n=300, seed=0):
    return torch.from_numpy(np.random.default_rng(seed).random((b, n, 3)).astype(np.float32))


def _reference_fps(x: np.ndarray, s: int, start: int) -> np.ndarray:
    dist = np.full(len(x), np.inf)
    idx = [start]
    for _ in range(s - 1):
        dist = np.minimum(dist, ((x - x[idx[-1]]) ** 2).sum(1))
        idx.append(int(dist.argmax()))
    return np.array(idx)


def _reference_ball(x: np.ndarray, q: np.ndarray, r: float, k: int) -> np.ndarray:
    """yanx27 semantics: first k in-ball indices in index order, padded with the first."""
    d2 = ((q[:, None] - x[None]) ** 2).sum(-1)
    idx = np.tile(np.arange(len(x)), (len(q), 1))
    idx[d2 > r * r] = len(x)
    idx = np.sort(idx, axis=1)[:, :k]
    first = np.repeat(idx[:, :1], k, axis=1)
    return np.where(idx == len(x), first, idx)


@pytest.mark.parametrize("backend", ["fast", "torch", "reference"])
def test_fps_matches_reference_exactly(backend):
    xyz = _cloud()
    with g.grouping_backend(backend):
        idx = g.farthest_point_sample(xyz, 64).numpy()
    start = g.fps_start_index(xyz).numpy()
    for b in range(2):
        np.testing.assert_array_equal(idx[b], _reference_fps(xyz[b].double().numpy(), 64, int(start[b])))


def test_fps_is_order_independent_and_clamped():
    xyz = _cloud(b=1, n=200)
    perm = torch.randperm(200, generator=torch.Generator().manual_seed(1))
    a = xyz[0, g.farthest_point_sample(xyz, 50)[0]]
    b = xyz[0, perm][g.farthest_point_sample(xyz[:, perm], 50)[0]]
    torch.testing.assert_close(a, b)
    assert g.farthest_point_sample(xyz, 500).shape == (1, 200)


@pytest.mark.parametrize("radius,k", [(0.08, 8), (0.2, 16), (0.35, 64)])
def test_ball_query_fast_equals_torch_and_reference(radius, k):
    xyz = _cloud()
    new = g.index_points(xyz, g.farthest_point_sample(xyz, 40))
    with g.grouping_backend("fast"):
        fast = g.ball_query(radius, k, xyz, new).numpy()
    with g.grouping_backend("torch"):
        slow = g.ball_query(radius, k, xyz, new).numpy()
    with g.grouping_backend("reference"):
        ref_t = g.ball_query(radius, k, xyz, new).numpy()
    for b in range(2):
        x, q = xyz[b].numpy(), new[b].numpy()
        ref = _reference_ball(x, q, radius, k)
        np.testing.assert_array_equal(ref_t[b], ref)
        d = np.linalg.norm(q[:, None] - x[None], axis=-1)
        n_in = (d <= radius).sum(1)
        for s in range(len(q)):
            assert set(fast[b, s]) == set(slow[b, s])
            assert fast[b, s, 0] == int(d[s].argmin())  # padded with / led by the nearest point
            if n_in[s] <= k:  # all in-ball points fit: the same set as the reference
                assert set(fast[b, s]) == set(ref[s])
            else:  # the k nearest of the in-ball points
                assert set(fast[b, s]) == set(np.argsort(d[s])[:k])
                assert set(fast[b, s]) <= set(np.flatnonzero(d[s] <= radius))


@pytest.mark.parametrize("backend", ["fast", "torch", "reference"])
def test_ball_query_scales_equal_one_query_per_scale(backend):
    xyz = _cloud()
    new = g.index_points(xyz, g.farthest_point_sample(xyz, 40))
    radii, ks = (0.05, 0.1, 0.2), (8, 16, 16)
    with g.grouping_backend(backend):
        joint = g.ball_query_scales(radii, ks, xyz, new)
        for idx, radius, k in zip(joint, radii, ks):
            torch.testing.assert_close(idx, g.ball_query(radius, k, xyz, new), rtol=0, atol=0)


def test_ball_query_pads_sparse_neighbourhoods():
    xyz = torch.tensor([[[0.0, 0, 0], [0.05, 0, 0], [1, 1, 1], [2, 2, 2]]])
    idx = g.ball_query(0.1, 4, xyz, xyz[:, :1])
    assert idx[0, 0].tolist() == [0, 1, 0, 0]


@pytest.mark.parametrize("backend", ["fast", "torch", "reference"])
def test_knn_and_interpolation(backend):
    xyz, other = _cloud(seed=1), _cloud(n=50, seed=2)
    with g.grouping_backend(backend):
        dist, idx = g.knn(3, other, xyz)
        feats = torch.randn(2, 50, 5)
        at_sources = g.three_nn_interpolate(other, other, feats)
        inter = g.three_nn_interpolate(xyz, other, feats)
    d = torch.cdist(xyz, other)
    torch.testing.assert_close(dist, d.topk(3, largest=False)[0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(at_sources, feats, atol=1e-4, rtol=1e-4)  # IDW reproduces known values
    lo = torch.stack([g.index_points(feats, idx)[..., j, :] for j in range(3)]).amin(0)
    assert (inter >= lo - 1e-5).all()  # convex combination of the 3 neighbours
    assert g.three_nn_interpolate(xyz, other[:, :1], feats[:, :1]).shape == (2, 300, 5)


def test_backend_switch_validates_and_restores():
    assert g.get_grouping_backend() == "auto"
    with g.grouping_backend("torch"):
        assert g.get_grouping_backend() == "torch"
    assert g.get_grouping_backend() == "auto"
    with pytest.raises(ValueError, match="grouping backend"):
        g.set_grouping_backend("gpu")
