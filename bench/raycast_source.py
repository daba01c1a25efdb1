"""A second sensing path for the cross-domain protocol: the project's plant meshes ray-cast by Open3D.

The env, the datasets and every training cloud are rendered by MuJoCo (`safflower_env.sensors`) with the
project's depth-noise model. This script writes labelled clouds that come from neither: random cultivars of
the training envelope (`--preset randomised`, randomised palette) seen by an ideal pinhole camera ray-cast
with Open3D's `RaycastingScene` (no MuJoCo, no texture atlas, no camera response), Lambertian shading under
one random sun plus ambient light, and depth noise of std ``noise_coeff * Z**2`` along each ray (no dropout
of thin parts, no flying pixels). Test data only: nothing is trained or tuned on it, and it is no product
sensing path (the env has one, `safflower_env.sensors`).

    python bench/raycast_source.py --out data/shifted_raycast --plants 40 --seed 7600

Files: ``OUT/test/NNNNN.npz`` in the labelled-cloud format (docs/ARCHITECTURE.md: points, labels, instance,
picking_points, axes, stages, harvestable, head_ids, camera_poses, seed) and ``OUT/meta.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from perception.frames import look_at  # noqa: E402
from perception.labels import CLASS_NAMES, STAGE_CODES  # noqa: E402


def raycast_cloud(
    plant,
    rng: np.random.Generator,
    width: int = 640,
    height: int = 480,
    hfov_deg: float = 87.0,
    distance_m: tuple[float, float] = (0.5, 1.0),
    elevation_deg: tuple[float, float] = (5.0, 50.0),
    noise_coeff: float = 0.004,
) -> dict[str, np.ndarray]:
    """One single-view labelled cloud of `plant` (a `safflower_env.plant.Plant`, metres, plant frame).

    Returns:
        The npz arrays: points (M, 6) float32 (xyz metres, rgb 0..1), labels (M,) int64, instance (M,) int64,
        camera_poses (1, 4, 4) float64.
    """
    import open3d as o3d

    v = np.asarray(plant.vertices, dtype=np.float32)
    f = np.asarray(plant.faces, dtype=np.uint32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))
    target = 0.5 * (v.min(axis=0) + v.max(axis=0)).astype(np.float64)
    az = rng.uniform(0.0, 2 * np.pi)
    el = np.radians(rng.uniform(*elevation_deg))
    direction = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    eye = target + rng.uniform(*distance_m) * direction
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        fov_deg=hfov_deg, center=target.tolist(), eye=eye.tolist(), up=[0.0, 0.0, 1.0],
        width_px=width, height_px=height,
    )  # fmt: skip
    ans = scene.cast_rays(rays)
    t = ans["t_hit"].numpy().reshape(-1)
    hit = np.isfinite(t)
    ray = rays.numpy().reshape(-1, 6)[hit]
    t = t[hit].astype(np.float64)
    prim = ans["primitive_ids"].numpy().reshape(-1)[hit].astype(np.int64)
    uv = ans["primitive_uvs"].numpy().reshape(-1, 2)[hit].astype(np.float64)
    normal = ans["primitive_normals"].numpy().reshape(-1, 3)[hit].astype(np.float64)
    # t is the depth along the optical axis (the pinhole rays have unit forward component): Z^2 noise.
    depth = t + rng.normal(0.0, 1.0, t.shape) * noise_coeff * t**2
    xyz = ray[:, :3] + depth[:, None] * ray[:, 3:6]
    bary = np.column_stack([1.0 - uv.sum(axis=1), uv])
    rgb = np.einsum("mk,mkc->mc", bary, plant.vertex_colors[f[prim]].astype(np.float64) / 255.0)
    sun = np.array([*rng.normal(0.0, 0.5, 2), 1.0])
    sun /= np.linalg.norm(sun)
    ambient = rng.uniform(0.3, 0.5)
    shade = ambient + (1.0 - ambient) * np.abs(normal @ sun)  # thin leaves and florets lit from either side
    points = np.column_stack([xyz, np.clip(rgb * shade[:, None], 0.0, 1.0)]).astype(np.float32)
    return {
        "points": points,
        "labels": np.asarray(plant.face_label, dtype=np.int64)[prim],
        "instance": np.asarray(plant.face_instance, dtype=np.int64)[prim],
        "camera_poses": look_at(eye, target)[None],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--plants", type=int, default=40)
    parser.add_argument("--seed", type=int, default=7600)
    parser.add_argument("--force", action="store_true", help="replace the files of an existing --out")
    args = parser.parse_args(argv)
    from safflower_env.plant import generate_plant
    from safflower_env.plant.appearance import APPEARANCES
    from safflower_env.plant.config import preset_config

    out = Path(args.out)
    if (out / "meta.json").exists() and not args.force:
        print(f"raycast_source: {out} exists; give --force to replace it", file=sys.stderr)
        return 2
    (out / "test").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    for i in range(args.plants):
        seed = args.seed * 1000 + i
        config = replace(preset_config("randomised", seed), appearance=APPEARANCES["randomised"])
        plant = generate_plant(config, seed)
        cloud = raycast_cloud(plant, rng)
        heads = plant.heads
        np.savez(
            out / "test" / f"{i:05d}.npz",
            **cloud,
            picking_points=np.array([h.picking_point for h in heads], dtype=np.float64).reshape(-1, 3),
            axes=np.array([h.axis for h in heads], dtype=np.float64).reshape(-1, 3),
            stages=np.array([STAGE_CODES[h.stage] for h in heads], dtype=np.int64),
            harvestable=np.array([h.harvestable for h in heads], dtype=bool),
            head_ids=np.array([h.id for h in heads], dtype=np.int64),
            seed=np.int64(seed),
        )
    meta = {
        "format": "SafflowerPick labelled clouds v1 (docs/ARCHITECTURE.md, 'Labelled cloud')",
        "generator": "bench/raycast_source.py (safflower_env.plant meshes, Open3D ray casting)",
        "class_names": list(CLASS_NAMES),
        "config": {
            "plants": args.plants,
            "seed": args.seed,
            "preset": "randomised",
            "appearance": "randomised",
        },  # fmt: skip
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"{args.plants} clouds in {out / 'test'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
