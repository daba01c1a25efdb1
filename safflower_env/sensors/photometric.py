"""Light and camera colour randomisation for the sensing path: scene lights, exposure, white balance, gain.

Field light varies from overcast (flat, bluish) to low sun (warm, hard light) and a camera's auto exposure and
white balance shift every colour (`shared/notes/safflower-morphology.md`). `LightingConfig` ranges are applied
to a built model in place (`randomize_lights`: direction, intensity, colour temperature of the sun and fill
lights, the ambient headlight, specular highlights); `CameraResponseConfig` ranges give one
`CameraResponse` per capture (`sample_response`) that `apply_response` applies to the rendered RGB images
before back-projection (`safflower_env.sensors.capture.capture_cloud`). Depth and labels never change.

Named settings: `LIGHTINGS` ("fixed": the scene's own lights, "randomised": the training range, "low_sun"
and "overcast": held-out shifted-domain lights) and `RESPONSES` ("ideal", "randomised", "shifted").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from safflower_env.plant._checks import _check_range

__all__ = [
    "LIGHTINGS",
    "RESPONSES",
    "CameraResponse",
    "CameraResponseConfig",
    "LightingConfig",
    "apply_response",
    "randomize_lights",
    "sample_response",
]

Range = tuple[float, float]
_WARM = np.array([1.0, 0.82, 0.62])
_COOL = np.array([0.78, 0.88, 1.0])


@dataclass(frozen=True)
class LightingConfig:
    """Ranges of the scene lights drawn per capture; each a (min, max) pair checked on construction
    (elevation 0..90 degrees, sun and fill intensity 0..2, the others 0..1), ValueError naming the field.

    Attributes:
        sun_elevation_deg: elevation of the main (directional) light above the horizon, degrees.
        sun_intensity: diffuse intensity of the main light (0..1 per channel before the colour).
        fill_intensity: diffuse intensity of the fill light (0 switches it off).
        ambient: ambient term of the headlight (uniform light on every surface).
        headlight: diffuse term of the headlight (light from the camera).
        specular: specular intensity of the main light.
        warmth: colour temperature, 0 = cool (overcast, bluish) .. 1 = warm (low sun).
    """

    sun_elevation_deg: Range = (8.0, 90.0)
    sun_intensity: Range = (0.35, 1.0)
    fill_intensity: Range = (0.0, 0.45)
    ambient: Range = (0.1, 0.45)
    headlight: Range = (0.1, 0.45)
    specular: Range = (0.0, 0.5)
    warmth: Range = (0.0, 1.0)

    def __post_init__(self) -> None:
        for name, hi in (("sun_elevation_deg", 90.0), ("sun_intensity", 2.0), ("fill_intensity", 2.0)):
            _check_range(self, name, 0.0, hi)
        for name in ("ambient", "headlight", "specular", "warmth"):
            _check_range(self, name, 0.0, 1.0)


@dataclass(frozen=True)
class CameraResponseConfig:
    """Ranges of the camera's colour response drawn per capture (images in 0..1); each a (min, max) pair
    checked on construction (exposure 0.05..5, white balance 0.1..3, gamma 0.2..5, saturation 0..3, noise
    0..0.5), ValueError naming the field.

    Attributes:
        exposure: brightness gain.
        white_balance: per-channel gain range (each of r, g, b drawn independently).
        gamma: tone curve exponent (out = in ** gamma).
        saturation: saturation scale about each pixel's grey value.
        noise: std of per-pixel Gaussian gain noise, in 0..1 units.
    """

    exposure: Range = (0.65, 1.45)
    white_balance: Range = (0.85, 1.15)
    gamma: Range = (0.8, 1.25)
    saturation: Range = (0.7, 1.3)
    noise: Range = (0.0, 0.025)

    def __post_init__(self) -> None:
        _check_range(self, "exposure", 0.05, 5.0)
        _check_range(self, "white_balance", 0.1, 3.0)
        _check_range(self, "gamma", 0.2, 5.0)
        _check_range(self, "saturation", 0.0, 3.0)
        _check_range(self, "noise", 0.0, 0.5)


@dataclass(frozen=True)
class CameraResponse:
    """One capture's camera colour response (see `CameraResponseConfig`); gains (3,) per channel."""

    exposure: float
    gains: np.ndarray
    gamma: float
    saturation: float
    noise: float


