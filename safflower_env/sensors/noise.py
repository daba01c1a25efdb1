"""Stereo depth noise for metric depth images (numpy only, no MuJoCo).

An active-stereo RGB-D camera (D435 class) measures disparity `d = fx * B / Z` between two rectified imagers
and converts it to depth. Its characteristic errors all follow from that measurement, so the model works in
the disparity domain and on the geometry of the depth image:

* Sub-pixel disparity noise: Gaussian with `sigma` px in disparity, so the depth RMS error is
  `Z**2 * sigma / (fx * B)` (grows with the square of distance). Intel quotes ~0.08 px on well-textured
  targets; real plain surfaces are 3-5x worse. Default 0.15 px (plant organs: some texture, thin parts).
  With the D435 baseline (50 mm) and the default sensor camera (640 px, 87 deg HFOV: fx = 337 px) that is
  2.2 mm RMS at 0.5 m and 8.9 mm at 1 m; at 848 px (fx = 447) 1.7 mm and 6.7 mm.
* Depth quantisation: the D435 reports depth in 1 mm units (`depth_units = 0.001`).
* Flying pixels: at depth steps larger than ~2 cm the correlation window straddles foreground and background
  and the camera reports depths in between. Each pixel whose 3x3 neighbourhood spans a larger step is moved
  to a uniform depth between the neighbourhood's nearest and farthest depth with probability
  `flying_pixel_prob`.
* Dropout on thin structures: a structure narrower than ~2 px (a 1 mm floret is about one pixel wide at
  0.4 m) does not fill the correlation window and is lost (or blobbed); such pixels are detected with a
  grey-scale closing of the depth image and drop out with probability `thin_dropout_prob`.
* Dropout at grazing angles: surfaces seen nearly edge-on return too little texture. Normals are estimated
  from the back-projected depth image; pixels viewed at more than `grazing_angle_rad` from the normal drop out
  with probability `grazing_dropout_prob`.
* Stereo occlusion and the left-edge band: depth is in the left imager's frame and a pixel at column `u`
  appears at column `u - d` in the right imager. Pixels with `u - d < 0` are outside the right image (the
  invalid band at the left image edge, `fx * B / Z` pixels wide: 34 px at 0.5 m for fx = 337) and pixels
  hidden in the right view by a nearer surface (occlusion shadows, on the left of foreground objects) have
  no match: both are invalid.
* No published figures exist for the thin-structure and grazing dropout rates; the defaults (0.6 below 2 px,
  0.7 beyond 78 deg) are judgement calls that leave fragmented but present stems and florets, as in D435
  captures of plants. On rendered potted-plant clouds the realistic model keeps ~60 % of the noise-free
  plant points (`bench/dataset.py`).
* Range: depths outside `[min_range_m, max_range_m]` (D435: ~0.1-0.3 m minimum, ~3 m useful) are invalid.

`apply_depth_noise` takes and returns `(H, W) float32` depth in metres with 0 meaning invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np

from perception.validate import check_number

__all__ = [
    "CleanDepthTerms",
    "DepthNoiseConfig",
    "NoiseName",
    "apply_depth_noise",
    "clean_depth_terms",
    "noise_config",
]

NoiseName = Literal["off", "realistic"]


@dataclass(frozen=True)
class DepthNoiseConfig:
    """Parameters of the stereo depth noise model; defaults are a realistic D435-class camera.

    Attributes:
        baseline_m: stereo baseline B, metres (D435: 0.050; D405: 0.018).
        disparity_sigma_px: standard deviation of the Gaussian sub-pixel disparity noise, pixels
            (published 0.08 on good texture; 0.15 default for plant surfaces; 0 disables).
        quantization_m: depth quantisation step, metres (D435 depth unit 0.001; 0 disables).
        depth_step_m: neighbouring depth difference that counts as a depth discontinuity, metres (~0.02);
            used for flying pixels and for detecting thin foreground structures.
        flying_pixel_prob: probability that a pixel at a depth discontinuity gets an intermediate depth.
        thin_structure_px: structures narrower than this many pixels count as thin (0 disables).
        thin_dropout_prob: probability that a thin-structure pixel is invalid.
        grazing_angle_rad: angle between viewing ray and surface normal above which a pixel is grazing.
        grazing_dropout_prob: probability that a grazing pixel is invalid (0 disables).
        stereo_occlusion: mark pixels without a match in the right imager invalid (left-edge band and
            occlusion shadows, computed from the stereo geometry).
        edge_band_px: extra fixed invalid band at the left image edge, pixels (0: only the geometric band).
        min_range_m, max_range_m: valid depth range, metres.
    """

    baseline_m: float = 0.050
    disparity_sigma_px: float = 0.15
    quantization_m: float = 0.001
    depth_step_m: float = 0.02
    flying_pixel_prob: float = 0.5
    thin_structure_px: int = 2
    thin_dropout_prob: float = 0.6
    grazing_angle_rad: float = math.radians(78.0)
    grazing_dropout_prob: float = 0.7
    stereo_occlusion: bool = True
    edge_band_px: int = 0
    min_range_m: float = 0.1
    max_range_m: float = 3.0

    def __post_init__(self) -> None:
        check_number("DepthNoiseConfig", "baseline_m", self.baseline_m, 0.0, 1.0, lo_open=True)
        check_number("DepthNoiseConfig", "disparity_sigma_px", self.disparity_sigma_px, 0.0, 5.0)
        check_number("DepthNoiseConfig", "quantization_m", self.quantization_m, 0.0, 0.1)
        check_number("DepthNoiseConfig", "depth_step_m", self.depth_step_m, 0.0, 1.0, lo_open=True)
        for name in ("flying_pixel_prob", "thin_dropout_prob", "grazing_dropout_prob"):
            check_number("DepthNoiseConfig", name, getattr(self, name), 0.0, 1.0)
        check_number("DepthNoiseConfig", "thin_structure_px", self.thin_structure_px, 0, 16, integer=True)
        check_number("DepthNoiseConfig", "grazing_angle_rad", self.grazing_angle_rad, 0.0, math.pi / 2)
        check_number("DepthNoiseConfig", "edge_band_px", self.edge_band_px, 0, 4096, integer=True)
        check_number("DepthNoiseConfig", "min_range_m", self.min_range_m, 0.0, 100.0)
        check_number("DepthNoiseConfig", "max_range_m", self.max_range_m, 0.0, 1000.0, lo_open=True)
        if self.min_range_m >= self.max_range_m:
            raise ValueError(
                f"DepthNoiseConfig.min_range_m ({self.min_range_m}) must be below "
                f"max_range_m ({self.max_range_m})"
            )

    @classmethod
    def realistic(cls) -> DepthNoiseConfig:
        """The default D435-class model (all artefacts on)."""
        return cls()

    @classmethod
    def off(cls) -> DepthNoiseConfig:
        """No artefacts at all: `apply_depth_noise` returns the input depth unchanged (range limits open)."""
        return cls(
            disparity_sigma_px=0.0,
            quantization_m=0.0,
            flying_pixel_prob=0.0,
            thin_structure_px=0,
            thin_dropout_prob=0.0,
            grazing_dropout_prob=0.0,
            stereo_occlusion=False,
            edge_band_px=0,
            min_range_m=0.0,
            max_range_m=1000.0,
        )

    @property
    def is_off(self) -> bool:
        """True when the model changes nothing (identity)."""
        return self == DepthNoiseConfig.off()

    def depth_rms_m(self, depth_m: float | np.ndarray, fx: float) -> float | np.ndarray:
        """Predicted RMS depth error, metres, of the disparity noise alone: `Z**2 * sigma / (fx * B)`."""
        return np.asarray(depth_m) ** 2 * self.disparity_sigma_px / (fx * self.baseline_m)

    def to_dict(self) -> dict[str, float | int | bool]:
        """Plain dict of the fields (for meta.json)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def replace(self, **changes: object) -> DepthNoiseConfig:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


