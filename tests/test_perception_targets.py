"""Perception targets of SafflowerPick-v0: one pipeline for env, eval-picking and demo; no truth in choice.

The env chooses its target among the perceived picks with what a robot knows (pick ok, confidence, IK
reachability, a perceived stage when there is one); the ground truth only scores the episode
(`info["false_pick"]`, the scored head, `true_distance`).
"""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: registers the env and selects headless EGL before mujoco loads)

# isort: split
import dataclasses
import types

import gymnasium as gym
import numpy as np
import pytest

from perception.picking import PickingConfig
from perception.picking_eval import evaluate_clouds
from safflower_env.env import MATCH_RADIUS_M, MIN_PICK_CONFIDENCE, TrueHead
from safflower_env.labels import stage_code


def make(**kwargs):
    kw = dict(target_source="perception", weights="ground_truth", noise="realistic", plant_bank_size=2)
    return gym.make("SafflowerPick-v0", **{**kw, **kwargs})


def _head(i: int, point, harvestable: bool = True) -> TrueHead:
    return TrueHead(i, 100 + i, 200 + i, np.asarray(point, float), np.array([0.0, 0.0, 1.0]), harvestable)


def test_false_pick_and_the_scored_head_come_from_the_truth_only():
    entry = types.SimpleNamespace(
        true_heads=[
            _head(0, [0.0, 0.0, 0.5]),
            _head(1, [0.1, 0.0, 0.5]),
            _head(2, [0.0, 0.1, 0.5], harvestable=False),
        ]
    )
    from safflower_env.tasks.perception_target import score

    head, false_pick, on_other = score(entry, np.array([0.09, 0.0, 0.5]), None)  # 1 cm from head 1
    assert head.head == 1 and not false_pick and not on_other
    head, false_pick, on_other = score(entry, np.array([0.0, 0.1, 0.51]), None)  # on the decayed head 2
    assert false_pick and on_other and head.head in (0, 1)  # scored against the nearest harvestable head
    head, false_pick, on_other = score(entry, np.array([0.05, 0.0, 0.5]), None)  # between heads 0 and 1
    assert false_pick and not on_other and head.head in (0, 1)
    edge = np.array([0.1 + MATCH_RADIUS_M * 0.999, 0.0, 0.5])
    assert not score(entry, edge, None)[1]
    wanted = types.SimpleNamespace(head=0, point=np.zeros(3))
    assert score(entry, np.array([0.09, 0.0, 0.5]), wanted)[0] is wanted  # a requested head is scored


def test_info_scores_the_perceived_target_against_the_nearest_harvestable_head():
    env = make()
    for seed in range(4):
        _, info = env.reset(seed=seed)
        inner = env.unwrapped
        assert info["target_source"] == "perception"
        entry = inner.bank_entry(info["bank_index"])
        target = inner._target
        harvestable = [h for h in entry.true_heads if h.harvestable]
        dist = [float(np.linalg.norm(target - h.point)) for h in harvestable]
        nearest = harvestable[int(np.argmin(dist))]
        assert info["head"] == nearest.head
        assert info["perception_error"] == pytest.approx(min(dist), abs=1e-12)
        assert info["false_pick"] == (min(dist) > MATCH_RADIUS_M)
        np.testing.assert_array_equal(inner._true_point, nearest.point)
        tcp = inner._entry.data.site_xpos[inner._entry.arm.tcp_site]
        assert info["true_distance"] == pytest.approx(float(np.linalg.norm(tcp - nearest.point)), abs=1e-9)
        assert info["pick_confidence"] >= MIN_PICK_CONFIDENCE
        assert any(np.array_equal(target, p.point) for p in inner.last_perception.usable)
    env.close()


def test_the_target_choice_reads_no_truth():
    """Move every true picking point 1 m away and add a reachable candidate: the same seed picks the same
    perceived target (point, axis, tool orientation); only its score changes."""
    env = make(plant_bank_size=1)
    _, before = env.reset(seed=3)
    inner = env.unwrapped
    target, axis, quat = inner._target.copy(), inner._axis.copy(), inner._hold_quat.copy()
    entry = inner.bank_entry(0)
    far = np.array([1.0, 1.0, 1.0])
    entry.true_heads = [dataclasses.replace(h, point=h.point + far) for h in entry.true_heads]
    for c in entry.candidates:
        c.point = c.point + far
        c.axis = -c.axis
    entry.candidates.append(dataclasses.replace(entry.candidates[0]))
    _, after = env.reset(seed=3)
    np.testing.assert_array_equal(inner._target, target)
    np.testing.assert_array_equal(inner._axis, axis)
    np.testing.assert_array_equal(inner._hold_quat, quat)
    assert after["target_source"] == "perception" and after["false_pick"]  # now far from every true head
    assert before["pick_confidence"] == after["pick_confidence"]
    env.close()


