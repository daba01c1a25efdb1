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
from safflower_env.cli import main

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