def noise_config(name: str) -> DepthNoiseConfig:
    """The named noise preset: `"off"` or `"realistic"`; raises ValueError for any other name."""
    if name == "off":
        return DepthNoiseConfig.off()
    if name == "realistic":
        return DepthNoiseConfig.realistic()
    raise ValueError(f"unknown depth noise preset {name!r}; valid names: 'off', 'realistic'")


def _filter1d(a: np.ndarray, k: int, axis: int, op: np.ufunc, before: int) -> np.ndarray:
    """Running `op` (np.minimum / np.maximum) over windows [i - before, i - before + k - 1] along `axis`.

    Edge-padded; numpy slicing is ~5x faster than scipy.ndimage's rank filters on 640x480 float32.
    """
    pad = [(0, 0), (0, 0)]
    pad[axis] = (before, k - 1 - before)
    p = np.pad(a, pad, mode="edge")
    n = a.shape[axis]

    def window(j: int) -> np.ndarray:
        return p[j : j + n] if axis == 0 else p[:, j : j + n]

    out = window(0).copy()
    for j in range(1, k):
        op(out, window(j), out=out)
    return out


def _filter2d(a: np.ndarray, k: int, op: np.ufunc, before: int) -> np.ndarray:
    """Separable k x k running min / max (see `_filter1d`)."""
    return _filter1d(_filter1d(a, k, 1, op, before), k, 0, op, before)


