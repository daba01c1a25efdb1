"""A user's labelled TXT / PLY clouds: read, validated, fine-tuned on from the shipped weights, evaluated."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from perception.data import load_labelled_cloud
from perception.models import build_model, load_checkpoint_payload
from perception.segment import resolve_weights
from perception.train import TrainConfig, _load_init, train
from safflower_cli import main

ROOT = Path(__file__).resolve().parents[1]


def _own_clouds():
    spec = importlib.util.spec_from_file_location("own_clouds", ROOT / "examples" / "own_clouds.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory):
    return _own_clouds().write(tmp_path_factory.mktemp("own") / "clouds", {"train": 4, "val": 2, "test": 2})


def test_txt_and_ply_read_alike(user_folder):
    files = sorted((user_folder / "train").iterdir())
    assert {f.suffix for f in files} == {".txt", ".ply"}
    for f in files:
        points, labels = load_labelled_cloud(f)
        assert points.shape[1] == 6 and len(points) == len(labels) > 100
        assert 0.0 <= points[:, 3:].min() and points[:, 3:].max() <= 1.0  # TXT 0..255 taken as 0..255
        assert set(np.unique(labels)) <= {0, 1, 2, 3}


def test_bad_user_files(tmp_path):
    bad = tmp_path / "a.txt"
    bad.write_text("0 0 0 1 1 1\n")
    with pytest.raises(ValueError, match="7 columns"):
        load_labelled_cloud(bad)
    mm = tmp_path / "mm.txt"
    xyz = np.random.default_rng(0).uniform(0, 800, (200, 3))  # millimetres
    rows = np.column_stack([xyz, np.full((200, 3), 100), np.zeros(200)])
    np.savetxt(mm, rows)
    with pytest.raises(ValueError, match="mm|millimet"):
        load_labelled_cloud(mm)


def test_init_loads_the_shipped_weights_and_checks_the_model():
    model = build_model("pointsafnet")
    cfg = TrainConfig(model="pointsafnet", data=".", out=".", init="pointsafnet")
    _load_init(model, cfg, torch.device("cpu"))
    shipped = load_checkpoint_payload(resolve_weights("pointsafnet"), "cpu")["state_dict"]
    assert all(torch.equal(model.state_dict()[k], v) for k, v in shipped.items())
    with pytest.raises(ValueError, match="--init"):
        other = TrainConfig(model="pointnet", data=".", out=".", init="pointsafnet")
        _load_init(build_model("pointnet"), other, torch.device("cpu"))
    with pytest.raises(ValueError, match="not both"):
        TrainConfig(model="pointsafnet", data=".", out=".", init="pointsafnet", resume=True)


def test_fine_tune_on_user_clouds_then_evaluate(user_folder, tmp_path, capsys):
    run = tmp_path / "run"
    summary = train(TrainConfig(model="pointsafnet", data=str(user_folder), out=str(run), epochs=1,
                                batch_size=2, init="pointsafnet", threads=1, lr=3e-4))  # fmt: skip
    assert summary["epochs_run"] == 1 and (run / "best.pt").exists()
    out = tmp_path / "eval.json"
    assert main(["eval-seg", "--weights", str(run / "best.pt"), "--data", str(user_folder), "--split", "test",
                 "--json", str(out)]) == 0  # fmt: skip
    assert out.exists()


def test_a_permuted_class_map_keeps_what_the_shipped_weights_know(user_folder):
    """--classes in another order: the init classifier rows follow the names, so the fine-tune starts from
    the same predictions (permuted); the pipeline maps them back to the organs; a new class starts fresh."""
    from perception.data import normalize_points, select_channels
    from perception.segment import Segmenter

    shipped = Segmenter.from_weights("pointsafnet")
    order = ("stem", "leaf", "fruit_ball", "filament")
    torch.manual_seed(0)
    model = build_model("pointsafnet", num_classes=4)
    _load_init(model, TrainConfig(model="pointsafnet", data=".", out=".", init="pointsafnet", classes=order),
               torch.device("cpu"))  # fmt: skip
    points, _ = load_labelled_cloud(sorted((user_folder / "test").iterdir())[0])
    x = torch.from_numpy(select_channels(normalize_points(points[:512]), model))[None]
    with torch.inference_mode():
        ref, got = shipped.model(x)[0], model.eval()(x)[0]
    np.testing.assert_array_equal(got.numpy(), ref[:, [3, 2, 1, 0]].numpy())
    permuted = Segmenter(model, {**shipped.meta, "classes": list(order)})
    assert permuted.classes == order
    np.testing.assert_array_equal(permuted.organ_labels(permuted.predict(points)), shipped.predict(points))
    assert (permuted.organ_labels(np.arange(4)) == np.array([3, 2, 1, 0])).all()
    # a new class ("bract") keeps its fresh row; the known ones are copied from the shipped weights
    torch.manual_seed(0)
    fresh = build_model("pointsafnet", num_classes=5)
    before = fresh.classifier.weight.detach().clone()
    classes = ("filament", "fruit_ball", "leaf", "stem", "bract")
    cfg = TrainConfig(model="pointsafnet", data=".", out=".", init="pointsafnet", classes=classes)
    _load_init(fresh, cfg, torch.device("cpu"))
    w = load_checkpoint_payload(resolve_weights("pointsafnet"), "cpu")["state_dict"]["classifier.weight"]
    assert torch.equal(fresh.classifier.weight[:4], w) and torch.equal(fresh.classifier.weight[4], before[4])
    mapped = Segmenter(fresh, {"classes": list(classes)}).organ_labels(np.array([4, 0, 3]))
    assert mapped.tolist() == [-1, 0, 3]


def test_training_with_a_class_map_of_its_own(user_folder, tmp_path, capsys):
    """Three classes (the heads' two organs merged into "head"): a 3-output model, its checkpoint names
    them, eval-seg scores them; labels outside the map get a clear one-line error."""
    import shutil

    data = tmp_path / "merged"
    for split in ("train", "val", "test"):
        (data / split).mkdir(parents=True)
        for f in sorted((user_folder / split).iterdir()):
            points, labels = load_labelled_cloud(f)
            merged = np.where(labels <= 1, 0, labels - 1)  # filament, fruit_ball -> head; leaf 1; stem 2
            np.savez(data / split / f"{f.stem}.npz", points=points, labels=merged)
    with pytest.raises(ValueError, match=r"class ids 0\.\.1 \('a', 'b'\)"):
        train(TrainConfig(model="pointnet", data=str(data), out=str(tmp_path / "bad"), epochs=1,
                          batch_size=2, threads=1, classes=("a", "b")))  # fmt: skip
    with pytest.raises(ValueError, match="distinct"):
        TrainConfig(model="pointnet", data=".", out=".", classes="head,head")
    run = tmp_path / "run3"
    assert main(["train", "--model", "pointnet", "--data", str(data), "--out", str(run), "--epochs", "1",
                 "--batch-size", "2", "--threads", "1", "--classes", "head,leaf,stem"]) == 0  # fmt: skip
    payload = load_checkpoint_payload(run / "best.pt", "cpu")
    assert payload["meta"]["classes"] == ["head", "leaf", "stem"] and payload["kwargs"]["num_classes"] == 3
    out = tmp_path / "eval3.json"
    assert main(["eval-seg", "--weights", str(run / "best.pt"), "--data", str(data), "--json", str(out)]) == 0
    import json

    result = json.loads(out.read_text())
    assert list(result["iou"]) == ["head", "leaf", "stem"] and np.array(result["confusion"]).shape == (3, 3)
    # `safflower segment` with it: the organs by name for the rule ("head" is none: -1), the model's own
    # ids and names beside them
    cloud = sorted((user_folder / "test").glob("*.ply"))[0]
    seg_out = tmp_path / "seg3"
    assert main(["segment", str(cloud), "--weights", str(run / "best.pt"), "--out", str(seg_out)]) == 0
    picks = json.loads((seg_out / "picks.json").read_text())
    assert picks["model_classes"] == ["head", "leaf", "stem"]
    import open3d as o3d

    ply = o3d.t.io.read_point_cloud(str(seg_out / "labelled.ply"))
    own, organ = ply.point["class"].numpy().ravel(), ply.point["label"].numpy().ravel()
    np.testing.assert_array_equal(organ, np.array([-1, 2, 3])[own])
    assert sum(picks["points_per_model_class"].values()) == len(own)
    shutil.rmtree(data)


def test_eval_seg_up_scores_a_y_up_copy_as_the_original(user_folder, tmp_path):
    """A labelled set written y-up: `eval-seg --up y` turns it back and scores exactly what the z-up
    original scores; read as z-up it scores otherwise (the network knows which way is up)."""
    import json

    from perception.frames import rotate_points, up_rotation

    inv = up_rotation("y").T
    for f in sorted((user_folder / "test").iterdir()):
        points, labels = load_labelled_cloud(f)
        for name, pts in (("z", points), ("y", rotate_points(points, inv))):
            (tmp_path / name / "test").mkdir(parents=True, exist_ok=True)
            np.savez(tmp_path / name / "test" / f"{f.stem}.npz", points=pts, labels=labels)
    scores = {}
    for name, extra in (("z", []), ("y", ["--up", "y"]), ("y_as_z", [])):
        out = tmp_path / f"{name}.json"
        data = tmp_path / name[0]
        assert main(["eval-seg", "--weights", "pointsafnet", "--data", str(data), "--split", "test",
                     "--votes", "1", "--json", str(out), *extra]) == 0  # fmt: skip
        scores[name] = json.loads(out.read_text())
    assert scores["y"]["up"] == "y" and scores["z"]["up"] == "z"
    assert scores["y"]["confusion"] == scores["z"]["confusion"]
    assert scores["y_as_z"]["confusion"] != scores["z"]["confusion"]
