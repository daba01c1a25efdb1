"""Benchmark of the sensing path and the dataset generator; prints one JSON object.

    .venv/bin/python bench/dataset.py                      # 640x480, 1 camera, noise on and off
    .venv/bin/python bench/dataset.py --png docs/noisy_cloud.png

Figures: render ms per frame (RGB + depth + segmentation of one sensor camera), depth-noise ms per frame,
labelled clouds per second of the capture alone (scene built; render -> noise -> cloud, as in the env), and
end-to-end dataset clouds per second (plant generation + scene build + renderer + capture + compressed npz):
noise on and off, 1 or 4 views per plant, 1 or 2 worker processes; and `--ray` on a local 2-CPU Ray
against the local one-process run, per plant (Ray's start-up reported apart). The machine is shared: the
load average before and after is reported with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import safflower_env  # noqa: E402,F401  (headless GL default)
from safflower_env.dataset import DatasetConfig, generate_dataset, look_at, sample_view_cameras  # noqa: E402
from safflower_env.labels import CLASS_NAMES, NUM_CLASSES  # noqa: E402
from safflower_env.plant import PRESETS, generate_plant  # noqa: E402
from safflower_env.sensors.capture import PlantCapture  # noqa: E402
from safflower_env.sensors.noise import apply_depth_noise, noise_config  # noqa: E402

ORGAN_COLOURS = {0: "#e8400c", 1: "#e0b000", 2: "#2f8f2f", 3: "#6a3d9a"}


def _poses(capture: PlantCapture, rng: np.random.Generator, cameras: int) -> np.ndarray:
    target = capture.look_at_target()
    pos = sample_view_cameras(rng, target, cameras, (0.5, 1.0), (np.radians(5), np.radians(50)))
    return np.stack([look_at(p, target) for p in pos])


def _timed(fn, repeats: int) -> tuple[float, float, object]:
    """(wall ms, process CPU ms) per call of `fn` over `repeats` calls, and the last result."""
    t, c = time.perf_counter(), time.process_time()
    for _ in range(repeats):
        result = fn()
    return 1000 * (time.perf_counter() - t) / repeats, 1000 * (time.process_time() - c) / repeats, result


def bench_capture(width: int, height: int, repeats: int) -> dict[str, float]:
    plant = generate_plant(PRESETS["potted"], 0)
    capture = PlantCapture(plant, cameras=1, width=width, height=height)
    rng = np.random.default_rng(0)
    out: dict[str, float] = {}
    try:
        capture.capture(_poses(capture, rng, 1), None, None)  # warm-up (renderer creation)
        poses = _poses(capture, rng, 1)
        wall, cpu, frames = _timed(lambda: capture.render(poses), repeats)
        out["render_ms_per_frame"], out["render_cpu_ms_per_frame"] = wall, cpu
        depth, fx = frames[0].depth, float(frames[0].K[0, 0])
        cfg = noise_config("realistic")
        wall, cpu, _ = _timed(lambda: apply_depth_noise(depth, fx, cfg, rng), repeats)
        out["noise_ms_per_frame"], out["noise_cpu_ms_per_frame"] = wall, cpu
        for name in ("realistic", "off"):
            cfg = noise_config(name)
            key = "on" if name == "realistic" else "off"
            sizes: list[int] = []

            def one() -> None:
                sizes.append(len(capture.capture(_poses(capture, rng, 1), cfg, rng).points))  # noqa: B023

            wall, cpu, _ = _timed(one, repeats)
            out[f"capture_clouds_per_s_noise_{key}"] = 1000 / wall
            out[f"capture_cpu_ms_per_cloud_noise_{key}"] = cpu
            out[f"points_per_cloud_noise_{key}"] = float(np.mean(sizes))
    finally:
        capture.close()
    return out


def bench_dataset(plants: int, width: int, height: int) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, views, workers in (
        ("realistic", 1, 1),
        ("off", 1, 1),
        ("realistic", 4, 1),
        ("realistic", 1, 2),
    ):
        key = f"noise_{'on' if name == 'realistic' else 'off'}_views{views}_workers{workers}"
        with tempfile.TemporaryDirectory() as tmp:
            cfg = DatasetConfig(plants=plants, seed=1, views=views, noise=name, width=width, height=height)
            t, c = time.perf_counter(), time.process_time()
            summary = generate_dataset(tmp, cfg, workers=workers)
            out[f"dataset_clouds_per_s_{key}"] = plants * views / (time.perf_counter() - t)
            if workers == 1:  # process CPU time misses worker processes
                out[f"dataset_cpu_ms_per_cloud_{key}"] = 1000 * (time.process_time() - c) / (plants * views)
            paths = [p for v in summary.files.values() for p in v]
            full = [len(np.unique(np.load(p)["labels"])) == NUM_CLASSES for p in paths]
            out[f"all_four_classes_fraction_{key}"] = float(np.mean(full))
    return out


def bench_workers(plants: int, width: int, height: int) -> dict[str, float]:
    """`--workers 2` against one process on a run long enough (`plants`, one view, noise on) for the
    workers' start-up (spawn, imports, first GL context: ~2 s each) not to dominate."""
    out: dict[str, float] = {"workers_plants": plants}
    cfg = DatasetConfig(plants=plants, seed=3, views=1, noise="realistic", width=width, height=height)
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            generate_dataset(tmp, cfg, workers=workers)
            out[f"workers{workers}_clouds_per_s"] = plants / (time.perf_counter() - t)
    out["workers2_speedup"] = out["workers2_clouds_per_s"] / out["workers1_clouds_per_s"]
    return out


