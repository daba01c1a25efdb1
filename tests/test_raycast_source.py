"""bench/raycast_source.py, the second sensing path of the cross-domain protocol (Open3D ray casting)."""

from __future__ import annotations

import json
from importlib.util import module_from_spec, spec_from_file_location
from pathlib import Path

import numpy as np

from perception.labels import FILAMENT, FRUIT_BALL
from safflower_cli import main

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "raycast_source.py"


def _module():
    spec = spec_from_file_location("raycast_source", SCRIPT)
    mod = module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_raycast_clouds_are_labelled_views_whose_heads_the_rule_finds(tmp_path: Path, capsys):
    mod = _module()
    out = tmp_path / "rc"
    assert mod.main(["--out", str(out), "--plants", "4", "--seed", "9"]) == 0
    files = sorted((out / "test").glob("*.npz"))
    assert len(files) == 4
    d = np.load(files[0])
    pose = d["camera_poses"][0]
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
    # Every point lies in front of the camera (OpenCV +z forward), and only head organs carry a head id.
    local = (d["points"][:, :3] - pose[:3, 3]) @ pose[:3, :3]
    assert np.all(local[:, 2] > 0.1)
    head = d["instance"] >= 0
    assert np.all(np.isin(d["labels"][head], [FILAMENT, FRUIT_BALL]))
    assert set(np.unique(d["instance"][head])) <= set(d["head_ids"].tolist())
    # Deterministic, and nothing is replaced without --force.
    again = tmp_path / "again"
    assert mod.main(["--out", str(again), "--plants", "4", "--seed", "9"]) == 0
    assert np.array_equal(np.load(again / "test" / "00003.npz")["points"], np.load(files[3])["points"])
    assert mod.main(["--out", str(out), "--plants", "4", "--seed", "9"]) == 2
    assert "--force" in capsys.readouterr().err
    # The heads' truth agrees with what the camera saw: the corrected rule finds most visible heads.
    res = tmp_path / "gt.json"
    argv = ["eval-picking", "--data", str(out), "--gt-labels", "--json", str(res), "--no-progress"]
    assert main(argv) == 0
    r = json.loads(res.read_text())
    assert r["n_gt"] >= 5 and r["success_rate_at"]["10mm"] >= 0.7
