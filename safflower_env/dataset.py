"""Labelled point clouds of procedural plants for segmentation training.

For each plant (its seed derived from the dataset seed, the split and the plant index, so two splits never
share a plant) the generator builds the MuJoCo scene once, then renders `views` randomised views (camera
azimuth, elevation and distance 0.5-1.0 m around the plant, `cameras` cameras fused per view), applies the
stereo depth noise, crops to the plant's box and keeps plant-only points: the same sensing path as the env
(`safflower_env.sensors.capture.capture_cloud`).

Output (`docs/ARCHITECTURE.md`, "Labelled cloud")::

    DIR/meta.json                  class names, per-class point counts, config, seed, clouds per second
    DIR/{train,val,test}/NNNNN.npz points (M, 6) float32 world xyz metres + rgb 0..1, labels (M,) int64,
                                   instance (M,) int64 (head id, -1 = none), picking_points (K, 3)
                                   float32 world metres, axes (K, 3) float32, stages (K,) int64 codes
                                   into `safflower_env.labels.STAGES`, harvestable (K,) bool,
                                   camera_poses (C, 4, 4) float64 camera-to-world (OpenCV),
                                   head_ids (K,) int64, seed () int64 (the plant's seed)
    DIR/{split}/NNNNN.txt          with --txt: `x y z r g b label` per line (rgb 0..1), ShapeNet-style

The K heads are all heads of the plant, visible or not (`instance` tells which are seen). With
`split="all"` the plants are divided 8:1:1 into train/val/test, stratified by their dominant head stage;
all views of a plant go to the same split.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import re
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from perception.cli_common import SPLITS
from perception.frames import look_at
from perception.validate import (
    INCOMPLETE_MARKER,
)
from safflower_env._headless import configure_headless_gl
from safflower_env.dataset_config import (
    _MIXED_CAPTURE_P,
    _SPLIT_SALT,
    CAPTURES,
    SPLIT_CHOICES,
    DatasetConfig,
    _view_rng,
    assign_splits,
    dominant_stage,
    plant_seed,
    sample_view_cameras,
)
from safflower_env.labels import CLASS_NAMES, NUM_CLASSES, STAGES
from safflower_env.plant import generate_plant, sample_surface
from safflower_env.plant.appearance import APPEARANCES
from safflower_env.plant.config import preset_config
from safflower_env.sensors.camera import RendererCache
from safflower_env.sensors.capture import CapturedCloud, PlantCapture
from safflower_env.sensors.noise import noise_config
from safflower_env.sensors.photogrammetry import photogrammetry_artifacts
from safflower_env.sensors.photometric import LIGHTINGS, RESPONSES, apply_response, sample_response

configure_headless_gl()  # before anything imports mujoco (idempotent; the CLI may bypass the package init)

__all__ = [
    "CAPTURES",
    "NPZ_KEYS",
    "SPLITS",
    "SPLIT_CHOICES",
    "DatasetConfig",
    "DatasetSummary",
    "assign_splits",
    "capture_view",
    "dominant_stage",
    "finished_shards",
    "generate_dataset",
    "look_at",
    "plant_seed",
    "sample_view_cameras",
]

log = logging.getLogger(__name__)

NPZ_KEYS: tuple[str, ...] = (
    "points",
    "labels",
    "instance",
    "picking_points",
    "axes",
    "stages",
    "harvestable",
    "camera_poses",
    "head_ids",
    "seed",
    "capture",
)
_KEEP_PLANTS = 64
"""Plants of the split pass kept in memory for rendering (~1-2 MB each); later ones are regenerated."""
_FILE_RE = re.compile(r"^\d{5}\.(npz|txt)$")


@dataclass(frozen=True)
class DatasetSummary:
    """What `generate_dataset` wrote.

    Attributes:
        out: the output directory.
        files: split -> list of written npz paths.
        class_points: split -> per-class point counts (NUM_CLASSES,).
        seconds: wall-clock generation time, seconds.
        clouds_per_second: labelled clouds written per second.
    """

    out: Path
    files: dict[str, list[Path]]
    class_points: dict[str, list[int]]
    seconds: float
    clouds_per_second: float


def _clear_split_dir(path: Path) -> None:
    """Remove earlier NNNNN.npz / NNNNN.txt files of a split (nothing else)."""
    if path.is_dir():
        for f in path.iterdir():
            if f.is_file() and _FILE_RE.match(f.name):
                f.unlink()


def _write_txt(path: Path, points: np.ndarray, labels: np.ndarray) -> None:
    rows = np.column_stack([points.astype(np.float64), labels.astype(np.float64)])
    np.savetxt(path, rows, fmt=["%.5f", "%.5f", "%.5f", "%.4f", "%.4f", "%.4f", "%d"])


@dataclass(frozen=True)
class _PlantJob:
    """Everything one plant's captures need (picklable, for worker processes)."""

    cfg: DatasetConfig
    index: int
    seed: int
    split: str
    first_file: int
    out: Path


