"""The `safflower` commands' outputs (issue 30): every subcommand prints exactly one JSON object on stdout;
no output replaces an input, nor an existing file without `--force` (one helper: `check_output`); the same
flags take the same values; values are checked before any work; datasets are complete or refused; `train
--resume` keeps the run's settings and a schedule that never rises."""

from __future__ import annotations

import csv
import json
import math
import types
from pathlib import Path

import numpy as np
import pytest

from safflower_cli import COMMANDS, build_parser, main

AGENT_ARGS = ["--steps", "20", "--learning-starts", "10", "--eval-freq", "0", "--checkpoint-freq", "0"]
AGENT_ARGS += ["--batch-size", "8", "--no-her", "--obs-mode", "state", "--no-progress"]
AGENT_ARGS += ["--env-kwargs", json.dumps({"plant_bank_size": 1})]


@pytest.fixture(scope="module")
def agent_run(tmp_path_factory) -> Path:
    """A tiny train-agent run (20 steps; the report's own test checks its stdout)."""
    run = tmp_path_factory.mktemp("agent") / "run"
    argv = ["train-agent", "--out", str(run), *AGENT_ARGS]
    assert main(argv) == 0
    return run


def _report(capsys, argv: list, rc: int = 0) -> dict:
    """Run the CLI; its stdout must be exactly one JSON object (one line)."""
    assert main([str(a) for a in argv]) == rc, capsys.readouterr().err
    out = capsys.readouterr().out
    assert len(out.strip().splitlines()) == 1, out
    report = json.loads(out)
    assert isinstance(report, dict), out
    return report


def _fails(capsys, argv: list, match: str) -> str:
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and match in err, err
    return err


def _cloud_txt(data_dir: Path, path: Path) -> Path:
    with np.load(data_dir / "test" / "00005.npz") as z:
        np.savetxt(path, z["points"], fmt="%.6f")
    return path


# ------------------------------------------------------------------- one JSON object from every subcommand
CASES = {
    "plant": lambda t, d, w, a: ["--out", t / "p", "--points", "500", "--no-preview"],
    "dataset": lambda t, d, w, a: ["--out", t / "ds", "--plants", "1", "--split", "test", "--noise", "off"],
    "train": lambda t, d, w, a: [
        "--model",
        "pointnet",
        "--data",
        d,
        "--out",
        t / "r",
        "--epochs",
        "1",
        "--num-points",
        "64",
        "--batch-size",
        "2",
    ],  # fmt: skip
    "eval-seg": lambda t, d, w, a: ["--weights", w, "--data", d, "--json", t / "s.json", "--markdown"],
    "eval-picking": lambda t, d, w, a: ["--data", d, "--gt-labels", "--json", t / "p.json"],
    "calibrate": lambda t, d, w, a: [w, "--data", d, "--out", t / "c.pt"],
    "segment": lambda t, d, w, a: [
        _cloud_txt(d, t / "c.txt"),
        "--out",
        t / "seg",
        "--weights",
        w,
        "--camera",
        "none",
        "--votes",
        "1",
    ],  # fmt: skip
    "view": lambda t, d, w, a: [d / "test" / "00005.npz", "--labels", "true", "--port", "0"],
    "demo": lambda t, d, w, a: [
        "--episodes",
        "1",
        "--no-video",
        "--target-source",
        "oracle",
        "--out",
        t / "o",
        "--bank-size",
        "1",
    ],  # fmt: skip
    "train-agent": None,  # the agent_run fixture (its own test below)
    "eval-agent": lambda t, d, w, a: ["--model", a, "--episodes", "1", "--json", t / "e.json"],
    "record": lambda t, d, w, a: ["--episodes", "1", "--target-source", "oracle", "--out", t / "m"],
}


def test_the_cases_cover_every_subcommand():
    assert set(CASES) == set(COMMANDS)


