"""Test-time voting: a Segmenter labels several samples of a cloud and sums their class probabilities."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from perception.data import (
    SPACING_KEY,
    CloudDataset,
    density_matched_sample,
    normalize_points,
    reference_spacing,
    synthetic_cloud,
    write_synthetic_dataset,
)
from perception.evaluate import evaluate_model, evaluate_segmenter
from perception.metrics import confusion_matrix
from perception.models import build_model
from perception.segment import Segmenter
from safflower_env.env_config import EnvConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model("pointnet2").eval()


def test_one_vote_is_one_pass_and_more_votes_sum_probabilities():
    model = Segmenter.from_weights("pointsafnet").model  # trained: its labels differ between organs
    cloud = synthetic_cloud(np.random.default_rng(0), 3000)[0].astype(np.float32)
    one = Segmenter(model, {"num_points": 256})
    four = Segmenter(model, {"num_points": 256}, votes=4)
    # one vote: the labels of one sample, each point that of its nearest sampled point
    rng = np.random.default_rng(7)
    idx, scale = density_matched_sample(cloud, 256, "fps", rng, None)
    with torch.no_grad():
        logits = one.inference_model(
            torch.from_numpy(normalize_points(cloud[idx]))[None], centroid_scale=scale
        )[0]
    pred = logits.argmax(-1).numpy()[cKDTree(cloud[idx, :3]).query(cloud[:, :3])[1]]
    labels, first = one.predict_sampled(cloud, np.random.default_rng(7))
    np.testing.assert_array_equal(labels, pred)
    np.testing.assert_array_equal(first, idx)
    # four votes: four samples from the same generator, probabilities summed on every point
    rng, total = np.random.default_rng(7), 0.0
    for _ in range(4):
        idx, scale = density_matched_sample(cloud, 256, "fps", rng, None)
        with torch.no_grad():
            x = torch.from_numpy(normalize_points(cloud[idx]))[None]
            prob = one.inference_model(x, centroid_scale=scale)[0].softmax(-1).double().numpy()
        total = total + prob[cKDTree(cloud[idx, :3]).query(cloud[:, :3])[1]]
    voted, first4 = four.predict_sampled(cloud, np.random.default_rng(7))
    np.testing.assert_array_equal(voted, total.argmax(1))
    np.testing.assert_array_equal(first4, first)  # the first vote is the one-pass sample
    assert len(np.unique(labels)) > 1 and 0 < np.count_nonzero(voted != labels) < len(
        cloud
    )  # votes change some
    np.testing.assert_array_equal(four.predict(cloud, np.random.default_rng(7)), voted)  # deterministic


@pytest.mark.parametrize("votes", [0, -1, 1.5, True, "4"])
def test_bad_votes_are_refused(votes):
    with pytest.raises(ValueError, match="votes"):
        Segmenter(_model(), {"num_points": 64}, votes=votes)
    with pytest.raises(ValueError, match="perception_votes"):
        EnvConfig(perception_votes=votes)


def test_network_point_scores_of_one_vote_equal_the_batched_evaluation(tmp_path):
    data = write_synthetic_dataset(tmp_path / "d", {"test": 5}, seed=2, num_points=1200)
    ds = CloudDataset(data, "test", num_points=256)
    model = _model()
    ref = 0.6 * reference_spacing(ds)  # sparser than this reference: every cloud gets more points
    batched, _ = evaluate_model(model, ds, seed=3, batch_size=2, reference_spacing_m=ref)
    seg = Segmenter(model, {"num_points": 256, SPACING_KEY: ref})
    single, kept = evaluate_segmenter(seg, ds, seed=3, keep_predictions=True, per_point=False)
    assert single["confusion"] == batched["confusion"]
    assert single["density_matched_clouds"] == batched["density_matched_clouds"] == len(ds)
    for i, (points, labels, pred) in enumerate(kept):  # scored on eval_sample_matched's points
        xs, ys, _ = ds.eval_sample_matched(i, 3, ref)
        np.testing.assert_array_equal(points, xs)
        np.testing.assert_array_equal(labels, ys)
        assert confusion_matrix(labels, pred, 4).sum() == len(xs)
    every, kept = evaluate_segmenter(seg, ds, seed=3, keep_predictions=True, per_point=True)
    assert (
        sum(len(p) for p, _, _ in kept)
        == np.asarray(every["confusion"]).sum()
        > np.asarray(single["confusion"]).sum()
    )
