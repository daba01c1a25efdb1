"""Domain randomisation: palettes, varieties, light and camera response, capture kinds, shifted sources."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, STEM
from safflower_env.plant import PRESETS, generate_plant
from safflower_env.plant.appearance import APPEARANCES, AppearanceConfig
from safflower_env.plant.config import TRAINING_VARIETIES, preset_config


def _organ_rgb(plant, organ: int) -> np.ndarray:
    used = np.unique(plant.faces[plant.face_label == organ])
    return plant.vertex_colors[used].astype(float)


def test_appearance_changes_colours_never_geometry():
    cfg = PRESETS["potted"]
    plants = [generate_plant(dataclasses.replace(cfg, appearance=APPEARANCES[k]), 21) for k in APPEARANCES]
    for p in plants[1:]:
        np.testing.assert_array_equal(p.vertices, plants[0].vertices)
        np.testing.assert_array_equal(p.faces, plants[0].faces)
        assert [h.picking_point.tolist() for h in p.heads] == [
            h.picking_point.tolist() for h in plants[0].heads
        ]
    assert not np.array_equal(plants[0].vertex_colors, plants[1].vertex_colors)
    again = generate_plant(cfg, 21)
    np.testing.assert_array_equal(again.vertex_colors, generate_plant(cfg, 21).vertex_colors)  # deterministic


def test_randomised_palettes_overlap_between_green_organs():
    """Over many plants the mean colours of fruit ball, leaf and stem overlap: colour cannot separate them."""
    means = {o: [] for o in (FRUIT_BALL, LEAF, STEM)}
    for seed in range(40):
        p = generate_plant(PRESETS["potted"], seed)
        for o in means:
            means[o].append(_organ_rgb(p, o).mean(axis=0))
    lo = {o: np.min(v, axis=0) for o, v in means.items()}
    hi = {o: np.max(v, axis=0) for o, v in means.items()}
    for a in means:
        for b in means:
            assert (np.minimum(hi[a], hi[b]) > np.maximum(lo[a], lo[b])).all(), (a, b)  # ranges intersect
    # within one plant the florets keep their stage colour: redder than green organs
    p = generate_plant(PRESETS["potted"], 3)
    fil = _organ_rgb(p, FILAMENT).mean(axis=0)
    assert fil[0] > fil[1]


def test_appearance_config_validates():
    with pytest.raises(ValueError, match="mode"):
        AppearanceConfig(mode="neon")
    with pytest.raises(ValueError, match="green_hue_deg"):
        AppearanceConfig(green_hue_deg=(200.0, 100.0))
    with pytest.raises(ValueError, match="mottle"):
        AppearanceConfig(mottle=(0.0, 0.9))


def test_mixed_preset_draws_training_varieties_and_random_cultivars():
    names = {id(PRESETS[v]): v for v in PRESETS}
    drawn = [names.get(id(preset_config("mixed", s)), "random") for s in range(200)]
    assert set(drawn) == {*TRAINING_VARIETIES, "random"}
    assert 0.35 < drawn.count("random") / len(drawn) < 0.65  # MIXED_RANDOM_FRACTION = 0.5
    assert "tall_spineless" not in TRAINING_VARIETIES
    assert preset_config("mixed", 5) == preset_config("mixed", 5)
    with pytest.raises(ValueError, match="unknown plant preset"):
        preset_config("giant", 0)
    tall = generate_plant(PRESETS["tall_spineless"], 0)
    assert tall.height_m >= 1.05 and len(tall.heads) >= 5


def test_random_cultivars_span_the_documented_envelope():
    configs = [preset_config("randomised", s) for s in range(300)]
    assert configs[7] == preset_config("randomised", 7) and configs[7] != configs[8]
    heights = np.array([c.height_m for c in configs])
    balls = np.array([c.head.fruit_ball_diameter_m for c in configs])
    # plant height 0.3-1.5 m, fruit ball 19.5-29 mm (safflower-morphology.md): both ends are reached
    assert heights.min() < 0.32 and heights.max() > 1.3 and heights.max() <= 1.5
    assert balls.min() >= 0.0195 - 1e-9 and balls.max() <= 0.029 + 1e-9
    assert balls[:, 0].min() < 0.021 and balls[:, 1].max() > 0.027
    assert any(c.leaf.spines_high == 0 for c in configs) and any(c.leaf.spines_high >= 8 for c in configs)
    assert any(c.head.bract_spine_m == 0 for c in configs) and any(c.head.bract_spine_m > 0 for c in configs)
    # stem diameter grows with the height
    stems = np.array([c.stem_base_diameter_m[0] for c in configs])
    assert np.corrcoef(heights[:, 0], stems)[0, 1] > 0.8
    for s in (0, 1, 2):
        plant = generate_plant(configs[s], s)
        assert configs[s].height_m[0] <= plant.height_m <= configs[s].height_m[1] + 1e-9
        assert len(plant.heads) >= 1


def test_camera_response_and_lights():
    import mujoco

    from safflower_env.sensors.photometric import (
        LIGHTINGS,
        RESPONSES,
        CameraResponse,
        apply_response,
        randomize_lights,
        sample_response,
    )

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (8, 9, 3)).astype(np.uint8)
    ident = CameraResponse(exposure=1.0, gains=np.ones(3), gamma=1.0, saturation=1.0, noise=0.0)
    np.testing.assert_array_equal(apply_response(img, ident, rng), img)
    dark = CameraResponse(exposure=0.5, gains=np.ones(3), gamma=1.0, saturation=1.0, noise=0.0)
    assert apply_response(img, dark, rng).mean() < img.mean() * 0.6
    grey = CameraResponse(exposure=1.0, gains=np.ones(3), gamma=1.0, saturation=0.0, noise=0.0)
    out = apply_response(img, grey, rng).astype(int)
    assert np.abs(out - out[..., :1]).max() <= 1
    r = sample_response(RESPONSES["randomised"], rng)
    assert 0.65 <= r.exposure <= 1.45 and r.gains.shape == (3,)

    spec = mujoco.MjSpec()
    for _ in range(2):
        spec.worldbody.add_light(type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=[0, 0, -1])
    model = spec.compile()
    before = model.light_diffuse.copy()
    randomize_lights(model, LIGHTINGS["randomised"], np.random.default_rng(1))
    assert not np.allclose(model.light_diffuse, before)
    assert (model.light_dir[:, 2] < 0).all()  # the sun and the fill shine from above
    low = LIGHTINGS["low_sun"]
    randomize_lights(model, low, np.random.default_rng(2))
    elev = np.degrees(np.arcsin(-model.light_dir[0, 2]))
    assert low.sun_elevation_deg[0] - 1e-6 <= elev <= low.sun_elevation_deg[1] + 1e-6


def test_photogrammetry_artifacts():
    from safflower_env.sensors.photogrammetry import PhotogrammetryConfig, photogrammetry_artifacts

    rng = np.random.default_rng(0)
    n = 4000
    xyz = np.column_stack([rng.uniform(0, 0.2, n), rng.uniform(0, 0.2, n), np.zeros(n)])
    labels = (xyz[:, 0] > 0.1).astype(np.int64)  # two organs touching along x = 0.1
    pts = np.column_stack([xyz, np.full((n, 3), 0.5)]).astype(np.float32)
    cfg = PhotogrammetryConfig(
        sigma_m=(0.0, 0.0), hole_prob=1.0, silhouette_fraction=0.0, floater_fraction=0.0
    )
    out, out_labels, _ = photogrammetry_artifacts(pts, labels, np.full(n, -1), rng, cfg)
    gone = len(pts) - len(out)
    assert gone > 0
    near = np.abs(xyz[:, 0] - 0.1) < cfg.hole_radius_m
    assert gone <= near.sum()  # holes only where two organs come close
    full, full_labels, inst = photogrammetry_artifacts(pts, labels, np.full(n, -1), np.random.default_rng(1))
    assert len(full) == len(full_labels) == len(inst) and np.isfinite(full).all()


def test_dataset_capture_kinds(tmp_path):
    from safflower_env.dataset import DatasetConfig, generate_dataset

    with pytest.raises(ValueError, match="cameras=1"):
        DatasetConfig(capture="dense", cameras=3)
    with pytest.raises(ValueError, match="lighting"):
        DatasetConfig(lighting="disco")
    kinds = {}
    for kind in ("fused", "surface"):
        cfg = DatasetConfig(plants=1, views=1, split="test", capture=kind, lighting="randomised",
                            response="randomised", width=160, height=120, preset="dwarf")  # fmt: skip
        summary = generate_dataset(tmp_path / kind, cfg)
        with np.load(summary.files["test"][0]) as d:
            kinds[kind] = (str(d["capture"]), d["camera_poses"].shape, len(d["points"]))
    assert kinds["fused"][0] == "fused" and kinds["fused"][1] == (3, 4, 4)
    assert (
        kinds["surface"][0] == "surface" and kinds["surface"][1] == (0, 4, 4) and kinds["surface"][2] >= 15000
    )


def test_primitives_single_view_sees_part_of_the_plant():
    from perception.data import single_view, synthetic_cloud

    rng = np.random.default_rng(0)
    pts, labels = synthetic_cloud(rng, 20000)
    seen, seen_labels = single_view(pts, labels, rng)
    assert 0 < len(seen) < len(pts) and len(seen) == len(seen_labels)
    assert set(np.unique(seen_labels)) <= set(np.unique(labels))


def test_radius_outlier_mask_matches_open3d():
    import open3d as o3d

    from perception.preprocess import radius_outlier_mask

    rng = np.random.default_rng(0)
    xyz = np.concatenate([rng.normal(0, 0.02, (3000, 3)), rng.uniform(-0.5, 0.5, (200, 3))])
    ours = radius_outlier_mask(xyz, 0.015, 3)
    _, kept = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz)).remove_radius_outlier(3, 0.015)
    ref = np.zeros(len(xyz), dtype=bool)
    ref[np.asarray(kept)] = True
    np.testing.assert_array_equal(ours, ref)
    assert 0 < ours.sum() < len(xyz)


def test_light_and_response_ranges_are_checked() -> None:
    from safflower_env.sensors.photometric import CameraResponseConfig, LightingConfig

    with pytest.raises(ValueError, match=r"LightingConfig\.ambient"):
        LightingConfig(ambient=(0.5, 0.2))
    with pytest.raises(ValueError, match=r"LightingConfig\.sun_elevation_deg"):
        LightingConfig(sun_elevation_deg=(10.0, 120.0))
    with pytest.raises(ValueError, match=r"LightingConfig\.warmth"):
        LightingConfig(warmth=(0.0, float("nan")))
    with pytest.raises(ValueError, match=r"CameraResponseConfig\.gamma"):
        CameraResponseConfig(gamma=(0.0, 1.0))
    assert LightingConfig(ambient=[0.2, 0.3]).ambient == (0.2, 0.3)  # lists stored as tuples