@pytest.mark.parametrize("command", [c for c in CASES if CASES[c] is not None])
def test_every_subcommand_prints_one_json_object(command, data_dir, weights, tmp_path, capsys, monkeypatch,
                                                 request):  # fmt: skip
    agent = request.getfixturevalue("agent_run") if command == "eval-agent" else None
    capsys.readouterr()  # the fixture's own report
    argv = [command, *CASES[command](tmp_path, data_dir, weights, agent), "--no-progress"]
    rc = 0
    if command == "view":  # serves until Ctrl-C: the first wait is one
        import safflower_cli.view as viewer

        def interrupt(seconds: float) -> None:
            raise KeyboardInterrupt

        monkeypatch.setattr(viewer, "time", types.SimpleNamespace(sleep=interrupt))
        rc = 130
    report = _report(capsys, argv, rc)
    assert report


def test_train_agent_prints_one_json_object(agent_run, tmp_path, capsys):
    assert (agent_run / "model.zip").is_file()
    capsys.readouterr()
    argv = ["train-agent", "--out", tmp_path / "a", *AGENT_ARGS]
    report = _report(capsys, argv)
    assert report["steps"] == 20 and Path(report["model"]).is_file()
    # a non-empty run folder is replaced only with --force (its checkpoints too: none is resumed stale)
    _fails(capsys, argv, "--force")
    (tmp_path / "a" / "checkpoints").mkdir(exist_ok=True)
    (tmp_path / "a" / "checkpoints" / "rl_model_999_steps.zip").write_bytes(b"stale")
    _report(capsys, [*argv, "--force"])
    assert not (tmp_path / "a" / "checkpoints" / "rl_model_999_steps.zip").exists()


def test_view_says_on_stderr_when_it_changes_port(data_dir, capsys, monkeypatch):
    import socket

    import safflower_cli.view as viewer

    def interrupt(seconds: float) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(viewer, "time", types.SimpleNamespace(sleep=interrupt))
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        argv = ["view", data_dir / "test" / "00005.npz", "--labels", "true", "--port", port]
        assert main([str(a) for a in argv]) == 130
    out, err = capsys.readouterr()
    report = json.loads(out)
    assert report["port"] != port and f":{report['port']}/" in report["url"]
    assert f"port {port} is busy" in err and str(report["port"]) in err


# ----------------------------------------------------------------------- item 3: outputs never destroy inputs
def test_eval_seg_never_writes_predictions_into_its_dataset(data_dir, weights, tmp_path, capsys):
    before = {f: f.read_bytes() for f in (data_dir / "test").iterdir()}
    args = ["eval-seg", "--weights", weights, "--data", data_dir, "--json", tmp_path / "o.json"]
    for target in (data_dir / "test", data_dir, data_dir / "new"):
        _fails(capsys, [*args, "--save-predictions", target], "input folder")
        _fails(capsys, [*args, "--save-predictions", target, "--force"], "input folder")
    assert {f: f.read_bytes() for f in (data_dir / "test").iterdir()} == before
    assert not (tmp_path / "o.json").exists()  # refused before any work


def test_eval_picking_never_writes_predictions_into_its_dataset(data_dir, tmp_path, capsys):
    before = {f: f.read_bytes() for f in (data_dir / "test").iterdir()}
    args = ["eval-picking", "--data", data_dir, "--gt-labels", "--json", tmp_path / "o.json"]
    _fails(capsys, [*args, "--save-predictions", data_dir / "test", "--force"], "input folder")
    _fails(capsys, [*args, "--json", data_dir / "test" / "00005.npz", "--force"], "input")
    assert {f: f.read_bytes() for f in (data_dir / "test").iterdir()} == before


