"""Training augmentation (colour, geometry, thinning), the presets and xyz-only networks."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from perception.augment import AUGMENT_PRESETS, AugmentConfig, augment, hue_rotate, thin_cloud
from perception.data import (
    CloudDataset,
    network_sample,
    normalize_points,
    select_channels,
    synthetic_cloud,
    write_synthetic_dataset,
)
from perception.models import build_model, load_checkpoint
from perception.segment import Segmenter
from safflower_cli import main

OFF = replace(
    AUGMENT_PRESETS["basic"], rotate_z=False, scale_range=(1.0, 1.0), jitter_sigma=0.0, brightness=0.0
)
"""Identity augmentation: each test switches on only what it checks."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def cloud() -> tuple[np.ndarray, np.ndarray]:
    return synthetic_cloud(np.random.default_rng(0), 2000)


def _hue(rgb: np.ndarray) -> np.ndarray:
    """Hue angle (radians) of rgb in the plane normal to the grey axis."""
    return np.arctan2(np.sqrt(3.0) * (rgb[:, 1] - rgb[:, 2]), 2 * rgb[:, 0] - rgb[:, 1] - rgb[:, 2])


def test_off_is_identity_and_basic_is_the_default(cloud):
    x = normalize_points(cloud[0])
    np.testing.assert_array_equal(augment(x, np.random.default_rng(0), OFF), x)
    assert AUGMENT_PRESETS["basic"] == AugmentConfig() and not AugmentConfig().thins
    a = augment(x, np.random.default_rng(3), AUGMENT_PRESETS["basic"])
    np.testing.assert_array_equal(a, augment(x, np.random.default_rng(3)))
    ratio = a[:, 3:] / np.maximum(x[:, 3:], 1e-6)  # basic colour change: one brightness factor in 0.9..1.1
    unclipped = (a[:, 3:] < 1) & (x[:, 3:] > 0.05)
    assert np.ptp(ratio[unclipped]) < 1e-4 and 0.9 <= ratio[unclipped].mean() <= 1.1


def test_grayscale_and_colour_dropout(cloud):
    x = normalize_points(cloud[0])
    g = augment(x, np.random.default_rng(1), replace(OFF, grayscale_p=1.0))
    np.testing.assert_array_equal(g[:, 3], g[:, 4])
    np.testing.assert_array_equal(g[:, 4], g[:, 5])
    np.testing.assert_allclose(g[:, 3], x[:, 3:6] @ [0.299, 0.587, 0.114], atol=1e-5)
    np.testing.assert_array_equal(g[:, :3], x[:, :3])
    d = augment(x, np.random.default_rng(1), replace(AUGMENT_PRESETS["transfer"], color_drop_p=1.0))
    assert (d[:, 3:] == 0.5).all()


def test_hue_rotation_keeps_brightness_and_turns_hue(cloud):
    rgb = cloud[0][:, 3:6]
    turned = hue_rotate(rgb, 0.5)
    np.testing.assert_allclose(turned.mean(1), rgb.mean(1), atol=1e-5)
    chroma = [np.linalg.norm(c - c.mean(1, keepdims=True), axis=1) for c in (turned, rgb)]
    np.testing.assert_allclose(*chroma, atol=1e-5)  # saturation kept too
    dh = np.angle(np.exp(1j * (_hue(turned) - _hue(rgb))))
    np.testing.assert_allclose(dh, 0.5, atol=1e-4)
    x = normalize_points(cloud[0])
    y = augment(x, np.random.default_rng(2), replace(OFF, hue_p=1.0, hue_max=np.deg2rad(40)))
    assert np.abs(y[:, 3:].mean(1) - x[:, 3:].mean(1)).mean() < 0.01  # only clipping changes the mean
    shift = np.angle(np.exp(1j * (_hue(y[:, 3:]) - _hue(x[:, 3:]))))
    assert 0.01 < abs(np.median(shift)) <= np.deg2rad(40) + 1e-3