def plant_config(cfg: DatasetConfig, seed: int) -> Any:
    """The `PlantConfig` of the dataset plant with generator seed `seed` (preset and appearance applied)."""

    return replace(preset_config(cfg.preset, seed), appearance=APPEARANCES[cfg.appearance])


def _fuse(clouds: list[Any]) -> Any:
    """One `CapturedCloud` from several (points concatenated, camera indices renumbered)."""

    offsets = np.cumsum([0] + [len(c.camera_poses) for c in clouds[:-1]])
    return CapturedCloud(
        points=np.concatenate([c.points for c in clouds]),
        labels=np.concatenate([c.labels for c in clouds]),
        instance=np.concatenate([c.instance for c in clouds]),
        camera_index=np.concatenate([c.camera_index + o for c, o in zip(clouds, offsets)]),
        camera_poses=np.concatenate([c.camera_poses for c in clouds]),
    )


def capture_view(
    capture: Any, kind: str, cfg: DatasetConfig, target: np.ndarray, noise: Any, rng: Any
) -> Any:
    """One cloud of capture `kind` ("single", "fused", "dense" or "surface") of the plant of `capture`."""

    lighting, response = LIGHTINGS[cfg.lighting], RESPONSES[cfg.response]
    if kind == "single":
        positions = sample_view_cameras(
            rng, target, cfg.cameras, cfg.distance_range_m, cfg.elevation_range_rad
        )
        poses = np.stack([look_at(p, target) for p in positions])
        return capture.capture(poses, noise, rng, lighting=lighting, response=response)
    if kind == "surface":
        pts, labels, inst = sample_surface(capture.scene.plants[0], int(rng.integers(15_000, 60_000)), rng)
        pts[:, :3] += np.asarray(capture.scene.plant_positions[0], np.float32)
        pts[:, :3] += rng.normal(0.0, rng.uniform(0.0005, 0.0015), (len(pts), 3)).astype(np.float32)
        if response is not None:
            rgb = (pts[:, 3:6] * 255.0 + 0.5).astype(np.uint8)[:, None, :]
            pts[:, 3:6] = apply_response(rgb, sample_response(response, rng), rng)[:, 0, :] / 255.0
        return CapturedCloud(pts, labels, inst, np.zeros(len(pts), np.int64), np.zeros((0, 4, 4)))
    dense = kind == "dense"
    n = cfg.dense_views if dense else 3
    elev = (np.radians(-10.0), np.radians(70.0)) if dense else cfg.elevation_range_rad
    dist = (0.4, 0.9) if dense else cfg.distance_range_m
    positions = sample_view_cameras(rng, target, n, dist, elev)
    drawn = sample_response(response, rng) if response is not None else None
    view_noise = None if dense else noise
    clouds = [
        capture.capture(look_at(p, target)[None], view_noise, rng, lighting=lighting if i == 0 else None,
                        response=drawn)
        for i, p in enumerate(positions)
    ]  # fmt: skip
    cloud = _fuse(clouds)
    if not dense:
        return cloud
    pts, labels, inst = photogrammetry_artifacts(cloud.points, cloud.labels, cloud.instance, rng)
    return CapturedCloud(pts, labels, inst, np.zeros(len(pts), np.int64), cloud.camera_poses)