def _neighbourhood_min_max(depth: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3x3 minimum and maximum of the valid depths, (H, W) float32 each (invalid neighbours ignored)."""
    lo = _filter2d(np.where(valid, depth, np.float32(np.inf)).astype(np.float32), 3, np.minimum, 1)
    hi = _filter2d(np.where(valid, depth, np.float32(0.0)).astype(np.float32), 3, np.maximum, 1)
    return lo, hi


def _thin_mask(depth: np.ndarray, valid: np.ndarray, width_px: int, step_m: float) -> np.ndarray:
    """Pixels of foreground structures narrower than `width_px`: a grey closing fills them by > step_m.

    The closing (k x k max filter, then the reflected k x k min filter) raises every pixel that no k x k
    square of nearer-or-equal depth covers, i.e. pixels of structures less than k pixels wide.
    """
    k = width_px
    filled = np.where(valid, depth, np.float32(1e4)).astype(np.float32)
    dilated = _filter2d(filled, k, np.maximum, 0)
    closed = _filter2d(dilated, k, np.minimum, k - 1)
    return valid & (closed - filled > step_m)


def _grazing_mask(
    depth: np.ndarray, valid: np.ndarray, fx: float, fy: float, cx: float, cy: float, angle_rad: float
) -> np.ndarray:
    """Pixels whose surface is seen beyond `angle_rad` from its normal, (H, W) bool.

    With `P = z * r`, `r = ((u - cx) / fx, (v - cy) / fy, 1)`, the normal `dP/du x dP/dv` is parallel to
    `n = (-fx z_u, -fy z_v, fx z_u r_x + fy z_v r_y + z)` and `n . r = z`, so the cosine of the viewing angle
    is `z / (|n| |r|)`. Central differences need both neighbours valid (silhouettes are left to other terms).
    """
    h, w = depth.shape
    zu = np.zeros((h, w), dtype=np.float32)
    zv = np.zeros((h, w), dtype=np.float32)
    ok = np.zeros((h, w), dtype=bool)
    zu[:, 1:-1] = (depth[:, 2:] - depth[:, :-2]) * np.float32(0.5 * fx)
    zv[1:-1, :] = (depth[2:, :] - depth[:-2, :]) * np.float32(0.5 * fy)
    ok[1:-1, 1:-1] = valid[1:-1, 2:] & valid[1:-1, :-2] & valid[2:, 1:-1] & valid[:-2, 1:-1]
    rx = ((np.arange(w, dtype=np.float32) - np.float32(cx)) / np.float32(fx))[None, :]
    ry = ((np.arange(h, dtype=np.float32) - np.float32(cy)) / np.float32(fy))[:, None]
    nz = zu * rx + zv * ry + depth
    n2 = zu * zu + zv * zv + nz * nz
    r2 = rx * rx + ry * ry + np.float32(1.0)
    cos2_limit = np.float32(math.cos(angle_rad) ** 2)
    # cos^2 < limit  <=>  z^2 < limit * |n|^2 * |r|^2
    return valid & ok & (depth * depth < cos2_limit * n2 * r2)


def _stereo_unmatched(disparity: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Left-image pixels with no match in the right image: outside it (left band) or occluded there.

    A left pixel at column u lands at column u - d in the right image; it is hidden there when a pixel to
    its right (u' > u) lands at or left of it, i.e. `min_{u' > u}(u' - d(u')) <= u - d(u)`.
    """
    h, w = disparity.shape
    u = np.arange(w, dtype=np.float32)[None, :]
    xr = np.where(valid, u - disparity, np.inf).astype(np.float32)  # right-image column, inf for no surface
    suffix_min = np.minimum.accumulate(xr[:, ::-1], axis=1)[:, ::-1]
    right_min = np.full_like(xr, np.inf)
    right_min[:, :-1] = suffix_min[:, 1:]
    occluded = right_min <= xr - 0.5  # half a pixel of slack: neighbours on one smooth surface stay visible
    return valid & ((xr < 0) | occluded)


def _keep(candidates: np.ndarray, prob: float, rng: np.random.Generator) -> np.ndarray:
    """Boolean selection keeping each of `candidates` (N,) with probability `prob` (N draws)."""
    return rng.random(candidates.size) < prob


@dataclass(frozen=True)
class CleanDepthTerms:
    """What `apply_depth_noise` derives from one clean depth image and config alone, before any draw.

    Computing these (masks, filters, normals: most of the model's cost) once per frame lets every new draw
    of the noise on the same frame (the env's resets re-sense the same rest frames) do only the random part.
    Pixel sets are row-major flat indices, in the order `apply_depth_noise` draws for them.

    Attributes:
        cfg: the noise config they were computed for.
        shape: (H, W) of the depth image.
        fb: fx * baseline, pixels * metres (disparity = fb / depth).
        valid: (H, W) bool, depth within the config's range.
        base: (H, W) float32: the clean disparity, pixels (disparity noise on), else the valid depth, metres.
        drop: (H, W) bool, pixels always dropped (stereo-unmatched, left-edge band).
        thin: flat indices of thin-structure pixels (dropout candidates), or None when that term is off.
        grazing: flat indices of grazing-angle pixels (dropout candidates), or None when off.
        step: flat indices of depth-step pixels (flying-pixel candidates), or None when off.
        step_lo: (len(step),) float32 3x3 minimum valid depth at `step`, metres (None when off).
        step_hi: (len(step),) float32 3x3 maximum valid depth at `step`, metres (None when off).
    """

    cfg: DepthNoiseConfig
    shape: tuple[int, int]
    fb: np.float32
    valid: np.ndarray
    base: np.ndarray
    drop: np.ndarray
    thin: np.ndarray | None
    grazing: np.ndarray | None
    step: np.ndarray | None
    step_lo: np.ndarray | None
    step_hi: np.ndarray | None


def _clean_depth(depth: np.ndarray, fx: float) -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise ValueError(f"depth must be a non-empty (H, W) image, got shape {depth.shape}")
    if not (math.isfinite(fx) and fx > 0):
        raise ValueError(f"fx must be a positive focal length in pixels, got {fx!r}")
    return depth.astype(np.float32, copy=False)


def clean_depth_terms(
    depth: np.ndarray,
    fx: float,
    cfg: DepthNoiseConfig | None = None,
    *,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
) -> CleanDepthTerms:
    """The draw-free part of `apply_depth_noise` for one depth image (same arguments, no rng).

    Raises:
        ValueError: an empty or non-2-D depth image, a non-positive fx, or a noise config that is off.
    """
    cfg = DepthNoiseConfig.realistic() if cfg is None else cfg
    z = _clean_depth(depth, fx)
    if cfg.is_off:
        raise ValueError("clean_depth_terms needs a noise config that is not off")
    h, w = z.shape
    fy = fx if fy is None else fy
    cx = (w - 1) / 2.0 if cx is None else cx
    cy = (h - 1) / 2.0 if cy is None else cy
    fb = np.float32(fx * cfg.baseline_m)

    valid = (z >= max(cfg.min_range_m, 1e-9)) & (z <= cfg.max_range_m)  # NaN and 0 are never valid
    z = np.where(valid, z, np.float32(0.0))
    disparity = fb / np.where(valid, z, np.float32(1.0))  # pixels; finite everywhere
    drop = np.zeros((h, w), dtype=bool)
    if cfg.stereo_occlusion:
        drop |= _stereo_unmatched(disparity, valid)
    if cfg.edge_band_px > 0:
        drop[:, : cfg.edge_band_px] = True
    thin = grazing = step = lo = hi = None
    if cfg.thin_structure_px > 1 and cfg.thin_dropout_prob > 0:
        thin = np.flatnonzero(_thin_mask(z, valid, cfg.thin_structure_px, cfg.depth_step_m))
    if cfg.grazing_dropout_prob > 0:
        grazing = np.flatnonzero(_grazing_mask(z, valid, fx, fy, cx, cy, cfg.grazing_angle_rad))
    if cfg.flying_pixel_prob > 0:
        lo_img, hi_img = _neighbourhood_min_max(z, valid)
        step = np.flatnonzero(valid & (hi_img - lo_img > cfg.depth_step_m))
        lo, hi = lo_img.reshape(-1)[step], hi_img.reshape(-1)[step]
    base = disparity if cfg.disparity_sigma_px > 0 else z
    return CleanDepthTerms(cfg, (h, w), fb, valid, base, drop, thin, grazing, step, lo, hi)


def apply_depth_noise(
    depth: np.ndarray,
    fx: float,
    cfg: DepthNoiseConfig | None = None,
    rng: np.random.Generator | None = None,
    *,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    terms: CleanDepthTerms | None = None,
    pixels: np.ndarray | None = None,
    draws: Literal["image", "pixels"] = "image",
) -> np.ndarray:
    """Apply the stereo depth noise model to a metric depth image.

    Args:
        depth: (H, W) depth along the optical axis, metres, 0 (or non-finite) = no measurement.
        fx: horizontal focal length, pixels.
        cfg: noise parameters (default: `DepthNoiseConfig.realistic()`).
        rng: source of all randomness (required unless `cfg` is off; same seed -> identical output).
        fy, cx, cy: remaining intrinsics, pixels (default fx and the image centre); used for normals only.
        terms: `clean_depth_terms` of this very depth image, intrinsics and `cfg`, when the caller keeps
            them (the same output, without recomputing them); default computed here.
        pixels: sorted, unique row-major flat indices: return the noisy depth of these pixels only, (P,)
            float32, bit for bit the full image's values there, from the same draws (the rng ends in the
            same state); the arithmetic runs on P pixels instead of H * W (the env's plant pixels).
        draws: with `pixels`, "image" (default) draws the noise of every pixel as above; "pixels" draws it
            for those pixels alone, in the same order (dropout and flying-pixel choices of the candidates
            among them, then their disparity noise, then the flying depths): the same model and
            distribution per pixel, another stream (not the "image" values), and the draw no longer grows
            with the image (~4 ms for 640 x 480 against ~0.05 ms for a plant's few thousand pixels).

    Returns:
        (H, W) float32 depth in metres, 0 = invalid ((P,) with `pixels`). The input is not modified.

    Raises:
        ValueError: a bad depth image or fx, no rng for a noise model that is not off, or `terms` of
            another config or image size.
    """
    cfg = DepthNoiseConfig.realistic() if cfg is None else cfg
    z = _clean_depth(depth, fx)
    if cfg.is_off:
        if pixels is not None:
            z = z.reshape(-1)[pixels]
        return np.where(z > 0, z, np.float32(0.0))  # NaN compares False: non-finite and negative -> 0
    if rng is None:
        raise ValueError("apply_depth_noise needs rng=np.random.Generator for a noise model that is not off")
    if terms is None:
        terms = clean_depth_terms(z, fx, cfg, fy=fy, cx=cx, cy=cy)
    elif terms.cfg != cfg or terms.shape != z.shape:
        raise ValueError("apply_depth_noise: terms were computed for another noise config or image size")
    if draws not in ("image", "pixels"):
        raise ValueError(f"apply_depth_noise: draws must be 'image' or 'pixels', got {draws!r}")
    if pixels is None:
        if draws == "pixels":
            raise ValueError("apply_depth_noise: draws='pixels' needs pixels")
        return _noisy_depth(terms, rng)
    pixels = np.asarray(pixels, dtype=np.int64).reshape(-1)
    if pixels.size and (pixels[0] < 0 or pixels[-1] >= z.size or np.any(np.diff(pixels) <= 0)):
        raise ValueError("apply_depth_noise: pixels must be sorted, unique flat indices into the image")
    if draws == "pixels":
        return _noisy_pixels(terms, rng, pixels)
    return _noisy_depth(terms, rng, pixels)


def _in_pixels(flat: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(which of the flat indices `flat` are among the sorted `pixels`, their positions in `pixels`)."""
    pos = np.searchsorted(pixels, flat)
    hit = pos < len(pixels)
    hit[hit] = pixels[pos[hit]] == flat[hit]
    return hit, pos[hit]


def _noisy_pixels(terms: CleanDepthTerms, rng: np.random.Generator, pixels: np.ndarray) -> np.ndarray:
    """`_noisy_depth` drawn for the sorted flat `pixels` alone (P,), in the same order of draws."""
    cfg = terms.cfg
    drop = terms.drop.reshape(-1)[pixels]
    for candidates, prob in ((terms.thin, cfg.thin_dropout_prob), (terms.grazing, cfg.grazing_dropout_prob)):
        if candidates is not None:
            _, pos = _in_pixels(candidates, pixels)
            drop[pos[_keep(pos, prob, rng)]] = True
    step_hit = step_pos = flying = None
    if terms.step is not None:
        step_hit, step_pos = _in_pixels(terms.step, pixels)
        flying = _keep(step_pos, cfg.flying_pixel_prob, rng)
    valid = terms.valid.reshape(-1)[pixels]
    base = terms.base.reshape(-1)[pixels]
    if cfg.disparity_sigma_px > 0:
        d = rng.standard_normal(len(pixels), dtype=np.float32)
        d *= np.float32(cfg.disparity_sigma_px)
        d += base
        valid &= d > 0
        np.copyto(d, np.float32(1.0), where=~valid)
        out = terms.fb / d
    else:
        out = np.where(valid, base, np.float32(1.0))
    if flying is not None and flying.any():
        t = rng.random(int(flying.sum()), dtype=np.float32)
        lo, hi = terms.step_lo[step_hit][flying], terms.step_hi[step_hit][flying]
        out[step_pos[flying]] = lo + t * (hi - lo)
    return _finish(out, valid, drop, cfg)


def _finish(out: np.ndarray, valid: np.ndarray, drop: np.ndarray, cfg: DepthNoiseConfig) -> np.ndarray:
    """Quantisation, then 0 for dropped, invalid and out-of-range pixels (in place on `out`, `valid`)."""
    if cfg.quantization_m > 0:
        q = np.float32(cfg.quantization_m)
        out /= q
        np.round(out, out=out)
        out *= q
    valid &= ~drop
    valid &= out >= cfg.min_range_m
    valid &= out <= cfg.max_range_m
    out *= valid
    return out.astype(np.float32, copy=False)


def _noisy_depth(
    terms: CleanDepthTerms, rng: np.random.Generator, pixels: np.ndarray | None = None
) -> np.ndarray:
    """The random part of the noise model, drawn in a fixed order: thin and grazing dropout, flying-pixel
    choice, disparity noise, flying-pixel depths. With `pixels` (sorted flat indices) every draw is the
    same but the arithmetic runs on those pixels alone: (P,) float32, the full image's values there."""
    cfg = terms.cfg

    def at(img: np.ndarray) -> np.ndarray:  # the image, or its values at `pixels` (a copy either way)
        return img.copy() if pixels is None else img.reshape(-1)[pixels]

    def into(flat: np.ndarray, values: np.ndarray | bool, out: np.ndarray) -> None:  # out.flat[flat] = values
        if pixels is None:
            out.reshape(-1)[flat] = values
            return
        hit, pos = _in_pixels(flat, pixels)
        out[pos] = values if np.ndim(values) == 0 else values[hit]

    drop = at(terms.drop)
    for candidates, prob in ((terms.thin, cfg.thin_dropout_prob), (terms.grazing, cfg.grazing_dropout_prob)):
        if candidates is not None:
            into(candidates[_keep(candidates, prob, rng)], True, drop)
    flying = None if terms.step is None else _keep(terms.step, cfg.flying_pixel_prob, rng)

    valid = at(terms.valid)
    if cfg.disparity_sigma_px > 0:
        d = rng.standard_normal(terms.shape, dtype=np.float32)  # drawn on the whole image (the stream)
        if pixels is not None:
            d = d.reshape(-1)[pixels]
        d *= np.float32(cfg.disparity_sigma_px)
        d += at(terms.base) if pixels is not None else terms.base
        valid &= d > 0
        np.copyto(d, np.float32(1.0), where=~valid)  # np.where(valid, d, 1) in place
        out = terms.fb / d
    else:
        out = np.where(valid, at(terms.base), np.float32(1.0))
    if flying is not None and flying.any():
        t = rng.random(int(flying.sum()), dtype=np.float32)
        lo, hi = terms.step_lo[flying], terms.step_hi[flying]
        into(terms.step[flying], lo + t * (hi - lo), out)
    return _finish(out, valid, drop, cfg)