def test_colour_ranges_stay_in_unit_interval(cloud):
    x = normalize_points(cloud[0])
    cfg = replace(AUGMENT_PRESETS["transfer"], **{f: 1.0 for f in ("gain_p", "hue_p", "saturation_p",
                  "brightness_p", "contrast_p", "color_noise_p")})  # fmt: skip
    for seed in range(5):
        y = augment(x, np.random.default_rng(seed), cfg)
        assert y.dtype == np.float32 and y[:, 3:].min() >= 0 and y[:, 3:].max() <= 1
        assert not np.allclose(y[:, 3:], x[:, 3:], atol=0.02)


def test_shade_is_one_linear_gain_across_the_cloud(cloud):
    x = normalize_points(cloud[0])
    x[:, 3:6] = np.clip(x[:, 3:6], 0.05, 0.6)  # nothing clipped after a gain up to 1.6
    for seed in range(4):
        y = augment(x, np.random.default_rng(seed), replace(OFF, shade_p=1.0, shade_max=0.6))
        np.testing.assert_array_equal(y[:, :3], x[:, :3])
        gain = y[:, 3:6] / x[:, 3:6]
        assert np.ptp(gain, axis=1).max() < 1e-5  # one factor per point: hue and saturation kept
        g = gain[:, 0]
        design = np.column_stack([x[:, :3], np.ones(len(x))])
        coef, *_ = np.linalg.lstsq(design, g, rcond=None)
        assert np.abs(design @ coef - g).max() < 1e-4  # affine in xyz: a gradient along one direction
        assert 0.4 - 1e-5 <= g.min() and g.max() <= 1.6 + 1e-5 and abs(g.min() + g.max() - 2) < 1e-4


def test_shadows_darken_only_points_inside_spheres(cloud):
    x = normalize_points(cloud[0])
    r = 0.1
    cfg = replace(OFF, shadow_p=1.0, shadow_count=(1, 1), shadow_radius=(r, r), shadow_dim=(0.3, 0.7))
    y = augment(x, np.random.default_rng(2), cfg)
    gain = y[:, 3:6] / np.maximum(x[:, 3:6], 1e-6)
    dark = (x[:, 3:6] > 0.01).all(axis=1) & (gain[:, 0] < 1 - 1e-6)
    assert 0 < dark.sum() < len(x)
    factor = np.unique(np.round(gain[dark], 5))
    assert len(factor) == 1 and 0.3 <= factor[0] <= 0.7  # one factor for the one shadow
    inside = x[dark, :3]
    assert np.linalg.norm(inside[:, None] - inside[None], axis=-1).max() <= 2 * r + 1e-5  # one sphere
    far = np.linalg.norm(x[:, None, :3] - inside[None], axis=-1).min(axis=1) > 2 * r
    assert far.any()
    np.testing.assert_array_equal(y[far, 3:6], x[far, 3:6])
    with pytest.raises(ValueError, match="shadow_dim"):
        AugmentConfig(shadow_dim=(0.5, 1.5))


def test_light_changes_off_draw_nothing(cloud):
    """With shade and shadows off, their other settings change no draw: `transfer` is what it was."""
    x = normalize_points(cloud[0])
    base = AUGMENT_PRESETS["transfer"]
    other = replace(base, shade_max=0.5, shadow_count=(2, 5), shadow_radius=(0.1, 0.2), shadow_dim=(0.1, 0.2))
    for seed in range(3):
        np.testing.assert_array_equal(
            augment(x, np.random.default_rng(seed), base), augment(x, np.random.default_rng(seed), other)
        )
    lit = augment(x, np.random.default_rng(0), replace(base, shade_p=1.0, shade_max=0.5))
    assert not np.array_equal(lit, augment(x, np.random.default_rng(0), base))


