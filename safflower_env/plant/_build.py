"""The generator's building blocks (`safflower_env.plant.generator`, `head`, `leaf`): the mesh accumulator
grouped by organ class, capsule colliders, double-sided sheets and the random draws of config ranges."""

from __future__ import annotations

import math

import numpy as np

from safflower_env.labels import NO_INSTANCE, NUM_CLASSES, STEM
from safflower_env.plant.geometry import normalize, quat_z_to
from safflower_env.plant.types import PART_CODES, Collider

GOLDEN_ANGLE = math.radians(137.5)
"""Phyllotaxis divergence angle, radians."""
_Z = np.array([0.0, 0.0, 1.0])
_BACK_OFFSET_M = 0.00025
"""Offset of the back side of double-sided leaves and bracts, metres."""


def _u(rng: np.random.Generator, r: tuple[float, float], size: int | None = None) -> np.ndarray | float:
    return rng.uniform(r[0], r[1], size) if size is not None else float(rng.uniform(r[0], r[1]))


def _lerp(r: tuple[float, float], q: float) -> float:
    return float(r[0] + (r[1] - r[0]) * q)


def _ui(rng: np.random.Generator, r: tuple[int, int]) -> int:
    return int(rng.integers(r[0], r[1] + 1))


def _capsule(
    a: np.ndarray, b: np.ndarray, radius: float, organ: int = STEM, head: int = NO_INSTANCE
) -> Collider:
    d = b - a
    length = float(np.linalg.norm(d))
    return Collider(
        kind="capsule",
        organ=organ,
        head=head,
        pos=(a + b) / 2,
        quat=quat_z_to(d if length > 1e-9 else _Z),
        size=np.array([radius, length / 2, 0.0]),
    )


def _clamp_tilt(d: np.ndarray, max_tilt: float) -> np.ndarray:
    """Rotate unit `d` towards +z so that its angle from +z is at most `max_tilt` (radians)."""
    d = normalize(d)
    if math.acos(float(np.clip(d[2], -1, 1))) <= max_tilt:
        return d
    h = d.copy()
    h[2] = 0.0
    h = normalize(h) if np.linalg.norm(h) > 1e-9 else np.array([1.0, 0.0, 0.0])
    return math.cos(max_tilt) * _Z + math.sin(max_tilt) * h


def _double_sided(verts: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Add a back copy (offset against `normals`, reversed winding) of an open surface."""
    back = verts - normals * _BACK_OFFSET_M
    return np.concatenate([verts, back]), np.concatenate([faces, faces[:, ::-1] + len(verts)])


class _MeshBuilder:
    """Collects mesh parts and concatenates them grouped by organ class."""

    def __init__(self) -> None:
        self.parts: list[list[tuple]] = [[] for _ in range(NUM_CLASSES)]

    def add(
        self,
        verts: np.ndarray,
        faces: np.ndarray,
        label: int,
        part: str,
        colors: np.ndarray,
        instance: int = NO_INSTANCE,
    ) -> None:
        colors = np.broadcast_to(np.asarray(colors, dtype=np.float64), verts.shape)
        self.parts[label].append((verts, faces, PART_CODES[part], instance, colors))

    def build(self) -> tuple[np.ndarray, ...]:
        vs, fs, labels, insts, parts, cols = [], [], [], [], [], []
        offset = 0
        for label in range(NUM_CLASSES):
            for verts, faces, part, inst, colors in self.parts[label]:
                vs.append(verts)
                fs.append(faces + offset)
                cols.append(colors)
                n = len(faces)
                labels.append(np.full(n, label, np.int8))
                insts.append(np.full(n, inst, np.int32))
                parts.append(np.full(n, part, np.int8))
                offset += len(verts)
        return (
            np.concatenate(vs).astype(np.float32),
            np.concatenate(fs).astype(np.int32),
            np.concatenate(labels),
            np.concatenate(insts),
            np.clip(np.rint(np.concatenate(cols)), 0, 255).astype(np.uint8),
            np.concatenate(parts),
        )
