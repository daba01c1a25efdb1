"""Benchmark the segmentation networks on this machine; prints JSON.

Per model (cpu profile unless ``--profile paper``) and per grouping backend, in the same run:
- ``inference_ms``: median latency of one cloud (B=1, 1024 points, eval mode, no grad);
- ``train_clouds_per_s``: training throughput (forward + backward + Adam step, batch 8 x 1024);
plus ``speedup_fast_vs_torch`` / ``speedup_fast_vs_reference`` (inference), and the whole-cloud
``Segmenter.predict`` latency for M = 20 000 points (PointSafNet, sampling + network + label propagation).

Backends: ``fast`` (fpsample + cKDTree, the CPU default), ``torch`` (plain torch with topk, the GPU path) and
``reference`` (the yanx27 PointNet++ formulation: sort-based ball query). Random weights: timing only.

    .venv/bin/python bench/perception.py [--models pointsafnet ...] [--threads 2] [--repeats 10]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

# This file shares the `perception` package's name: drop its folder from sys.path so imports find the package.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

import numpy as np  # noqa: E402
import torch  # noqa: E402

from perception.data import normalize_points, synthetic_cloud  # noqa: E402
from perception.models import MODEL_NAMES, build_model, count_parameters  # noqa: E402
from perception.models.grouping import grouping_backend  # noqa: E402
from perception.segment import Segmenter  # noqa: E402

BACKENDS = ("fast", "torch", "reference")


def _batch(rng: np.random.Generator, b: int, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    xs, ys = zip(*(synthetic_cloud(rng, n) for _ in range(b)))
    return torch.from_numpy(normalize_points(np.stack(xs))), torch.from_numpy(np.stack(ys))


def _median_s(fn, repeats: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def bench_model(name: str, profile: str, repeats: int, train_steps: int, rng: np.random.Generator) -> dict:
    torch.manual_seed(0)
    model = build_model(name, profile=profile)
    x1, _ = _batch(rng, 1, 1024)
    x8, y8 = _batch(rng, 8, 1024)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    out: dict = {"params": count_parameters(model)}
    for backend in BACKENDS:
        with grouping_backend(backend):
            model.eval()
            with torch.inference_mode():
                inf = _median_s(lambda: model(x1), repeats)
            model.train()

            def step() -> None:
                loss = torch.nn.functional.cross_entropy(model(x8).reshape(-1, 4), y8.reshape(-1))
                opt.zero_grad()
                loss.backward()
                opt.step()

            tr = _median_s(step, train_steps, warmup=1)
        out[backend] = {"inference_ms": 1000 * inf, "train_step_s": tr, "train_clouds_per_s": 8 / tr}
    out["speedup_fast_vs_torch"] = out["torch"]["inference_ms"] / out["fast"]["inference_ms"]
    out["speedup_fast_vs_reference"] = out["reference"]["inference_ms"] / out["fast"]["inference_ms"]
    return out


def bench_segmenter(repeats: int, rng: np.random.Generator) -> dict:
    torch.manual_seed(0)
    model = build_model("pointsafnet")
    seg = Segmenter(model, {"name": "pointsafnet", "num_points": 1024})
    cloud, _ = synthetic_cloud(rng, 20000)
    t = _median_s(lambda: seg.predict(cloud, np.random.default_rng(0)), repeats)
    return {"model": "pointsafnet", "m_points": 20000, "num_points": 1024, "predict_ms": 1000 * t}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=list(MODEL_NAMES), choices=MODEL_NAMES)
    parser.add_argument("--profile", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--repeats", type=int, default=10, help="timed inference repeats (median)")
    parser.add_argument("--train-steps", type=int, default=3, help="timed training steps (median)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    result = {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
        },  # fmt: skip
        "profile": args.profile,
        "batch": {"inference": [1, 1024], "train": [8, 1024]},
        "models": {
            name: bench_model(name, args.profile, args.repeats, args.train_steps, rng) for name in args.models
        },
        "segmenter": bench_segmenter(args.repeats, rng),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
