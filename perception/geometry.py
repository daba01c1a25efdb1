"""Geometry primitives shared by the picking rule and the view estimate: unit vectors, bit-exact fast
median / quantile of small arrays, a robust sphere fit."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fit_sphere", "median", "quantile", "unit"]


def unit(v: np.ndarray) -> np.ndarray | None:
    """`v` / |v|, or None when |v| is below 1e-9 or not finite."""
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-9:
        return None
    return v / n


def quantile(values: np.ndarray, q: float) -> float:
    """`np.quantile(values, q)` of 1-D finite `values` (N >= 1), bit for bit (numpy's default "linear"
    method), without np.quantile's per-call overhead (~20x a sort of a few hundred points)."""
    s = np.sort(values)
    pos = (len(s) - 1) * q
    if pos >= len(s) - 1:
        return float(s[-1])
    lo = math.floor(pos)
    a, b, g = float(s[lo]), float(s[lo + 1]), pos - lo
    diff = b - a
    return b - diff * (1 - g) if g >= 0.5 else a + diff * g  # numpy's _lerp


def median(values: np.ndarray) -> float:
    """`np.median(values)` of 1-D finite `values` (N >= 1), bit for bit, without its per-call overhead."""
    s = np.sort(values)
    h = len(s) // 2
    return float(s[h]) if len(s) % 2 else (float(s[h - 1]) + float(s[h])) / 2.0


def fit_sphere(
    points: np.ndarray,
    center: np.ndarray,
    radius: float,
    radius_weight: float = 1.0,
    huber_m: float = 0.002,
    iterations: int = 10,
) -> tuple[np.ndarray, float, float]:
    """Robust sphere fit: Gauss-Newton on the radial residuals |x - c| - r with Huber weights (IRLS).

    The radius is pulled towards its start value by a quadratic prior of weight `radius_weight` per point,
    so a cap (one camera's view of a ball) still gives a stable centre.

    Args:
        points: (N, 3) float metres, N >= 4, finite.
        center: (3,) start centre, metres.
        radius: start and prior radius, metres (> 0).
        radius_weight: prior strength relative to one unit-weight residual, per point (>= 0).
        huber_m: Huber threshold, metres (> 0): residuals beyond it get weight huber_m / |residual|.
        iterations: most Gauss-Newton steps.

    Returns:
        (centre (3,) float64 metres, radius metres, median absolute residual metres); NaN-free when the
        input is (a non-finite solve returns the start centre and radius with an infinite residual).
    """
    x = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    c0 = np.asarray(center, dtype=np.float64)
    c, r = c0.copy(), float(radius)
    prior = radius_weight * len(x)
    ridge = 1e-12 * np.eye(4)
    jac = np.full((len(x), 4), -1.0)  # d res / d (c, r); the radius column stays -1
    for _ in range(iterations):
        d = x - c
        n = np.maximum(np.sqrt((d * d).sum(axis=1)), 1e-12)  # np.linalg.norm(d, axis=1), bit for bit
        res = n - r
        w = huber_m / np.maximum(np.abs(res), huber_m)  # Huber: 1 within huber_m (h / h is exactly 1)
        np.divide(d, -n[:, None], out=jac[:, :3])
        jw = jac * w[:, None]
        lhs = jac.T @ jw
        rhs = -(jw.T @ res)
        lhs[3, 3] += prior
        rhs[3] -= prior * (r - radius)
        try:
            step = np.linalg.solve(lhs + ridge, rhs)
        except np.linalg.LinAlgError:
            break
        if not np.isfinite(step).all():
            break
        c, r = c + step[:3], r + float(step[3])
        if math.sqrt(step @ step) < 1e-7:  # |step|, as np.linalg.norm computes it
            break
    if not (np.all(np.isfinite(c)) and np.isfinite(r)):
        return c0, float(radius), float("inf")
    resid = median(np.abs(np.linalg.norm(x - c, axis=1) - r))
    return c, r, resid
