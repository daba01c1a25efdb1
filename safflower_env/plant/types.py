"""Typed values produced by the plant generator and consumed by the scene, sensors and checks.

Pure numpy. Coordinates are metres in the plant frame: origin at the stem base on the ground, +z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from safflower_env.labels import CLASS_NAMES

PART_NAMES: tuple[str, ...] = ("main_stem", "branch", "peduncle", "leaf", "involucre", "bract", "floret")
"""Finer organ parts (`Plant.face_part` codes index this tuple). Class of each part: main_stem, branch and
peduncle are `stem`; leaf is `leaf`; involucre (the ovoid ball body) and bract (reflexed outer bracts) are
`fruit_ball`; floret is `filament`."""
PART_CODES: dict[str, int] = {name: i for i, name in enumerate(PART_NAMES)}


@dataclass(frozen=True)
class Head:
    """Ground truth of one flower head (capitulum).

    Attributes:
        id: head instance id (0..K-1), the value in `Plant.face_instance` for its filament and fruit-ball
            faces.
        stage: one of `safflower_env.labels.STAGES`.
        harvestable: whether a picker should cut this head.
        picking_point: (3,) metres, centre of the filament/fruit-ball junction on the head axis
            (the top of the involucre).
        axis: (3,) unit vector from the fruit ball towards the filaments.
        ball_center: (3,) metres, centre of the fruit-ball ovoid.
        fruit_ball_diameter_m, fruit_ball_height_m, neck_diameter_m, tuft_spread_m, floret_length_m: sizes
            drawn, metres.
    """

    id: int
    stage: str
    harvestable: bool
    picking_point: np.ndarray
    axis: np.ndarray
    ball_center: np.ndarray
    fruit_ball_diameter_m: float
    fruit_ball_height_m: float
    neck_diameter_m: float
    tuft_spread_m: float
    floret_length_m: float


ColliderKind = Literal["capsule", "ellipsoid", "sphere"]


@dataclass(frozen=True)
class Collider:
    """A primitive collision shape for one organ part (plant meshes themselves are visual-only).

    Attributes:
        kind: MuJoCo geom type.
        organ: class id (0 filament, 1 fruit_ball, 2 leaf, 3 stem).
        head: head id for filament / fruit-ball colliders (and a head's peduncle), else -1.
        pos: (3,) metres, centre in the plant frame.
        quat: (4,) orientation (w, x, y, z); for a capsule the local z axis is its long axis.
        size: MuJoCo size semantics: capsule (radius, half_length, 0); ellipsoid (rx, ry, rz);
            sphere (r, 0, 0).
    """

    kind: ColliderKind
    organ: int
    head: int
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray


@dataclass
class Plant:
    """One procedural (or loaded) safflower plant as a labelled triangle mesh plus ground truth.

    Attributes:
        seed: generator seed (-1 for a loaded user plant without one).
        height_m: main stem height, metres.
        vertices: (V, 3) float32 metres.
        faces: (F, 3) int32 vertex indices.
        face_label: (F,) int8 organ class per face.
        face_instance: (F,) int32 head id for filament and fruit-ball faces, -1 otherwise.
        vertex_colors: (V, 3) uint8 RGB.
        heads: ground truth per head, `heads[i].id == i`.
        colliders: primitive colliders per organ part.
        config: the generator configuration used (restored by `load_plant` from plant.json; None for a
            user plant without one).
        face_part: (F,) int8 codes into `PART_NAMES` (finer than `face_label`), or None when unknown.
    """

    seed: int
    height_m: float
    vertices: np.ndarray
    faces: np.ndarray
    face_label: np.ndarray
    face_instance: np.ndarray
    vertex_colors: np.ndarray
    heads: list[Head] = field(default_factory=list)
    colliders: list[Collider] = field(default_factory=list)
    config: object | None = None
    face_part: np.ndarray | None = None

    @property
    def classes(self) -> tuple[str, ...]:
        return CLASS_NAMES

    def submesh(
        self, label: int, instance: int | None = None, part: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (V', 3) float32 and faces (F', 3) int32 of faces with `label` (and `instance`, `part`)."""
        mask = self.face_label == label
        if instance is not None:
            mask &= self.face_instance == instance
        if part is not None:
            if self.face_part is None:
                raise ValueError("this plant has no face_part array; call submesh without part=")
            mask &= self.face_part == part
        faces = self.faces[mask]
        used, inverse = np.unique(faces.ravel(), return_inverse=True)
        return self.vertices[used], inverse.reshape(-1, 3).astype(np.int32)
