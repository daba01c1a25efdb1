"""Vector envs measured: Gymnasium's `AsyncVectorEnv` (spawned workers, each with its own EGL context) and
SB3's `SubprocVecEnv` with 1, 2 and 4 workers, in the state and point-cloud modes; prints one JSON object.

    .venv/bin/python bench/vector_env.py [--seconds 8] [--json docs/results/bench_vector_env.json]

Figures: env steps per second summed over the workers (random actions, oracle targets, warm banks: the
first episodes of every worker run before the clock starts), median of `--rounds` timed windows, with the
single-process env in the same run for the ratio. This machine has 2 cores: more workers than cores
cannot scale, and the point-cloud mode renders on the CPU (EGL through Mesa's software rasteriser).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import safflower_env  # noqa: E402,F401  (registers the envs, headless GL)

MODES = {
    "state": {"obs_mode": "state", "target_source": "oracle"},
    "pointcloud": {"obs_mode": "pointcloud", "target_source": "oracle", "pointcloud_points": 512},
}


def make_fn(kwargs: dict):
    def make() -> gym.Env:
        return gym.make("SafflowerPick-v0", **kwargs)

    return make


def _rate(step, n_envs: int, seconds: float, rounds: int, act) -> float:
    rates = []
    for _ in range(rounds):
        t, n = time.perf_counter(), 0
        while time.perf_counter() - t < seconds / rounds:
            step(act())
            n += n_envs
        rates.append(n / (time.perf_counter() - t))
    return statistics.median(rates)


def bench(mode: str, kind: str, n_envs: int, seconds: float, rounds: int) -> float:
    kwargs = MODES[mode]
    rng = np.random.default_rng(0)
    if kind == "single":
        env = make_fn(kwargs)()
        env.reset(seed=0)

        def step(a):
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()

        for _ in range(150):  # warm: the bank's first plants built and rendered
            step(rng.uniform(-1, 1, 3).astype(np.float32))
        rate = _rate(step, 1, seconds, rounds, lambda: rng.uniform(-1, 1, 3).astype(np.float32))
        env.close()
        return rate
    if kind == "async":
        envs = gym.vector.AsyncVectorEnv([make_fn(kwargs)] * n_envs, context="spawn")
    else:
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        envs = make_vec_env("SafflowerPick-v0", n_envs=n_envs, env_kwargs=kwargs, vec_env_cls=SubprocVecEnv,
                            vec_env_kwargs={"start_method": "spawn"})  # fmt: skip
    envs.reset(seed=0) if kind == "async" else envs.reset()

    def act():
        return rng.uniform(-1, 1, (n_envs, 3)).astype(np.float32)

    for _ in range(150):
        envs.step(act())
    rate = _rate(envs.step, n_envs, seconds, rounds, act)
    envs.close()
    return rate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="timed seconds per configuration")
    parser.add_argument("--rounds", type=int, default=4, help="timed windows per configuration (median)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    out: dict[str, object] = {
        "machine": f"{platform.machine()} {os.cpu_count()} cpus",
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "seconds": args.seconds,
        "rounds": args.rounds,
        "load_average_1min_before": round(os.getloadavg()[0], 2),
    }
    for mode in MODES:
        single = bench(mode, "single", 1, args.seconds, args.rounds)
        out[f"{mode}_single_steps_per_s"] = round(single, 1)
        for kind in ("async", "subproc"):
            for n in args.workers:
                rate = bench(mode, kind, n, args.seconds, args.rounds)
                out[f"{mode}_{kind}_{n}_steps_per_s"] = round(rate, 1)
                out[f"{mode}_{kind}_{n}_vs_single"] = round(rate / single, 3)
    out["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(out, indent=2)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
