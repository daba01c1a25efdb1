"""Tests of perception.pick_model (the learned per-head correction), perception.fit_pick_model and its
command (`python -m safflower_cli.fit_pick_model`)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perception.fit_pick_model import (
    HeadSample,
    MlpConfig,
    fit_mlp_pick_model,
    fit_pick_model,
    mlp_xy,
    rates,
)
from perception.pick_model import (
    N_FEATURES,
    N_MLP_FEATURES,
    N_OUTPUTS,
    MlpPickModel,
    PickModel,
    head_features,
    head_frame,
    head_local,
    load_pick_model,
    mlp_features,
    mlp_forward,
    shipped_pick_model_path,
)
from perception.picking import PickingConfig, head_point_sets, pick_head
from safflower_cli.fit_pick_model import main as fit_main
from tests.test_picking import front_view, synthetic_head

CORRECTED = PickingConfig(variant="corrected", pick_model="shipped")


def _head(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    fil = rng.normal([0.0, 0.0, 0.02], [0.008, 0.008, 0.006], size=(80, 3))
    ball = rng.normal([0.0, 0.0, 0.0], 0.009, size=(120, 3))
    return fil, ball, np.array([0.4, -0.1, 0.15])


def test_head_frame_is_orthonormal_with_the_camera_in_its_xz_plane():
    rng = np.random.default_rng(0)
    for _ in range(20):
        axis, view = rng.normal(size=3), rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        view /= np.linalg.norm(view)
        f = head_frame(axis, view)
        np.testing.assert_allclose(f @ f.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(f) == pytest.approx(1.0)
        np.testing.assert_allclose(f[2], axis)
        assert abs(f[1] @ view) < 1e-12 and f[0] @ view >= 0.0
    f = head_frame(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))  # camera on the axis
    np.testing.assert_allclose(f @ f.T, np.eye(3), atol=1e-12)


def test_features_do_not_see_the_pose_of_the_head():
    """Turning and moving the head, its rule estimate and the camera together leaves the features alone."""
    rng = np.random.default_rng(1)
    fil, ball, cam = _head(rng)
    point, axis, centre = np.array([0.0, 0.0, 0.011]), np.array([0.0, 0.0, 1.0]), np.zeros(3)
    x0, _ = head_features(fil, ball, point, axis, centre, cam)
    assert x0.shape == (N_FEATURES,) and np.isfinite(x0).all()
    for k in range(5):
        rot = Rotation.random(random_state=k)
        t = rng.normal(size=3)
        moved = [rot.apply(v) + t for v in (fil, ball, point)]
        x1, frame = head_features(*moved, rot.apply(axis), rot.apply(centre) + t, rot.apply(cam) + t)
        np.testing.assert_allclose(x1, x0, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(frame[2], rot.apply(axis), atol=1e-12)
    assert head_features(fil, ball, point, axis, centre, point) is None  # camera on the point


def _random_model(rng: np.random.Generator, scale: float = 0.0) -> PickModel:
    return PickModel(
        mean=tuple(np.zeros(N_FEATURES)),
        scale=tuple(np.ones(N_FEATURES)),
        weights=tuple(tuple(r) for r in (scale * rng.normal(size=(N_FEATURES, N_OUTPUTS))).tolist()),
        bias=(0.0,) * N_OUTPUTS,
    )


def test_model_json_round_trip_and_validation(tmp_path):
    rng = np.random.default_rng(2)
    model = _random_model(rng, 0.1)
    again = PickModel.from_json(json.loads(json.dumps(model.to_json())))
    x = rng.normal(size=(4, N_FEATURES))
    np.testing.assert_array_equal(again.predict(x), model.predict(x))
    with pytest.raises(ValueError, match="PickModel needs"):
        PickModel(mean=(0.0,), scale=(1.0,), weights=((0.0,),), bias=(0.0,))
    with pytest.raises(ValueError, match="not a pick model"):
        PickModel.from_json({"mean": []})
    with pytest.raises(FileNotFoundError, match="fit_pick_model"):
        load_pick_model(str(tmp_path / "missing.json"))


def test_correction_is_bounded_and_the_axis_unit():
    rng = np.random.default_rng(3)
    big = PickModel(
        mean=(0.0,) * N_FEATURES,
        scale=(1.0,) * N_FEATURES,
        weights=((0.0,) * N_OUTPUTS,) * N_FEATURES,
        bias=(40.0, 0.0, 0.0, 30.0, 0.0, np.log(8.5)),  # 40 mm across, an axis of 90+ degrees, 8 mm error
    )
    fil, ball, cam = _head(rng)
    point, axis = np.array([0.0, 0.0, 0.011]), np.array([0.0, 0.0, 1.0])
    feats = head_features(fil, ball, point, axis, np.zeros(3), cam)
    new, new_axis, err = big.correct(*feats, point, 0.015)
    assert np.linalg.norm(new - point) == pytest.approx(0.015)
    assert np.linalg.norm(new_axis) == pytest.approx(1.0) and new_axis @ axis > 0.4
    assert err == pytest.approx(8.0)


def test_shipped_model_applies_only_to_noisy_single_view_corrected_picks():
    assert shipped_pick_model_path().is_file()
    assert isinstance(load_pick_model("shipped"), MlpPickModel)
    rng = np.random.default_rng(4)
    pts, labels, junction, axis = synthetic_head(rng, rot=Rotation.from_euler("x", 40, degrees=True))
    cam = np.array([0.5, 0.0, 0.05])  # front_view: a camera on +x
    seen, lab = front_view(pts, labels)
    fil, ball = seen[lab == 0], seen[lab == 1]
    plain = dataclasses.replace(CORRECTED, pick_model=None)
    with_model = pick_head(fil, ball, CORRECTED, cam)
    without = pick_head(fil, ball, plain, cam)
    assert with_model.expected_error_mm is not None and with_model.expected_error_mm >= 0.0
    assert without.expected_error_mm is None
    assert 0.0 < np.linalg.norm(with_model.point - without.point) <= CORRECTED.pick_model_max_shift_m + 1e-12
    c, e = without.confidence, with_model.expected_error_mm
    cfg = CORRECTED
    factor = 0.5 + 0.5 * np.exp(-e / cfg.pick_model_error_scale_mm)
    assert with_model.confidence == pytest.approx(c**cfg.pick_model_confidence_power * factor)
    assert 0.5 * c <= with_model.confidence <= 1.0
    for other in (
        pick_head(fil, ball, CORRECTED, None),  # no camera
        pick_head(fil, ball, CORRECTED, np.stack([cam, -cam])),  # fused cloud
        pick_head(fil, ball, CORRECTED, cam, clean=True),  # clean cloud: the rule's own refinements
        pick_head(fil, ball, PickingConfig(), cam),  # the paper's rule
    ):
        assert other.expected_error_mm is None
    for bad in ({"pick_model": ""}, {"pick_model": 3}, {"pick_model_confidence_power": 2.0}):
        with pytest.raises(ValueError, match="PickingConfig.pick_model"):
            PickingConfig(**bad)


def test_head_point_sets_are_the_heads_the_rule_picks():
    rng = np.random.default_rng(5)
    parts = [synthetic_head(rng, centre=(0.07 * i, 0.0, 0.0), n=300) for i in range(3)]
    pts = np.vstack([p[0] for p in parts])
    labels = np.concatenate([p[1] for p in parts])
    heads, clean = head_point_sets(pts, labels, CORRECTED)
    assert len(heads) == 3 and clean
    assert sum(len(f) + len(b) for f, b in heads) == len(pts)
    assert sorted(round(float(b[:, 0].mean()), 2) for _, b in heads) == [0.0, 0.07, 0.14]


def test_fit_recovers_a_linear_offset_and_writes_only_with_force(tmp_path, monkeypatch, capsys):
    rng = np.random.default_rng(6)
    x = rng.normal(size=(400, N_FEATURES))
    w = rng.normal(size=(N_FEATURES, 5)) * 0.3
    y = x @ w + np.array([1.0, -2.0, 0.5, 0.0, 0.0])
    model = fit_pick_model(x, y, ridge=1e-6)
    np.testing.assert_allclose(model.predict(x)[:, :5], y, atol=1e-4)
    with pytest.raises(ValueError, match="at least"):
        fit_pick_model(x[:10], y[:10])
    out = tmp_path / "m.json"
    out.write_text("{}")
    assert fit_main(["--data", str(tmp_path), "--out", str(out)]) == 2  # exists, no --force
    assert out.read_text() == "{}"
    assert fit_main(["--data", str(tmp_path / "none"), "--out", str(out), "--force"]) == 2  # no such data
    assert out.read_text() == "{}"
    assert fit_main(["--data", str(tmp_path), "--out", str(out), "--force", "--epochs", "0"]) == 2
    assert out.read_text() == "{}"
    capsys.readouterr()
    assert fit_main(["--data", str(tmp_path), "--out", str(out), "--force", "--members", "0"]) == 2
    assert out.read_text() == "{}"
    err = capsys.readouterr().err
    assert "--members must be >= 1" in err and err.count("\n") == 1


def test_confidence_calibration_counts_misses_among_the_least_confident():
    from perception.picking import PickResult
    from perception.picking_eval import CloudRecord, summarise

    n = 20
    conf = np.linspace(0.3, 1.0, n)
    err_mm = np.where(np.arange(n) < 2, 8.0, 1.0)  # the two least confident picks miss
    err_mm[10] = 7.0  # and one confident one
    picks = [PickResult(True, np.zeros(3), np.array([0, 0, 1.0]), None, 30, 30, float(c), None) for c in conf]
    picks.append(PickResult(True, np.ones(3), np.array([0, 0, 1.0]), None, 30, 30, 0.29, None))  # false pick
    rec = CloudRecord(
        name="x",
        points=np.zeros((0, 6), np.float32),
        labels=np.zeros(0, np.int64),
        results=picks,
        gt_points=np.zeros((n, 3)),
        gt_axes=np.tile([0.0, 0.0, 1.0], (n, 1)),
        stages=np.zeros(n, np.int64),
        harvestable=np.ones(n, bool),
        visible=np.ones(n, bool),
        match=np.arange(n),
        error=np.c_[err_mm / 1000.0, np.zeros((n, 2))],
        pred_match=np.r_[np.arange(n), -1],
    )
    cal = summarise([rec])["confidence_calibration"]
    assert cal["n_picks"] == 21 and cal["n_misses"] == 4
    assert cal["least_confident_10pct_picks"] == 3 and cal["misses_in_least_confident_10pct"] == 3
    assert cal["share_of_misses_in_least_confident_10pct"] == 0.75
    assert len(cal["miss_rate_by_confidence_decile"]) == 10


# ------------------------------------------------------------------------------------------- the MLP


def _random_mlp(
    rng: np.random.Generator, hidden: int = 8, members: int = 1, spread_weight: float = 0.0
) -> MlpPickModel:
    def layers(n_out: int) -> tuple:
        shapes = [(N_MLP_FEATURES, hidden), (hidden, hidden), (hidden, n_out)]
        return tuple(
            (tuple(map(tuple, rng.normal(size=s) * 0.3)), tuple(rng.normal(size=s[1]) * 0.1)) for s in shapes
        )

    return MlpPickModel(
        mean=tuple(rng.normal(size=N_MLP_FEATURES)),
        scale=tuple(rng.uniform(0.5, 2.0, size=N_MLP_FEATURES)),
        point_nets=tuple(layers(5) for _ in range(members)),
        error_layers=layers(1),
        out_mean=tuple(rng.normal(size=N_OUTPUTS)),
        out_scale=tuple(rng.uniform(0.5, 2.0, size=N_OUTPUTS)),
        spread_weight=spread_weight,
    )


def test_mlp_inference_equals_torch_on_the_same_weights():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(10)
    model = _random_mlp(rng)
    x = rng.normal(size=(7, N_MLP_FEATURES))

    def reference(layers: tuple, z: torch.Tensor) -> torch.Tensor:
        lin = []
        for w, b in layers:
            m = torch.nn.Linear(len(w), len(b)).double()
            with torch.no_grad():
                m.weight.copy_(torch.tensor(w, dtype=torch.float64).T)
                m.bias.copy_(torch.tensor(b, dtype=torch.float64))
            lin += [m, torch.nn.Tanh()]
        return torch.nn.Sequential(*lin[:-1])(z)

    z = torch.tensor((x - np.array(model.mean)) / np.array(model.scale))
    with torch.no_grad():
        ref = torch.cat([reference(model.point_nets[0], z), reference(model.error_layers, z)], dim=1).numpy()
    ref = ref * np.array(model.out_scale) + np.array(model.out_mean)
    np.testing.assert_allclose(model.predict(x), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.predict(x[3]), ref[3], rtol=1e-12, atol=1e-12)  # one row


def test_mlp_json_round_trip_and_bad_files_get_one_line_errors(tmp_path):
    rng = np.random.default_rng(11)
    model = _random_mlp(rng)
    path = tmp_path / "mlp.json"
    path.write_text(json.dumps({"model": model.to_json(), "kind": "mlp"}))
    load_pick_model.cache_clear()
    loaded = load_pick_model(str(path))
    assert isinstance(loaded, MlpPickModel)
    x = rng.normal(size=(3, N_MLP_FEATURES))
    np.testing.assert_array_equal(loaded.predict(x), model.predict(x))
    good = model.to_json()
    nan_layer = json.loads(json.dumps(good))
    nan_layer["point_nets"][0][0]["bias"][0] = float("nan")
    short = dict(good, mean=good["mean"][:-1])
    wrong_chain = json.loads(json.dumps(good))
    wrong_chain["error_layers"] = wrong_chain["point_nets"][0]  # 5 outputs where the error net needs 1
    no_layers = {k: v for k, v in good.items() if k != "error_layers"}
    bad_scale = dict(good, out_scale=[0.0] * N_OUTPUTS)
    cases = {
        "nan.json": (json.dumps(nan_layer), "MlpPickModel needs"),
        "short.json": (json.dumps(short), "MlpPickModel needs"),
        "chain.json": (json.dumps(wrong_chain), "MlpPickModel needs"),
        "nolayers.json": (json.dumps(no_layers), "not an MLP pick model"),
        "scale.json": (json.dumps(bad_scale), "MlpPickModel needs"),
        "kind.json": (json.dumps(dict(good, kind="forest")), "unknown pick model kind"),
        "text.json": ("not json {", "is not a pick model JSON"),
        "list.json": ("[1, 2]", "needs an object"),
    }
    for name, (text, message) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ValueError, match=message) as err:
            load_pick_model(str(tmp_path / name))
        assert "\n" not in str(err.value), name
    load_pick_model.cache_clear()


def test_ensemble_inference_is_the_members_mean_and_the_spread_raises_the_error():
    rng = np.random.default_rng(15)
    model = _random_mlp(rng, members=3, spread_weight=2.0)
    x = rng.normal(size=(6, N_MLP_FEATURES))
    singles = [
        dataclasses.replace(model, point_nets=(n,), spread_weight=0.0).predict(x) for n in model.point_nets
    ]
    stacked = np.stack(singles)
    out = model.predict(x)
    np.testing.assert_allclose(out[:, :5], stacked[:, :, :5].mean(axis=0), rtol=1e-12, atol=1e-12)
    spread = np.linalg.norm(stacked[:, :, :3].std(axis=0), axis=1)
    assert (spread > 0).all()
    ref_err = np.log(np.exp(singles[0][:, 5]) + 2.0 * spread)  # every single model has the same error net
    np.testing.assert_allclose(out[:, 5], ref_err, rtol=1e-12, atol=1e-12)
    assert (out[:, 5] > singles[0][:, 5]).all()
    np.testing.assert_allclose(model.predict(x[2]), out[2], rtol=1e-12, atol=1e-12)  # one row
    # K copies of one net: no spread, the one net's outputs
    same = dataclasses.replace(model, point_nets=(model.point_nets[0],) * 3)
    np.testing.assert_allclose(same.predict(x), singles[0], rtol=1e-12, atol=1e-12)
    assert model.net_outputs(x).shape == (3, 6, 5)
    # the stacked forward (one product per layer) equals each member's own forward
    z = (x - np.array(model.mean)) / np.array(model.scale)
    each = np.stack([mlp_forward(model._points[k], z) for k in range(3)])
    ref = each * np.array(model.out_scale[:5]) + np.array(model.out_mean[:5])
    np.testing.assert_allclose(model.net_outputs(x), ref, rtol=1e-12, atol=1e-12)


def test_ensemble_files_round_trip_the_one_net_file_loads_and_bad_ones_get_one_line_errors(tmp_path):
    rng = np.random.default_rng(16)
    model = _random_mlp(rng, members=2, spread_weight=1.5)
    x = rng.normal(size=(4, N_MLP_FEATURES))
    good = model.to_json()
    path = tmp_path / "ens.json"
    path.write_text(json.dumps({"model": good, "kind": "mlp"}))
    load_pick_model.cache_clear()
    loaded = load_pick_model(str(path))
    assert len(loaded.point_nets) == 2 and loaded.spread_weight == 1.5
    np.testing.assert_array_equal(loaded.predict(x), model.predict(x))
    # a file of the one-net model (point_layers, no spread_weight) is a one-member ensemble
    one = _random_mlp(rng)
    legacy = {k: v for k, v in one.to_json().items() if k not in ("point_nets", "spread_weight")}
    legacy["point_layers"] = one.to_json()["point_nets"][0]
    (tmp_path / "legacy.json").write_text(json.dumps(legacy))
    old = load_pick_model(str(tmp_path / "legacy.json"))
    assert len(old.point_nets) == 1
    np.testing.assert_array_equal(old.predict(x), one.predict(x))
    bad_member = json.loads(json.dumps(good))
    bad_member["point_nets"][1] = bad_member["error_layers"]  # a member with 1 output where 5 are needed
    cases = {
        "empty.json": (dict(good, point_nets=[]), "MlpPickModel needs"),
        "member.json": (bad_member, "MlpPickModel needs"),
        "negative.json": (dict(good, spread_weight=-1.0), "MlpPickModel needs"),
        "nan_spread.json": (dict(good, spread_weight=float("nan")), "MlpPickModel needs"),
        "not_list.json": (dict(good, point_nets={"a": 1}), "not an MLP pick model"),
        "no_nets.json": ({k: v for k, v in good.items() if k != "point_nets"}, "not an MLP pick model"),
    }
    for name, (d, message) in cases.items():
        (tmp_path / name).write_text(json.dumps(d))
        with pytest.raises(ValueError, match=message) as err:
            load_pick_model(str(tmp_path / name))
        assert "\n" not in str(err.value), name
    load_pick_model.cache_clear()


def test_mlp_features_do_not_see_the_pose_and_mirror_flips_y():
    rng = np.random.default_rng(12)
    fil, ball, cam = _head(rng)
    point, axis, centre = np.array([0.0, 0.0, 0.011]), np.array([0.0, 0.0, 1.0]), np.zeros(3)
    model = _random_mlp(rng)
    x0, _ = model.features(fil, ball, point, axis, centre, cam)
    assert x0.shape == (N_MLP_FEATURES,) and np.isfinite(x0).all()
    for k in range(3):
        rot = Rotation.random(random_state=20 + k)
        t = rng.normal(size=3)
        moved = [rot.apply(v) + t for v in (fil, ball, point)]
        x1, _ = model.features(*moved, rot.apply(axis), rot.apply(centre) + t, rot.apply(cam) + t)
        np.testing.assert_allclose(x1, x0, rtol=1e-9, atol=1e-9)
    # the mirror image of the head (y -> -y in its frame) is the head mirrored in the world
    fil_l, ball_l, centre_l, c, frame = head_local(fil, ball, point, axis, centre, cam)
    sample = HeadSample(fil_l, ball_l, centre_l, c, np.arange(5.0))
    twice = sample.mirrored().mirrored()
    np.testing.assert_array_equal(twice.fruit_ball, sample.fruit_ball)
    np.testing.assert_array_equal(twice.target, sample.target)
    reflect = np.eye(3) - 2.0 * np.outer(frame[1], frame[1])  # the world reflection across the frame's xz
    m = sample.mirrored()
    xm = mlp_features(m.filament, m.fruit_ball, m.centre, m.c)
    fil_w, ball_w, centre_w = (point + (v - point) @ reflect for v in (fil, ball, centre))
    xw, _ = model.features(fil_w, ball_w, point, axis, centre_w, cam)  # axis and camera lie on the plane
    np.testing.assert_allclose(xm, xw, rtol=1e-9, atol=1e-9)
    assert m.target[1] == -1.0 and m.target[4] == -4.0


def _synthetic_heads(rng: np.random.Generator, n: int) -> list[HeadSample]:
    """Heads whose true point sits over the ball's visible cap centroid shifted by a lean of the tuft."""
    heads = []
    for _ in range(n):
        lean = rng.normal(0.0, 3.0, size=2)
        ball = rng.normal([0.0, 0.0, -10.0], 4.0, size=(int(rng.integers(40, 90)), 3))
        ball[:, 0] = np.abs(ball[:, 0])  # the seen half
        fil = rng.normal([lean[0], lean[1], 8.0], 3.0, size=(int(rng.integers(30, 60)), 3))
        target = np.array(
            [lean[0] * 0.8, lean[1] * 0.8, 0.5 * np.tanh(lean[0]), lean[0] * 0.2, lean[1] * 0.2]
        )
        heads.append(HeadSample(fil, ball, ball.mean(axis=0), float(rng.uniform(-0.3, 0.3)), target))
    return heads


