"""`perception_cache=K`: K perceptions per bank scene, each from its own noise draw, computed once and drawn
by the episode's generator; deterministic per seed (also on a used env); the target is what a fresh
perception with that draw gives."""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: registers the env and selects headless EGL before mujoco loads)

# isort: split
import gymnasium as gym
import numpy as np
import pytest

from safflower_env.bank import perception_cache_rng, plant_config
from safflower_env.env_config import EnvConfig
from safflower_env.tasks.perception_target import choose_target


def make(**kwargs):
    kw = dict(target_source="perception", weights="ground_truth", noise="realistic", plant_bank_size=2)
    return gym.make("SafflowerPick-v1", **{**kw, **kwargs})


def _episode(env, seed: int) -> tuple:
    _, info = env.reset(seed=seed)
    u = env.unwrapped
    return info["bank_index"], u.task.perception_draw, tuple(u.task.target.tolist()), info["head"]


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        (dict(perception_cache=-1), "perception_cache"),
        (dict(perception_cache=257), "perception_cache"),
        (dict(perception_cache=1.5), "perception_cache"),
        (dict(perception_cache=True), "perception_cache"),
        (dict(perception_cache=2, target_source="oracle"), "target_source='perception'"),
    ],
)
def test_bad_cache_sizes_raise_naming_the_field(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        EnvConfig(**kwargs)


def test_default_is_fresh_sensing_every_reset():
    assert EnvConfig().perception_cache == 0
    env = make(plant_bank_size=1)
    try:
        clouds = []
        for seed in (0, 1):
            _, info = env.reset(seed=seed)
            assert env.unwrapped.task.perception_draw is None
            assert "cloud" in info["reset_time_s"]  # sensed again
            clouds.append(env.unwrapped.last_perception.points.copy())
        assert not env.unwrapped.bank_entry(0).perceptions
        assert clouds[0].shape != clouds[1].shape or not np.array_equal(*clouds)  # a new noise draw
    finally:
        env.close()


def test_same_seed_same_draw_and_target_on_fresh_and_used_envs():
    seeds = list(range(10))
    a, b = make(perception_cache=3), make(perception_cache=3)
    try:
        first = [_episode(a, s) for s in seeds]
        for s in (99, 42, 7):  # b is used first, with other seeds, and visits the seeds backwards
            _episode(b, s)
        second = [_episode(b, s) for s in reversed(seeds)][::-1]
        assert first == second
        assert [_episode(a, s) for s in seeds] == first  # and a again, now every slot cached
    finally:
        a.close()
        b.close()


def test_k_distinct_draws_occur_and_are_computed_once_per_scene():
    k = 3
    env = make(perception_cache=k)
    try:
        draws: dict[int, set[int]] = {0: set(), 1: set()}
        seen_ids: dict[tuple[int, int], int] = {}
        for seed in range(24):
            _, info = env.reset(seed=seed)
            u = env.unwrapped
            scene, slot = info["bank_index"], u.task.perception_draw
            draws[scene].add(slot)
            key = (scene, slot)
            if key in seen_ids:  # a cache hit: the very perception of the first draw, no sensing or network
                assert id(u.last_perception) == seen_ids[key]
                assert "perception_cache" in info["reset_time_s"] and "cloud" not in info["reset_time_s"]
            else:
                seen_ids[key] = id(u.last_perception)
                assert "cloud" in info["reset_time_s"]
        assert draws == {0: set(range(k)), 1: set(range(k))}
        for scene in (0, 1):
            cache = env.unwrapped.bank_entry(scene).perceptions
            assert sorted(cache) == list(range(k))
            clouds = [cache[i][0].points for i in range(k)]
            for i in range(k):  # K distinct noise draws: K distinct clouds of the plant
                for j in range(i + 1, k):
                    assert clouds[i].shape != clouds[j].shape or not np.array_equal(clouds[i], clouds[j])
        # Per scene: slot 0 of scene 0 is not slot 0 of scene 1 (another plant, another draw).
        p0, p1 = (env.unwrapped.bank_entry(s).perceptions[0][0] for s in (0, 1))
        assert p0.points.shape != p1.points.shape or not np.array_equal(p0.points, p1.points)
    finally:
        env.close()


@pytest.mark.parametrize("weights", ["ground_truth", None])  # None: the shipped PointSafNet
def test_the_cached_target_is_what_a_fresh_perception_with_that_draw_gives(weights):
    env = make(perception_cache=2, weights=weights, plant_bank_size=1)
    try:
        u = env.unwrapped
        entry = u.bank_entry(0)
        checked = 0
        for head in [c.head for c in entry.candidates][:2]:
            for seed in (0, 1, 2):
                _, info = env.reset(seed=seed, options={"bank_index": 0, "head": head})
                slot = u.task.perception_draw
                fresh = u.perceive_scene(0, perception_cache_rng(u.config.bank_seed, 0, slot))
                cached = u.last_perception
                np.testing.assert_array_equal(cached.points, fresh.points)
                np.testing.assert_array_equal(cached.labels, fresh.labels)
                assert len(cached.picks) == len(fresh.picks)
                for pc, pf in zip(cached.picks, fresh.picks):
                    np.testing.assert_array_equal(pc.point, pf.point)
                if info["perception_fallback"]:
                    continue
                wanted = u.task.requested_head(entry, head)
                chosen, _ = choose_target(
                    entry, fresh, wanted, np.random.default_rng(0), plant_config(u.config), "head"
                )
                np.testing.assert_array_equal(u.task.target, chosen.point)
                # The slot's IK solves are kept (`BankEntry.reach_memo`) and give what a fresh solve gives.
                assert entry.reach_memo[slot]
                np.testing.assert_array_equal(u.task.hold_quat, chosen.quat)
                np.testing.assert_array_equal(u.task.cand.q_reach, chosen.scored.q_reach)
                assert info["target_source"] == "perception"
                checked += 1
        assert checked >= 3
    finally:
        env.close()
