"""Tests of the stereo depth noise model (safflower_env/sensors/noise.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safflower_env.sensors.noise import DepthNoiseConfig, apply_depth_noise, noise_config

H, W, FX = 240, 320, 300.0
OFF = DepthNoiseConfig.off()


def plane(z: float) -> np.ndarray:
    return np.full((H, W), z, dtype=np.float32)


@pytest.mark.parametrize("z", [0.3, 0.6, 1.0, 2.0])
def test_rms_follows_z_squared_law(z: float) -> None:
    cfg = OFF.replace(disparity_sigma_px=0.15)
    out = apply_depth_noise(plane(z), FX, cfg, np.random.default_rng(1))
    rms = float(np.sqrt(np.mean((out.astype(np.float64) - z) ** 2)))
    expected = z**2 * 0.15 / (FX * 0.05)
    assert expected == pytest.approx(float(cfg.depth_rms_m(z, FX)))
    assert rms == pytest.approx(expected, rel=0.15)


def test_realistic_error_grows_with_depth() -> None:
    cfg = DepthNoiseConfig.realistic()
    rms = []
    for z in (0.4, 0.8, 1.6):
        out = apply_depth_noise(plane(z), FX, cfg, np.random.default_rng(2))
        ok = out > 0
        assert ok.mean() > 0.5
        rms.append(float(np.sqrt(np.mean((out[ok] - z) ** 2))))
    assert rms[0] < rms[1] < rms[2]
    assert rms[2] / rms[1] == pytest.approx(4.0, rel=0.2)


def test_quantisation_step() -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.3, 1.5, (H, W)).astype(np.float32)
    out = apply_depth_noise(depth, FX, OFF.replace(quantization_m=0.001), rng)
    mm = out / 0.001
    assert np.allclose(mm, np.round(mm), atol=1e-3)
    assert np.abs(out - depth).max() <= 0.0005 + 1e-6
    assert len(np.unique(out)) > 100


def test_one_pixel_line_drops_out_wide_bar_survives() -> None:
    depth = plane(1.0)
    depth[40:200, 100] = 0.5  # a 1-px wide stalk in front of the background
    depth[40:200, 200:212] = 0.5  # a 12-px wide bar
    cfg = OFF.replace(thin_structure_px=2, thin_dropout_prob=1.0)
    out = apply_depth_noise(depth, FX, cfg, np.random.default_rng(4))
    assert np.all(out[40:200, 100] == 0)
    assert np.all(out[40:200, 200:212] == pytest.approx(0.5))
    assert np.all(out[:, 50] == pytest.approx(1.0))


def test_left_edge_band_from_stereo_geometry() -> None:
    z = 0.5
    cfg = OFF.replace(stereo_occlusion=True)
    out = apply_depth_noise(plane(z), FX, cfg, np.random.default_rng(5))
    band = FX * 0.05 / z  # 30 px
    cols_invalid = np.all(out == 0, axis=0)
    assert cols_invalid[: int(band)].all()
    assert not cols_invalid[int(math.ceil(band)) + 1 :].any()
    fixed = apply_depth_noise(plane(z), FX, OFF.replace(edge_band_px=7), np.random.default_rng(5))
    assert np.all(fixed[:, :7] == 0) and np.all(fixed[:, 7:] > 0)


def test_occlusion_shadow_left_of_foreground() -> None:
    depth = plane(0.8)
    depth[:, 200:260] = 0.4
    out = apply_depth_noise(depth, FX, OFF.replace(stereo_occlusion=True), np.random.default_rng(6))
    shadow = FX * 0.05 * (1 / 0.4 - 1 / 0.8)  # 23.4 px left of the foreground edge
    row = out[H // 2]
    assert np.all(row[200 - int(shadow) + 1 : 200] == 0)
    assert np.all(row[200:260] > 0)
    assert np.all(row[60 : 200 - int(shadow) - 2] > 0)


def test_flying_pixels_at_depth_steps() -> None:
    depth = plane(1.0)
    depth[:, 160:] = 0.6
    cfg = OFF.replace(flying_pixel_prob=1.0)
    out = apply_depth_noise(depth, FX, cfg, np.random.default_rng(7))
    edge = out[:, 159:161]
    assert np.all((edge >= 0.6) & (edge <= 1.0))
    assert np.mean((edge > 0.61) & (edge < 0.99)) > 0.9
    assert np.all(out[:, :150] == 1.0) and np.all(out[:, 170:] == pytest.approx(0.6))


def test_grazing_surfaces_drop_out() -> None:
    cfg = OFF.replace(grazing_dropout_prob=1.0, grazing_angle_rad=math.radians(75.0))
    u = (np.arange(W) - (W - 1) / 2) / FX
    for tilt_deg, expect_drop in ((20.0, False), (84.0, True)):
        a = math.radians(tilt_deg)
        # plane through (0, 0, 0.8) with normal (sin a, 0, -cos a): z = 0.8 cos a / (cos a - sin a * x/z)
        z = 0.8 * math.cos(a) / (math.cos(a) - math.sin(a) * u)
        depth = np.broadcast_to(z, (H, W)).astype(np.float32)
        centre = apply_depth_noise(depth, FX, cfg, np.random.default_rng(8))[100:140, 150:170]
        assert np.all(centre == 0) if expect_drop else np.all(centre > 0)


def test_range_limits() -> None:
    depth = plane(1.0)
    depth[:10] = 0.05
    depth[10:20] = 4.0
    depth[20:30] = np.nan
    cfg = OFF.replace(min_range_m=0.1, max_range_m=3.0)
    out = apply_depth_noise(depth, FX, cfg, np.random.default_rng(0))
    assert np.all(out[:30] == 0) and np.all(out[30:] == 1.0)


def test_deterministic_for_seed_and_input_untouched() -> None:
    depth = plane(0.9)
    depth[50:60, 30:300] = 0.5
    depth[:, 10] = 0.0
    before = depth.copy()
    cfg = noise_config("realistic")
    a = apply_depth_noise(depth, FX, cfg, np.random.default_rng(42))
    b = apply_depth_noise(depth, FX, cfg, np.random.default_rng(42))
    c = apply_depth_noise(depth, FX, cfg, np.random.default_rng(43))
    assert a.dtype == np.float32 and a.shape == depth.shape
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(depth, before)
    assert np.all(a[:, 10] == 0)


def test_off_is_identity() -> None:
    rng = np.random.default_rng(9)
    depth = rng.uniform(0.2, 2.0, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = 0
    out = apply_depth_noise(depth, FX, noise_config("off"), None)
    assert np.array_equal(out, depth)
    assert DepthNoiseConfig.off().is_off and not DepthNoiseConfig.realistic().is_off


def test_bad_config_and_input() -> None:
    with pytest.raises(ValueError, match="disparity_sigma_px"):
        DepthNoiseConfig(disparity_sigma_px=-1.0)
    with pytest.raises(ValueError, match="flying_pixel_prob"):
        DepthNoiseConfig(flying_pixel_prob=1.5)
    with pytest.raises(ValueError, match="min_range_m"):
        DepthNoiseConfig(min_range_m=2.0, max_range_m=1.0)
    with pytest.raises(ValueError, match="'off', 'realistic'"):
        noise_config("heavy")
    with pytest.raises(ValueError, match="rng"):
        apply_depth_noise(plane(1.0), FX, DepthNoiseConfig(), None)
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        apply_depth_noise(np.zeros((3, 4, 2), np.float32), FX, OFF, None)
    with pytest.raises(ValueError, match="fx"):
        apply_depth_noise(plane(1.0), -1.0, OFF, None)


def _scene_depth() -> np.ndarray:
    """A plane with a nearer bar and a thin post: every term of the realistic model has candidates."""
    depth = plane(0.9)
    depth[50:90, 60:260] = 0.5
    depth[:, 150] = 0.45
    depth[120:200, 100:103] = 0.4
    return depth


def test_pixels_give_the_full_images_values_there_from_the_same_draws() -> None:
    depth = _scene_depth()
    cfg = noise_config("realistic")
    pixels = np.flatnonzero((depth < 0.6).reshape(-1))  # the near structures, like a plant's pixels
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    full = apply_depth_noise(depth, FX, cfg, rng_a)
    part = apply_depth_noise(depth, FX, cfg, rng_b, pixels=pixels)
    assert part.dtype == np.float32 and part.shape == pixels.shape
    np.testing.assert_array_equal(part, full.reshape(-1)[pixels])
    assert rng_a.bit_generator.state == rng_b.bit_generator.state  # the same draws, the stream in step
    with pytest.raises(ValueError, match="sorted"):
        apply_depth_noise(depth, FX, cfg, np.random.default_rng(3), pixels=pixels[::-1])
    with pytest.raises(ValueError, match="needs pixels"):
        apply_depth_noise(depth, FX, cfg, np.random.default_rng(3), draws="pixels")


def test_pixel_draws_follow_the_same_model() -> None:
    """draws="pixels": seeded, another stream than the image's, and the same error and dropout statistics
    on the pixels it draws for (a 0.5 m bar of 8000 pixels: RMS within 10 %, kept fraction within 0.05)."""
    depth = _scene_depth()
    cfg = noise_config("realistic")
    pixels = np.flatnonzero((depth == np.float32(0.5)).reshape(-1))
    a = apply_depth_noise(depth, FX, cfg, np.random.default_rng(5), pixels=pixels, draws="pixels")
    b = apply_depth_noise(depth, FX, cfg, np.random.default_rng(5), pixels=pixels, draws="pixels")
    full = apply_depth_noise(depth, FX, cfg, np.random.default_rng(5), pixels=pixels)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, full)
    ok_a, ok_f = a > 0, full > 0
    assert abs(ok_a.mean() - ok_f.mean()) < 0.05 and ok_a.mean() > 0.5

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean((x.astype(np.float64) - 0.5) ** 2)))

    assert rms(a[ok_a]) == pytest.approx(rms(full[ok_f]), rel=0.1)
