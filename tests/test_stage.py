"""`perception.stage`: the decayed-tuft model, its fitting rule and the shipped model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from perception.stage import MAX_FALSE_FLAG, STAGE_FEATURES, StageModel, shipped_stage_model
from perception.stage_fit import fit_stage_model
from safflower_cli.stage import main


def _rows(rng: np.random.Generator, n: int, decayed: bool) -> np.ndarray:
    """Feature rows like the training data's: decayed tufts darker, duller and closer to the ball."""
    value = rng.normal(0.3 if decayed else 0.7, 0.1, n)
    relative = rng.normal(0.4 if decayed else 0.9, 0.1, n)
    saturation = rng.normal(0.55 if decayed else 0.75, 0.1, n)
    offset = rng.normal(16.0 if decayed else 21.0, 2.0, n)
    return np.column_stack([value, relative, saturation, offset])


def test_fit_flags_most_decayed_and_at_most_the_allowed_share_of_the_others() -> None:
    rng = np.random.default_rng(0)
    x_tr = np.concatenate([_rows(rng, 100, True), _rows(rng, 900, False)])
    y_tr = np.arange(1000) < 100
    x_va = np.concatenate([_rows(rng, 60, True), _rows(rng, 500, False)])
    y_va = np.arange(560) < 60
    model = fit_stage_model(x_tr, y_tr, x_va, y_va)
    flag = model.decayed(x_va)
    assert flag[~y_va].mean() <= MAX_FALSE_FLAG
    assert flag[y_va].mean() > 0.9
    # darker, relatively darker, duller and collapsed tufts all score higher
    assert all(w < 0 for w in model.weights)
    # the fitted model survives its JSON form
    again = StageModel.from_json(json.loads(json.dumps(model.to_json())))
    np.testing.assert_allclose(again.score(x_va), model.score(x_va))
    with pytest.raises(ValueError, match="decayed and other tufts"):
        fit_stage_model(x_tr, np.zeros(1000, bool), x_va, y_va)


def test_invalid_models_are_refused() -> None:
    good = dict(mean=(0.0,) * 4, scale=(1.0,) * 4, weights=(-1.0,) * 4, bias=0.0, threshold=0.0)
    StageModel(**good)
    with pytest.raises(ValueError, match="features"):
        StageModel(**good, features=("value", "relative", "offset_mm", "saturation"))
    with pytest.raises(ValueError, match="finite"):
        StageModel(**{**good, "weights": (np.nan, 0.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match="positive"):
        StageModel(**{**good, "scale": (0.0, 1.0, 1.0, 1.0)})
    with pytest.raises(ValueError, match="not a stage model"):
        StageModel.from_json({"mean": [0, 0, 0, 0]})


def test_the_shipped_model_is_the_fitting_command_output_and_reads_the_documented_features() -> None:
    model = shipped_stage_model()
    assert model.features == STAGE_FEATURES
    # the physical directions the fit must have found on the training split: dark, relatively dark and
    # collapsed tufts are decayed
    value, relative, _, offset = model.weights
    assert value < 0 and relative < 0 and offset < 0
    path = Path(__file__).resolve().parents[1] / "assets" / "weights" / "stage.json"
    report = json.loads(path.read_text())
    # the command that fitted it (`python -m safflower_cli.stage` since issue 31; the shipped file predates
    # the move and names the module the fitting then lived in)
    assert report["command"].split()[:3] in (["python", "-m", "safflower_cli.stage"],
                                             ["python", "-m", "perception.stage"])  # fmt: skip
    assert report["val"]["others_flagged"] <= MAX_FALSE_FLAG


def test_cli_refuses_to_overwrite_and_reports_missing_data(tmp_path: Path, capsys) -> None:
    out = tmp_path / "stage.json"
    out.write_text("keep")
    assert main(["--data", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "keep"
    assert main(["--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "new.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: no .npz clouds") and "\n" not in err
    assert not (tmp_path / "new.json").exists()
