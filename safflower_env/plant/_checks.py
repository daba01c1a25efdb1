"""Validators of the plant configuration dataclasses (shared by `config` and `appearance`).

Each raises ValueError naming the class, the field and the allowed range; pairs are stored back as tuples.
"""

from __future__ import annotations

import math


def _check_range(obj: object, name: str, lo: float, hi: float, integer: bool = False) -> None:
    """Validate that `obj.name` is a (a, b) pair with lo <= a <= b <= hi."""
    value = getattr(obj, name)
    cls = type(obj).__name__
    kind = "integers" if integer else "numbers"
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{cls}.{name} must be a (min, max) pair of {kind}, got {value!r}") from None
    for v in (a, b):
        if integer and (isinstance(v, bool) or not float(v).is_integer()):
            raise ValueError(f"{cls}.{name} must hold integers, got {value!r}")
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{cls}.{name} must hold finite {kind}, got {value!r}")
    if not (lo <= a <= b <= hi):
        raise ValueError(f"{cls}.{name} = {value!r} must satisfy {lo} <= min <= max <= {hi}")
    object.__setattr__(obj, name, (int(a), int(b)) if integer else (float(a), float(b)))


def _check_value(obj: object, name: str, lo: float, hi: float, integer: bool = False) -> None:
    """Validate that scalar `obj.name` lies in [lo, hi]."""
    value = getattr(obj, name)
    cls = type(obj).__name__
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and integer:
        ok = float(value).is_integer()
    if not ok or not (lo <= value <= hi):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"{cls}.{name} = {value!r} must be {kind} in [{lo}, {hi}]")


def _check_rgb(obj: object, name: str) -> None:
    value = getattr(obj, name)
    cls = type(obj).__name__
    try:
        ok = len(value) == 3 and all(0 <= int(c) <= 255 and float(c).is_integer() for c in value)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{cls}.{name} = {value!r} must be an (r, g, b) triple of integers in [0, 255]")
    object.__setattr__(obj, name, tuple(int(c) for c in value))