LIGHTINGS: dict[str, LightingConfig | None] = {
    "fixed": None,
    "randomised": LightingConfig(),
    # Held out (shifted domain): a low, warm, hard sun with no fill and little ambient light.
    "low_sun": LightingConfig(
        sun_elevation_deg=(8.0, 22.0),
        sun_intensity=(0.8, 1.0),
        fill_intensity=(0.0, 0.0),
        ambient=(0.12, 0.22),
        headlight=(0.1, 0.2),
        specular=(0.3, 0.6),
        warmth=(0.85, 1.0),
    ),
    # Held out (second shifted set, made after the training ranges were last changed): a flat, bluish
    # overcast sky, far more ambient light than the training range allows and almost no direct sun.
    "overcast": LightingConfig(
        sun_elevation_deg=(60.0, 90.0),
        sun_intensity=(0.05, 0.2),
        fill_intensity=(0.3, 0.5),
        ambient=(0.55, 0.7),
        headlight=(0.05, 0.15),
        specular=(0.0, 0.05),
        warmth=(0.0, 0.1),
    ),
}
RESPONSES: dict[str, CameraResponseConfig | None] = {
    "ideal": None,
    "randomised": CameraResponseConfig(),
    # Held out (shifted domain): strong white-balance errors, a darkening tone curve, washed-out colours and
    # more gain noise (auto exposure keeps the brightness near the training range).
    "shifted": CameraResponseConfig(
        exposure=(0.9, 1.2),
        white_balance=(0.8, 1.2),
        gamma=(1.1, 1.3),
        saturation=(0.6, 0.8),
        noise=(0.02, 0.04),
    ),
}


def _u(rng: np.random.Generator, r: Range) -> float:
    return float(rng.uniform(r[0], r[1]))


def _tint(warmth: float) -> np.ndarray:
    return _COOL + (_WARM - _COOL) * warmth


def randomize_lights(model: mujoco.MjModel, cfg: LightingConfig, rng: np.random.Generator) -> None:
    """Draw the model's lights from `cfg` in place: light 0 (sun), light 1 (fill) and the headlight."""
    if model.nlight < 1:
        raise ValueError("the scene has no light to randomise")
    warm = _u(rng, cfg.warmth)
    tint = _tint(warm)
    elev = math.radians(_u(rng, cfg.sun_elevation_deg))
    az = rng.uniform(0.0, 2.0 * math.pi)
    sun_dir = -np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)])
    model.light_dir[0] = sun_dir
    model.light_diffuse[0] = _u(rng, cfg.sun_intensity) * tint
    model.light_specular[0] = _u(rng, cfg.specular) * tint
    if model.nlight > 1:
        fill_dir = -sun_dir * np.array([1.0, 1.0, -1.0])  # from the opposite side, also from above
        fill_dir[2] = -abs(fill_dir[2]) - 0.3
        model.light_dir[1] = fill_dir / np.linalg.norm(fill_dir)
        model.light_diffuse[1] = _u(rng, cfg.fill_intensity) * _tint(1.0 - warm)
        model.light_specular[1] = 0.0
    model.vis.headlight.ambient[:] = _u(rng, cfg.ambient) * _tint(0.5 * warm + 0.25)
    model.vis.headlight.diffuse[:] = _u(rng, cfg.headlight) * np.ones(3)
    model.vis.headlight.specular[:] = 0.0


def sample_response(cfg: CameraResponseConfig, rng: np.random.Generator) -> CameraResponse:
    """One capture's `CameraResponse` drawn from `cfg`."""
    return CameraResponse(
        exposure=_u(rng, cfg.exposure),
        gains=rng.uniform(*cfg.white_balance, 3),
        gamma=_u(rng, cfg.gamma),
        saturation=_u(rng, cfg.saturation),
        noise=_u(rng, cfg.noise),
    )


def apply_response(rgb: np.ndarray, response: CameraResponse, rng: np.random.Generator) -> np.ndarray:
    """Apply `response` to an (H, W, 3) uint8 image; returns a new uint8 image of the same shape."""
    x = rgb.astype(np.float32) / 255.0
    x = x * (response.exposure * response.gains).astype(np.float32)
    grey = x.mean(axis=-1, keepdims=True)
    x = grey + (x - grey) * np.float32(response.saturation)
    if response.noise > 0:
        x = x * (1.0 + rng.normal(0.0, response.noise, x.shape[:-1] + (1,)).astype(np.float32))
    x = np.clip(x, 0.0, 1.0) ** np.float32(response.gamma)
    return (x * 255.0 + 0.5).astype(np.uint8)
