"""Benchmark of scene building and sensor rendering; prints one JSON object.

    .venv/bin/python bench/scene.py              # generated "potted" plants, 640x480
    .venv/bin/python bench/scene.py --plants 5
    .venv/bin/python bench/scene.py --plants 1 --repeats 1 --png docs/scene.png   # also write a picture

Figures: `build_scene` ms (potted, row of 5, with wind joints), physics ms per 20 Hz control step,
render ms per camera (RGB, depth, segmentation passes), labelled clouds per second for one camera and for
the three-camera rig (noise off and on), points per cloud, the label agreement of rendered pixels with the
plant mesh (fraction of back-projected plant pixels whose exactly closest mesh face has the same organ label)
and the median distance of those noise-off points to the mesh.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import safflower_env  # noqa: E402,F401  (headless GL default)
from safflower_env.plant import generate_plant  # noqa: E402
from safflower_env.scene import SceneConfig, build_scene  # noqa: E402
from safflower_env.sensors import RendererCache, SensorRigConfig, frames_to_cloud, render_frames  # noqa: E402


def _ms(samples: list[float]) -> float:
    return round(1e3 * float(np.median(samples)), 2)


def _label_agreement(scene, cloud) -> tuple[float, float]:
    """Fraction of cloud points whose exactly nearest mesh face has their label; median distance (mm)."""
    import open3d as o3d

    p = scene.plants[0]
    rc = o3d.t.geometry.RaycastingScene()
    verts = (p.vertices.astype(np.float64) + scene.plant_positions[0]).astype(np.float32)
    rc.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(p.faces.astype(np.uint32)))
    ans = rc.compute_closest_points(o3d.core.Tensor(np.ascontiguousarray(cloud.xyz, dtype=np.float32)))
    face = ans["primitive_ids"].numpy().astype(np.int64)
    dist = np.linalg.norm(ans["points"].numpy() - cloud.xyz, axis=1)
    return float(np.mean(p.face_label[face] == cloud.labels)), float(1e3 * np.median(dist))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, default=3, help="generated plants to average over")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per figure")
    parser.add_argument("--png", type=Path, default=None, help="write a picture of the scenes (PNG or JPEG)")
    args = parser.parse_args()

    import mujoco

    from safflower_env.sensors.noise import DepthNoiseConfig

    plants = [generate_plant(rng=s) for s in range(args.plants)]
    out: dict[str, object] = {"machine": platform.processor() or platform.machine(), "plants": args.plants}
    out["faces_per_plant"] = int(np.mean([len(p.faces) for p in plants]))

    build = {"potted": [], "row5": [], "wind": []}
    for p in plants:
        for _ in range(args.repeats):
            build["potted"].append(build_scene(p).build_time_s)
            build["wind"].append(build_scene(p, SceneConfig(wind_joints=True)).build_time_s)
        build["row5"].append(build_scene([p, *plants[:1] * 4], SceneConfig(layout="row")).build_time_s)
    out["build_ms"] = {k: _ms(v) for k, v in build.items()}

    scene = build_scene(plants[0])
    m, d = scene.model, scene.data
    t = time.perf_counter()
    n_ctrl = 40
    for _ in range(n_ctrl):
        mujoco.mj_step(m, d, nstep=25)
    out["physics_ms_per_control_step"] = round(1e3 * (time.perf_counter() - t) / n_ctrl, 3)
    scene.reset()

    noise = DepthNoiseConfig.realistic()
    rng = np.random.default_rng(0)
    with RendererCache() as cache:
        for rig_name in ("single", "rig3"):
            rig = SensorRigConfig.preset(rig_name)
            res: dict[str, object] = {}
            render, off, on, npts = [], [], [], []
            for p in plants:
                s = build_scene(p, SceneConfig(rig=rig))
                render_frames(s, None, cache)  # warm the renderer
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    frames = render_frames(s, None, cache)
                    t1 = time.perf_counter()
                    cloud = frames_to_cloud(frames)
                    t2 = time.perf_counter()
                    frames = render_frames(s, None, cache)
                    t3 = time.perf_counter()
                    frames_to_cloud(frames, noise=noise, rng=rng)
                    t4 = time.perf_counter()
                    render.append((t1 - t0) / len(frames))
                    off.append(t2 - t0)
                    on.append(t4 - t2)  # render + noise + back-projection
                    npts.append(len(cloud))
                if rig_name == "single" and p is plants[0]:
                    agree, dist_mm = _label_agreement(s, cloud)
                    res["label_agreement"] = round(agree, 5)
                    res["median_surface_error_mm"] = round(dist_mm, 5)
            res["render_ms_per_camera"] = _ms(render)
            res["clouds_per_s_noise_off"] = round(1.0 / float(np.median(off)), 2)
            res["clouds_per_s_noise_on"] = round(1.0 / float(np.median(on)), 2)
            res["points_per_cloud"] = int(np.median(npts))
            out[rig_name] = res
        # Pass breakdown on one renderer.
        s = build_scene(plants[0])
        r = cache.get(s.model, 640, 480)
        cid = s.id("camera", s.sensor_cameras[0])
        passes = {"rgb": [], "depth": [], "segmentation": []}
        for _ in range(args.repeats):
            r.update_scene(s.data, camera=cid)
            t0 = time.perf_counter()
            r.render()
            t1 = time.perf_counter()
            r.enable_depth_rendering()
            r.render()
            r.disable_depth_rendering()
            t2 = time.perf_counter()
            r.enable_segmentation_rendering()
            r.render()
            r.disable_segmentation_rendering()
            t3 = time.perf_counter()
            passes["rgb"].append(t1 - t0)
            passes["depth"].append(t2 - t1)
            passes["segmentation"].append(t3 - t2)
        out["pass_ms_640x480"] = {k: _ms(v) for k, v in passes.items()}
    if args.png is not None:
        _picture(plants, args.png)
        out["picture"] = str(args.png)
    print(json.dumps(out, indent=2))
    return 0


def _picture(plants, path: Path) -> None:
    """Render camera views of the potted and row scenes and the sensor camera's organ labels, side by side."""
    import imageio.v3 as iio
    import mujoco

    palette = np.array([[250, 200, 30], [60, 160, 60], [30, 110, 220], [150, 90, 40], [0, 0, 0]], np.uint8)
    more = [generate_plant(rng=100 + i) for i in range(4)]
    potted = build_scene(plants[0])
    row = build_scene([plants[0], *more], SceneConfig(layout="row"))
    panels = []
    r = mujoco.Renderer(potted.model, 360, 480)
    r.update_scene(potted.data, camera=potted.render_camera)
    panels.append(r.render())
    r.close()
    r = mujoco.Renderer(row.model, 360, 480)
    r.update_scene(row.data, camera=row.render_camera)
    panels.append(r.render())
    r.close()
    with RendererCache() as cache:
        (frame,) = render_frames(potted, None, cache)
    label = palette[frame.label.astype(np.int64)]  # -1 (background) -> black
    ys, xs = np.nonzero(frame.label >= 0)
    cy, cx = int(np.median(ys)), int(np.median(xs))
    y0, x0 = (
        np.clip(cy - 180, 0, frame.label.shape[0] - 360),
        np.clip(cx - 240, 0, frame.label.shape[1] - 480),
    )
    panels.append(label[y0 : y0 + 360, x0 : x0 + 480])
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.concatenate(panels, axis=1))


if __name__ == "__main__":
    raise SystemExit(main())