_RENDERERS: list[Any] = []
"""This process's sensor renderers, shared by the plants it renders (`_process_renderers`)."""


def _process_renderers() -> Any:
    """One `RendererCache` per process: its GL context outlives each plant (~0.4 s saved per plant); each
    plant's render context is freed after it (`PlantCapture.close`). A fork closes it first
    (`safflower_env._headless`); it re-creates its context on next use."""
    if not _RENDERERS:
        _RENDERERS.append(RendererCache(max_size=2))
    return _RENDERERS[0]


def _render_plant(job: _PlantJob, plant: Any = None) -> tuple[list[Path], np.ndarray, float]:
    """Capture and write one plant's views; returns (paths, class point counts, capture seconds)."""

    cfg = job.cfg
    plant = generate_plant(plant_config(cfg, job.seed), job.seed) if plant is None else plant
    noise = noise_config(cfg.noise)
    rng = _view_rng(cfg.seed, cfg.split, job.index)
    capture = PlantCapture(
        plant,
        cameras=cfg.cameras,
        width=cfg.width,
        height=cfg.height,
        hfov_deg=cfg.hfov_deg,
        crop_margin_m=cfg.crop_margin_m,
        renderer_cache=_process_renderers(),
    )
    paths: list[Path] = []
    counts = np.zeros(NUM_CLASSES, dtype=np.int64)
    seconds = 0.0
    try:
        heads = capture.heads_world()
        target = capture.look_at_target()
        kinds, probs = list(_MIXED_CAPTURE_P), np.array(list(_MIXED_CAPTURE_P.values()))
        for v in range(cfg.views):
            kind = cfg.capture if cfg.capture != "mixed" else kinds[int(rng.choice(len(kinds), p=probs))]
            tc = time.perf_counter()
            cloud = capture_view(capture, kind, cfg, target, noise, rng)
            seconds += time.perf_counter() - tc
            path = job.out / job.split / f"{job.first_file + v:05d}.npz"
            np.savez_compressed(
                path,
                points=cloud.points.astype(np.float32),
                labels=cloud.labels.astype(np.int64),
                instance=cloud.instance.astype(np.int64),
                camera_poses=cloud.camera_poses.astype(np.float64),
                seed=np.int64(job.seed),
                capture=np.array(kind),
                **heads,
            )
            if cfg.txt:
                _write_txt(path.with_suffix(".txt"), cloud.points, cloud.labels)
            paths.append(path)
            counts += np.bincount(cloud.labels, minlength=NUM_CLASSES)[:NUM_CLASSES]
    finally:
        capture.close()
    return paths, counts, seconds


def _render_plant_worker(job: _PlantJob) -> tuple[list[Path], np.ndarray, float]:
    return _render_plant(job)


def _share_render_threads(threads: int) -> None:
    """Cap Mesa's software rasteriser (llvmpipe) at `threads` threads in this process, unless the user set
    `LP_NUM_THREADS`: it starts one thread per core in every process, so N workers would run N x cores
    render threads (as OMP_NUM_THREADS=1 for BLAS in worker pools). Read when the process opens its first
    GL context, so call it before the first render; the pixels do not depend on the thread count. On this
    2-core machine it made no measurable difference: two workers stay slower than one on a 12-plant run
    (`bench/dataset.py`; each worker's start-up and first GL context dominate short runs)."""
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, int(threads))))


RAY_SHARD_PLANTS = 4
"""Plants per Ray task (`generate_dataset(ray_address=...)`)."""
SHARD_DIR = ".shards"
"""Folder (inside the dataset) of the finished Ray shards' records, removed when the dataset is complete."""