@pytest.mark.parametrize("cameras", ["single", "rig3"])
def test_eval_picking_and_the_env_find_the_same_picks_on_the_same_cloud(cameras, tmp_path, monkeypatch):
    env = make(cameras=cameras, plant_bank_size=1)
    inner = env.unwrapped
    sensed = []
    sense = inner.sensors.sense

    def spy(*args, **kwargs):
        sensed.append(sense(*args, **kwargs))
        return sensed[-1]

    monkeypatch.setattr(inner.sensors, "sense", spy)
    env.reset(seed=1)
    cloud, entry = sensed[0], inner.bank_entry(0)
    poses = np.stack([np.asarray(f.cam_to_world, dtype=np.float64) for f in inner.sensors.of(entry).frames])
    assert len(poses) == (3 if cameras == "rig3" else 1)
    seen = inner.last_perception
    np.testing.assert_array_equal(seen.view_points, poses[:, :3, 3])  # every camera centre reached the rule
    # The cloud as a dataset file (the keys `safflower dataset` writes), evaluated by eval-picking's code.
    heads = entry.heads
    path = tmp_path / "test" / "00000.npz"
    path.parent.mkdir()
    np.savez(
        path,
        points=cloud.points,
        labels=cloud.labels,
        instance=cloud.instance,
        picking_points=np.array([h.point for h in entry.true_heads]),
        axes=np.array([h.axis for h in entry.true_heads]),
        stages=np.array([stage_code(h.stage) for h in heads], dtype=np.int64),
        harvestable=np.array([h.harvestable for h in heads]),
        head_ids=np.array([h.id for h in heads], dtype=np.int64),
        camera_poses=poses,
    )
    assert len(cloud.points) <= 60_000  # below the down-sampling cap: the preprocessing draws nothing
    (record,) = evaluate_clouds([path], PickingConfig(variant="corrected"))
    assert record.view_point_used
    np.testing.assert_array_equal(record.kept_index, seen.kept_index)
    assert len(record.results) == len(seen.picks) > 0
    for a, b in zip(record.results, seen.picks):
        assert a.ok == b.ok and a.reason == b.reason and a.confidence == b.confidence
        np.testing.assert_array_equal(a.point, b.point)
        np.testing.assert_array_equal(a.axis, b.axis)
    env.close()


@pytest.mark.parametrize("variant", ["corrected", "paper"])
def test_the_demo_figure_runs_the_envs_perception_with_its_rule(variant):
    from agents.demo import sensed_perception

    env = gym.make(
        "SafflowerPick-v0",
        target_source="oracle",
        weights="ground_truth",
        picking_variant=variant,
        plant_bank_size=1,
    )
    _, info = env.reset(seed=0)
    assert env.unwrapped.last_perception is None  # an oracle reset perceives nothing
    state = env.unwrapped.np_random.bit_generator.state
    sensed = sensed_perception(env, info, np.random.default_rng(4))
    assert env.unwrapped.np_random.bit_generator.state == state  # the episode's generator is untouched
    ref = env.unwrapped.perceive_scene(0, np.random.default_rng(4), true_labels=True)
    assert sensed["picks"] and all(p.variant == variant for p in sensed["picks"])
    assert [p.point.tolist() for p in sensed["picks"]] == [p.point.tolist() for p in ref.picks]
    assert "ground-truth" in sensed["source"]
    env.close()


def test_the_demo_defaults_to_the_envs_picking_rule():
    from agents.demo import sensed_perception
    from safflower_env.env_config import EnvConfig

    assert EnvConfig().picking_variant == "corrected"
    env = gym.make("SafflowerPick-v0", target_source="oracle", weights="ground_truth", plant_bank_size=1)
    _, info = env.reset(seed=0)
    picks = sensed_perception(env, info, np.random.default_rng(0))["picks"]
    assert picks and {p.variant for p in picks} == {env.unwrapped.config.picking_variant} == {"corrected"}
    env.close()


def test_a_requested_head_steers_the_perceived_choice_and_is_scored():
    env = make(plant_bank_size=1)
    env.reset(seed=0)
    heads = [c.head for c in env.unwrapped.bank_entry(0).candidates]
    for head in heads[:3]:
        _, info = env.reset(seed=0, options={"bank_index": 0, "head": head})
        if info["perception_fallback"]:  # no eligible pick within 3 cm of it: the oracle target of that head
            assert info["target_source"] == "oracle" and info["head"] == head
            continue
        assert info["head"] == head and info["perception_error"] <= MATCH_RADIUS_M
    env.close()


def test_the_env_applies_the_learned_pick_correction_unless_told_not_to():
    """pick_model="shipped" (default): the env's picks of a single-camera cloud carry the learned model's
    expected error and move off the rule's points; pick_model=None: the geometric rule alone."""
    from safflower_env.env_config import EnvConfig

    assert EnvConfig().pick_model == "shipped"
    with pytest.raises(FileNotFoundError, match="no such file"):
        EnvConfig(pick_model="/nonexistent/pick_model.json")
    for bad in (3, ""):
        with pytest.raises(ValueError, match="pick_model"):
            EnvConfig(pick_model=bad)
    seen = {}
    for model in ("shipped", None):
        env = gym.make(
            "SafflowerPick-v0", target_source="oracle", weights="ground_truth", plant_bank_size=1,
            pick_model=model,
        )  # fmt: skip
        env.reset(seed=0)
        seen[model] = [
            p
            for p in env.unwrapped.perceive_scene(0, np.random.default_rng(4), true_labels=True).picks
            if p.ok
        ]
        env.close()
    assert seen["shipped"] and len(seen["shipped"]) == len(seen[None])
    assert all(p.expected_error_mm is not None for p in seen["shipped"])
    assert all(p.expected_error_mm is None for p in seen[None])
    rule = np.array([p.point for p in seen[None]])
    moved = [np.linalg.norm(rule - a.point, axis=1).min() for a in seen["shipped"]]  # the same head's pick
    assert max(moved) > 1e-4 and max(moved) <= 0.015 + 1e-9  # moved, within pick_model_max_shift_m
