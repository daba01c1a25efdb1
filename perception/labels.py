"""Organ classes and growth stages shared by every stage of the pipeline.

Class ids follow the paper's order (PointSafNet, Agronomy 2025): 0 filament, 1 fruit ball, 2 leaf, 3 stem.
Bracts belong to the fruit ball (as in the paper's annotation); peduncles belong to the stem.
It lives in `perception/` (which never imports mujoco or the env registration) and is re-exported as
`safflower_env.labels` for the simulator side.
"""

from __future__ import annotations

import re

import numpy as np

FILAMENT = 0
FRUIT_BALL = 1
LEAF = 2
STEM = 3
CLASS_NAMES: tuple[str, ...] = ("filament", "fruit_ball", "leaf", "stem")
NUM_CLASSES = len(CLASS_NAMES)
CLASS_COLORS: tuple[tuple[float, float, float], ...] = (
    (0.95, 0.45, 0.1),
    (0.1, 0.45, 0.9),
    (0.2, 0.7, 0.2),
    (0.55, 0.35, 0.2),
)
"""Display colour (rgb 0..1) per class: orange filament, blue fruit ball (told apart from the green leaf at a
glance), green leaf, brown stem; pictures and the 3-D viewer use it."""
OTHER_COLOR: tuple[float, float, float] = (0.6, 0.6, 0.6)
"""Display colour of a point of no organ class (-1: a class of a model's own map that is none of the four)."""


def label_colors(labels: np.ndarray) -> np.ndarray:
    """(N, 3) float display colours (rgb 0..1) of (N,) organ ids; any other id gets `OTHER_COLOR`."""
    lab = np.asarray(labels, dtype=np.int64)
    lut = np.array((*CLASS_COLORS, OTHER_COLOR))
    return lut[np.where((lab >= 0) & (lab < NUM_CLASSES), lab, NUM_CLASSES)]


NO_INSTANCE = -1
"""Instance id of points/faces that belong to no flower head (leaves, stems, background)."""
BACKGROUND = -1
"""Label of pixels that show no plant (floor, pot, arm, sky)."""

_CLASS_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")


def parse_classes(text: str | tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """A class map: the names of label ids 0..K-1, from ``"filament,fruit_ball,leaf,stem"`` or a sequence.

    Raises ValueError (one line) unless there are >= 2 distinct names of letters, digits, ``_`` or ``-``.
    """
    names = tuple(n.strip() for n in (text.split(",") if isinstance(text, str) else text))
    bad = next((n for n in names if not _CLASS_NAME.fullmatch(n)), None)
    if bad is not None or len(names) < 2 or len(set(names)) != len(names):
        raise ValueError(
            f"classes {','.join(names)!r} are invalid: give >= 2 distinct comma-separated names of letters, "
            f"digits, _ or -, label id 0 first (this project's: {','.join(CLASS_NAMES)})"
        )
    return names


def to_project_labels(labels: np.ndarray, classes: tuple[str, ...]) -> np.ndarray:
    """(M,) ids of a model with class map `classes` -> this project's organ ids (`CLASS_NAMES`), matched by
    name; a class without a counterpart becomes -1 (the picking rule ignores it)."""
    lut = np.array([CLASS_NAMES.index(c) if c in CLASS_NAMES else -1 for c in classes], dtype=np.int64)
    return lut[np.asarray(labels, dtype=np.int64)]


STAGES: tuple[str, ...] = ("opening", "bloom", "wilting", "decayed")
"""Growth stages of one head, the paper's Figure 12. Stage codes in arrays are indices into this tuple."""
STAGE_CODES: dict[str, int] = {name: i for i, name in enumerate(STAGES)}


def stage_code(stage: str) -> int:
    """Integer code of a stage name; raises ValueError listing the valid names."""
    try:
        return STAGE_CODES[stage]
    except KeyError:
        raise ValueError(f"unknown stage {stage!r}; valid stages: {', '.join(STAGES)}") from None