def test_json_and_confusion_png_refuse_existing_files_without_force(data_dir, weights, tmp_path, capsys):
    victim = tmp_path / "victim.ply"
    victim.write_text("keep")
    args = ["eval-seg", "--weights", weights, "--data", data_dir]
    _fails(capsys, [*args, "--json", victim], "--force")
    assert victim.read_text() == "keep"
    # the confusion PNG beside the JSON follows the same rule
    (tmp_path / "r_confusion.png").write_text("keep")
    _fails(capsys, [*args, "--json", tmp_path / "r.json"], "--force")
    assert (tmp_path / "r_confusion.png").read_text() == "keep" and not (tmp_path / "r.json").exists()
    report = _report(capsys, [*args, "--json", tmp_path / "r.json", "--force", "--no-progress"])
    assert report["confusion_png"] == [str(tmp_path / "r_confusion.png")]
    assert (tmp_path / "r_confusion.png").read_bytes()[:4] == b"\x89PNG"
    _fails(capsys, [*args, "--json", tmp_path / "r.json"], "--force")  # now it exists
    _fails(capsys, [*args, "--json", weights, "--force"], "input")  # never the weights it reads
    # eval-picking --json / --png, eval-agent --json, demo --json and calibrate --out: the same rule
    _fails(capsys, ["eval-picking", "--data", data_dir, "--gt-labels", "--json", victim], "--force")
    _fails(capsys, ["eval-picking", "--data", data_dir, "--gt-labels", "--json", tmp_path / "n.json", "--png",
                    victim], "--force")  # fmt: skip
    _fails(capsys, ["eval-agent", "--model", tmp_path / "none", "--json", victim], "--force")
    _fails(capsys, ["demo", "--out", tmp_path / "demo", "--json", victim], "--force")
    _fails(capsys, ["calibrate", weights, "--data", data_dir, "--out", victim], "--force")
    assert victim.read_text() == "keep"


def test_a_forced_output_folder_never_removes_an_input(data_dir, weights, tmp_path, capsys):
    """--force removes a command's old outputs first: never the file the command is about to read."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "best.pt").write_bytes(weights.read_bytes())
    argv = ["train", "--model", "pointnet", "--data", data_dir, "--out", run, "--init", run / "best.pt"]
    _fails(capsys, [*argv, "--force"], "would replace its input")
    into_data = ["--out", data_dir / "train", "--force"]
    _fails(capsys, ["train", "--model", "pointnet", "--data", data_dir, *into_data], "input folder")
    seg = tmp_path / "seg"
    seg.mkdir()
    cloud = _cloud_txt(data_dir, seg / "c.txt").rename(seg / "labelled.ply")
    _fails(
        capsys, ["segment", cloud, "--out", seg, "--weights", weights, "--force"], "would replace its input"
    )
    assert (run / "best.pt").read_bytes() == weights.read_bytes() and cloud.is_file()


def test_demo_refuses_a_non_empty_out_without_force(tmp_path, capsys):
    (tmp_path / "summary.json").write_text("keep")
    _fails(capsys, ["demo", "--out", tmp_path, "--episodes", "1"], "--force")
    assert (tmp_path / "summary.json").read_text() == "keep"


def test_one_refuse_to_overwrite_helper(tmp_path):
    """Every command's check is `perception.validate.check_output` (folders through `check_out_dir`)."""
    import inspect

    import agents.record
    import perception.calibrate
    import safflower_cli.merge_data
    import safflower_cli.stage
    from perception.validate import OutputExistsError, check_output
    from safflower_cli import command_module

    commands = ("dataset", "demo", "eval-agent", "eval-picking", "eval-seg", "train-agent", "view")
    # `record`'s and `calibrate`'s checks are in the library functions that write (`agents.record.record`,
    # `perception.calibrate.calibrate`)
    for module in (
        *map(command_module, commands),
        agents.record,
        perception.calibrate,
        safflower_cli.stage,
        safflower_cli.merge_data,
    ):
        assert "check_output(" in inspect.getsource(module), module.__name__
    f = tmp_path / "f.json"
    assert check_output(f, False, what="--json") == f
    f.write_text("x")
    with pytest.raises(OutputExistsError, match="--json .* exists; pass --force"):
        check_output(f, False, what="--json")
    assert check_output(f, True, what="--json") == f
    with pytest.raises(ValueError, match="input"):
        check_output(f, True, what="--json", inputs=(f,))
    with pytest.raises(ValueError, match="input folder"):
        check_output(tmp_path / "sub" / "x.npz", True, what="--json", inputs=(tmp_path,))


