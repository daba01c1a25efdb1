"""`safflower record`: scripted episodes as a Minari dataset that loads back and replays to the same
states; gymnasium's RecordVideo works (its moviepy dependency is declared)."""

from __future__ import annotations

import pytest

from agents.record import load, record, replay_episode
from safflower_cli import main


def test_recorded_dataset_loads_and_replays(tmp_path):
    folder = record(tmp_path, task="reach", episodes=3, seed=7)
    assert (folder / "record.json").exists()
    ds = load(tmp_path)
    assert ds.total_episodes == 3
    for i, ep in enumerate(ds.iterate_episodes()):
        assert len(ep.actions) >= 1 and len(ep.observations) == len(ep.actions) + 1
        assert replay_episode(ds, ep, seed=7 + i) == 0.0
    with pytest.raises(ValueError, match="--force"):
        record(tmp_path, task="reach", episodes=1)


def test_record_cli_and_harvest(tmp_path, capsys):
    assert main(["record", "--task", "harvest", "--episodes", "1", "--out", str(tmp_path)]) == 0
    assert '"episodes": 1' in capsys.readouterr().out
    assert main(["record", "--task", "harvest", "--episodes", "1", "--out", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err


def test_gymnasium_record_video_works(tmp_path):
    import gymnasium as gym
    from gymnasium.wrappers import RecordVideo

    base = gym.make("SafflowerPick-v0", target_source="oracle", render_mode="rgb_array", render_width=96,
                    render_height=64, plant_bank_size=1)  # fmt: skip
    env = RecordVideo(base, str(tmp_path / "videos"), episode_trigger=lambda e: True)
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000
