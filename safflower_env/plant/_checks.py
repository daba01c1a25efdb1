"""Validators of the plant and sensor configuration dataclasses, on the object (`perception.validate`'s field
checks, with the class name taken from the object; pairs are stored back as tuples).
"""

from __future__ import annotations

from perception.validate import check_number, check_pair


def _check_range(obj: object, name: str, lo: float, hi: float, integer: bool = False) -> None:
    """Validate that `obj.name` is a (a, b) pair with lo <= a <= b <= hi; store it back as a tuple."""
    pair = check_pair(type(obj).__name__, name, getattr(obj, name), lo, hi, integer=integer)
    object.__setattr__(obj, name, pair)


def _check_value(obj: object, name: str, lo: float, hi: float, integer: bool = False) -> None:
    """Validate that scalar `obj.name` lies in [lo, hi]."""
    check_number(type(obj).__name__, name, getattr(obj, name), lo, hi, integer=integer)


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
