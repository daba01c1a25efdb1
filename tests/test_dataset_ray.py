"""`safflower dataset --ray`: Ray shards write the local run's files, and an interrupted run resumes."""

from __future__ import annotations

import pytest

from safflower_env.dataset import (
    SHARD_DIR,
    DatasetConfig,
    _PlantJob,
    _render_shard,
    generate_dataset,
    plant_seed,
)

ray = pytest.importorskip("ray")

CFG = DatasetConfig(plants=2, seed=21, views=1, split="test", width=320, height=240)


@pytest.fixture(scope="module")
def local_ray():
    """One local 2-CPU Ray for the module (`generate_dataset` leaves a Ray it did not start running)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local_files(tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("local")
    generate_dataset(out, CFG)
    return {p.name: p.read_bytes() for p in sorted((out / "test").glob("*.npz"))}


def test_ray_shards_write_the_local_runs_files_byte_for_byte(local_ray, local_files, tmp_path) -> None:
    summary = generate_dataset(tmp_path, CFG, workers=2, ray_address="local", shard_plants=1)
    written = {p.name: p.read_bytes() for p in sorted((tmp_path / "test").glob("*.npz"))}
    assert written == local_files and len(written) == CFG.plants
    assert [p.name for p in summary.files["test"]] == sorted(local_files)
    assert not (tmp_path / SHARD_DIR).exists()  # complete: no resume records left


def test_an_interrupted_ray_run_resumes_without_rendering_finished_shards(local_ray, local_files, tmp_path):
    # the first shard (plant 0) finished before the interruption; plant 1's shard did not
    (tmp_path / "test").mkdir(parents=True)
    (tmp_path / SHARD_DIR).mkdir()
    jobs = [_PlantJob(CFG, i, plant_seed(CFG.seed, CFG.split, i), "test", i, tmp_path) for i in range(1)]
    _render_shard(jobs, tmp_path / SHARD_DIR / "000000.json")
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "test").glob("*.npz")}
    generate_dataset(tmp_path, CFG, workers=2, ray_address="local", shard_plants=1)
    after = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "test").glob("*.npz")}
    assert all(after[name] == t for name, t in before.items()), "finished shards are not rendered again"
    assert {p.name: p.read_bytes() for p in (tmp_path / "test").glob("*.npz")} == local_files
    # a record of another config is not trusted: the run starts over
    other = DatasetConfig(plants=2, seed=22, views=1, split="test", width=320, height=240)
    generate_dataset(tmp_path, other, workers=2, ray_address="local", shard_plants=2)
    assert {p.name: p.read_bytes() for p in (tmp_path / "test").glob("*.npz")} != local_files


def test_bad_shard_size_is_refused(local_ray, tmp_path) -> None:
    with pytest.raises(ValueError, match="shard_plants"):
        generate_dataset(tmp_path, CFG, ray_address="local", shard_plants=0)