def bench_ray(plants: int, width: int, height: int) -> dict[str, float]:
    """`safflower dataset --ray` (a local Ray with 2 CPUs) against the local run in one process, per plant:
    Ray's start-up (`ray.init`, paid once per run) timed apart from the rendering."""
    import ray

    cfg = DatasetConfig(plants=plants, seed=2, views=1, noise="realistic", width=width, height=height)
    out: dict[str, float] = {"ray_plants": plants}
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate_dataset(Path(tmp) / "local", cfg, workers=1)
        out["local_workers1_s_per_plant"] = (time.perf_counter() - t) / plants
        t = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
        out["ray_init_s"] = time.perf_counter() - t
        try:
            t = time.perf_counter()
            generate_dataset(Path(tmp) / "ray", cfg, workers=2, ray_address="local")
            out["ray_2cpu_s_per_plant"] = (time.perf_counter() - t) / plants
        finally:
            ray.shutdown()
    out["ray_speed_vs_local"] = out["local_workers1_s_per_plant"] / out["ray_2cpu_s_per_plant"]
    out["ray_speed_vs_local_with_init"] = out["local_workers1_s_per_plant"] / (
        out["ray_2cpu_s_per_plant"] + out["ray_init_s"] / plants
    )
    return out


def write_png(path: Path, width: int, height: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plant = generate_plant(PRESETS["potted"], 3)
    capture = PlantCapture(plant, cameras=1, width=width, height=height)
    try:
        target = capture.look_at_target()
        pose = look_at(target + np.array([0.42, -0.27, 0.22]), target)
        cloud = capture.capture(pose[None], noise_config("realistic"), np.random.default_rng(0))
    finally:
        capture.close()
    p, lab = cloud.points, cloud.labels
    fig = plt.figure(figsize=(10, 6.0), dpi=100)
    for k, (title, colours) in enumerate(
        (("RGB", np.clip(p[:, 3:], 0, 1)), ("organ labels", [ORGAN_COLOURS[int(c)] for c in lab]))
    ):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=colours, s=2.0, linewidths=0)
        ax.view_init(elev=15, azim=-35)
        ax.set_title(f"{title} ({len(p)} points)")
        ax.set_box_aspect(np.ptp(p[:, :3], axis=0))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.tick_params(labelsize=6)
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=ORGAN_COLOURS[i], label=n)
        for i, n in enumerate(CLASS_NAMES)
    ]
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.93), ncol=4, frameon=False)
    fig.suptitle(
        "Noisy labelled cloud: potted plant seed 3, one D435-class camera (640x480), 0.55 m, realistic noise"
    )
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.02, top=0.86, wspace=0.05)
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--repeats", type=int, default=10, help="captures per measurement")
    parser.add_argument("--plants", type=int, default=12, help="plants of the end-to-end dataset runs")
    parser.add_argument("--png", type=Path, default=None, help="also write a PNG of one noisy labelled cloud")
    parser.add_argument("--ray-plants", type=int, default=24, help="plants of the Ray comparison (0: skip)")
    parser.add_argument("--workers-plants", type=int, default=48, help="plants of the 1-vs-2 workers run")
    args = parser.parse_args()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    result: dict[str, object] = {
        "width": args.width,
        "height": args.height,
        "cameras": 1,
        "machine": f"{platform.machine()} {os.cpu_count()} cpus",
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "load_average_1min_before": round(os.getloadavg()[0], 2),
    }
    result.update(bench_capture(args.width, args.height, args.repeats))
    result.update(bench_dataset(args.plants, args.width, args.height))
    result.update(bench_workers(args.workers_plants, args.width, args.height))
    if args.ray_plants > 0:
        result.update(bench_ray(args.ray_plants, args.width, args.height))
    result["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    if args.png is not None:
        write_png(args.png, args.width, args.height)
        result["png"] = str(args.png)
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in result.items()}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