# ------------------------------------------------------------------------------ conventions across commands
def _choices(command: str, option: str) -> tuple | None:
    parser = build_parser(command)
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    action = next((a for a in sub._actions if option in a.option_strings), None)
    return None if action is None else tuple(action.choices or ())


def test_the_same_flags_take_the_same_values():
    splits = {c: _choices(c, "--split") for c in COMMANDS if _choices(c, "--split") is not None}
    assert splits.keys() >= {"eval-seg", "eval-picking", "calibrate", "dataset"}
    assert {s for c, s in splits.items() if c != "dataset"} == {("train", "val", "test")}
    assert splits["dataset"] == ("all", "train", "val", "test")  # writing: also all three at once
    presets = {c: _choices(c, "--preset") for c in ("plant", "dataset")}
    assert presets["plant"] == presets["dataset"] and len(presets["plant"]) == 8
    devices = {c for c in COMMANDS if _choices(c, "--device") is not None}
    assert devices == {"train", "eval-seg"}
    for c in devices:
        parser = build_parser(c)
        sub = next(a for a in parser._actions if a.dest == "command").choices[c]
        assert "cuda:N" in next(a for a in sub._actions if "--device" in a.option_strings).help


def test_plant_takes_every_dataset_preset(tmp_path, capsys):
    report = _report(capsys, ["plant", "--out", tmp_path, "--preset", "randomised", "--points", "300",
                              "--no-preview", "--seed", "4"])  # fmt: skip
    assert report["preset"] == "randomised" and report["heads"]


