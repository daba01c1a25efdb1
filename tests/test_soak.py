"""Soak and fault tests of `SafflowerPick-v0`: memory stays flat, values finite, no warning, no hang.

Full size (`make test-slow`): 10^6 state steps, 500 perception resets, 500 point-cloud resets with a bank
of 12, and sync / async fork / async spawn vector envs. `SAFFLOWER_SOAK_SCALE=0.02` (a factor in (0, 1])
runs a scaled-down version; every figure is printed (`pytest -s`).
"""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: registers the env and selects headless EGL before mujoco loads)

# isort: split
import os
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest

SCALE = float(os.environ.get("SAFFLOWER_SOAK_SCALE", "1"))
MAX_RSS_GROWTH = 0.02
"""Largest allowed RSS growth from the end of the warm-up to the end of the run (2 %)."""
CALL_TIMEOUT_S = 120.0
"""Longest a vector-env worker may take for one reset or step before the test fails (a hang)."""

pytestmark = pytest.mark.slow


def _count(full: int) -> int:
    return max(2, int(round(full * SCALE)))


def _rss_mib(pid: int | str = "self") -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _check_growth(label: str, base: float, end: float, seconds: float, n: int) -> None:
    growth = (end - base) / base
    print(f"{label}: {n} iterations in {seconds:.1f} s, RSS {base:.1f} -> {end:.1f} MiB ({growth:+.2%})")
    assert growth <= MAX_RSS_GROWTH, f"{label}: RSS grew {growth:.2%} ({base:.1f} -> {end:.1f} MiB)"


def _finite(obs) -> bool:
    if isinstance(obs, dict):
        return all(_finite(v) for v in obs.values())
    return bool(np.isfinite(obs).all())


def _perception_weights() -> str | None:
    from safflower_env.env import shipped_weights_path

    return None if os.path.exists(shipped_weights_path()) else "ground_truth"


@pytest.fixture
def no_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    # Gymnasium's own note on making a v0 id while a v1 is registered is not a warning of the env's.
    assert [str(w.message) for w in caught if "is out of date" not in str(w.message)] == []


def test_state_mode_steps(no_warnings):
    env = gym.make("SafflowerPick-v0", target_source="oracle")
    env.unwrapped.warm_bank()
    n = _count(1_000_000)
    warm = max(1, n // 10)
    env.reset(seed=0)
    env.action_space.seed(0)
    t0, base = time.perf_counter(), 0.0
    for i in range(n):
        if i == warm:
            base = _rss_mib()
        obs, reward, term, trunc, _ = env.step(env.action_space.sample())
        assert np.isfinite(reward) and _finite(obs)
        if term or trunc:
            env.reset()
    _check_growth("state steps", base, _rss_mib(), time.perf_counter() - t0, n)
    env.close()


def _reset_soak(label: str, n_full: int, steps: int, **kwargs) -> None:
    env = gym.make("SafflowerPick-v0", plant_bank_size=12, **kwargs)
    bank = env.unwrapped.config.plant_bank_size

    def episode(seed: int, options: dict | None = None) -> None:
        obs, info = env.reset(seed=seed, options=options)
        assert _finite(obs) and np.isfinite(info["perception_error"])
        for _ in range(steps):
            obs, reward, *_ = env.step(env.action_space.sample())
            assert np.isfinite(reward) and _finite(obs)

    for i in range(2 * bank):  # warm-up: every bank scene built, rendered and its renderer churned
        episode(i, {"bank_index": i % bank})
    n = max(_count(n_full), bank)
    t0, base = time.perf_counter(), _rss_mib()
    for i in range(n):
        episode(1000 + i)
    _check_growth(label, base, _rss_mib(), time.perf_counter() - t0, n)
    env.close()


def test_perception_resets(no_warnings):
    _reset_soak("perception resets", 500, 0, target_source="perception", weights=_perception_weights())


def test_pointcloud_resets_with_a_bank_of_12(no_warnings):
    _reset_soak("point-cloud resets", 500, 5, obs_mode="pointcloud", target_source="oracle")


def _make_worker() -> gym.Env:
    """A perception env with its bank built and rendered (so the soak measures the steady state)."""
    env = gym.make("SafflowerPick-v0", target_source="perception", weights="ground_truth", plant_bank_size=2)
    for i in range(2):
        env.reset(seed=i, options={"bank_index": i})
    return env


@pytest.mark.parametrize("kind", ["sync", "fork", "spawn"])
def test_vector_envs(kind, no_warnings):
    parent = _make_worker()
    parent.reset(seed=0)  # the parent has rendered before the workers start (the fork deadlock's trigger)
    fns = [_make_worker] * 2
    if kind == "sync":
        envs = gym.vector.SyncVectorEnv(fns)
        pids = [os.getpid()]
    else:
        envs = gym.vector.AsyncVectorEnv(fns, context=kind)
        pids = [p.pid for p in envs.processes]
    n = max(_count(20_000), 400)
    warm = max(200, n // 10)  # two time-limited episodes per worker

    def reset(seed=None):
        if kind == "sync":
            return envs.reset(seed=seed)
        envs.reset_async(seed=seed)
        return envs.reset_wait(timeout=CALL_TIMEOUT_S)

    def step(actions):
        if kind == "sync":
            return envs.step(actions)
        envs.step_async(actions)
        return envs.step_wait(timeout=CALL_TIMEOUT_S)

    reset(seed=0)
    envs.action_space.seed(0)
    t0, base = time.perf_counter(), []
    for i in range(n):
        if i == warm:
            base = [_rss_mib(p) for p in pids]
        obs, reward, *_ = step(envs.action_space.sample())
        assert np.isfinite(reward).all() and _finite(obs)
    seconds = time.perf_counter() - t0
    for p, b in zip(pids, base):
        _check_growth(f"{kind} vector env, process {p}", b, _rss_mib(p), seconds, n)
    envs.close()
    parent.close()