def _render_shard(jobs: list[_PlantJob], record: Path) -> list[tuple[list[Path], np.ndarray, float]]:
    """One Ray task: render its plants, then write the shard's record (what makes it resumable)."""
    _share_render_threads(1)  # a one-CPU task
    rows = [_render_plant(job) for job in jobs]
    tmp = record.with_suffix(".tmp")
    tmp.write_text(json.dumps({
        "config": jobs[0].cfg.to_dict(),
        "plants": [job.index for job in jobs],
        "rows": [[[str(p) for p in paths], counts.tolist(), secs] for paths, counts, secs in rows],
    }))  # fmt: skip
    tmp.replace(record)  # atomic: a record exists only for a complete shard
    return rows


def finished_shards(out: Path, cfg: DatasetConfig) -> dict[tuple[int, ...], list]:
    """Records of the shards an earlier Ray run of the same config finished (plant indices -> rows)."""
    done: dict[tuple[int, ...], list] = {}
    for record in sorted((out / SHARD_DIR).glob("*.json")):
        try:
            d = json.loads(record.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        rows = [
            (tuple(Path(p) for p in paths), np.asarray(c, np.int64), float(t)) for paths, c, t in d["rows"]
        ]
        if d.get("config") == json.loads(json.dumps(cfg.to_dict())) and all(
            p.is_file() for paths, _, _ in rows for p in paths
        ):
            done[tuple(d["plants"])] = [(list(paths), c, t) for paths, c, t in rows]
    return done


def ray_shards(
    jobs: list[_PlantJob],
    address: str,
    cpus: int,
    shard_plants: int,
    done: dict[tuple[int, ...], list],
) -> Iterator[tuple[list[Path], np.ndarray, float]]:
    """Each plant's (paths, class counts, seconds), in plant order, rendered by Ray tasks of `shard_plants`
    plants (one CPU each); shards in `done` are not rendered again. A Ray started here is shut down after."""
    import ray  # optional: Ray scale-out only

    if isinstance(shard_plants, bool) or not isinstance(shard_plants, int) or shard_plants < 1:
        raise ValueError(f"shard_plants must be an integer >= 1, got {shard_plants!r}")
    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"num_cpus": cpus} if address == "local" else {"address": address}
        ray.init(**kw, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        records = jobs[0].out / SHARD_DIR if jobs else None
        if records is not None:
            records.mkdir(parents=True, exist_ok=True)
        task = ray.remote(num_cpus=1)(_render_shard)
        shards = [jobs[i : i + shard_plants] for i in range(0, len(jobs), shard_plants)]
        pending = {}
        for k, shard in enumerate(shards):
            key = tuple(job.index for job in shard)
            if key not in done:
                pending[k] = task.remote(shard, records / f"{shard[0].index:06d}.json")
        for k, shard in enumerate(shards):
            key = tuple(job.index for job in shard)
            yield from done[key] if k not in pending else ray.get(pending[k])
    finally:
        if started:
            ray.shutdown()


def generate_dataset(
    out: str | Path,
    config: DatasetConfig | None = None,
    *,
    progress: bool | Callable[[Iterable[Any]], Iterable[Any]] = False,
    workers: int = 1,
    ray_address: str | None = None,
    shard_plants: int = RAY_SHARD_PLANTS,
) -> DatasetSummary:
    """Generate and write a labelled point-cloud dataset (deterministic for a config).

    Args:
        out: output directory (created; earlier NNNNN files of the written splits are removed).
        config: what to generate (default `DatasetConfig()`).
        progress: True for a tqdm progress bar on stderr, or a wrapper `f(iterable) -> iterable`.
        workers: worker processes (1: in this process). Each plant depends only on (config, plant index),
            so the files are identical for any number of workers.
        ray_address: render on Ray instead (`ray_shards`): "local" starts a local Ray with `workers` CPUs,
            "auto" or "HOST:PORT" joins a running cluster. The files are the same as a local run's, and a
            run stopped midway resumes: the shards finished for the same config are kept.
        shard_plants: plants per Ray task.

    Returns:
        `DatasetSummary` of the files written; `out/meta.json` describes them.
    """

    cfg = DatasetConfig() if config is None else config
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 64:
        raise ValueError(f"workers must be an integer in [1, 64], got {workers!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    noise = noise_config(cfg.noise)
    seeds = [plant_seed(cfg.seed, cfg.split, i) for i in range(cfg.plants)]

    split_of, first_pass = _assign_plant_splits(cfg, seeds, workers)
    done_shards = finished_shards(out, cfg) if ray_address is not None else {}
    marker = _start_output(out, cfg, split_of, done_shards)
    jobs = _plant_jobs(cfg, seeds, split_of, out)
    results, pool = _render_jobs(jobs, ray_address, workers, shard_plants, done_shards, first_pass)
    if progress is True:
        results = tqdm(results, total=len(jobs), desc="plants", unit="plant")
    elif callable(progress):
        results = progress(results)

    files: dict[str, list[Path]] = {name: [] for name in SPLITS}
    class_points = {name: np.zeros(NUM_CLASSES, dtype=np.int64) for name in SPLITS}
    plant_seeds: dict[str, list[int]] = {name: [] for name in SPLITS}
    capture_seconds = 0.0
    try:
        for job, (paths, counts, seconds) in zip(jobs, results):
            files[job.split].extend(paths)
            class_points[job.split] += counts
            plant_seeds[job.split].append(job.seed)
            capture_seconds += seconds
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)

    seconds = time.perf_counter() - t0
    n_clouds = sum(len(v) for v in files.values())
    summary = DatasetSummary(
        out=out,
        files={k: v for k, v in files.items() if v},
        class_points={k: v.tolist() for k, v in class_points.items() if files[k]},
        seconds=seconds,
        clouds_per_second=n_clouds / seconds if seconds > 0 else float("inf"),
    )
    _write_meta(out, cfg, noise.to_dict(), summary, plant_seeds, n_clouds / max(capture_seconds, 1e-9))
    shutil.rmtree(out / SHARD_DIR, ignore_errors=True)  # complete: nothing to resume
    marker.unlink(missing_ok=True)
    log.info(
        "wrote %d clouds to %s in %.1f s (%.2f clouds/s)", n_clouds, out, seconds, summary.clouds_per_second
    )
    return summary


def _assign_plant_splits(
    cfg: DatasetConfig, seeds: list[int], workers: int
) -> tuple[list[str], dict[int, Any]]:
    """Each plant's split (stratified by its dominant head stage for split="all": a first generation pass;
    in-process, the first `_KEEP_PLANTS` plants are kept for rendering, the others regenerated from their
    seed). Returns (split per plant, kept plants by index)."""
    first_pass: dict[int, Any] = {}
    if cfg.split == "all":
        strata = np.empty(cfg.plants, dtype=np.int64)
        for i, s in enumerate(seeds):
            plant = generate_plant(plant_config(cfg, s), s)
            strata[i] = dominant_stage(h.stage for h in plant.heads)
            if i < _KEEP_PLANTS and workers == 1:
                first_pass[i] = plant
        split_rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, _SPLIT_SALT["all"], 99]))
        split_of = [SPLITS[c] for c in assign_splits(strata, cfg.split_ratios, split_rng)]
    else:
        split_of = [cfg.split] * cfg.plants
    return split_of, first_pass


