"""Where a SafflowerPick-v1 / -v2 step's time goes (`--controller ik`: v1; `site`: v1 with
`controller="site"`, which is `SafflowerPick-v2`'s config): the scripted picker's recorded episodes replayed
with the step's parts timed one by one (controller, `mj_step`, the sensing pass, the contact count, the state,
the task's reward and info), what the `gym.make` wrappers add, for SafflowerPick and for Pusher-v5, and the
reset's median cost in a loop of resets and right after an episode's steps (`reset_us_median`).

    python bench/step_parts.py [--controller ik|site ...] [--passes 7] [--episodes 16] [--json OUT]

The timed step makes the same calls as `SafflowerPickEnv.step` in the same order (a measurement only; its
observations and rewards are checked equal to the real step's). Each part is the minimum over `--passes`
passes (the controllers' envs interleaved pass by pass) of its mean per step, microseconds; `unwrapped` is
the timed step as a whole (its own minimum, not the sum of the parts'). The wrappers' cost is the median over
the passes of the wrapped minus the unwrapped step, each episode replayed both ways in turn. Pusher-v5
replays 100-step episodes of presampled random actions. Timings vary with the machine's load: compare within
one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import safflower_env  # noqa: E402,F401  (registers the env, headless GL before mujoco loads)

# isort: split
import gymnasium as gym
import mujoco

from bench.env_step import pusher_episodes, record_scripted
from safflower_env.registration import ENV_ID_V1
from safflower_env.tasks.reach import NO_CONTACTS

PARTS = ("control", "mj_step", "sense", "contacts", "state", "reward_info", "unwrapped")


def _timed_step(env: Any, action: np.ndarray, acc: dict[str, int]) -> tuple[np.ndarray, float]:
    """`SafflowerPickEnv.step` (state mode, no wind, no after-physics hook) with each part timed into `acc`
    (nanoseconds); returns (state, reward)."""
    ns = time.perf_counter_ns
    t0 = ns()
    entry = env._entry
    env._control(entry, action)
    t1 = ns()
    m, d = entry.model, entry.data
    mujoco.mj_step(m, d, entry.frame_skip)
    env._steps += 1
    bad = env._bad_warn_v
    unstable = bool(bad[0] or bad[1] or bad[2]) and env._recover(entry)
    t2 = ns()
    if env._sense is not None:
        env._sense(m, d)
    t3 = ns()
    contacts = env._contacts(entry) if d.ncon else NO_CONTACTS.copy()
    t4 = ns()
    state, dist, true_dist = env._observer.read()
    t5 = ns()
    reward, _, _ = env.task.evaluate(dist, true_dist, contacts, unstable)
    t6 = ns()
    for k, a, b in zip(PARTS, (t0, t1, t2, t3, t4, t5, t0), (t1, t2, t3, t4, t5, t6, t6)):
        acc[k] += b - a
    return state, reward


def _wrapper_us(env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]]) -> tuple[float, float]:
    """Mean microseconds per step of `env.step` and of `env.unwrapped.step`, interleaved episode by episode
    over the replayed episodes (the same episode both ways, so that both see the same load)."""
    busy = [0, 0]
    n = 0
    for seed, actions in episodes:
        for i, step in enumerate((env.step, env.unwrapped.step)):
            env.reset(seed=seed)
            t0 = time.perf_counter_ns()
            for a in actions:
                step(a)
            busy[i] += time.perf_counter_ns() - t0
        n += len(actions)
    return busy[0] / n / 1e3, busy[1] / n / 1e3


def _saff(controller: str, n_episodes: int) -> tuple[gym.Env, list[tuple[int, list[np.ndarray]]]]:
    """A v1 env with `controller`, its bank built, its own scripted episodes; the timed step checked equal
    to the real one (observations and rewards) on four of them."""
    env = gym.make(ENV_ID_V1, target_source="oracle", plant_bank_size=4, controller=controller)
    env.reset(seed=0)
    u = env.unwrapped
    u.warm_bank()
    episodes = record_scripted(env, n_episodes)
    for seed, actions in episodes[:4]:
        env.reset(seed=seed)
        real = [env.step(a)[:2] for a in actions]
        env.reset(seed=seed)
        acc = dict.fromkeys(PARTS, 0)
        timed = [_timed_step(u, a, acc) for a in actions]
        assert all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(real, timed)), "step drifted"
    return env, episodes


def _reset_us(env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]]) -> tuple[float, float]:
    """Median microseconds of `env.reset(seed)` in a loop of resets alone, and right after each replayed
    episode's steps (what a training run pays: the reset on the caches the steps left)."""
    alone, after = [], []
    for seed, actions in episodes:
        env.reset(seed=seed)
        t0 = time.perf_counter_ns()
        env.reset(seed=seed)
        alone.append(time.perf_counter_ns() - t0)
        for a in actions:
            env.step(a)
        t0 = time.perf_counter_ns()
        env.reset(seed=seed)
        after.append(time.perf_counter_ns() - t0)
    return float(np.median(alone)) / 1e3, float(np.median(after)) / 1e3