def test_organ_light_gives_each_organ_its_own_brightness_and_saturation(cloud):
    """One brightness and one saturation factor per organ class, in their ranges; nothing without labels;
    `transfer` (organ light off) draws the same with or without labels."""
    x = normalize_points(cloud[0])
    x[:, 3:6] = np.clip(x[:, 3:6], 0.05, 0.6)  # nothing clipped after a gain up to 1.25
    labels = np.arange(len(x)) % 4
    cfg = replace(OFF, organ_light_p=1.0, organ_light_range=(0.25, 1.25), organ_saturation_range=(1.0, 1.0))
    gains = []
    for seed in range(4):
        y = augment(x, np.random.default_rng(seed), cfg, labels)
        np.testing.assert_array_equal(y[:, :3], x[:, :3])
        gain = y[:, 3:6] / x[:, 3:6]
        for c in range(4):
            g = gain[labels == c]
            assert np.ptp(g) < 1e-5  # one factor for the whole organ, hue kept
            assert 0.25 - 1e-5 <= g[0, 0] <= 1.25 + 1e-5
            gains.append(float(g[0, 0]))
    assert len(set(np.round(gains, 4))) > 8  # each organ and cloud its own factor
    grey = replace(OFF, organ_light_p=1.0, organ_saturation_range=(0.0001, 0.0001))
    y = augment(x, np.random.default_rng(0), grey, labels)
    assert np.ptp(y[:, 3:6], axis=1).max() < 1e-3  # saturation to (almost) zero: every organ grey
    np.testing.assert_array_equal(augment(x, np.random.default_rng(1), cfg), x)  # no labels: untouched
    base = AUGMENT_PRESETS["transfer"]
    np.testing.assert_array_equal(
        augment(x, np.random.default_rng(3), base), augment(x, np.random.default_rng(3), base, labels)
    )
    with pytest.raises(ValueError, match="organ_light_range"):
        AugmentConfig(organ_light_range=(1.5, 1.0))


def test_tilt_and_anisotropic_scale():
    x = normalize_points(synthetic_cloud(np.random.default_rng(4), 500)[0])
    y = augment(x, np.random.default_rng(0), replace(OFF, tilt_max=np.deg2rad(15)))
    np.testing.assert_allclose(np.linalg.norm(y[:, :3], axis=1), np.linalg.norm(x[:, :3], axis=1), atol=1e-5)
    rot, *_ = np.linalg.lstsq(x[:, :3], y[:, :3], rcond=None)
    tilt = np.degrees(np.arccos(np.clip(rot[2, 2], -1, 1)))  # angle between old and new z axes
    assert 0 < tilt <= 15 + 1e-3
    s = augment(x, np.random.default_rng(0), replace(OFF, anisotropy=0.1))
    f = s[:, :3] / np.where(np.abs(x[:, :3]) > 1e-3, x[:, :3], np.nan)
    factors = np.nanmedian(f, axis=0)
    assert ((0.9 <= factors) & (factors <= 1.1)).all() and np.ptp(factors) > 1e-4


def test_occluders_remove_only_points_inside_one_sphere(cloud):
    pts = cloud[0]
    r = 0.04
    cfg = replace(OFF, occlude_p=1.0, occluder_count=(1, 1), occluder_radius_m=(r, r))
    keep = thin_cloud(pts, np.random.default_rng(5), cfg)
    gone = np.setdiff1d(np.arange(len(pts)), keep)
    assert 0 < len(gone) < len(pts)
    inside = [np.linalg.norm(pts[:, :3] - pts[c, :3], axis=1) < r for c in gone]  # centre: a removed point
    assert any(np.array_equal(np.flatnonzero(m), gone) for m in inside)


def test_thinning_never_empties_and_crop_keeps_most(cloud):
    pts = cloud[0]
    harsh = replace(OFF, occlude_p=1.0, occluder_count=(3, 3), occluder_radius_m=(5.0, 5.0), min_points=64)
    np.testing.assert_array_equal(thin_cloud(pts, np.random.default_rng(0), harsh), np.arange(len(pts)))
    tiny = pts[:40]
    assert (
        len(thin_cloud(tiny, np.random.default_rng(0), replace(AUGMENT_PRESETS["transfer"], drop_p=1))) == 40
    )
    crop = replace(OFF, crop_p=1.0, crop_min_keep=0.6)
    everything = replace(AUGMENT_PRESETS["transfer"], drop_p=1, falloff_p=1, crop_p=1, occlude_p=1)
    for seed in range(10):
        kept = thin_cloud(pts, np.random.default_rng(seed), crop)
        assert 0.6 * len(pts) - 1 <= len(kept) <= len(pts)
        assert len(thin_cloud(pts, np.random.default_rng(seed), everything)) >= 64