def _start_output(out: Path, cfg: DatasetConfig, split_of: list[str], done_shards: dict) -> Path:
    """Mark `out` incomplete (returns the marker), clear the split folders it rewrites (not those of a
    resumed Ray run) and create the ones it writes."""
    marker = out / INCOMPLETE_MARKER  # until meta.json is written: readers refuse the dataset
    marker.write_text(
        "safflower dataset is writing (or was interrupted while writing) this dataset; readers refuse it "
        "until the run completes (rerun it with --force; a --ray run resumes)\n"
    )
    for name in SPLITS if cfg.split == "all" else (cfg.split,):  # "all" replaces the whole dataset
        if not done_shards:  # a resumed Ray run keeps its finished shards' files
            _clear_split_dir(out / name)
    for name in sorted(set(split_of)):
        (out / name).mkdir(parents=True, exist_ok=True)
    return marker


def _plant_jobs(cfg: DatasetConfig, seeds: list[int], split_of: list[str], out: Path) -> list[_PlantJob]:
    """One job per plant; its clouds numbered on from the earlier plants' of its split."""
    rank = {name: 0 for name in SPLITS}
    jobs = []
    for i in range(cfg.plants):
        jobs.append(_PlantJob(cfg, i, seeds[i], split_of[i], rank[split_of[i]] * cfg.views, out))
        rank[split_of[i]] += 1
    return jobs


