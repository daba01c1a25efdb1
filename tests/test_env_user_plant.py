"""A user's reconstructed plant mesh in SafflowerPick-v0 through gym.make (`plant=` a Plant or a path)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import trimesh
from plant_fixtures import make_test_plant

import safflower_env  # noqa: F401  (registers SafflowerPick-v0)
from safflower_env.env_config import EnvConfig, plant_source
from safflower_env.scene import plant_from_mesh

ORACLE = {"obs_mode": "goal", "target_source": "oracle", "plant_bank_size": 1, "noise": "off"}


@pytest.fixture
def mesh_path(tmp_path):
    """A small labelled plant mesh (stem, leaf, two heads) written by trimesh as a PLY with face labels."""
    plant = make_test_plant()
    mesh = trimesh.Trimesh(plant.vertices, plant.faces, vertex_colors=plant.vertex_colors, process=False)
    mesh.face_attributes["label"] = plant.face_label.astype(np.uint8)
    path = tmp_path / "my_plant.ply"
    mesh.export(path)
    return path


def _episode(env: gym.Env, seed: int) -> tuple[np.ndarray, dict]:
    obs, info = env.reset(seed=seed)
    for _ in range(3):
        obs, _, _, _, info = env.step(env.action_space.sample())
        assert all(np.all(np.isfinite(v)) for v in obs.values())
    return obs["desired_goal"], info


def test_user_mesh_path_and_plant_load_through_gym_make(mesh_path):
    loaded = plant_from_mesh(mesh_path)
    env = gym.make("SafflowerPick-v0", plant=str(mesh_path), **ORACLE)
    entry = env.unwrapped.bank_entry(0)
    scene_plant = entry.scene.plants[0]
    np.testing.assert_array_equal(scene_plant.vertices, loaded.vertices)  # the user's mesh is the plant
    np.testing.assert_array_equal(scene_plant.face_label, loaded.face_label)
    assert len(scene_plant.heads) == 2 and entry.candidates
    goal, info = _episode(env, seed=0)
    # the oracle target is one of the user plant's heads
    points = [t.point for t in entry.true_heads]
    assert min(np.linalg.norm(goal - p) for p in points) < 1e-9
    assert info["head"] in {h.id for h in scene_plant.heads}
    env.close()

    for plant in (mesh_path, loaded):  # a PathLike, and what plant_from_mesh returns
        other = gym.make("SafflowerPick-v0", plant=plant, **ORACLE)
        goal2, _ = _episode(other, seed=0)
        np.testing.assert_array_equal(goal2, goal)
        other.close()


def test_user_plant_folder_and_cache(tmp_path, mesh_path):
    from safflower_env.plant.io import export_plant

    folder = tmp_path / "exported"
    export_plant(make_test_plant(), folder)  # what `safflower plant` writes
    source = plant_source(str(folder))
    assert len(source.heads) == 2
    assert plant_source(str(mesh_path)) is plant_source(str(mesh_path))  # loaded once per file version
    cfg = EnvConfig.from_kwargs(plant=str(mesh_path))
    assert cfg.plant == str(mesh_path)  # the config keeps the path (JSON-serialisable for train-agent)


def _write(tmp_path, name: str, data: bytes) -> str:
    (tmp_path / name).write_bytes(data)
    return str(tmp_path / name)


def _bare_mesh(tmp_path):
    plant = make_test_plant()
    path = tmp_path / "bare.ply"
    trimesh.Trimesh(plant.vertices, plant.faces, process=False).export(path)
    return path


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda tmp: "poted", "valid.*'potted'.*no such file"),
        (lambda tmp: str(tmp / "missing.obj"), "no such file"),
        (lambda tmp: _write(tmp, "cloud.txt", b"0 0 0 1 1 1\n"), "point-cloud"),
        (lambda tmp: _write(tmp, "plant.glb", b"x"), "unknown mesh type"),
        (lambda tmp: _write(tmp, "broken.obj", b"v 0 0 0\n"), "could not load it as a plant"),
        (lambda tmp: str(tmp), "could not load it as a plant"),  # a folder without organ files
        (lambda tmp: str(_bare_mesh(tmp)), "no organ labels"),
        (lambda tmp: dataclasses.replace(make_test_plant(), heads=[]), "no flower head"),
        (
            lambda tmp: dataclasses.replace(
                make_test_plant(),
                heads=[dataclasses.replace(h, harvestable=False) for h in make_test_plant().heads],
            ),
            "harvestable",
        ),
        (lambda tmp: 3, "give a preset name"),
        (lambda tmp: None, "give a preset name"),
    ],
)
def test_bad_plant_values_fail_in_one_line_at_gym_make(tmp_path, make, match):
    with pytest.raises(ValueError, match=match) as err:
        gym.make("SafflowerPick-v0", plant=make(tmp_path), **ORACLE)
    message = str(err.value)
    assert "\n" not in message and message.startswith("plant=")