def test_mlp_fit_is_deterministic_and_improves_its_training_heads():
    rng = np.random.default_rng(13)
    heads = _synthetic_heads(rng, 2 * N_MLP_FEATURES + 40)
    cfg = MlpConfig(hidden=16, epochs=40, folds=2)
    a = fit_mlp_pick_model(heads, cfg)
    b = fit_mlp_pick_model(heads, cfg)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    x, y = mlp_xy(heads)
    before = np.linalg.norm(y[:, :3], axis=1)
    after = np.linalg.norm(y[:, :3] - a.predict(x)[:, :3], axis=1)
    assert np.median(after) < 0.5 * np.median(before)
    assert rates(a, x, y)["within_3mm"] > rates(None, x, y)["within_3mm"]
    # the expected error ranks the heads: the worse half of the true residuals gets more
    e_hat = a.predict(x)[:, 5]
    worse = after > np.median(after)
    assert e_hat[worse].mean() > e_hat[~worse].mean()
    with pytest.raises(ValueError, match="at least"):
        fit_mlp_pick_model(heads[:10], cfg)


def test_ensemble_fit_is_deterministic_and_extends_the_one_net_fit():
    rng = np.random.default_rng(17)
    heads = _synthetic_heads(rng, 2 * N_MLP_FEATURES + 40)
    one = fit_mlp_pick_model(heads, MlpConfig(hidden=16, epochs=20))
    cfg = MlpConfig(hidden=16, epochs=20, members=3, spread_weight=2.0)
    a = fit_mlp_pick_model(heads, cfg)
    b = fit_mlp_pick_model(heads, cfg)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    assert len(a.point_nets) == 3 and a.spread_weight == 2.0 and one.spread_weight == 0.0
    # member 0 and the error net are the one-net fit's; the other members differ (their own seeds)
    assert a.point_nets[0] == one.point_nets[0] and a.error_layers == one.error_layers
    assert a.point_nets[1] != a.point_nets[0] and a.point_nets[2] != a.point_nets[1]
    x, y = mlp_xy(heads)
    assert rates(a, x, y)["within_3mm"] > rates(None, x, y)["within_3mm"]
    with pytest.raises(ValueError, match="members"):
        fit_mlp_pick_model(heads, MlpConfig(hidden=16, epochs=2, members=0))


def test_an_mlp_file_drives_pick_head(tmp_path):
    rng = np.random.default_rng(14)
    model = _random_mlp(rng)
    path = tmp_path / "mlp.json"
    path.write_text(json.dumps(model.to_json()))
    pts, labels, _, _ = synthetic_head(rng, rot=Rotation.from_euler("x", 30, degrees=True))
    cam = np.array([0.5, 0.0, 0.05])
    seen, lab = front_view(pts, labels)
    fil, ball = seen[lab == 0], seen[lab == 1]
    cfg = PickingConfig(variant="corrected", pick_model=str(path))
    with_model = pick_head(fil, ball, cfg, cam, clean=False)
    plain = pick_head(fil, ball, dataclasses.replace(cfg, pick_model=None), cam, clean=False)
    feats = model.features(fil, ball, plain.point, plain.axis, plain.ball_center, cam)
    point, axis, err = model.correct(*feats, plain.point, cfg.pick_model_max_shift_m)
    np.testing.assert_allclose(with_model.point, point, atol=1e-12)
    np.testing.assert_allclose(with_model.axis, axis, atol=1e-12)
    assert with_model.expected_error_mm == pytest.approx(err)
    load_pick_model.cache_clear()
