"""Density matching: a cloud sparser than the training samples gets more network points (and centroids)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.calibrate import calibrate
from perception.data import (
    SPACING_KEY,
    CloudDataset,
    density_matched_sample,
    network_sample,
    reference_spacing,
    sample_spacing,
    write_synthetic_dataset,
)
from perception.models import build_model, load_checkpoint_payload, save_checkpoint
from perception.segment import Segmenter

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _surface(n: int, size_m: float, seed: int = 0) -> np.ndarray:
    """(n, 6) points on a sphere of diameter `size_m` (a surface, as the depth clouds are), grey colour."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    xyz = 0.5 * size_m * v / np.linalg.norm(v, axis=1, keepdims=True)
    return np.hstack([xyz, np.full((n, 3), 0.5)]).astype(np.float32)


def test_a_sparse_cloud_gets_more_points_and_a_dense_one_keeps_n():
    small, large = _surface(8000, 0.3), _surface(8000, 1.2)  # the same count on 16x the area
    ref = sample_spacing(small[network_sample(small, 512, "fps", np.random.default_rng(0)), :3])
    idx, scale = density_matched_sample(small, 512, "fps", np.random.default_rng(0), ref)
    np.testing.assert_array_equal(idx, network_sample(small, 512, "fps", np.random.default_rng(0)))
    assert scale == 1.0
    idx, scale = density_matched_sample(large, 512, "fps", np.random.default_rng(0), ref)
    assert scale == len(idx) / 512 == 4.0  # 16x the area would want 16x: capped at MAX_DENSITY_FACTOR
    assert len(np.unique(idx)) == len(idx)
    idx, scale = density_matched_sample(large, 512, "fps", np.random.default_rng(0), ref, max_factor=2.0)
    assert scale == 2.0 and len(idx) == 1024
    mid = _surface(8000, 0.45)  # 2.25x the area: about 2.25x the points
    _, scale = density_matched_sample(mid, 512, "fps", np.random.default_rng(0), ref)
    assert 1.8 < scale < 2.7
    few = large[:700]  # never more points than the cloud has
    idx, scale = density_matched_sample(few, 512, "fps", np.random.default_rng(0), ref)
    assert len(idx) == 700 and scale == 700 / 512
    idx, scale = density_matched_sample(large, 512, "fps", np.random.default_rng(0), None)  # off
    assert len(idx) == 512 and scale == 1.0


def test_min_factor_thins_a_dense_cloud_to_a_prefix_of_its_farthest_point_sample():
    small, large = _surface(8000, 0.3), _surface(8000, 1.2)
    ref = sample_spacing(large[network_sample(large, 512, "fps", np.random.default_rng(0)), :3])
    full = network_sample(small, 512, "fps", np.random.default_rng(0))
    idx, scale = density_matched_sample(small, 512, "fps", np.random.default_rng(0), ref)
    assert scale == 1.0 and np.array_equal(idx, full)  # the default never thins
    idx, scale = density_matched_sample(small, 512, "fps", np.random.default_rng(0), ref, min_factor=0.5)
    assert scale == 0.5 and np.array_equal(idx, full[:256])  # 1/16 of the area wants 1/16: capped at 0.5
    idx, scale = density_matched_sample(small, 512, "fps", np.random.default_rng(0), ref, min_factor=0.01)
    assert 0.04 < scale < 0.09 and np.array_equal(idx, full[: len(idx)])
    idx, scale = density_matched_sample(small, 512, "random", np.random.default_rng(0), ref, min_factor=0.5)
    assert scale == 0.5 and len(idx) == 256 and len(np.unique(idx)) == 256
    with pytest.raises(ValueError, match="min_factor"):
        density_matched_sample(small, 512, "fps", np.random.default_rng(0), ref, min_factor=0.0)


def test_network_sample_is_the_sampling_step_of_preprocess():
    from perception.preprocess import PreprocessConfig, preprocess

    cloud = _surface(3000, 0.4)
    for n, how in ((1024, "fps"), (1024, "random"), (3000, "fps"), (5000, "fps"), (200, "random")):
        cfg = PreprocessConfig(min_neighbors=0, max_points=None, num_points=n, sampling=how)
        want = preprocess(cloud, cfg, np.random.default_rng(4)).index
        np.testing.assert_array_equal(network_sample(cloud, n, how, np.random.default_rng(4)), want)
    with pytest.raises(ValueError):
        network_sample(np.full((10, 6), np.nan, np.float32), 4, "fps", np.random.default_rng(0))