def test_demo_harvest_help_names_what_it_writes(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "harvest_summary.json" in text and "harvest.mp4" in text


# ------------------------------------------------------------------------------------ item 10: checked values
def test_demo_checks_fps_and_size_before_any_work(tmp_path, capsys):
    for fps in ("0", "-5", "1000"):
        _fails(capsys, ["demo", "--out", tmp_path / "o", "--fps", fps], "--fps")
    for size in ("0x480", "640", "640x", "axb", "640x99999"):
        _fails(capsys, ["demo", "--out", tmp_path / "o", "--size", size], "--size")
    assert not (tmp_path / "o").exists()


def test_demo_frame_is_640x480_with_a_legible_caption():
    """The default size, and a caption whose text grows with the frame (at least 16 px at 480 rows)."""
    from agents.demo import DEFAULT_SIZE, draw_markers

    assert DEFAULT_SIZE == (640, 480)
    frame = np.full((480, 640, 3), 128, np.uint8)
    out = draw_markers(frame, np.array([100.0, 200.0]), np.array([300.0, 240.0]), "ep 0 step 12 d= 3.2 mm")
    assert out.shape == frame.shape
    text_rows = np.flatnonzero((out[:, :, 0] > 200).any(axis=1) & (np.arange(480) < 60))
    assert text_rows.max() - text_rows.min() >= 13  # the glyphs span >= 13 rows (size 16 font)
    bar = np.flatnonzero((out[:60, 5:, :] == 0).all(axis=2).any(axis=1))
    assert bar.max() >= 19  # the caption bar is >= 20 px high (was 13)


# ------------------------------------------------------------------------------ item 11: complete datasets
def test_dataset_refuses_split_all_that_leaves_splits_empty(tmp_path, capsys):
    _fails(capsys, ["dataset", "--out", tmp_path / "d", "--plants", "2", "--split", "all"], "at least 3")
    assert not (tmp_path / "d").exists()


def test_an_interrupted_dataset_is_refused_by_its_readers(tmp_path, capsys, monkeypatch, weights):
    import safflower_env.dataset as dataset
    from perception.data import CloudDataset
    from perception.validate import INCOMPLETE_MARKER

    out = tmp_path / "d"
    real = dataset._render_plant
    calls = []

    def interrupted(job, *a, **k):  # the second plant never finishes
        calls.append(job.index)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(job, *a, **k)

    monkeypatch.setattr(dataset, "_render_plant", interrupted)
    argv = ["dataset", "--out", out, "--plants", "3", "--split", "test", "--noise", "off", "--no-progress"]
    assert main([str(a) for a in argv]) == 130
    capsys.readouterr()
    assert (out / "test" / "00000.npz").is_file() and (out / INCOMPLETE_MARKER).is_file()
    with pytest.raises(ValueError, match="incomplete dataset"):
        CloudDataset(out, "test")
    _fails(
        capsys, ["eval-seg", "--weights", weights, "--data", out, "--json", tmp_path / "o.json"], "incomplete"
    )
    _fails(
        capsys, ["eval-picking", "--data", out, "--gt-labels", "--json", tmp_path / "o.json"], "incomplete"
    )
    _fails(capsys, ["train", "--model", "pointnet", "--data", out, "--out", tmp_path / "r"], "incomplete")
    monkeypatch.setattr(dataset, "_render_plant", real)
    _fails(capsys, argv, "--force")  # the rerun replaces it, with --force
    report = _report(capsys, [*argv, "--force"])
    assert report["splits"]["test"]["clouds"] == 3 and not (out / INCOMPLETE_MARKER).exists()
    assert len(CloudDataset(out, "test")) == 3


# ------------------------------------------------------------------------------------- item 9: train --resume
def test_resume_keeps_the_runs_settings_and_a_falling_schedule(data_dir, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["train", "--model", "pointnet", "--data", data_dir, "--out", run, "--num-points", "64",
            "--batch-size", "2", "--no-progress"]  # fmt: skip
    _report(capsys, [*base, "--epochs", "3", "--lr", "0.01"])
    _fails(capsys, [*base, "--epochs", "5", "--resume", "--lr", "0.5"], "lr 0.5 (the run's 0.01)")
    _fails(capsys, [*base, "--epochs", "3", "--resume"], "trained 3 epochs")
    _report(capsys, [*base, "--epochs", "5", "--resume"])  # the run's lr, without --lr
    lrs = [float(r["lr"]) for r in csv.DictReader(open(run / "metrics.csv"))]
    summary = json.loads((run / "run.json").read_text())
    assert summary["config"]["lr"] == 0.01 and summary["epochs_run"] == 5
    assert all(b <= a for a, b in zip(lrs, lrs[1:])), lrs  # never back up
    cosine = [1e-4 + (0.01 - 1e-4) * (1 + math.cos(math.pi * e / 3)) / 2 for e in range(3)]
    np.testing.assert_allclose(lrs[:3], cosine, rtol=1e-5)  # the first 3 epochs: the 3-epoch cosine
    assert lrs[3] == lrs[4] == pytest.approx(1e-4)  # a finished run extended: on at its floor


def test_resume_of_an_interrupted_run_decays_on_to_the_new_end(data_dir, tmp_path):
    from perception.train import TrainConfig, planned_lr, train

    cfg = dict(model="pointnet", data=str(data_dir), out=str(tmp_path), num_points=64, batch_size=2, lr=0.01)
    train(TrainConfig(**cfg, epochs=2))  # as if a 4-epoch run had stopped after epoch 2...
    import torch

    from perception.models import load_checkpoint_payload

    state = load_checkpoint_payload(tmp_path / "last.pt")
    state["train_state"]["lr_plan"] = {"start_epoch": 0, "epochs": 4, "lr": 0.01}
    torch.save(state, tmp_path / "last.pt")
    train(TrainConfig(**cfg, epochs=8, resume=True))  # ...and resumed with 8
    lrs = [float(r["lr"]) for r in csv.DictReader(open(tmp_path / "metrics.csv"))]
    old = {"start_epoch": 0, "epochs": 4, "lr": 0.01}
    assert lrs[2] == pytest.approx(planned_lr(3, old, 1e-4), rel=1e-5)  # continuous at the resume
    assert all(b < a for a, b in zip(lrs[2:], lrs[3:])) and lrs[-1] > 1e-4  # falling to the new end
