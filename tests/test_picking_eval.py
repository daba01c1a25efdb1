"""Tests of perception.picking_eval (`safflower eval-picking`) on a tiny synthetic dataset."""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perception.picking_eval import match_points, visible_heads
from perception.pipeline import DEFAULT_VOTES
from safflower_cli import main
from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, NO_INSTANCE, STEM, stage_code

SEMI = np.array([0.0127, 0.0127, 0.0106])  # fruit ball semi-axes, metres (wider than tall)


def head_points(rng: np.random.Generator, centre, rot: Rotation, n: int = 500):
    """Ball (full ellipsoid surface) + filament cone of one head; returns points, labels, junction, axis."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ball = np.vstack([v, -v]) * SEMI
    t, phi = rng.uniform(0, 1, n), rng.uniform(0, 2 * np.pi, n)
    r = t * 0.025 * np.tan(np.radians(30))
    tuft = np.stack([r * np.cos(phi), r * np.sin(phi), SEMI[2] + 0.025 * t], axis=1)
    tuft = np.vstack([tuft, tuft * [-1, -1, 1]])
    pts = rot.apply(np.vstack([tuft, ball])) + centre
    lab = np.r_[np.full(len(tuft), FILAMENT), np.full(len(ball), FRUIT_BALL)]
    axis = rot.apply([0.0, 0.0, 1.0])
    return pts, lab, np.asarray(centre) + SEMI[2] * axis, axis


def write_cloud(path: Path, rng: np.random.Generator, extra_unlisted_head: bool = False) -> dict:
    """A cloud with 2 harvestable heads, 1 decayed (visible), 1 harvestable barely visible, leaves, stem."""
    specs = [  # (centre, rotation, stage, harvestable, n points)
        ((0.0, 0.0, 0.6), Rotation.identity(), "bloom", True, 400),
        ((0.08, 0.0, 0.55), Rotation.from_euler("y", 25, degrees=True), "opening", True, 400),
        ((0.0, 0.09, 0.5), Rotation.from_euler("x", -40, degrees=True), "decayed", False, 400),
        ((-0.09, 0.0, 0.5), Rotation.identity(), "bloom", True, 4),  # 16 points: not visible
    ]
    if extra_unlisted_head:
        specs.append(((0.0, -0.1, 0.45), Rotation.identity(), "bloom", True, 400))
    pts, lab, inst, picks, axes, stages, harv = [], [], [], [], [], [], []
    for hid, (centre, rot, stage, h, n) in enumerate(specs):
        p, lbl, junction, axis = head_points(rng, np.asarray(centre), rot, n)
        pts.append(p)
        lab.append(lbl)
        inst.append(np.full(len(p), hid))
        if extra_unlisted_head and hid == len(specs) - 1:
            continue  # present in the cloud, absent from the ground truth
        picks.append(junction)
        axes.append(axis)
        stages.append(stage_code(stage))
        harv.append(h)
    leaves = rng.uniform([-0.1, -0.1, 0.1], [0.1, 0.1, 0.4], size=(500, 3))
    stem = np.stack([np.zeros(200), np.zeros(200), np.linspace(0, 0.58, 200)], axis=1)
    pts += [leaves, stem]
    lab += [np.full(500, LEAF), np.full(200, STEM)]
    inst += [np.full(700, NO_INSTANCE)]
    xyz = np.vstack(pts).astype(np.float32)
    rgb = rng.uniform(0, 1, size=xyz.shape).astype(np.float32)
    data = dict(
        points=np.hstack([xyz, rgb]),
        labels=np.concatenate(lab).astype(np.int64),
        instance=np.concatenate(inst).astype(np.int64),
        picking_points=np.array(picks),
        axes=np.array(axes),
        stages=np.array(stages, dtype=np.int64),
        harvestable=np.array(harv, dtype=bool),
        camera_poses=np.tile(np.eye(4), (1, 1, 1)),
        head_ids=np.arange(len(picks), dtype=np.int64),
        seed=np.int64(0),
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **data)
    return data


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("pickdata")
    rng = np.random.default_rng(0)
    for i in range(3):
        write_cloud(root / "test" / f"{i:05d}.npz", rng, extra_unlisted_head=(i == 2))
    return root


def run_cli(*argv: str) -> int:
    """`safflower eval-picking` with the paper's rule unless a variant is given (the synthetic heads' known
    offsets are built for it; the command's own default is the corrected rule, as in the env). The tests
    rerun into their own JSON files: --force."""
    args = [str(a) for a in argv]
    return main(["eval-picking", *args, *([] if "--variant" in args else ["--variant", "paper"]), "--force"])


def test_default_rule_is_the_corrected_one(dataset: Path, tmp_path: Path):
    out = tmp_path / "default.json"
    assert main(["eval-picking", "--data", str(dataset), "--gt-labels", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["variant"] == "corrected"


def test_every_command_takes_no_progress_and_it_silences_the_bars(dataset: Path, tmp_path: Path, monkeypatch):
    import perception.picking_eval
    from safflower_cli import COMMANDS, build_parser

    for name in COMMANDS:
        assert "--no-progress" in build_parser(name)._subparsers._group_actions[0].choices[name].format_help()
    bars: list[str] = []  # the bars the command opens (a real one shows after 1 s only)

    def fake_tqdm(iterable=None, *args, **kwargs):
        bars.append(kwargs.get("desc", ""))
        return iterable

    monkeypatch.setattr(perception.picking_eval, "tqdm", fake_tqdm)
    out = tmp_path / "p.json"
    assert run_cli("--data", dataset, "--gt-labels", "--json", out) == 0
    assert bars == ["eval-picking"]
    assert run_cli("--data", dataset, "--gt-labels", "--json", out, "--no-progress") == 0
    assert bars == ["eval-picking"]  # no second bar


def test_eval_cli_on_synthetic_dataset(dataset: Path, tmp_path: Path, capsys):
    out = tmp_path / "pick.json"
    pdir = tmp_path / "pred"
    png = tmp_path / "pick.png"
    rc = run_cli("--data", dataset, "--gt-labels", "--json", out, "--save-predictions", pdir, "--png", png)
    assert rc == 0
    s = json.loads(out.read_text())
    assert s["n_clouds"] == 3
    assert s["n_gt"] == 6  # 2 harvestable visible heads per cloud
    assert s["not_visible"] == 3  # the 16-point head of every cloud
    assert s["success_rate"] == 1.0 and s["success_rate_at"] == {"3mm": 1.0, "5mm": 1.0, "10mm": 1.0}
    assert s["n_pred"] == 3 * 3 + 1  # 3 visible heads per cloud + the unlisted head
    assert s["false_picks"] == 1  # the head missing from the ground truth
    assert s["picks_on_non_harvestable"] == 3  # the decayed heads: matched, not false picks
    assert all(0 <= v < 0.5 for v in s["mean_abs_error_mm"].values())
    assert s["median_error_mm"] < 0.5 and s["p90_error_mm"] >= s["median_error_mm"]
    assert set(s["per_stage"]) == {"opening", "bloom", "wilting", "decayed"}
    assert s["per_stage"]["decayed"]["n_gt"] == 3 and s["per_stage"]["decayed"]["n_harvestable"] == 0
    assert s["per_stage"]["bloom"]["not_visible"] == 3 and s["per_stage"]["wilting"]["n_gt"] == 0
    assert s["per_stage"]["wilting"]["success_rate"] is None
    files = sorted(pdir.glob("*.npz"))
    assert [f.stem for f in files] == ["00000", "00001", "00002"]
    with np.load(files[0]) as z:
        assert z["picking_points"].shape == (3, 3) and z["labels"].dtype == np.int64
        assert z["obb_axes"].shape[1:] == (3, 3) and set(z["matched_head_row"]) == {0, 1, 2}
    assert png.stat().st_size > 10_000
    printed = capsys.readouterr()
    assert "harvestable" in printed.err and "100.0%" in printed.err  # the table: stderr
    assert json.loads(printed.out)["json"] == str(out)  # stdout: the one JSON report


def test_eval_metrics_follow_a_known_offset(tmp_path: Path):
    """True picking points moved +4 mm in x: errors are 4 mm in x, success at 5 mm, not at 3 mm."""
    rng = np.random.default_rng(1)
    data = write_cloud(tmp_path / "d" / "test" / "00000.npz", rng)
    data["picking_points"] = data["picking_points"] + [0.004, 0.0, 0.0]
    np.savez(tmp_path / "d" / "test" / "00000.npz", **data)
    out = tmp_path / "o.json"
    assert run_cli("--data", tmp_path / "d", "--gt-labels", "--json", out) == 0
    s = json.loads(out.read_text())
    assert s["success_rate_at"]["3mm"] == 0.0 and s["success_rate_at"]["5mm"] == 1.0
    assert abs(s["mean_abs_error_mm"]["x"] - 4.0) < 0.5 and s["mean_error_mm"]["x"] < -3.5
    assert s["mean_abs_error_mm"]["y"] < 0.5
    # with a 3 mm tolerance the headline rate drops to 0
    assert run_cli("--data", tmp_path / "d", "--gt-labels", "--json", out, "--tolerance-mm", 3) == 0
    assert json.loads(out.read_text())["success_rate"] == 0.0


def test_corrected_variant_runs_and_is_reported(dataset: Path, tmp_path: Path):
    out = tmp_path / "c.json"
    assert run_cli("--data", dataset, "--gt-labels", "--json", out, "--variant", "corrected") == 0
    s = json.loads(out.read_text())
    assert s["variant"] == "corrected" and s["success_rate_at"]["5mm"] == 1.0


def test_user_errors_are_clear(dataset: Path, tmp_path: Path, capsys):
    assert run_cli("--data", tmp_path / "nowhere", "--gt-labels", "--json", tmp_path / "x.json") == 2
    assert "no split folder" in capsys.readouterr().err
    assert run_cli("--data", dataset, "--split", "val", "--gt-labels", "--json", tmp_path / "x.json") == 2
    assert run_cli("--data", dataset, "--gt-labels", "--json", tmp_path / "x.json", "--tolerance-mm", 0) == 2
    assert "tolerance" in capsys.readouterr().err
    bad = tmp_path / "bad" / "test"
    bad.mkdir(parents=True)
    np.savez(bad / "00000.npz", points=np.zeros((3, 6), np.float32))
    assert run_cli("--data", tmp_path / "bad", "--gt-labels", "--json", tmp_path / "x.json") == 2
    assert "missing keys" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: --weights and --gt-labels are exclusive, one is required
        run_cli("--data", dataset, "--json", tmp_path / "x.json")


def test_weights_without_segmenter_module_errors_clearly(dataset: Path, tmp_path: Path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "perception.segment", None)  # import fails as if the module were absent
    assert run_cli("--data", dataset, "--weights", "w.pt", "--json", tmp_path / "x.json") == 2
    err = capsys.readouterr().err
    assert "perception.segment" in err and "--gt-labels" in err


def test_weights_use_the_segmenter_labels(dataset: Path, tmp_path: Path, monkeypatch, capsys):
    """A stand-in Segmenter that labels everything 'leaf': no picks, every harvestable head missed."""
    calls = []

    class FakeSegmenter:
        @classmethod
        def from_weights(cls, path, density_matching=True, votes=1):
            calls.append((path, density_matching, votes))
            return cls()

        def predict(self, points, rng=None):
            assert points.shape[1] == 6 and isinstance(rng, np.random.Generator)
            return np.full(len(points), LEAF, dtype=np.int64)

    fake = types.ModuleType("perception.segment")
    fake.Segmenter = FakeSegmenter
    monkeypatch.setitem(sys.modules, "perception.segment", fake)
    out = tmp_path / "w.json"
    assert run_cli("--data", dataset, "--weights", "my.pt", "--json", out) == 0
    s = json.loads(out.read_text())
    assert calls == [("my.pt", True, DEFAULT_VOTES)] and s["labels"] == "segmenter my.pt"
    assert s["votes"] == DEFAULT_VOTES and s["density_matching"] is True
    assert s["n_gt"] == 6 and s["n_pred"] == 0 and s["success_rate"] == 0.0
    assert s["failed_head_reasons"] == {"no_head_points": 3}
    assert run_cli("--data", dataset, "--weights", "my.pt", "--json", out, "--no-density-matching") == 0
    assert calls[-1] == ("my.pt", False, DEFAULT_VOTES)
    assert run_cli("--data", dataset, "--weights", "my.pt", "--json", out, "--votes", "1") == 0
    assert calls[-1] == ("my.pt", True, 1) and json.loads(out.read_text())["votes"] == 1
    before = out.read_text()
    assert run_cli("--data", dataset, "--weights", "my.pt", "--json", out, "--votes", "0") != 0
    assert "--votes must be >= 1" in capsys.readouterr().err and out.read_text() == before


def test_match_points_is_optimal_and_gated():
    gt = np.array([[0.0, 0.0, 0.0], [0.010, 0.0, 0.0]])
    # greedy nearest-first pairs pred 0 with gt 1 (3 mm), then pred 1 with gt 0 (17 mm); Hungarian: 7 + 7 mm
    pred = np.array([[0.007, 0.0, 0.0], [0.017, 0.0, 0.0], [0.5, 0.5, 0.5]])
    gm, pm = match_points(pred, gt, gate_m=0.02)
    assert gm.tolist() == [0, 1] and pm.tolist() == [0, 1, -1]
    gm, pm = match_points(pred, gt, gate_m=0.005)  # only the 3 mm pair is within the gate
    assert gm.tolist() == [-1, 0] and pm.tolist() == [1, -1, -1]
    gm, pm = match_points(np.zeros((0, 3)), gt, 0.02)
    assert gm.tolist() == [-1, -1] and pm.shape == (0,)


def test_visible_heads_counts_each_organ():
    labels = np.r_[
        np.full(25, FILAMENT), np.full(25, FRUIT_BALL), np.full(30, FRUIT_BALL), np.full(5, FILAMENT)
    ]
    instance = np.r_[np.full(50, 3), np.full(35, 7)]
    vis, n_f, n_b = visible_heads(labels, instance, np.array([3, 7, 9]))
    assert vis.tolist() == [True, False, False]
    assert n_f.tolist() == [25, 5, 0] and n_b.tolist() == [25, 30, 0]


def test_eval_on_rendered_single_view_clouds(tmp_path: Path):
    """End to end on real renders (4 plants, one camera, noise off): the view bias of the paper rule shows."""
    dataset = pytest.importorskip("safflower_env.dataset")
    dataset.generate_dataset(
        tmp_path / "d", dataset.DatasetConfig(plants=4, seed=5, split="test", noise="off")
    )
    out = {}
    for variant in ("paper", "corrected"):
        path = tmp_path / f"{variant}.json"
        assert run_cli("--data", tmp_path / "d", "--gt-labels", "--json", path, "--variant", variant) == 0
        out[variant] = json.loads(path.read_text())
    paper, corrected = out["paper"], out["corrected"]
    assert paper["n_gt"] >= 8 and corrected["n_clouds_with_view_point"] == 4
    assert corrected["success_rate_at"]["5mm"] >= 0.9 and corrected["median_error_mm"] < 2.5
    assert paper["median_error_mm"] > 3.0 > corrected["median_error_mm"]  # ~5 mm towards the camera
    assert corrected["false_picks"] == 0


def test_primitives_source_carries_its_heads_truth(tmp_path: Path):
    """The other generator's files score end to end: every head's picking point is the top of its ball
    sphere (where the tuft starts), instances cover exactly the head organs, and the corrected rule finds
    the heads on its noisy single views from their truth alone."""
    from perception.data import SYNTHETIC_BALL_RADIUS_M as R
    from perception.data import synthetic_cloud, synthetic_plant, write_synthetic_dataset

    plant = synthetic_plant(np.random.default_rng(4), 3000)
    pts, lab = synthetic_cloud(np.random.default_rng(4), 3000)
    assert np.array_equal(pts, plant.points) and np.array_equal(lab, plant.labels)
    head_pt = plant.instance >= 0
    assert set(np.unique(plant.labels[head_pt])) == {FILAMENT, FRUIT_BALL}
    assert not np.any(np.isin(plant.labels[~head_pt], [FILAMENT, FRUIT_BALL]))
    for h, (pick, axis) in enumerate(zip(plant.picking_points, plant.axes)):
        ball = plant.points[(plant.instance == h) & (plant.labels == FRUIT_BALL), :3]
        tuft = plant.points[(plant.instance == h) & (plant.labels == FILAMENT), :3]
        centre = pick - R * axis
        assert np.median(np.linalg.norm(ball - centre, axis=1)) == pytest.approx(R, abs=0.001)
        assert np.percentile((tuft - pick) @ axis, 5) > -0.002  # the tuft starts at the picking point

    data = write_synthetic_dataset(tmp_path / "prim", {"test": 8}, seed=11, num_points=20000, view=True)
    f = np.load(data / "test" / "00000.npz")
    assert f["camera_poses"].shape == (1, 4, 4) and len(f["instance"]) == len(f["points"])
    assert json.loads((data / "meta.json").read_text())["generator"] == "perception.data.synthetic_plant"
    out = tmp_path / "gt.json"
    argv = ["eval-picking", "--data", str(data), "--gt-labels", "--json", str(out), "--no-progress"]
    assert main(argv) == 0
    r = json.loads(out.read_text())
    assert r["n_gt"] >= 12 and r["n_clouds_with_view_point"] == 8
    assert r["success_rate_at"]["10mm"] >= 0.7 and r["false_pick_rate"] <= 0.1


def _turned_copy(src: Path, dst: Path, up: str, camera=(0.45, -0.35, 0.75)) -> tuple[Path, Path]:
    """`src`'s test split twice: z-up with a camera at `camera` looking at the plant, and the same clouds
    written with `up` as their up axis (every frame quantity turned by the inverse of `up_rotation(up)`)."""
    from perception.frames import look_at, up_rotation
    from perception.picking_eval import turn_cloud

    inv = up_rotation(up).T
    for f in sorted((src / "test").glob("*.npz")):
        with np.load(f) as z:
            data = {k: z[k] for k in z.files}
        data["camera_poses"] = look_at(np.array(camera), np.array([0.0, 0.0, 0.5]))[None]
        for root, rot in ((dst / "z", np.eye(3)), (dst / up, inv)):
            (root / "test").mkdir(parents=True, exist_ok=True)
            np.savez(root / "test" / f.name, **turn_cloud(dict(data), rot))
    return dst / "z", dst / up


@pytest.mark.parametrize("up", ["y", "-x"])
def test_up_turns_a_dataset_of_another_frame_back(dataset: Path, tmp_path: Path, up: str):
    """`eval-picking --up AXIS` on a dataset written with AXIS up scores exactly what the z-up original
    scores (points, picking points, head axes and the camera centre all turned)."""
    z_root, turned = _turned_copy(dataset, tmp_path, up)
    with np.load(sorted((turned / "test").glob("*.npz"))[0]) as z:
        assert np.abs(z["points"][:, 2]).max() < 0.2  # that copy's plant really stands along another axis
    outs = {}
    for name, root, extra in (("z", z_root, []), ("turned", turned, [f"--up={up}"])):  # --up=-x: argparse
        outs[name] = tmp_path / f"{name}.json"
        args = ["--data", root, "--gt-labels", "--json", outs[name], "--variant", "corrected", *extra]
        assert run_cli(*args) == 0
    a, b = (json.loads(p.read_text()) for p in outs.values())
    assert b["up"] == up and a["up"] == "z" and a["n_clouds_with_view_point"] == 3
    for key in ("success_rate", "success_rate_at", "n_pred", "false_picks", "mean_abs_error_mm"):
        assert a[key] == b[key], key
    with pytest.raises(SystemExit):
        run_cli("--data", turned, "--gt-labels", "--json", tmp_path / "bad.json", "--up", "w")
