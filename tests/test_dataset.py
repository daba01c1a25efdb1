"""Tests of the dataset generator (safflower_env/dataset.py) and the shared capture path."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from safflower_env.dataset import (
    NPZ_KEYS,
    SPLITS,
    DatasetConfig,
    assign_splits,
    generate_dataset,
    look_at,
    plant_seed,
    sample_view_cameras,
)
from safflower_env.labels import CLASS_NAMES, NUM_CLASSES, STAGES

SMALL: dict[str, int] = {}  # default 640x480: rendering is fast enough


# ---------------------------------------------------------------- pure helpers (no rendering)
def test_plant_seeds_differ_between_splits_and_indices() -> None:
    seeds = {(s, i): plant_seed(5, s, i) for s in ("train", "val", "test", "all") for i in range(50)}
    assert len(set(seeds.values())) == len(seeds)
    assert plant_seed(5, "train", 3) == plant_seed(5, "train", 3) != plant_seed(6, "train", 3)


def test_assign_splits_ratio_and_stratification() -> None:
    rng = np.random.default_rng(0)
    strata = rng.integers(0, 4, 200)
    codes = assign_splits(strata, (0.8, 0.1, 0.1), np.random.default_rng(1))
    assert np.bincount(codes, minlength=3).tolist() == [160, 20, 20]
    for s in range(4):
        share = np.bincount(codes[strata == s], minlength=3) / (strata == s).sum()
        assert share[0] == pytest.approx(0.8, abs=0.06)
        assert share[1] > 0 and share[2] > 0
    small = assign_splits(np.zeros(3, int), (0.8, 0.1, 0.1), np.random.default_rng(1))
    assert sorted(small.tolist()) == [0, 1, 2]


def test_view_cameras_in_range_and_looking_at_target() -> None:
    target = np.array([0.1, -0.2, 0.4])
    pos = sample_view_cameras(np.random.default_rng(2), target, 3, (0.5, 1.0), (0.1, 0.8))
    dist = np.linalg.norm(pos - target, axis=1)
    assert pos.shape == (3, 3) and np.all((dist >= 0.5) & (dist <= 1.0))
    elev = np.arcsin((pos[:, 2] - target[2]) / dist)
    assert np.all((elev >= 0.1 - 1e-9) & (elev <= 0.8 + 1e-9))
    az = np.sort(np.mod(np.arctan2(pos[:, 1] - target[1], pos[:, 0] - target[0]), 2 * math.pi))
    gaps = np.diff(np.concatenate([az, az[:1] + 2 * math.pi]))
    assert gaps.min() > math.radians(60)  # spread around the plant
    for seed in range(200):
        many = sample_view_cameras(np.random.default_rng(seed), target, 2, (0.5, 1.0), (0.1, 0.8))
        az_many = np.arctan2(many[:, 1] - target[1], many[:, 0] - target[0])
        assert np.all(np.abs(np.angle(np.exp(1j * (az_many - math.pi)))) >= math.radians(50) - 1e-9)
    for p in pos:
        pose = look_at(p, target)
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
        fwd = (target - p) / np.linalg.norm(target - p)
        np.testing.assert_allclose(pose[:3, 2], fwd, atol=1e-9)
        assert pose[2, 1] < 0  # image y (down) points downwards in the world


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="plants"):
        DatasetConfig(plants=0)
    with pytest.raises(ValueError, match="noise"):
        DatasetConfig(noise="loud")
    with pytest.raises(ValueError, match="split"):
        DatasetConfig(split="holdout")
    with pytest.raises(ValueError, match="distance_range_m"):
        DatasetConfig(distance_range_m=(1.0, 0.5))
    with pytest.raises(ValueError, match="split_ratios"):
        DatasetConfig(split_ratios=(0.5, 0.5, 0.5))


# ---------------------------------------------------------------- end to end (renders)
@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DatasetConfig]:
    out = tmp_path_factory.mktemp("ds")
    cfg = DatasetConfig(plants=3, seed=11, views=1, split="all", txt=True, **SMALL)
    generate_dataset(out, cfg)
    return out, cfg


def test_small_dataset_files_keys_dtypes(small_dataset: tuple[Path, DatasetConfig]) -> None:
    out, _ = small_dataset
    files = sorted(out.glob("*/*.npz"))
    assert len(files) == 3
    assert {f.parent.name for f in files} == set(SPLITS)
    for f in files:
        with np.load(f) as z:
            assert sorted(z.files) == sorted(NPZ_KEYS)
            m, k = len(z["points"]), len(z["head_ids"])
            assert m > 300 and k >= 1
            assert z["points"].dtype == np.float32 and z["points"].shape == (m, 6)
            assert z["labels"].dtype == np.int64 and z["labels"].shape == (m,)
            assert z["instance"].dtype == np.int64 and z["instance"].shape == (m,)
            assert set(np.unique(z["labels"])) <= set(range(NUM_CLASSES))
            assert np.all((z["points"][:, 3:] >= 0) & (z["points"][:, 3:] <= 1))
            assert z["picking_points"].shape == (k, 3) and z["axes"].shape == (k, 3)
            np.testing.assert_allclose(np.linalg.norm(z["axes"], axis=1), 1.0, atol=1e-5)
            assert z["stages"].dtype == np.int64 and np.all((z["stages"] >= 0) & (z["stages"] < len(STAGES)))
            assert z["harvestable"].dtype == np.bool_ and z["head_ids"].dtype == np.int64
            assert z["camera_poses"].shape == (1, 4, 4)
            assert z["seed"].shape == () and z["seed"].dtype == np.int64
            # head instances only on filament / fruit-ball points, and only ids of this plant
            inst = z["instance"]
            assert np.all(np.isin(inst[inst >= 0], z["head_ids"]))
            assert np.all(inst[np.isin(z["labels"], [2, 3])] == -1)
            # picking points lie near the seen fruit-ball points of their head
            for hid, pp in zip(z["head_ids"], z["picking_points"]):
                ball = z["points"][(inst == hid) & (z["labels"] == 1), :3]
                if len(ball) > 50:
                    assert np.linalg.norm(ball - pp, axis=1).min() < 0.03
        txt = np.loadtxt(f.with_suffix(".txt"))
        assert txt.shape == (m, 7)
    seeds = [int(np.load(f)["seed"]) for f in files]
    assert len(set(seeds)) == len(seeds)  # one plant per split here, never shared
    meta = json.loads((out / "meta.json").read_text())
    assert meta["class_names"] == list(CLASS_NAMES)
    assert sum(meta["class_points"].values()) == sum(len(np.load(f)["labels"]) for f in files)
    assert meta["clouds_per_second"] > 0 and meta["seed"] == 11


def test_same_seed_identical_files(small_dataset: tuple[Path, DatasetConfig], tmp_path: Path) -> None:
    """A second run, in two worker processes, writes byte-identical arrays."""
    out, cfg = small_dataset
    generate_dataset(tmp_path, cfg, workers=2)
    for f in sorted(out.glob("*/*.npz")):
        g = tmp_path / f.parent.name / f.name
        with np.load(f) as a, np.load(g) as b:
            for key in NPZ_KEYS:
                np.testing.assert_array_equal(a[key], b[key])


def test_named_splits_disjoint_plants(tmp_path: Path) -> None:
    seeds = {}
    for split in ("train", "test"):
        cfg = DatasetConfig(plants=2, seed=3, split=split, noise="off", **SMALL)
        summary = generate_dataset(tmp_path, cfg)
        assert list(summary.files) == [split]
        seeds[split] = {int(np.load(f)["seed"]) for f in summary.files[split]}
    assert seeds["train"] and seeds["test"] and not seeds["train"] & seeds["test"]
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert set(meta["splits"]) == {"train", "test"}


def test_all_classes_present_small(small_dataset: tuple[Path, DatasetConfig]) -> None:
    out, _ = small_dataset
    for f in sorted(out.glob("*/*.npz")):
        assert set(np.unique(np.load(f)["labels"])) == set(range(NUM_CLASSES)), f


@pytest.mark.slow
def test_all_classes_present_default_dataset(tmp_path: Path) -> None:
    summary = generate_dataset(tmp_path, DatasetConfig(plants=40, seed=0))
    paths = [p for v in summary.files.values() for p in v]
    full = [set(np.unique(np.load(p)["labels"])) == set(range(NUM_CLASSES)) for p in paths]
    assert np.mean(full) >= 0.95


def test_rendered_depth_error_grows_with_distance_as_modelled() -> None:
    """Noise on rendered plant depth: RMS error per distance follows Z^2 sigma / (fx B)."""
    from safflower_env.plant import PRESETS, generate_plant
    from safflower_env.sensors.capture import PlantCapture
    from safflower_env.sensors.noise import DepthNoiseConfig, apply_depth_noise

    capture = PlantCapture(generate_plant(PRESETS["potted"], 4), cameras=1)
    cfg = DepthNoiseConfig.off().replace(disparity_sigma_px=0.15)
    try:
        target = capture.look_at_target()
        rms, predicted = [], []
        for dist in (0.5, 1.0):
            pose = look_at(target + dist * np.array([0.8, -0.6, 0.0]), target)
            frame = capture.render(pose[None])[0]
            noisy = apply_depth_noise(frame.depth, frame.fx, cfg, np.random.default_rng(0))
            plant = (frame.label >= 0) & (frame.depth > 0) & (noisy > 0)
            z = frame.depth[plant].astype(np.float64)
            assert plant.sum() > 500
            rms.append(float(np.sqrt(np.mean((noisy[plant] - z) ** 2))))
            predicted.append(float(np.sqrt(np.mean(cfg.depth_rms_m(z, frame.fx) ** 2))))
    finally:
        capture.close()
    for r, p in zip(rms, predicted):
        assert r == pytest.approx(p, rel=0.15)
    assert rms[1] / rms[0] == pytest.approx(predicted[1] / predicted[0], rel=0.2)
    assert rms[1] > 3 * rms[0]


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from safflower_cli import main

    argv = ["dataset", "--out", str(tmp_path), "--plants", "1", "--split", "test", "--noise", "off"]
    assert main([*argv, "--no-progress", "--txt"]) == 0
    report = json.loads(capsys.readouterr().out)  # one JSON object on stdout
    assert report["splits"]["test"]["clouds"] == 1 and (tmp_path / "test" / "00000.npz").exists()
    assert (tmp_path / "test" / "00000.txt").exists() and (tmp_path / "meta.json").exists()
    assert main(["dataset", "--out", str(tmp_path), "--plants", "0", "--no-progress"]) == 2
    assert "plants" in capsys.readouterr().err
