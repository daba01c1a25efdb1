"""Benchmark the segmentation networks on this machine; prints JSON.

Per model (cpu profile unless ``--profile paper``) and per grouping backend, in the same run:
- ``inference_ms_{median,min}``: latency of one cloud (B=1, 1024 points, eval mode, no grad);
- ``train_clouds_per_s`` (median step) / ``_best`` (fastest step): training throughput (forward + backward +
  Adam step, batch 8 x 1024);
plus ``speedup_fast_vs_torch`` / ``speedup_fast_vs_reference`` (inference), and the whole-cloud
``Segmenter.predict`` latency for M = 1024 and 20 000 points (PointSafNet: sampling + network + propagation),
and PointSafNet's forward pass as the eval network, with its norms folded, and as `Segmenter` runs it
(``inference_forms``).
Backends run round-robin within each round so that load from other processes affects them alike; on a shared
machine the ``min`` figures are the better estimate of the uncontended cost.

Backends: ``fast`` (fpsample + cKDTree, the CPU default), ``torch`` (plain torch with topk, the GPU path) and
``reference`` (the yanx27 PointNet++ formulation: sort-based ball query). Random weights: timing only.

    .venv/bin/python bench/perception_speed.py [--models pointsafnet ...] [--threads 2] [--repeats 10]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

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


def _interleaved(fns: dict, repeats: int, warmup: int) -> dict[str, list[float]]:
    """Run each callable once per round, round-robin, so that load from other processes hits all alike."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return times


def _with_backend(backend: str, fn):
    def run() -> None:
        with grouping_backend(backend):
            fn()

    return run


def bench_model(name: str, profile: str, repeats: int, train_steps: int, rng: np.random.Generator) -> dict:
    torch.manual_seed(0)
    model = build_model(name, profile=profile)
    x1, _ = _batch(rng, 1, 1024)
    x8, y8 = _batch(rng, 8, 1024)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)

    def infer() -> None:
        with torch.inference_mode():
            model(x1)

    def step() -> None:
        loss = torch.nn.functional.cross_entropy(model(x8).reshape(-1, 4), y8.reshape(-1))
        opt.zero_grad()
        loss.backward()
        opt.step()

    model.eval()
    inf = _interleaved({b: _with_backend(b, infer) for b in BACKENDS}, repeats, warmup=2)
    model.train()
    tr = _interleaved({b: _with_backend(b, step) for b in BACKENDS}, train_steps, warmup=1)
    out: dict = {"params": count_parameters(model)}
    for b in BACKENDS:
        out[b] = {
            "inference_ms_median": 1000 * statistics.median(inf[b]),
            "inference_ms_min": 1000 * min(inf[b]),
            "train_step_s_median": statistics.median(tr[b]),
            "train_clouds_per_s": 8 / statistics.median(tr[b]),
            "train_clouds_per_s_best": 8 / min(tr[b]),
        }
    for ref in ("torch", "reference"):
        out[f"speedup_fast_vs_{ref}"] = {
            stat: out[ref][f"inference_ms_{stat}"] / out["fast"][f"inference_ms_{stat}"]
            for stat in ("median", "min")
        }
    return out


def bench_segmenter(repeats: int, rng: np.random.Generator) -> dict:
    torch.manual_seed(0)
    seg = Segmenter(build_model("pointsafnet"), {"name": "pointsafnet", "num_points": 1024})
    out: dict = {"model": "pointsafnet", "num_points": 1024}
    for m in (1024, 20000):
        cloud, _ = synthetic_cloud(rng, m)
        t = _interleaved({"p": lambda c=cloud: seg.predict(c, np.random.default_rng(0))}, repeats, warmup=2)[
            "p"
        ]
        out[f"predict_ms_m{m}"] = {"median": 1000 * statistics.median(t), "min": 1000 * min(t)}
    out["inference_forms"] = bench_inference_forms(seg, repeats, rng)
    return out


def bench_inference_forms(seg: Segmenter, repeats: int, rng: np.random.Generator) -> dict:
    """PointSafNet's forward pass (B=1, 1024 points, inference mode) in its forms, interleaved: the eval-mode
    network, its BatchNorms folded only, what `Segmenter` runs (`fuse_batchnorm`: the norms and depthwise
    steps folded, the SA / FP inference forms, linear layers on torch's oneDNN kernel), and that with the
    default (MKL) matrix product instead of oneDNN; ms, and the speed-ups over the eval network."""
    import copy

    import perception.models.blocks as blocks

    norms_only = copy.deepcopy(seg.model).eval()
    blocks._fold_norms(norms_only)
    x, _ = _batch(rng, 1, 1024)
    forms = {
        "eval": seg.model,
        "norms_folded": norms_only,
        "inference_model": seg.inference_model,
        "inference_model_mkl": seg.inference_model,
    }
    onednn = blocks._ONEDNN_LINEAR

    def run(name: str, model: torch.nn.Module) -> None:
        blocks._ONEDNN_LINEAR = None if name == "inference_model_mkl" else onednn
        try:
            with torch.inference_mode():
                model(x)
        finally:
            blocks._ONEDNN_LINEAR = onednn

    t = _interleaved({k: (lambda k=k, m=m: run(k, m)) for k, m in forms.items()}, 3 * repeats, warmup=3)
    out: dict = {k: {"median": 1000 * statistics.median(v), "min": 1000 * min(v)} for k, v in t.items()}
    for k in ("norms_folded", "inference_model", "inference_model_mkl"):
        out[f"speedup_{k}_vs_eval"] = {s: out["eval"][s] / out[k][s] for s in ("median", "min")}
    return out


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
