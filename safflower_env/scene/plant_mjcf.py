"""A plant in the scene's MJCF: its head bodies (wind joints, picking-point sites, detachable tufts), one
visual mesh per organ and head with its vertex colours as a texture, and its primitive colliders."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from safflower_env.labels import CLASS_NAMES, FILAMENT, FRUIT_BALL, LEAF, STEM
from safflower_env.plant.geometry import shortest_quat_z_to
from safflower_env.plant.types import Plant
from safflower_env.scene import names
from safflower_env.scene.config import ARM_BIT, ENV_BIT, PLANT_BIT, PLANT_CONTACT_MODELS, SceneConfig

__all__ = ["add_plant", "vertex_color_atlas"]

_GEOM_TYPES = {
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
}


_ORGAN_SHINE = {FILAMENT: (0.1, 0.2), FRUIT_BALL: (0.25, 0.35), LEAF: (0.5, 0.7), STEM: (0.3, 0.4)}
"""(specular, shininess) of each organ's material: leaves are glossy, florets matte."""


def vertex_color_atlas(faces: np.ndarray, vertex_colors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex colours as a texture MuJoCo can render (it has no vertex colours).

    Face k owns a 2 x 2 texel block holding its corner colours c0, c1, c2 and c1 + c2 - c0; its corners map
    to the centres of the first three texels, so bilinear filtering reproduces the linear (Gouraud)
    interpolation of the vertex colours over the face (exact up to clipping of the fourth texel).

    Args:
        faces: (F, 3) int vertex indices.
        vertex_colors: (V, 3) uint8 RGB.

    Returns:
        (image (H, W, 3) uint8, uv (F, 3, 2) float32 texture coordinates of each face's corners).
    """
    nf = len(faces)
    nb = max(1, math.ceil(math.sqrt(nf)))
    size = 2 * nb
    c = vertex_colors.astype(np.int16)[faces]  # (F, 3, 3)
    block = np.stack(
        [
            np.stack([c[:, 0], c[:, 1]], 1),
            np.stack([c[:, 2], np.clip(c[:, 1] + c[:, 2] - c[:, 0], 0, 255)], 1),
        ],
        1,
    )  # (F, 2 rows, 2 cols, 3)
    image = np.zeros((nb * nb, 2, 2, 3), dtype=np.uint8)
    image[:nf] = block
    image = image.reshape(nb, nb, 2, 2, 3).transpose(0, 2, 1, 3, 4).reshape(size, size, 3)
    k = np.arange(nf)
    x0, y0 = 2 * (k % nb), 2 * (k // nb)
    corner = np.array([[0, 0], [1, 0], [0, 1]])
    uv = (np.stack([x0, y0], -1)[:, None, :] + corner[None] + 0.5) / size
    return image, uv.astype(np.float32)


def _add_plant_materials(spec: mujoco.MjSpec, plant: Plant, index: int) -> tuple[dict[int, str], np.ndarray]:
    """One vertex-colour texture per plant and a material per organ; returns (organ -> material, uv)."""
    image, uv = vertex_color_atlas(plant.faces, plant.vertex_colors)
    tex = spec.add_texture(
        name=f"plant{index}_colors",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=image.shape[1],
        height=image.shape[0],
        nchannel=3,
    )
    tex.data = image.tobytes()
    materials = {}
    for organ, (specular, shininess) in _ORGAN_SHINE.items():
        mat = spec.add_material(
            name=f"plant{index}_{CLASS_NAMES[organ]}", specular=specular, shininess=shininess, reflectance=0.0
        )
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        materials[organ] = mat.name
    return materials, uv


def add_plant(
    spec: mujoco.MjSpec, plant: Plant, index: int, pos: np.ndarray, config: SceneConfig, records: list
) -> None:
    """Add plant `index` at world `pos`; append (geom name, organ, head, plant, is_collider) to `records`."""
    body = spec.worldbody.add_body(name=names.plant_body(index), pos=pos.tolist())
    head_bodies, tuft_bodies = _add_heads(spec, body, plant, index, pos, config)
    _add_organ_meshes(spec, body, plant, index, head_bodies, tuft_bodies, records)
    _add_colliders(body, plant, index, config, head_bodies, tuft_bodies, records)


def _add_heads(
    spec: mujoco.MjSpec, body: mujoco.MjsBody, plant: Plant, index: int, pos: np.ndarray, config: SceneConfig
) -> tuple[dict[int, tuple[mujoco.MjsBody, np.ndarray]], dict[int, tuple[mujoco.MjsBody, np.ndarray]]]:
    """One body per head of plant `index` (its wind joints, its picking-point site) and, on the target plant
    with detachable tufts, its tuft body: ({head: (body, pivot)}, {head: (tuft body, pivot)})."""
    head_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]] = {}
    tuft_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]] = {}
    tufts = config.detachable_tufts and index == 0
    for head in plant.heads:
        axis = np.asarray(head.axis, dtype=np.float64)
        axis = axis / max(np.linalg.norm(axis), 1e-12)
        pivot = np.asarray(head.ball_center) - axis * (
            head.fruit_ball_height_m / 2 + config.wind_pivot_offset_m
        )
        hb = body.add_body(name=names.head_body(index, head.id), pos=pivot.tolist())
        # Explicit inertia: a point-ish mass at the ball centre (2/5 m r^2, r = half the ball diameter).
        r = head.fruit_ball_diameter_m / 2
        hb.mass = config.head_mass_kg
        hb.ipos = (np.asarray(head.ball_center) - pivot).tolist()
        hb.inertia = [0.4 * config.head_mass_kg * r * r] * 3
        hb.explicitinertial = True
        if config.wind_joints:
            for ax_name, ax in (("x", [1.0, 0.0, 0.0]), ("y", [0.0, 1.0, 0.0])):
                hb.add_joint(
                    name=names.head_wind_joint(index, head.id, ax_name),
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=ax,
                    stiffness=config.wind_stiffness_nm_per_rad,
                    damping=config.wind_damping_nms_per_rad,
                    armature=1e-5,  # kg m^2: keeps the 10 g head stable at the 2 ms step
                    range=[-0.6, 0.6],  # radians of sway
                )
        site_pos = np.asarray(head.picking_point, dtype=np.float64) - pivot
        hb.add_site(
            name=names.head_site(index, head.id),
            pos=site_pos.tolist(),
            quat=shortest_quat_z_to(axis).tolist(),
            size=[0.003, 0, 0],
            group=4,
            rgba=[1, 0, 1, 1],
        )
        head_bodies[head.id] = (hb, pivot)
        if tufts:
            com = np.asarray(head.picking_point) - pivot + 0.01 * axis  # ~1 cm up the tuft from the neck
            tuft_bodies[head.id] = (_add_tuft(spec, index, head, pos + pivot, com, config), pivot)
    return head_bodies, tuft_bodies


def _add_organ_meshes(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    plant: Plant,
    index: int,
    head_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]],
    tuft_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]],
    records: list,
) -> None:
    """One visual mesh geom per (organ, head) group of plant `index`, on its head, tuft or plant body."""
    # (organ, head) pairs in lexicographic order, through one int64 key (instances are >= -1)
    label, inst = plant.face_label.astype(np.int64), plant.face_instance.astype(np.int64)
    span = int(inst.max()) + 2 if len(inst) else 1
    keys = np.unique(label * span + (inst + 1))
    groups = np.stack([keys // span, keys % span - 1])
    materials, uv = _add_plant_materials(spec, plant, index)
    for organ, head in groups.T.tolist():
        mask = (plant.face_label == organ) & (plant.face_instance == head)
        faces = plant.faces[mask]
        used, inverse = np.unique(faces.ravel(), return_inverse=True)
        verts = plant.vertices[used].astype(np.float64)
        parent, origin = _organ_parent(body, head_bodies, tuft_bodies, organ, head)
        # lists: the bindings copy a list ~2x faster than a numpy array (the same float32 / int32 values)
        mesh = spec.add_mesh(
            name=names.organ_mesh(index, organ, head),
            uservert=(verts - origin).astype(np.float32).ravel().tolist(),
            userface=inverse.astype(np.int32).tolist(),
            usertexcoord=uv[mask].astype(np.float32).ravel().tolist(),
            userfacetexcoord=list(range(3 * len(faces))),
        )
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open surfaces have no volume
        gname = names.organ_geom(index, organ, head)
        parent.add_geom(
            name=gname,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh.name,
            contype=0,
            conaffinity=0,
            group=2,
            density=0.0,
            material=materials[organ],
        )
        records.append((gname, organ, head, index, False))


def _add_colliders(
    body: mujoco.MjsBody,
    plant: Plant,
    index: int,
    config: SceneConfig,
    head_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]],
    tuft_bodies: dict[int, tuple[mujoco.MjsBody, np.ndarray]],
    records: list,
) -> None:
    """Plant `index`'s primitive colliders, in the contact model `config.plant_contact`."""
    for ci, col in enumerate(plant.colliders):
        if col.kind not in _GEOM_TYPES:
            raise ValueError(
                f"plant {index} collider {ci}: unknown kind {col.kind!r} (capsule, ellipsoid, sphere)"
            )
        on_head = col.head >= 0 and col.organ in (FILAMENT, FRUIT_BALL) and col.head in head_bodies
        parent, origin = _organ_parent(body, head_bodies, tuft_bodies, col.organ, col.head)
        gname = names.collider_geom(index, col.organ, ci, col.head if on_head else -1)
        # A detachable tuft's colliders also meet the pot and the floor (where a cut tuft lands).
        falls = col.organ == FILAMENT and col.head in tuft_bodies
        kind, size = col.kind, np.asarray(col.size, dtype=np.float64)
        if kind == "ellipsoid" and col.organ == FRUIT_BALL and config.fruit_ball_collider == "sphere":
            kind, size = "sphere", np.array([np.cbrt(np.prod(size)), 0.0, 0.0])  # the same volume
        parent.add_geom(
            name=gname,
            type=_GEOM_TYPES[kind],
            pos=(np.asarray(col.pos) - origin).tolist(),
            quat=np.asarray(col.quat, dtype=np.float64).tolist(),
            size=size.tolist(),
            contype=PLANT_BIT,
            conaffinity=ARM_BIT | (ENV_BIT if falls else 0),
            group=3,
            density=0.0,
            condim=3,
            rgba=[0.2, 0.8, 0.2, 0.4],
            **PLANT_CONTACT_MODELS[config.plant_contact],
        )
        records.append((gname, col.organ, col.head, index, True))


def _organ_parent(
    body: mujoco.MjsBody, heads: dict[int, tuple], tufts: dict[int, tuple], organ: int, head: int
) -> tuple[mujoco.MjsBody, np.ndarray]:
    """(body, its origin in the plant frame) that carries a geom of (organ, head): a detachable tuft for
    filaments when the head has one, the head body for its fruit ball and filaments, else the plant body."""
    if head >= 0 and organ == FILAMENT and head in tufts:
        return tufts[head]
    if head >= 0 and organ in (FILAMENT, FRUIT_BALL) and head in heads:
        return heads[head]
    return body, np.zeros(3)


def _add_tuft(
    spec: mujoco.MjSpec, plant: int, head: Any, world_pos: np.ndarray, com: np.ndarray, config: SceneConfig
) -> mujoco.MjsBody:
    """A free filament-tuft body at `world_pos` (the head body's origin; centre of mass at `com` in its
    frame), welded to its head body."""
    tb = spec.worldbody.add_body(name=names.tuft_body(plant, head.id), pos=world_pos.tolist())
    # Damped (air drag and the florets' give, 0.2 s time constant) so that a cut tuft comes to rest.
    fj = tb.add_freejoint(name=names.tuft_joint(plant, head.id))
    fj.damping = [config.tuft_mass_kg / 0.2, 0.0, 0.0]
    tb.gravcomp = 1.0  # held by its weld without sagging until a cut releases it
    m = config.tuft_mass_kg
    r = max(head.fruit_ball_diameter_m, 0.02)  # a tuft spreads wider than the ball: 2-4 cm
    tb.mass = m
    tb.ipos = np.asarray(com, dtype=np.float64).tolist()
    tb.inertia = [0.4 * m * r * r] * 3
    tb.explicitinertial = True
    weld = spec.add_equality(
        name=names.tuft_weld(plant, head.id),
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=names.tuft_body(plant, head.id),
        name2=names.head_body(plant, head.id),
    )
    weld.data[3:10] = [0.0] * 7  # relative pose from the reference configuration (the tuft at rest)
    weld.data[10] = 1.0  # torquescale
    return tb