def test_centroids_follow_the_scale():
    torch.manual_seed(0)
    model = build_model("pointsafnet").eval()
    x = torch.rand(1, 2048, 6)
    counts = []
    for sa in model.sa:
        sa.register_forward_hook(lambda m, i, o: counts.append(o[0].shape[1]))
    with torch.no_grad():
        out = model(x, centroid_scale=2.0)
    assert out.shape == (1, 2048, 4)
    specs = [sa.spec.npoint for sa in model.sa]
    assert counts == [2 * n if n else 1 for n in specs]
    with torch.no_grad():  # scale 1 is the plain forward
        torch.testing.assert_close(model(x[:, :1024], centroid_scale=1.0), model(x[:, :1024]))
    with pytest.raises(ValueError, match="centroid_scale"):
        model(x, centroid_scale=0.0)
    assert build_model("pointnet").eval()(x, centroid_scale=2.0).shape == (1, 2048, 4)  # no centroids


def test_segmenter_matches_density_only_with_a_recorded_spacing(tmp_path):
    torch.manual_seed(0)
    model = build_model("pointnet2").eval()
    scales = []
    cloud = _surface(6000, 1.2)
    ref = sample_spacing(_surface(6000, 0.3)[:512, :3])
    for meta, matching, want_more in (
        ({"num_points": 512}, True, False),  # an old checkpoint: N points
        ({"num_points": 512, SPACING_KEY: ref}, True, True),
        ({"num_points": 512, SPACING_KEY: ref}, False, False),
    ):
        seg = Segmenter(model, meta, density_matching=matching)
        seg.inference_model.register_forward_pre_hook(
            lambda m, args, kw: scales.append((args[0].shape[1], kw.get("centroid_scale"))), with_kwargs=True
        )
        pred = seg.predict(cloud, rng=np.random.default_rng(1))
        assert pred.shape == (6000,)
        n, scale = scales[-1]
        assert (n > 512 and scale == n / 512) if want_more else (n == 512 and scale == 1.0)
        np.testing.assert_array_equal(pred, seg.predict(cloud, rng=np.random.default_rng(1)))  # deterministic
    # PointNet has no centroids to keep at their spacing: it always takes N points
    pointnet = Segmenter(build_model("pointnet").eval(), {"num_points": 512, SPACING_KEY: ref})
    assert pointnet.reference_spacing_m is None and seg.reference_spacing_m is None
    assert Segmenter(model, {"num_points": 512, SPACING_KEY: ref}).reference_spacing_m == ref
    # another N than the training one: the recorded spacing does not apply
    other_n = Segmenter(model, {"num_points": 512, SPACING_KEY: ref}, num_points=1024)
    assert other_n.reference_spacing_m is None


def test_calibrate_adds_the_spacing_to_an_old_checkpoint(tmp_path):
    data = write_synthetic_dataset(tmp_path / "data", {"train": 4, "val": 2}, seed=3, num_points=1500)
    ds = CloudDataset(data, "train", num_points=256)
    ref = reference_spacing(ds)
    assert 0 < ref < 0.05 and reference_spacing(ds) == ref  # metres, deterministic
    torch.manual_seed(0)
    path = tmp_path / "old.pt"
    save_checkpoint(path, build_model("pointnet"), meta={"num_points": 256})
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="--force"):
        calibrate(path, data)
    assert path.read_bytes() == before  # nothing written
    out, spacing = calibrate(path, data, out=tmp_path / "new.pt")
    assert spacing == ref
    new, old = load_checkpoint_payload(out), load_checkpoint_payload(path)
    assert new["meta"][SPACING_KEY] == ref and SPACING_KEY not in old["meta"]
    for k, v in old["state_dict"].items():
        torch.testing.assert_close(new["state_dict"][k], v, rtol=0, atol=0)
    with pytest.raises(FileExistsError):
        calibrate(path, data, out=out)
    calibrate(path, data, force=True)
    assert load_checkpoint_payload(path)["meta"][SPACING_KEY] == ref
    with pytest.raises(FileNotFoundError, match="no labelled clouds"):
        calibrate(path, tmp_path / "nowhere", force=True)
