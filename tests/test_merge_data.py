"""`python -m safflower_cli.merge_data`: several datasets' train splits linked into one, sources untouched."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perception.data import CloudDataset, write_synthetic_dataset
from safflower_cli.merge_data import main


@pytest.fixture()
def sources(tmp_path):
    a = write_synthetic_dataset(tmp_path / "a", {"train": 3, "val": 2}, seed=1, num_points=300)
    b = write_synthetic_dataset(tmp_path / "b", {"train": 2}, seed=2, num_points=300)
    return a, b


def test_links_every_train_cloud_and_the_first_val(sources, tmp_path, capsys):
    a, b = sources
    out = tmp_path / "merged"
    assert main(["--train", str(a), str(b), "--out", str(out)]) == 0
    train = sorted(p.name for p in (out / "train").iterdir())
    assert train == [f"a_{i:05d}.npz" for i in range(3)] + [f"b_{i:05d}.npz" for i in range(2)]
    assert all(p.is_symlink() for p in (out / "train").iterdir())
    assert len(list((out / "val").iterdir())) == 2
    for name, src in (("a_00001.npz", a / "train" / "00001.npz"), ("b_00000.npz", b / "train" / "00000.npz")):
        np.testing.assert_array_equal(np.load(out / "train" / name)["points"], np.load(src)["points"])
    meta = json.loads((out / "meta.json").read_text())
    assert meta["splits"] == {"train": {"clouds": 5}, "val": {"clouds": 2}}
    assert len(CloudDataset(out, "train", 64)) == 5 and len(CloudDataset(out, "val", 64)) == 2
    assert json.loads(capsys.readouterr().out.strip())["train"] == {"clouds": 5}


def test_refuses_without_force_and_never_deletes_real_files(sources, tmp_path, capsys):
    a, b = sources
    out = tmp_path / "merged"
    assert main(["--train", str(a), "--out", str(out)]) == 0
    assert main(["--train", str(a), str(b), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and len(list((out / "train").iterdir())) == 3
    assert main(["--train", str(a), str(b), "--out", str(out), "--force"]) == 0
    assert len(list((out / "train").iterdir())) == 5
    keep = out / "val" / "mine.npz"
    keep.write_bytes(b"data")
    assert main(["--train", str(a), "--out", str(out), "--force"]) == 2
    assert "not links" in capsys.readouterr().err and keep.read_bytes() == b"data"
    assert len(list((out / "train").iterdir())) == 5 and (out / "meta.json").is_file()  # nothing changed
    assert len(list((a / "train").iterdir())) == 3  # the sources are only read


@pytest.mark.parametrize("case", ["inside_source", "no_val", "same_name"])
def test_bad_sources_are_refused(sources, tmp_path, capsys, case):
    a, b = sources
    args = {
        "inside_source": ["--train", str(a), "--out", str(a / "merged")],
        "no_val": ["--train", str(b), "--out", str(tmp_path / "m")],
        "same_name": ["--train", str(a), str(tmp_path / "x" / ".." / "a"), "--out", str(tmp_path / "m")],
    }[case]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert not (a / "merged").exists()