def _render_jobs(
    jobs: list[_PlantJob],
    ray_address: str | None,
    workers: int,
    shard_plants: int,
    done_shards: dict,
    first_pass: dict[int, Any],
) -> tuple[Iterable[tuple[list[Path], np.ndarray, float]], ProcessPoolExecutor | None]:
    """The jobs' results (files, class point counts, capture seconds) in job order, rendered on Ray, in this
    process or in `workers` spawned processes; and the process pool to shut down (None without one)."""
    if ray_address is not None:
        results: Iterable[tuple[list[Path], np.ndarray, float]] = ray_shards(
            jobs, ray_address, workers, shard_plants, done_shards
        )
        pool = None
    elif workers == 1:
        results = (_render_plant(job, first_pass.pop(job.index, None)) for job in jobs)
        pool = None
    else:
        # spawn: every worker opens its own OpenGL (EGL) context; forked GL state is not safe.
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_share_render_threads,
            initargs=((os.cpu_count() or workers) // workers,),
        )
        results = pool.map(_render_plant_worker, jobs)
    return results, pool


def _write_meta(
    out: Path,
    cfg: DatasetConfig,
    noise: dict[str, Any],
    summary: DatasetSummary,
    plant_seeds: dict[str, list[int]],
    capture_clouds_per_second: float,
) -> None:
    """Write (or, for a single split into an existing dataset, update) `out/meta.json`."""
    meta_path = out / "meta.json"
    meta: dict[str, Any] = {}
    if cfg.split != "all" and meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError:
            meta = {}
    splits = meta.get("splits", {}) if isinstance(meta.get("splits"), dict) else {}
    for name in SPLITS:
        if name in summary.files:
            splits[name] = {
                "clouds": len(summary.files[name]),
                "files": [p.name for p in summary.files[name]],
                "class_points": dict(zip(CLASS_NAMES, summary.class_points[name])),
                "plant_seeds": plant_seeds[name],
                "config": cfg.to_dict(),
            }
        elif cfg.split == "all":
            splits.pop(name, None)
    total = np.zeros(NUM_CLASSES, dtype=np.int64)
    for entry in splits.values():
        total += np.array([entry["class_points"][c] for c in CLASS_NAMES], dtype=np.int64)
    meta.update(
        {
            "format": "SafflowerPick labelled clouds v1 (docs/ARCHITECTURE.md, 'Labelled cloud')",
            "class_names": list(CLASS_NAMES),
            "stages": list(STAGES),
            "npz_keys": list(NPZ_KEYS),
            "class_points": dict(zip(CLASS_NAMES, total.tolist())),
            "seed": cfg.seed,
            "config": cfg.to_dict(),
            "noise": noise,
            "splits": splits,
            "seconds": round(summary.seconds, 3),
            "clouds_per_second": round(summary.clouds_per_second, 3),
            "capture_clouds_per_second": round(capture_clouds_per_second, 3),
        }
    )
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
