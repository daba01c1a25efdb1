"""Organ classes and growth stages: re-exported from their one definition, `perception.labels`."""

from __future__ import annotations

from perception.labels import (
    BACKGROUND,
    CLASS_NAMES,
    FILAMENT,
    FRUIT_BALL,
    LEAF,
    NO_INSTANCE,
    NUM_CLASSES,
    STAGE_CODES,
    STAGES,
    STEM,
    stage_code,
)

__all__ = [
    "BACKGROUND",
    "CLASS_NAMES",
    "FILAMENT",
    "FRUIT_BALL",
    "LEAF",
    "NO_INSTANCE",
    "NUM_CLASSES",
    "STAGES",
    "STAGE_CODES",
    "STEM",
    "stage_code",
]
