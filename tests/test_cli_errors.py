"""User errors of the `safflower` CLI give one clear line and exit 2 (130 for Ctrl-C): no traceback, no silent
overwrite, no untrained model saved as best."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from perception.data import write_synthetic_dataset
from perception.models import build_model, save_checkpoint
from safflower_cli import main


def _fails(capsys, argv: list, rc: int = 2, match: str = "") -> str:
    """Run the CLI, expect exit `rc` and a one-line error containing `match`; returns that line."""
    assert main([str(a) for a in argv]) == rc
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert match in err, err
    return err


def _train(data: Path, out: Path, *extra) -> list:
    args = ["train", "--model", "pointnet", "--data", data, "--out", out, "--num-points", "64"]
    return [*args, "--epochs", "1", *extra]


# ------------------------------------------------------------------------- 4: untrained model saved as best
def test_train_refuses_batch_size_one_and_a_one_cloud_split(data_dir, tmp_path, capsys):
    _fails(capsys, _train(data_dir, tmp_path / "r1", "--batch-size", "1"), match="batch_size")
    one = write_synthetic_dataset(tmp_path / "one", {"train": 1, "val": 1}, num_points=600)
    _fails(capsys, _train(one, tmp_path / "r2"), match="needs >= 2")
    assert not (tmp_path / "r1" / "best.pt").exists() and not (tmp_path / "r2" / "best.pt").exists()


@pytest.mark.filterwarnings("ignore:Detected call of `lr_scheduler.step")
def test_an_epoch_without_a_batch_is_never_saved_as_best(data_dir, tmp_path, monkeypatch):
    from perception.data import CloudDataset
    from perception.train import TrainConfig, train

    monkeypatch.setattr(CloudDataset, "batches", lambda self, *a, **k: iter(()))
    train(TrainConfig(model="pointnet", data=str(data_dir), out=str(tmp_path), epochs=1, num_points=64))
    assert (tmp_path / "last.pt").is_file() and not (tmp_path / "best.pt").exists()


# ------------------------------------------------------------------------------- 9: one line, no traceback
def test_os_errors_and_bad_files_give_one_line(data_dir, weights, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    _fails(capsys, ["plant", "--out", afile, "--no-preview"], match="is a file")
    _fails(capsys, ["plant", "--out", afile / "sub", "--no-preview"], match="afile")  # NotADirectoryError
    _fails(capsys, ["plant", "--out", "/proc/no/such", "--no-preview"], match="/proc/no")
    bad = tmp_path / "bad"
    write_synthetic_dataset(bad, {"test": 2}, num_points=600)
    blob = (bad / "test" / "00001.npz").read_bytes()
    (bad / "test" / "00001.npz").write_bytes(blob[: len(blob) // 2])
    _fails(
        capsys,
        ["eval-seg", "--weights", weights, "--data", bad, "--json", tmp_path / "o.json"],
        match="00001",
    )
    (bad / "test" / "00001.npz").write_bytes(np.random.default_rng(0).bytes(4096))
    err = _fails(capsys, ["eval-seg", "--weights", weights, "--data", bad, "--json", tmp_path / "o.json"])
    assert "00001.npz" in err and "allow_pickle" not in err


def test_checkpoints_of_other_models_and_corrupt_files(data_dir, tmp_path, capsys):
    other = tmp_path / "other.pt"
    save_checkpoint(other, build_model("pointnet"), {"num_points": 64})
    payload = torch.load(other, weights_only=True)
    payload["kwargs"] = {"no_such_option": 3}
    torch.save(payload, other)
    args = ["eval-seg", "--data", data_dir, "--json", tmp_path / "o.json", "--weights"]
    _fails(capsys, [*args, other], match="do not match")
    (tmp_path / "corrupt.pt").write_bytes(np.random.default_rng(1).bytes(2048))
    err = _fails(capsys, [*args, tmp_path / "corrupt.pt"], match="not a readable checkpoint")
    assert "weights_only" not in err


def test_ctrl_c_exits_130_with_one_line(monkeypatch, capsys, tmp_path):
    import safflower_cli.plant as plant_cli

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(plant_cli, "run", interrupted)
    _fails(capsys, ["plant", "--out", tmp_path], rc=130, match="interrupted")


# ------------------------------------------------------------------------------------- 10: no overwrites
def test_plant_refuses_a_non_empty_folder_unless_forced(tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["plant", "--out", str(out), "--points", "500", "--no-preview"]) == 0
    (out / "preview.png").write_bytes(b"stale")
    _fails(capsys, ["plant", "--out", out, "--points", "500", "--no-preview"], match="--force")
    assert (
        main(["plant", "--out", str(out), "--points", "500", "--no-preview", "--force", "--seed", "1"]) == 0
    )
    assert not (out / "preview.png").exists()  # nothing stale beside the new plant
    _fails(capsys, ["plant", "--out", tmp_path / "q", "--points", "10000000"], match="--points")


def test_train_and_dataset_refuse_non_empty_outputs(data_dir, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "best.pt").write_bytes(b"old")
    _fails(capsys, _train(data_dir, run, "--batch-size", "2"), match="--force")
    _fails(capsys, _train(data_dir, run, "--resume", "--force"), match="--resume")
    (tmp_path / "ds" / "test").mkdir(parents=True)
    (tmp_path / "ds" / "test" / "00000.npz").write_bytes(b"old")
    _fails(capsys, ["dataset", "--out", tmp_path / "ds", "--split", "test", "--plants", "1"], match="--force")


# --------------------------------------------------------------------------------- 11: clear option errors
def test_eval_seg_option_errors(data_dir, weights, tmp_path, capsys):
    args = ["eval-seg", "--weights", weights, "--data", data_dir, "--json", tmp_path / "o.json"]
    _fails(capsys, [*args, "--batch-size", "0"], match="--batch-size")
    _fails(capsys, [*args, "--num-points", "0"], match="--num-points")
    if not torch.cuda.is_available():
        _fails(capsys, [*args, "--device", "cuda"], match="no CUDA GPU")


def test_version_flag(capsys):
    import safflower_env

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"safflower {safflower_env.__version__}"


def test_plant_reports_one_json_object(tmp_path, capsys):
    import json

    assert (
        main(["plant", "--out", str(tmp_path / "p"), "--points", "500", "--no-preview", "--seed", "3"]) == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["seed"] == 3 and report["heads"] and (tmp_path / "p" / "plant.json").exists()
    assert all(isinstance(h["harvestable"], bool) for h in report["heads"])


def test_a_bad_pick_model_fails_before_any_work(data_dir, tmp_path, capsys):
    """`--pick-model` of a missing or malformed file: one line, exit 2, nothing written."""
    bad = tmp_path / "bad_model.json"
    bad.write_text('{"kind": "mlp", "mean": [1]}')
    for model, match in ((tmp_path / "none.json", "no such file"), (bad, "not an MLP pick model")):
        out = tmp_path / f"seg_{model.stem}"
        cloud = sorted((Path(data_dir) / "test").glob("*.npz"))[0]
        _fails(capsys, ["segment", cloud, "--out", out, "--pick-model", model], match=match)
        assert not out.exists()
        js = tmp_path / f"eval_{model.stem}.json"
        argv = ["eval-picking", "--data", data_dir, "--gt-labels", "--pick-model", model, "--json", js]
        _fails(capsys, argv, match=match)
        assert not js.exists()