def step_parts(controllers: list[str], passes: int, n_episodes: int) -> dict[str, object]:
    """Per-part minima (over `passes` passes, the envs interleaved pass by pass) for each controller, and the
    wrappers' median cost per step for them and for Pusher-v5."""
    envs = {c: _saff(c, n_episodes) for c in controllers}
    pusher = gym.make("Pusher-v5")
    pusher.reset(seed=0)
    p_eps = pusher_episodes(pusher, 8)
    best = {c: dict.fromkeys(PARTS, float("inf")) for c in controllers}
    wrap: dict[str, list[tuple[float, float]]] = {k: [] for k in [*controllers, "pusher_v5"]}
    resets: dict[str, list[tuple[float, float]]] = {k: [] for k in [*controllers, "pusher_v5"]}
    for _ in range(passes):
        for c, (env, episodes) in envs.items():
            acc = dict.fromkeys(PARTS, 0)
            for seed, actions in episodes:
                env.reset(seed=seed)
                for a in actions:
                    _timed_step(env.unwrapped, a, acc)
            n = sum(len(a) for _, a in episodes)
            for k in PARTS:
                best[c][k] = min(best[c][k], acc[k] / n / 1e3)
            wrap[c].append(_wrapper_us(env, episodes))
            resets[c].append(_reset_us(env, episodes))
        wrap["pusher_v5"].append(_wrapper_us(pusher, p_eps))
        resets["pusher_v5"].append(_reset_us(pusher, p_eps))
    for env, _ in envs.values():
        env.close()
    pusher.close()
    out: dict[str, object] = {"env": ENV_ID_V1, "passes": passes}
    for c in controllers:
        out[c] = {
            "steps_per_pass": sum(len(a) for _, a in envs[c][1]),
            "parts_us_min": {k: round(v, 2) for k, v in best[c].items()},
        }
    out["wrapped_and_unwrapped_step_us_median"] = {
        k: [round(float(np.median([v[i] for v in vals])), 2) for i in (0, 1)] for k, vals in wrap.items()
    }
    out["wrappers_us_median"] = {
        k: round(float(np.median([w - u for w, u in vals])), 2) for k, vals in wrap.items()
    }
    out["reset_us_median"] = {
        k: {"alone": round(float(np.median([a for a, _ in v])), 1), "after_an_episode": round(
            float(np.median([b for _, b in v])), 1)} for k, v in resets.items()
    }  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--controller", choices=("ik", "site"), action="append", help="default: both")
    parser.add_argument("--passes", type=int, default=7)
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--json", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--force", action="store_true", help="replace an existing --json")
    args = parser.parse_args(argv)
    if args.json is not None and args.json.exists() and not args.force:
        parser.error(f"--json {args.json} exists; pass --force to replace it")
    result = step_parts(args.controller or ["ik", "site"], args.passes, args.episodes)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