def test_augmentation_is_deterministic(cloud):
    x, cfg = normalize_points(cloud[0]), AUGMENT_PRESETS["transfer"]
    np.testing.assert_array_equal(
        augment(x, np.random.default_rng(7), cfg), augment(x, np.random.default_rng(7), cfg)
    )
    np.testing.assert_array_equal(thin_cloud(cloud[0], np.random.default_rng(7), cfg),
                                  thin_cloud(cloud[0], np.random.default_rng(7), cfg))  # fmt: skip
    assert not np.array_equal(
        augment(x, np.random.default_rng(7), cfg), augment(x, np.random.default_rng(8), cfg)
    )


def test_config_validation():
    bad_values = (
        {"hue_p": 1.5},
        {"saturation_range": (0.0, 1.0)},
        {"crop_min_keep": 0.0},
        {"occluder_count": (3, 1)},
        {"drop_max": 1.0},
        {"tilt_max": 2.0},
        {"min_points": 0},
    )
    for bad in bad_values:
        with pytest.raises(ValueError, match=next(iter(bad))):
            AugmentConfig(**bad)


def test_dataset_samples_n_points_from_thinned_cloud(tmp_path):
    root = write_synthetic_dataset(tmp_path, {"train": 2}, seed=1, num_points=1500)
    cfg = replace(OFF, occlude_p=1.0, occluder_count=(3, 3), occluder_radius_m=(0.06, 0.06))
    ds = CloudDataset(root, "train", num_points=256, augment=cfg, clean=False)
    x, y = ds.sample(0, np.random.default_rng(0))
    assert x.shape == (256, 6) and y.shape == (256,)
    full, labels = ds.cloud(0)
    rng = np.random.default_rng(0)  # replay sample(): thin the metric cloud, then pick the N points from it
    keep = thin_cloud(full, rng, cfg)
    idx = network_sample(full[keep], 256, "fps", rng)
    assert len(keep) < len(full)
    np.testing.assert_array_equal(x, normalize_points(full[keep][idx]))  # OFF changes nothing after that
    np.testing.assert_array_equal(y, labels[keep][idx])


def test_select_channels_follows_the_model():
    x = torch.zeros(2, 10, 6)
    assert select_channels(x, build_model("pointnet", in_channels=3)).shape == (2, 10, 3)
    assert select_channels(x, build_model("pointnet")) is x
    with pytest.raises(ValueError, match="channels"):
        select_channels(x[..., :3], build_model("pointnet"))


def test_xyz_model_trains_and_segments(tmp_path):
    data = write_synthetic_dataset(tmp_path / "data", {"train": 4, "val": 2}, seed=3, num_points=1200)
    run = tmp_path / "run"
    args = ["train", "--model", "pointnet", "--data", str(data), "--out", str(run), "--num-points", "128",
            "--batch-size", "2", "--epochs", "1", "--channels", "xyz"]  # fmt: skip
    assert main(args) == 0
    model, meta = load_checkpoint(run / "best.pt")
    assert meta["kwargs"]["in_channels"] == 3 and meta["channels"] == "xyz"
    assert meta["augment"] == json.loads(json.dumps(AUGMENT_PRESETS["transfer"].__dict__))
    summary = json.loads((run / "run.json").read_text())
    assert summary["config"]["augment"] == "transfer" and summary["config"]["channels"] == "xyz"
    assert summary["augment_settings"]["hue_max"] == pytest.approx(np.deg2rad(40))
    seg = Segmenter.from_weights(run / "best.pt")
    cloud, _ = synthetic_cloud(np.random.default_rng(1), 600)
    pred = seg.predict(cloud)
    assert pred.shape == (600,) and pred.min() >= 0 and pred.max() <= 3
    recoloured = cloud.copy()
    recoloured[:, 3:] = np.random.default_rng(2).random((600, 3))
    np.testing.assert_array_equal(seg.predict(recoloured), pred)  # colour is not an input
    with pytest.raises(SystemExit):
        main(args[:-2] + ["--augment", "nope"])
