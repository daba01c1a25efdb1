"""Benchmark of the procedural plant generator: prints JSON with ms per plant, faces and heads per preset.

Usage: .venv/bin/python bench/plant_gen.py [--plants 30]   (one thread; the goal is <= 100 ms per plant)

Reports wall-clock and process CPU milliseconds: on a shared, loaded machine the wall time is inflated by
waiting for a core, the CPU time is what one plant costs. `load_avg_1min` says how busy the machine was.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from safflower_env.plant import PRESETS, generate_plant  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, default=30, help="plants per preset (seeds 0..N-1)")
    args = parser.parse_args()
    generate_plant(rng=0)  # warm-up (imports, caches)
    report: dict[str, object] = {"goal_ms": 100.0, "plants": args.plants}
    for name, cfg in PRESETS.items():
        ms, cpu, faces, heads, colliders = [], [], [], [], []
        for seed in range(args.plants):
            t0, c0 = time.perf_counter(), time.process_time()
            p = generate_plant(cfg, seed)
            ms.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
            faces.append(len(p.faces))
            heads.append(len(p.heads))
            colliders.append(len(p.colliders))
        report[name] = {
            "median_ms": round(float(np.median(ms)), 2),
            "p90_ms": round(float(np.percentile(ms, 90)), 2),
            "max_ms": round(float(np.max(ms)), 2),
            "cpu_median_ms": round(float(np.median(cpu)), 2),
            "cpu_p90_ms": round(float(np.percentile(cpu, 90)), 2),
            "faces_median": int(np.median(faces)),
            "faces_max": int(np.max(faces)),
            "heads_mean": round(float(np.mean(heads)), 2),
            "heads_min": int(np.min(heads)),
            "heads_max": int(np.max(heads)),
            "colliders_max": int(np.max(colliders)),
        }
    report["ok"] = all(report[n]["cpu_p90_ms"] <= 100.0 for n in PRESETS)
    report["load_avg_1min"] = round(os.getloadavg()[0], 2)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
