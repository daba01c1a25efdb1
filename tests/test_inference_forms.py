"""The inference-only shortcuts give what the code they stand in for gives: the folded layers
(`fold_layers`, `FoldedLinear` / `inference_linear`, `FoldedRankedDepthwise`), the tree-distance
interpolation, the shared k-d tree of the segmenter, the batch-free gather and the outlier filter's
unbalanced tree."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from model_fixtures import cloud_batch, trained_looking
from scipy.spatial import cKDTree

from perception.data import _density_matched, density_matched_sample
from perception.models import grouping as g
from perception.models.blocks import (
    FoldedLinear,
    FoldedRankedDepthwise,
    LinearBNReLU,
    RankedDepthwise,
    fuse_batchnorm,
    inference_linear,
)
from perception.models.pointnet2 import (
    FeaturePropagation,
    FoldedFeaturePropagation,
    FoldedSetAbstraction,
    SetAbstraction,
)
from perception.preprocess import radius_outlier_mask
from perception.segment import Segmenter

pytestmark = pytest.mark.usefixtures("one_torch_thread")


_x = cloud_batch


def _trained_looking(name: str) -> torch.nn.Module:
    return trained_looking(name, 30)


@pytest.mark.parametrize("relu", [False, True])
@pytest.mark.parametrize("shape", [(1, 64, 16, 64), (2, 300, 7), (5, 3)])
def test_inference_linear_is_f_linear(shape, relu):
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(*shape, generator=gen)
    w, b = torch.randn(9, shape[-1], generator=gen), torch.randn(9, generator=gen)
    for bias in (b, None):
        ref = F.linear(x, w, bias)
        ref = F.relu(ref) if relu else ref
        with torch.no_grad():
            torch.testing.assert_close(inference_linear(x, w, bias, relu), ref, atol=1e-5, rtol=1e-5)
    # with autograd it is F.linear itself (gradients flow)
    xg = x.clone().requires_grad_(True)
    inference_linear(xg, w, b, relu).sum().backward()
    assert xg.grad is not None and xg.grad.abs().sum() > 0


@pytest.mark.parametrize("name", ["pointnet2", "pointnet2_msg", "pointsafnet"])
def test_folded_layers_give_the_eval_output_and_labels(name):
    """Every non-global set abstraction and every feature propagation takes its inference form, every
    linear layer a `FoldedLinear`; logits within float rounding of the eval network, the same labels, and
    also at another centroid scale (density matching) and batch size."""
    model = _trained_looking(name)
    fused = fuse_batchnorm(model)
    kinds = [type(m) for m in fused.modules()]
    n_sa = sum(s.spec.npoint is not None for s in model.sa)
    assert kinds.count(FoldedSetAbstraction) == n_sa and SetAbstraction in kinds  # the global one stays
    assert kinds.count(FoldedFeaturePropagation) == len(model.fp) and FeaturePropagation not in kinds
    assert LinearBNReLU not in kinds and torch.nn.Linear not in kinds and FoldedLinear in kinds
    assert RankedDepthwise not in kinds
    for x, scale in ((_x(2, 256, seed=5), 1.0), (_x(1, 700, seed=6), 700 / 256)):
        with torch.no_grad():
            ref, out = model(x, centroid_scale=scale), fused(x, centroid_scale=scale)
        torch.testing.assert_close(out, ref, atol=1e-4, rtol=1e-4)
        assert (out.argmax(-1) == ref.argmax(-1)).float().mean() > 0.999
    assert any(isinstance(m, torch.nn.BatchNorm1d) for m in model.modules())  # the original is untouched


def test_folded_ranked_depthwise_is_the_same_function():
    block = RankedDepthwise(32, 11)
    with torch.no_grad():
        block.weight.uniform_(-1, 1)
        block.bias.uniform_(-1, 1)
    folded = FoldedRankedDepthwise(block)
    gen = torch.Generator().manual_seed(2)
    x = torch.randn(2, 40, 32, generator=gen)
    for k in (11, 7):
        idx = torch.randint(0, 40, (2, 40, k), generator=gen)
        with torch.no_grad():
            assert torch.equal(folded(x, idx), block(x, idx))


def test_tree_distance_interpolation_equals_the_gathered_distances():
    for seed in range(3):
        to, frm = _x(2, 200, seed)[..., :3].contiguous(), _x(2, 50, 9 + seed)
        feats = torch.randn(2, 50, 8, generator=torch.Generator().manual_seed(seed))
        ref = g.three_nn_interpolate(to, frm[..., :3], feats)
        out = g.three_nn_interpolate(to, frm[..., :3], feats, tree_distances=True)
        torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
        dist, idx = g._knn_tree_distances(3, frm[..., :3], to)
        ref_dist, ref_idx = g.knn(3, frm[..., :3], to)
        assert torch.equal(idx, ref_idx)
        torch.testing.assert_close(dist, ref_dist, atol=1e-6, rtol=1e-5)


def test_index_points_single_cloud_equals_the_batched_gather():
    points = torch.randn(3, 40, 5, generator=torch.Generator().manual_seed(0))
    idx = torch.randint(0, 40, (3, 7, 4), generator=torch.Generator().manual_seed(1))
    batched = g.index_points(points, idx)
    for i in range(3):
        assert torch.equal(g.index_points(points[i : i + 1], idx[i : i + 1])[0], batched[i])
        assert torch.equal(batched[i], points[i][idx[i]])


@pytest.mark.parametrize("reference", [None, 0.002, 0.05])
def test_density_matched_tree_is_the_tree_of_the_returned_rows(reference):
    """The private form draws what `density_matched_sample` draws; its tree, when it gives one, holds
    exactly the returned rows' xyz (so the segmenter's labelling is unchanged)."""
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.random((3000, 3)) * 0.3, rng.random((3000, 3))], 1).astype(np.float32)
    for sampling in ("fps", "random"):
        a, b = np.random.default_rng(4), np.random.default_rng(4)
        idx, scale = density_matched_sample(cloud, 512, sampling, a, reference, min_factor=0.5)
        idx2, scale2, tree, distinct = _density_matched(cloud[:, :3], 512, sampling, b, reference, 4.0, 0.5)
        assert np.array_equal(idx, idx2) and scale == scale2
        assert a.bit_generator.state == b.bit_generator.state
        if reference is None:
            assert tree is None
        if tree is not None:
            np.testing.assert_array_equal(tree.data, cloud[idx, :3].astype(np.float64))
            q = cloud[:, :3]
            assert np.array_equal(tree.query(q, k=1)[1], cKDTree(cloud[idx, :3]).query(q, k=1)[1])
            assert distinct == (len(np.unique(cloud[idx, :3], axis=0)) == len(idx))


def test_labelling_shortcut_gives_the_full_query():
    """`Segmenter._nearest`: with pairwise distinct sampled points it queries only the unsampled rows;
    the answer is the full nearest-neighbour query's, and with coinciding points it queries all."""
    rng = np.random.default_rng(3)
    cloud = rng.random((2000, 3)).astype(np.float32)
    cloud[1500:1600] = cloud[:100]  # unsampled duplicates of sampled points
    for dup in (False, True):
        idx = rng.choice(1500, 700, replace=False)
        if dup:
            cloud[idx[1]] = cloud[idx[0]]  # two sampled points coincide
        kd = cKDTree(cloud[idx])
        distinct = len(np.unique(cloud[idx], axis=0)) == len(idx)
        assert distinct != dup
        full = cKDTree(cloud[idx]).query(cloud, k=1)[1]
        got = Segmenter._nearest(cloud, idx, (kd, distinct))
        np.testing.assert_array_equal(got, full)
        if not dup:
            np.testing.assert_array_equal(got[idx], np.arange(len(idx)))
        np.testing.assert_array_equal(Segmenter._nearest(cloud, idx, None), full)


def test_outlier_mask_equals_the_balanced_tree_query():
    """The mask reads only the (k+1)-th nearest distance, which the tree's shape does not change:
    the same as a balanced tree's, also with duplicated points and points exactly at the radius."""
    rng = np.random.default_rng(0)
    for _ in range(4):
        xyz = rng.random((1500, 3)) * 0.2
        xyz = np.concatenate([xyz, xyz[:200], xyz[:50] + [0.015, 0.0, 0.0]])  # duplicates, radius ties
        for k in (1, 3, 5):
            d, _ = cKDTree(xyz).query(xyz, k=k + 1, distance_upper_bound=0.015)
            np.testing.assert_array_equal(radius_outlier_mask(xyz, 0.015, k), np.isfinite(d[:, -1]))
