"""Training, evaluation CLI and Segmenter, end to end on a small synthetic stand-in dataset."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from perception.data import (
    SPACING_KEY,
    CloudDataset,
    normalize_points,
    reference_spacing,
    synthetic_cloud,
    write_synthetic_dataset,
)
from perception.models import build_model, load_checkpoint_payload
from perception.segment import Segmenter, resolve_weights, shipped_weights_path
from safflower_cli import main

EVAL_KEYS = {"accuracy", "iou", "miou", "miou_per_cloud", "n_clouds", "model", "profile", "params"}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("data"), {"train": 6, "val": 2, "test": 3}, seed=5)


def test_tiny_model_loss_falls():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    xs, ys = zip(*(synthetic_cloud(rng, 2000) for _ in range(4)))
    idx = [rng.choice(2000, 256, replace=False) for _ in xs]
    x = torch.from_numpy(np.stack([normalize_points(p[i]) for p, i in zip(xs, idx)]))
    y = torch.from_numpy(np.stack([lab[i] for lab, i in zip(ys, idx)]))
    model = build_model("pointsafnet")
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(12):
        loss = torch.nn.functional.cross_entropy(model(x).reshape(-1, 4), y.reshape(-1))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.6 * losses[0]


def test_dataset_sampling_is_seeded_and_validated(data_dir, tmp_path):
    ds = CloudDataset(data_dir, "train", num_points=300)
    a, la = ds.eval_sample(1, seed=3)
    b, lb = ds.eval_sample(1, seed=3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (300, 6) and la.dtype == np.int64
    assert abs(a[:, :3].mean(0)).max() < 1e-5  # centred
    with pytest.raises(FileNotFoundError, match="safflower dataset"):
        CloudDataset(tmp_path, "train")
    (tmp_path / "train").mkdir()
    np.savez(tmp_path / "train" / "00000.npz", points=np.zeros((5, 3)), labels=np.zeros(5))
    with pytest.raises(ValueError, match=r"points must be an \(M, 6\)"):
        CloudDataset(tmp_path, "train").sample(0, np.random.default_rng(0))


def test_train_resume_eval_cli(data_dir, tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "--model", "pointnet2", "--data", str(data_dir), "--out", str(run),
            "--num-points", "256", "--batch-size", "3", "--epochs", "2", "--seed", "1"]  # fmt: skip
    assert main(args) == 0
    for f in ("best.pt", "last.pt", "metrics.csv", "curves.png", "run.json"):
        assert (run / f).is_file(), f
    meta = load_checkpoint_payload(run / "best.pt")["meta"]  # the training density, for density matching
    assert meta[SPACING_KEY] == reference_spacing(CloudDataset(data_dir, "train", num_points=256))
    summary = json.loads((run / "run.json").read_text())
    assert summary["wall_time_s"] > 0 and summary["epochs_run"] == 2 and 1 <= summary["best_epoch"] <= 2
    assert main(args[:-4] + ["--epochs", "3", "--seed", "1", "--resume"]) == 0
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    best = max(float(r["val_miou"]) for r in rows)
    assert json.loads((run / "run.json").read_text())["best_val_miou"] == pytest.approx(best, abs=1e-5)

    out = tmp_path / "eval.json"
    eval_args = ["eval-seg", "--weights", str(run / "best.pt"), "--data", str(data_dir), "--json", str(out),
                 "--save-predictions", str(tmp_path / "pred")]  # fmt: skip
    assert main(eval_args) == 0
    res = json.loads(out.read_text())
    assert EVAL_KEYS <= set(res) and res["n_clouds"] == 3 and res["model"] == "pointnet2"
    assert set(res["iou"]) == {"filament", "fruit_ball", "leaf", "stem"}
    assert all(0 <= v <= 1 for v in [res["accuracy"], res["miou"], res["miou_per_cloud"]])
    assert (tmp_path / "eval_confusion.png").is_file()
    saved = np.load(tmp_path / "pred" / "00008.npz")
    assert saved["points"].shape == (256, 6) and saved["pred"].shape == saved["labels"].shape == (256,)
    assert saved["points"][:, 2].mean() > 0.1  # world metres (plants stand on z = 0), not normalised
    assert main(eval_args) == 2  # its outputs exist: replaced only with --force
    assert main([*eval_args, "--force"]) == 0
    assert json.loads(out.read_text()) == res  # deterministic

    capsys.readouterr()
    two = ["eval-seg", "--weights", str(run / "best.pt"), str(run / "last.pt"), "--data", str(data_dir),
           "--json", str(tmp_path / "both.json"), "--markdown"]  # fmt: skip
    assert main(two) == 0
    printed = capsys.readouterr()
    table = json.loads(printed.out)["markdown"]  # stdout: the one JSON report; the table also on stderr
    assert "| Model |" in table and table.count("| pointnet2 |") == 2 and table in printed.err
    assert len(json.loads((tmp_path / "both.json").read_text())) == 2

    seg = Segmenter.from_weights(run / "best.pt")
    # --per-point: every cleaned point, labelled as `safflower segment` labels it
    pp = tmp_path / "per_point.json"
    per_point = ["--json", str(pp), "--per-point", "--save-predictions", str(tmp_path / "pp")]
    assert main(eval_args[:5] + per_point) == 0
    res_pp = json.loads(pp.read_text())
    assert res_pp["scored"] == "every point" and res["scored"] == "network points"
    test = CloudDataset(data_dir, "test", num_points=256)
    hits = total = 0
    for i in range(len(test)):
        points, labels = test.cloud(i)
        pred = seg.predict(points, rng=np.random.default_rng([0, i]))
        hits, total = hits + int((pred == labels).sum()), total + len(labels)
    assert res_pp["accuracy"] == pytest.approx(hits / total)
    assert np.load(tmp_path / "pp" / "00008.npz")["pred"].shape == (len(test.cloud(0)[1]),)

    cloud, _ = synthetic_cloud(np.random.default_rng(9), 3000)
    pred = seg.predict(cloud)
    assert pred.shape == (3000,) and pred.dtype == np.int64 and pred.min() >= 0 and pred.max() <= 3
    np.testing.assert_array_equal(pred, seg.predict(cloud))
    small = seg.predict(cloud[:100])
    assert small.shape == (100,)
    with pytest.raises(ValueError, match=r"\(M, 6\)"):
        seg.predict(cloud[:, :3])


def test_train_rejects_bad_settings(data_dir, tmp_path):
    assert main(["train", "--model", "pointnet", "--data", str(data_dir), "--out", str(tmp_path),
                 "--epochs", "0"]) == 2  # fmt: skip
    with pytest.raises(FileNotFoundError, match="safflower train"):
        resolve_weights(tmp_path / "nope.pt")


@pytest.mark.skipif(
    not shipped_weights_path("pointsafnet").is_file(), reason="shipped weights not trained yet"
)
def test_shipped_pointsafnet_weights_reach_miou(tmp_path):
    """Shipped weights on a small split freshly generated by the project's dataset command (unseen seed)."""
    pytest.importorskip("safflower_env.dataset")
    data = tmp_path / "fresh"
    rc = main(["dataset", "--out", str(data), "--plants", "6", "--split", "test", "--seed", "987654",
               "--noise", "realistic", "--no-progress"])  # fmt: skip
    assert rc == 0
    out = tmp_path / "e.json"
    assert main(["eval-seg", "--weights", "pointsafnet", "--data", str(data), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["miou"] >= 0.80


def test_augmentation_rotates_about_z_and_is_seeded():
    from perception.augment import AugmentConfig, augment

    x = normalize_points(synthetic_cloud(np.random.default_rng(0), 500)[0])
    cfg = AugmentConfig(scale_range=(1.0, 1.0), jitter_sigma=0.0, brightness=0.0)
    y = augment(x, np.random.default_rng(1), cfg)
    np.testing.assert_allclose(y[:, 2], x[:, 2], atol=1e-6)  # rotation about the vertical axis only
    np.testing.assert_allclose(np.linalg.norm(y[:, :2], axis=1), np.linalg.norm(x[:, :2], axis=1), atol=1e-5)
    assert not np.allclose(y[:, :2], x[:, :2])
    a, b = augment(x, np.random.default_rng(2)), augment(x, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert a[:, 3:].min() >= 0 and a[:, 3:].max() <= 1
    with pytest.raises(ValueError, match="scale_range"):
        AugmentConfig(scale_range=(1.2, 0.8))


def test_ddp_two_processes_keep_one_model(data_dir, tmp_path, capsys):
    """`--ddp 2`: torchrun starts two gloo workers, each trains on its share; DDP keeps one set of weights."""
    from perception.models import load_checkpoint
    from perception.train import _rank_order

    out = tmp_path / "ddp"
    argv = ["train", "--model", "pointnet", "--data", str(data_dir), "--out", str(out), "--epochs", "2",
            "--batch-size", "2", "--num-points", "128", "--threads", "1", "--ddp", "2"]  # fmt: skip
    assert main(argv) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["ddp"]["world_size"] == 2 and run["ddp"]["backend"] == "gloo"
    a, b = run["ddp"]["param_checksums"]
    assert a == b and a > 0  # gradients were averaged: both ranks hold the same weights
    assert run["epochs_run"] == 2
    load_checkpoint(out / "best.pt")
    # the ranks' shares of an epoch are disjoint, equally long, and the epoch's permutation changes
    r0, r1 = _rank_order(6, 0, 1, 0, 2), _rank_order(6, 0, 1, 1, 2)
    assert len(r0) == len(r1) == 3 and not set(r0) & set(r1)
    assert not np.array_equal(_rank_order(6, 0, 2, 0, 2), r0) or not np.array_equal(
        _rank_order(6, 0, 2, 1, 2), r1
    )
    # --resume with --ddp is refused in one line
    assert main([*argv[:-2], "--ddp", "2", "--resume"]) == 2
