"""Scripted episodes as a Minari dataset (`safflower record`) (observations, actions, rewards, terminations).

The scripted picker (`--task reach`, SafflowerPick-v0) or the scripted harvester (`--task harvest`,
SafflowerHarvest-v0) runs; its episodes go to `minari.create_dataset_from_buffers` (Minari's
`DataCollector` needs jax, which this project does not install); episode i is reset with seed `seed + i`,
so that `dataset.recover_environment()` (the env and its keyword arguments are stored in the dataset)
reset with that seed and stepped with the recorded actions replays the recorded states (`replay_episode`).
The dataset is written under `--out` (Minari's `MINARI_DATASETS_PATH` layout: `OUT/<dataset id>/`);
`OUT/<id>/record.json` holds the seeds and the command. For imitation learning::

    safflower record --episodes 10 --out datasets
    MINARI_DATASETS_PATH=datasets python -c \
        "import minari; d = minari.load_dataset('safflower/pick-scripted-v0')"
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import shutil
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import safflower_env  # noqa: F401  (registers the envs)
from agents.scripted import ScriptedHarvester, ScriptedPicker
from perception.validate import check_output
from safflower_env.registration import TASK_ENV_IDS

__all__ = ["DATASET_IDS", "load", "record", "replay_episode"]

DATASET_IDS = {"reach": "safflower/pick-scripted-v0", "harvest": "safflower/harvest-scripted-v0"}


@contextlib.contextmanager
def datasets_path(root: str | Path) -> Iterator[None]:
    """Point Minari's dataset root (`MINARI_DATASETS_PATH`) at `root` for the block."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def record(
    out: str | Path,
    task: str = "reach",
    episodes: int = 10,
    seed: int = 0,
    target_source: str = "oracle",
    force: bool = False,
    progress: bool = False,
) -> Path:
    """Record `episodes` scripted episodes into a Minari dataset under `out`; returns the dataset folder.

    Raises:
        ValueError: for a bad task or episode count, or an existing dataset without `force`.
    """
    import minari  # optional: Minari datasets only

    if task not in DATASET_IDS:
        raise ValueError(f"unknown task {task!r}; valid: {sorted(DATASET_IDS)}")
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    dataset_id, env_id = DATASET_IDS[task], TASK_ENV_IDS[task]
    folder = Path(out) / dataset_id
    if folder.exists():
        check_output(folder, force, what="the dataset", folder=True)
        shutil.rmtree(folder)
    from minari.data_collector import EpisodeBuffer  # optional: Minari datasets only

    env = gym.make(env_id, target_source=target_source)
    policy = (ScriptedHarvester if task == "harvest" else ScriptedPicker).from_env(env)
    buffers, seeds = [], []
    indices: Any = range(episodes)
    if progress:
        indices = tqdm(indices, desc="record", unit="ep", delay=1.0)
    for i in indices:
        obs, info = env.reset(seed=seed + i)
        policy.reset(obs, info)
        seeds.append(seed + i)
        ep: dict[str, list] = {"observations": [obs], "actions": [], "rewards": []}
        ep.update(terminations=[], truncations=[])
        done = False
        while not done:
            action = policy(obs, info) if task == "harvest" else policy(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            for key, value in zip(ep, (obs, action, reward, terminated, truncated)):
                ep[key].append(value)
            done = terminated or truncated
        buffers.append(EpisodeBuffer(id=i, seed=seed + i, **ep))
    name = type(policy).__name__
    with datasets_path(out), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*author_email", category=UserWarning)
        minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=env.spec,
            eval_env=env.spec,
            algorithm_name=f"agents.scripted.{name}",
            author="SafflowerPick",
            description=f"{episodes} episodes of {env_id} ({target_source} targets) driven by {name}; "
            f"episode i was reset with seed {seed} + i",
        )
    env.close()
    meta = {"dataset_id": dataset_id, "env": env_id, "target_source": target_source, "seeds": seeds}
    from_cli = sys.argv[1:2] == ["record"]
    meta["command"] = shlex.join(["safflower", "record", *sys.argv[2:]]) if from_cli else None
    (folder / "record.json").write_text(json.dumps(meta, indent=1) + "\n")
    return folder


def load(out: str | Path, task: str = "reach") -> Any:
    """The `minari.MinariDataset` recorded under `out`."""
    import minari  # optional: Minari datasets only

    with datasets_path(out):
        return minari.load_dataset(DATASET_IDS[task])


def replay_episode(dataset: Any, episode: Any, seed: int) -> float:
    """Replay a recorded episode's actions on the dataset's env reset with `seed`; the largest absolute
    difference between the replayed and the recorded observations."""
    env = dataset.recover_environment()
    try:
        obs, _ = env.reset(seed=seed)
        worst = float(np.max(np.abs(np.asarray(obs) - episode.observations[0])))
        for t, action in enumerate(episode.actions):
            obs, *_ = env.step(action)
            worst = max(worst, float(np.max(np.abs(np.asarray(obs) - episode.observations[t + 1]))))
    finally:
        env.close()
    return worst
