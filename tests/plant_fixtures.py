"""A small hand-built stand-in `Plant` for scene and sensor tests (no dependence on the generator).

A 0.5 m cylinder stem, one flat leaf, and two heads made of an ellipsoid fruit ball plus a cone tuft of
filaments, with labels, instances, vertex colours, ground truth and primitive colliders.
"""

from __future__ import annotations

import numpy as np
import trimesh

from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, NO_INSTANCE, STEM
from safflower_env.plant.geometry import shortest_quat_z_to
from safflower_env.plant.types import Collider, Head, Plant

STEM_HEIGHT_M = 0.5
STEM_RADIUS_M = 0.008
HEAD_CENTERS = (np.array([0.0, 0.0, 0.52]), np.array([0.09, 0.02, 0.42]))
BALL_RADII_M = (0.0125, 0.0125, 0.011)
TUFT_RADIUS_M = 0.022
TUFT_HEIGHT_M = 0.03


def make_test_plant(seed: int = 0) -> Plant:
    """Build the stand-in plant; `seed` only jitters the vertex colours (to test colour means)."""
    rng = np.random.default_rng(seed)
    parts: list[tuple[trimesh.Trimesh, int, int, tuple[int, int, int]]] = []

    stem = trimesh.creation.cylinder(radius=STEM_RADIUS_M, height=STEM_HEIGHT_M, sections=16)
    stem.apply_translation([0.0, 0.0, STEM_HEIGHT_M / 2])
    parts.append((stem, STEM, NO_INSTANCE, (110, 140, 60)))
    # Peduncle of head 1: a thin cylinder from the stem to the ball.
    ped_start, ped_end = np.array([0.0, 0.0, 0.33]), HEAD_CENTERS[1] - np.array([0.0, 0.0, 0.011])
    ped = trimesh.creation.cylinder(radius=0.004, segment=np.stack([ped_start, ped_end]), sections=10)
    parts.append((ped, STEM, NO_INSTANCE, (110, 140, 60)))

    leaf = trimesh.creation.box(extents=[0.10, 0.035, 0.003])
    leaf.apply_translation([-0.06, 0.0, 0.22])
    parts.append((leaf, LEAF, NO_INSTANCE, (40, 100, 35)))

    heads: list[Head] = []
    colliders: list[Collider] = []
    for hid, center in enumerate(HEAD_CENTERS):
        ball = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        ball.apply_scale(BALL_RADII_M)
        ball.apply_translation(center)
        parts.append((ball, FRUIT_BALL, hid, (70, 110, 40)))
        pick = center + np.array([0.0, 0.0, BALL_RADII_M[2]])
        # Inverted-base cone: apex at the junction, opening upwards.
        cone = trimesh.creation.cone(radius=TUFT_RADIUS_M, height=TUFT_HEIGHT_M, sections=24)
        cone.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
        cone.apply_translation(pick + np.array([0.0, 0.0, TUFT_HEIGHT_M]))
        parts.append((cone, FILAMENT, hid, (240, 140, 30)))
        axis = np.array([0.0, 0.0, 1.0])
        heads.append(
            Head(
                id=hid,
                stage="bloom",
                harvestable=True,
                picking_point=pick,
                axis=axis,
                ball_center=center.copy(),
                fruit_ball_diameter_m=2 * BALL_RADII_M[0],
                fruit_ball_height_m=2 * BALL_RADII_M[2],
                neck_diameter_m=0.005,
                tuft_spread_m=2 * TUFT_RADIUS_M,
                floret_length_m=TUFT_HEIGHT_M,
            )
        )
        colliders.append(
            Collider(
                "ellipsoid", FRUIT_BALL, hid, center.copy(), np.array([1.0, 0, 0, 0]), np.array(BALL_RADII_M)
            )
        )
        colliders.append(
            Collider(
                "ellipsoid",
                FILAMENT,
                hid,
                pick + np.array([0.0, 0.0, TUFT_HEIGHT_M / 2]),
                np.array([1.0, 0, 0, 0]),
                np.array([TUFT_RADIUS_M * 0.7, TUFT_RADIUS_M * 0.7, TUFT_HEIGHT_M / 2]),
            )
        )
    colliders.append(
        Collider(
            "capsule",
            STEM,
            -1,
            np.array([0.0, 0.0, STEM_HEIGHT_M / 2]),
            np.array([1.0, 0, 0, 0]),
            np.array([STEM_RADIUS_M, STEM_HEIGHT_M / 2, 0.0]),
        )
    )
    ped_axis = (ped_end - ped_start) / np.linalg.norm(ped_end - ped_start)
    colliders.append(
        Collider(
            "capsule",
            STEM,
            1,
            (ped_start + ped_end) / 2,
            shortest_quat_z_to(ped_axis),
            np.array([0.004, np.linalg.norm(ped_end - ped_start) / 2, 0.0]),
        )
    )
    colliders.append(
        Collider(
            "ellipsoid",
            LEAF,
            -1,
            np.array([-0.06, 0.0, 0.22]),
            np.array([1.0, 0, 0, 0]),
            np.array([0.05, 0.0175, 0.002]),
        )
    )

    vertices, faces, labels, instances, colors = [], [], [], [], []
    offset = 0
    for mesh, label, inst, rgb in parts:
        vertices.append(np.asarray(mesh.vertices))
        faces.append(np.asarray(mesh.faces) + offset)
        offset += len(mesh.vertices)
        labels.append(np.full(len(mesh.faces), label))
        instances.append(np.full(len(mesh.faces), inst))
        jitter = rng.integers(-10, 11, size=(len(mesh.vertices), 3))
        colors.append(np.clip(np.array(rgb) + jitter, 0, 255))
    return Plant(
        seed=seed,
        height_m=STEM_HEIGHT_M,
        vertices=np.concatenate(vertices).astype(np.float32),
        faces=np.concatenate(faces).astype(np.int32),
        face_label=np.concatenate(labels).astype(np.int8),
        face_instance=np.concatenate(instances).astype(np.int32),
        vertex_colors=np.concatenate(colors).astype(np.uint8),
        heads=heads,
        colliders=colliders,
        config=None,
    )
