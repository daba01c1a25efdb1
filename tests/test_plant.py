"""Tests of the procedural safflower plant: determinism, morphology, ground truth, files in and out, CLI."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, NO_INSTANCE, STAGES, STEM, stage_code
from safflower_env.plant import (
    PART_CODES,
    PRESETS,
    HeadConfig,
    LeafConfig,
    PlantConfig,
    StageShape,
    generate_plant,
)
from safflower_env.plant.io import export_plant, load_cloud, load_mesh, load_plant, sample_surface

SEEDS = range(50)
ARRAYS = ("vertices", "faces", "face_label", "face_instance", "vertex_colors", "face_part")


@pytest.fixture(scope="module")
def potted():
    return [generate_plant(PRESETS["potted"], s) for s in SEEDS]


@pytest.fixture(scope="module")
def field_plants():
    return [generate_plant(PRESETS["field"], s) for s in range(10)]


def _local(plant, head, mask):
    """Axial and radial coordinates (metres) of the vertices of faces `mask`, relative to the pick point."""
    idx = np.unique(plant.faces[mask])
    rel = plant.vertices[idx].astype(np.float64) - head.picking_point
    axial = rel @ head.axis
    radial = np.linalg.norm(rel - np.outer(axial, head.axis), axis=1)
    return axial, radial


def _head_mask(plant, head, part):
    return (plant.face_instance == head.id) & (plant.face_part == PART_CODES[part])


# ------------------------------------------------------------------------------------------------ determinism


def test_same_seed_same_plant_and_different_seed_differs():
    a, b, c = generate_plant(rng=7), generate_plant(rng=7), generate_plant(rng=8)
    for name in ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert [h.picking_point.tolist() for h in a.heads] == [h.picking_point.tolist() for h in b.heads]
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)
    # a Generator works and the stored seed reproduces the plant
    d = generate_plant(rng=np.random.default_rng(3))
    e = generate_plant(d.config, d.seed)
    assert np.array_equal(d.vertices, e.vertices)


def test_array_types_and_grouping(potted):
    p = potted[0]
    assert p.vertices.dtype == np.float32 and p.vertices.shape[1] == 3
    assert p.faces.dtype == np.int32 and p.faces.shape[1] == 3
    assert p.face_label.dtype == np.int8 and p.face_instance.dtype == np.int32
    assert p.vertex_colors.dtype == np.uint8 and p.vertex_colors.shape == p.vertices.shape
    assert p.faces.min() == 0 and p.faces.max() == len(p.vertices) - 1
    # grouped by class, no vertex shared between classes
    assert np.all(np.diff(p.face_label) >= 0)
    for label in range(4):
        f = p.faces[p.face_label == label]
        others = p.faces[p.face_label != label]
        assert not np.intersect1d(f, others).size
    assert p.config == PlantConfig()


# ------------------------------------------------------------------------------------------------ morphology


def test_drawn_sizes_in_configured_ranges(potted):
    cfg = PRESETS["potted"]
    hc = cfg.head
    n_heads = []
    for p in potted:
        assert cfg.height_m[0] <= p.height_m <= cfg.height_m[1]
        stem = p.vertices[np.unique(p.faces[p.face_part == PART_CODES["main_stem"]])]
        assert stem[:, 2].max() == pytest.approx(p.height_m, abs=2e-3)
        n_heads.append(len(p.heads))
        for h in p.heads:
            assert hc.fruit_ball_diameter_m[0] <= h.fruit_ball_diameter_m <= hc.fruit_ball_diameter_m[1]
            assert hc.fruit_ball_height_m[0] <= h.fruit_ball_height_m <= hc.fruit_ball_height_m[1]
            assert hc.neck_diameter_m[0] <= h.neck_diameter_m <= hc.neck_diameter_m[1]
            assert hc.floret_length_m[0] <= h.floret_length_m <= hc.floret_length_m[1]
            assert h.stage in STAGES
            assert h.harvestable == cfg.harvestable(h.stage)
    assert [h.id for h in potted[0].heads] == list(range(len(potted[0].heads)))
    assert 3 <= min(n_heads) and max(n_heads) <= cfg.max_heads
    assert np.mean(n_heads) >= 4


def test_measured_geometry_matches_drawn_sizes(potted):
    """Fruit-ball extent, neck, tuft spread and floret length measured on the faces agree within 10 %."""
    hc = PRESETS["potted"].head
    sides = hc.floret_sides
    checked = dict.fromkeys(STAGES, 0)
    for p in potted:
        for h in p.heads:
            axial, radial = _local(p, h, _head_mask(p, h, "involucre"))
            assert axial.max() - axial.min() == pytest.approx(h.fruit_ball_height_m, rel=0.1)
            assert 2 * radial.max() == pytest.approx(h.fruit_ball_diameter_m, rel=0.1)
            top = axial > -5e-4
            assert 2 * radial[top].max() == pytest.approx(h.neck_diameter_m, rel=0.1)
            # ball centre halfway along the involucre
            assert (
                np.linalg.norm(h.ball_center - (h.picking_point - h.axis * h.fruit_ball_height_m / 2)) < 1e-6
            )
            # tuft spread: radial extent of floret surfaces (tube radius < 1 mm on a ~20-60 mm spread)
            fmask = _head_mask(p, h, "floret")
            f_axial, f_radial = _local(p, h, fmask)
            assert 2 * f_radial.max() == pytest.approx(h.tuft_spread_m, rel=0.1)
            # floret length: arc length along the ring centroids of each floret tube
            idx = np.unique(p.faces[fmask])
            rings = p.vertices[idx].astype(np.float64).reshape(-1, hc.floret_rings, sides, 3).mean(axis=2)
            arc = np.linalg.norm(np.diff(rings, axis=1), axis=2).sum(axis=1)
            frac = p.config.head.stage_shape(h.stage).length_fraction
            assert np.all(arc >= h.floret_length_m * frac[0] * 0.9)
            assert np.all(arc <= h.floret_length_m * frac[1] * 1.1)
            assert hc.floret_count[0] <= len(arc) <= hc.floret_count[1]
            checked[h.stage] += 1
    assert all(n > 0 for n in checked.values()), checked


def test_stage_shapes(potted):
    """Bloom fans are about twice the ball; opening tufts are tight; wilting and decayed florets droop."""
    for p in potted:
        for h in p.heads:
            f_axial, f_radial = _local(p, h, _head_mask(p, h, "floret"))
            ratio = h.tuft_spread_m / h.fruit_ball_diameter_m
            if h.stage == "bloom":
                assert 1.5 <= ratio <= 2.6, ratio
            elif h.stage == "opening":
                assert ratio < 1.3, ratio
                assert f_axial.min() > -1e-3
            elif h.stage in ("wilting", "decayed"):
                assert f_axial.min() < f_axial.max() * 0.5  # tips come down again


def test_picking_point_at_ball_top_between_ball_and_tuft(potted):
    for p in potted:
        for h in p.heads:
            assert np.linalg.norm(h.axis) == pytest.approx(1.0, abs=1e-9)
            assert math.degrees(math.acos(h.axis[2])) <= 40.0 + 1e-6
            b_axial, _ = _local(p, h, (p.face_instance == h.id) & (p.face_label == FRUIT_BALL))
            assert abs(b_axial.max()) <= 1e-3  # within 1 mm of the top of the fruit ball along the axis
            f_axial, f_radial = _local(p, h, (p.face_instance == h.id) & (p.face_label == FILAMENT))
            # the florets start at the junction: their base rings sit on the neck
            assert np.min(np.abs(f_axial)) < 1e-3 and f_radial.min() < h.neck_diameter_m / 2
            if h.stage != "decayed":
                assert np.median(f_axial) > 0  # tuft above the picking point, ball below it
            assert (h.ball_center - h.picking_point) @ h.axis < 0


def test_heads_well_separated_in_potted(potted):
    for p in potted:
        trees = {}
        for h in p.heads:
            m = p.face_instance == h.id
            trees[h.id] = cKDTree(p.vertices[np.unique(p.faces[m])])
        for a in p.heads:
            fa = p.vertices[np.unique(p.faces[(p.face_instance == a.id) & (p.face_label == FILAMENT)])]
            for b in p.heads:
                if a.id != b.id:
                    dist, _ = trees[b.id].query(fa)
                    assert dist.min() > 0.005, (p.seed, a.id, b.id, dist.min())


def test_classes_instances_budgets_and_colliders(potted, field_plants):
    for p in potted + field_plants:
        assert set(np.unique(p.face_label)) == {FILAMENT, FRUIT_BALL, LEAF, STEM}
        head_faces = np.isin(p.face_label, (FILAMENT, FRUIT_BALL))
        assert np.all(p.face_instance[~head_faces] == NO_INSTANCE)
        assert set(np.unique(p.face_instance[head_faces])) == set(range(len(p.heads)))
        for c in p.colliders:
            assert c.kind in ("capsule", "ellipsoid", "sphere")
            assert np.linalg.norm(c.quat) == pytest.approx(1.0) and np.all(c.size >= 0)
            if c.organ in (FILAMENT, FRUIT_BALL):
                assert 0 <= c.head < len(p.heads)
        for h in p.heads:
            ball = [c for c in p.colliders if c.head == h.id and c.organ == FRUIT_BALL]
            assert len(ball) == 1 and np.allclose(ball[0].pos, h.ball_center)
    assert max(len(p.faces) for p in potted) <= 30000
    assert max(len(p.colliders) for p in potted) <= 80
    assert max(len(p.faces) for p in field_plants) <= 60000
    heads_field = [len(p.heads) for p in field_plants]
    assert max(heads_field) > 8 and max(heads_field) <= 20
    assert np.mean([p.height_m for p in field_plants]) == pytest.approx(0.9, abs=0.15)


def test_no_degenerate_faces_and_colliders_cover_organs(potted):
    for p in potted[:20]:
        tri = p.vertices[p.faces].astype(np.float64)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        assert area.min() > 1e-10  # m^2: no zero-area triangles (bad normals in renderers)
        for h in p.heads:
            (ball,) = [
                c for c in p.colliders if c.head == h.id and c.organ == FRUIT_BALL and c.kind == "ellipsoid"
            ]
            w, x, y, z = ball.quat
            rot = np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                ]
            )
            assert np.allclose(rot[:, 2], h.axis, atol=1e-9)  # local z = head axis
            v = p.vertices[np.unique(p.faces[_head_mask(p, h, "involucre")])].astype(np.float64)
            local = (v - ball.pos) @ rot / ball.size
            assert np.all(np.sum(local**2, axis=1) <= 1.1)  # the ovoid lies (within 5 %) inside its ellipsoid
        stem = p.vertices[np.unique(p.faces[p.face_part == PART_CODES["main_stem"]])].astype(np.float64)
        caps = [c for c in p.colliders if c.kind == "capsule" and c.organ == STEM and c.head == NO_INSTANCE]
        dist = np.full(len(stem), np.inf)
        for c in caps:
            w, x, y, z = c.quat
            axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
            t = np.clip((stem - c.pos) @ axis, -c.size[1], c.size[1])
            d = np.linalg.norm(stem - (c.pos + np.outer(t, axis)), axis=1) - c.size[0]
            dist = np.minimum(dist, d)
        assert dist.max() < 0.004  # every main-stem vertex within 4 mm of a stem capsule


def test_stage_order_override_and_colours(potted):
    for p in potted:
        codes = [stage_code(h.stage) for h in p.heads]
        assert codes[0] == max(codes)  # the terminal head is the oldest
    cfg = dataclasses.replace(PRESETS["potted"], stage="bloom")
    p = generate_plant(cfg, 1)
    assert {h.stage for h in p.heads} == {"bloom"}
    colours = {}
    for stage in STAGES:
        q = generate_plant(dataclasses.replace(PRESETS["potted"], stage=stage), 2)
        colours[stage] = q.vertex_colors[np.unique(q.faces[q.face_label == FILAMENT])].astype(float).mean(0)
    assert colours["opening"][1] > colours["bloom"][1] > colours["wilting"][1]  # yellow -> orange -> red
    assert colours["decayed"].sum() < colours["wilting"].sum()  # dark
    leaf = p.vertex_colors[np.unique(p.faces[p.face_label == LEAF])].astype(float).mean(0)
    assert leaf[1] > leaf[0] and leaf[1] > leaf[2]  # green
    wilt_off = dataclasses.replace(PRESETS["potted"], stage="wilting", wilting_harvestable=False)
    assert not any(h.harvestable for h in generate_plant(wilt_off, 0).heads)
    assert not any(h.harvestable for h in generate_plant(dataclasses.replace(cfg, stage="decayed"), 0).heads)


# ------------------------------------------------------------------------------------------------ config


@pytest.mark.parametrize(
    ("factory", "field_name"),
    [
        (lambda: PlantConfig(height_m=(0.7, 0.3)), "height_m"),
        (lambda: PlantConfig(height_m=(0.01, 0.3)), "height_m"),
        (lambda: PlantConfig(primary_branches=(2.5, 4)), "primary_branches"),
        (lambda: PlantConfig(stage="flowering"), "stage"),
        (lambda: PlantConfig(stage_weights=(0, 0, 0, 0)), "stage_weights"),
        (lambda: PlantConfig(max_head_tilt_rad=2.0), "max_head_tilt_rad"),
        (lambda: PlantConfig(wilting_harvestable="yes"), "wilting_harvestable"),
        (lambda: HeadConfig(fruit_ball_diameter_m=(0.03, 0.02)), "fruit_ball_diameter_m"),
        (lambda: HeadConfig(floret_count=(0, 10)), "floret_count"),
        (
            lambda: HeadConfig(neck_diameter_m=(0.003, 0.012), fruit_ball_diameter_m=(0.01, 0.02)),
            "neck_diameter_m",
        ),
        (lambda: LeafConfig(cols=4), "cols"),
        (lambda: LeafConfig(length_m=(float("nan"), 0.1)), "length_m"),
        (lambda: StageShape(base_rgb=(300, 0, 0)), "base_rgb"),
    ],
)
def test_bad_config_names_the_field(factory, field_name):
    with pytest.raises(ValueError, match=field_name):
        factory()


def test_config_dict_round_trip_and_bad_inputs():
    cfg = PRESETS["field"]
    assert PlantConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="unknown keys"):
        PlantConfig.from_dict({"hieght_m": [0.3, 0.5]})
    with pytest.raises(ValueError, match="config"):
        generate_plant({"height_m": (0.3, 0.5)})
    with pytest.raises(ValueError, match="rng"):
        generate_plant(None, "seed")
    with pytest.raises(ValueError, match="seed"):
        generate_plant(None, -3)


# ------------------------------------------------------------------------------------------------ files


def test_export_load_round_trip_exact(tmp_path, potted):
    p = potted[4]
    written = export_plant(p, tmp_path)
    assert {"filament", "fruit_ball", "leaf", "stem", "json", "labelled_ply", "txt"} <= set(written)
    q = load_plant(tmp_path)
    for name in ARRAYS:
        a, b = getattr(p, name), getattr(q, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert q.seed == p.seed and q.height_m == p.height_m and q.config == p.config
    assert len(q.heads) == len(p.heads)
    for a, b in zip(p.heads, q.heads):
        for f in dataclasses.fields(a):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            assert np.array_equal(va, vb) if isinstance(va, np.ndarray) else va == vb, f.name
    assert len(q.colliders) == len(p.colliders)
    assert all(np.array_equal(a.pos, b.pos) and a.kind == b.kind for a, b in zip(p.colliders, q.colliders))
    meta = json.loads((tmp_path / "plant.json").read_text())
    assert meta["classes"] == ["filament", "fruit_ball", "leaf", "stem"]
    assert isinstance(meta["seed"], int) and isinstance(meta["height_m"], float)
    required = {"id", "stage", "harvestable", "picking_point", "axis", "fruit_ball_diameter_m",
                "fruit_ball_height_m", "neck_diameter_m", "tuft_spread_m", "floret_length_m"}  # fmt: skip
    for h in meta["heads"]:
        assert required <= set(h) and len(h["picking_point"]) == 3 and len(h["axis"]) == 3


def test_labelled_ply_and_txt_clouds(tmp_path, potted):
    p = potted[5]
    export_plant(p, tmp_path, n_points=3000)
    c = load_cloud(tmp_path / "plant_labelled.ply")
    assert c.points.shape == (3000, 6) and c.points.dtype == np.float32
    assert c.labels.dtype == np.int64 and set(np.unique(c.labels)) == {0, 1, 2, 3}
    assert 0.0 <= c.points[:, 3:].min() and c.points[:, 3:].max() <= 1.0
    head_pts = np.isin(c.labels, (FILAMENT, FRUIT_BALL))
    assert np.all(c.instance[~head_pts] == -1) and np.all(c.instance[head_pts] >= 0)
    # the sample lies on the surface: every point is close to a vertex of its own class
    for label in range(4):
        tree = cKDTree(p.vertices[np.unique(p.faces[p.face_label == label])])
        d, _ = tree.query(c.points[c.labels == label, :3])
        assert d.max() < 0.02
    t = load_cloud(tmp_path / "plant.txt")
    assert t.labels is None and np.allclose(t.points[:, :3], c.points[:, :3], atol=1e-6)
    assert np.allclose(t.points[:, 3:], c.points[:, 3:], atol=1.0 / 255)
    # 7-column rows with labels and rgb in 0..1
    rows = np.concatenate([c.points, c.labels[:, None].astype(np.float32)], 1)
    np.savetxt(tmp_path / "lab01.txt", rows, fmt="%.6f")
    u = load_cloud(tmp_path / "lab01.txt")
    assert np.array_equal(u.labels, c.labels) and np.allclose(u.points, c.points, atol=1e-5)
    # comma separated, 0..255 colours
    np.savetxt(tmp_path / "c.csv", np.c_[c.points[:, :3], c.points[:, 3:] * 255], fmt="%.5f", delimiter=",")
    assert np.allclose(load_cloud(tmp_path / "c.csv").points[:, 3:], c.points[:, 3:], atol=1e-4)


def test_ascii_ply_without_labels_and_sample_surface(tmp_path, potted):
    text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    text += "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    text += "0 0 0 255 0 0\n1 2 3 0 255 0\n0.5 0.5 0.5 0 0 255\n"
    (tmp_path / "a.ply").write_text(text)
    c = load_cloud(tmp_path / "a.ply")
    assert c.labels is None and c.points.shape == (3, 6)
    assert np.allclose(c.points[1], [1, 2, 3, 0, 1, 0])
    p = potted[6]
    a = sample_surface(p, 4000, rng=1)
    b = sample_surface(p, 4000, rng=1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    # area weighting: class fractions of the sample match class area fractions
    tri = p.vertices[p.faces].astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    frac = np.bincount(p.face_label, weights=area, minlength=4) / area.sum()
    got = np.bincount(a[1], minlength=4) / 4000
    assert np.allclose(frac, got, atol=0.03)


def test_load_mesh_formats(tmp_path, potted):
    import trimesh

    p = potted[7]
    export_plant(p, tmp_path, n_points=100)
    m = load_mesh(tmp_path / "fruit_ball.ply")
    vb, fb = p.submesh(FRUIT_BALL)
    assert np.array_equal(m.vertices, vb) and np.array_equal(m.faces, fb)
    assert np.all(m.face_label == FRUIT_BALL) and m.vertex_colors.dtype == np.uint8
    tm = trimesh.Trimesh(vb, fb, process=False)
    tm.export(tmp_path / "ball.stl")
    tm.export(tmp_path / "ball.obj")
    for name in ("ball.stl", "ball.obj"):
        mm = load_mesh(tmp_path / name)
        assert mm.faces.shape == fb.shape and mm.face_label is None
        assert np.allclose(
            np.sort(mm.vertices[mm.faces].reshape(-1, 3), 0), np.sort(vb[fb].reshape(-1, 3), 0), atol=1e-5
        )


def test_sample_plant_asset_matches_generator():
    """Golden file: the packaged sample plant equals a fresh `generate_plant(potted, 5)` (if stale, regenerate
    it: `safflower plant --seed 5 --out assets/sample_plants/potted_seed5 --points 1000 --no-preview
    --force`)."""
    from importlib.resources import files

    sample = load_plant(files("assets") / "sample_plants" / "potted_seed5")
    fresh = generate_plant(PRESETS["potted"], 5)
    assert sample.seed == 5 and sample.config == PRESETS["potted"]
    for name in ("faces", "face_label", "face_instance", "face_part"):
        assert np.array_equal(getattr(sample, name), getattr(fresh, name)), name
    assert np.allclose(sample.vertices, fresh.vertices, atol=1e-6)
    assert np.abs(sample.vertex_colors.astype(int) - fresh.vertex_colors).max() <= 1
    assert [h.stage for h in sample.heads] == [h.stage for h in fresh.heads]
    assert np.allclose(
        [h.picking_point for h in sample.heads], [h.picking_point for h in fresh.heads], atol=1e-9
    )


def test_bad_files_raise_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.ply"):
        load_cloud(tmp_path / "nope.ply")
    with pytest.raises(FileNotFoundError, match="missing"):
        load_plant(tmp_path / "missing")
    (tmp_path / "empty.txt").write_text("")
    with pytest.raises(ValueError, match="empty.txt.*empty"):
        load_cloud(tmp_path / "empty.txt")
    (tmp_path / "cols.txt").write_text("0 0 0 1 1\n1 1 1 1 1\n")
    with pytest.raises(ValueError, match=r"cols.txt.*5 columns"):
        load_cloud(tmp_path / "cols.txt")
    (tmp_path / "ragged.txt").write_text("0 0 0 1 1 1\n1 1 1 1 1\n")
    with pytest.raises(ValueError, match="ragged.txt.*column counts"):
        load_cloud(tmp_path / "ragged.txt")
    (tmp_path / "word.txt").write_text("0 0 zero 1 1 1\n")
    with pytest.raises(ValueError, match="non-numeric"):
        load_cloud(tmp_path / "word.txt")
    (tmp_path / "big.txt").write_text("0 0 0 300 1 1\n")
    with pytest.raises(ValueError, match="above 255"):
        load_cloud(tmp_path / "big.txt")
    (tmp_path / "lab.txt").write_text("0 0 0 1 1 1 0.5\n")
    with pytest.raises(ValueError, match="integers"):
        load_cloud(tmp_path / "lab.txt")
    (tmp_path / "junk.ply").write_bytes(b"\x00\x01garbage")
    with pytest.raises(ValueError, match="junk.ply.*not a PLY"):
        load_cloud(tmp_path / "junk.ply")
    (tmp_path / "nohead.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 2\n")
    with pytest.raises(ValueError, match="end_header"):
        load_cloud(tmp_path / "nohead.ply")
    good = "ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nproperty float y\n"
    good += "property float z\nend_header\n"
    (tmp_path / "short.ply").write_bytes(good.encode() + np.zeros(7, np.float32).tobytes())
    with pytest.raises(ValueError, match="short.ply.*ends early"):
        load_cloud(tmp_path / "short.ply")
    noxyz = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nend_header\n1\n"
    (tmp_path / "noxyz.ply").write_text(noxyz)
    with pytest.raises(ValueError, match="x, y, z"):
        load_cloud(tmp_path / "noxyz.ply")
    (tmp_path / "x.obj").write_text("this is not an obj\n")
    with pytest.raises(ValueError, match="x.obj"):
        load_mesh(tmp_path / "x.obj")
    xyz_props = "property float x\nproperty float y\nproperty float z"
    (tmp_path / "pts.ply").write_text(
        noxyz.replace("property float a", xyz_props).replace("\n1\n", "\n1 2 3\n")
    )
    with pytest.raises(ValueError, match="no 'face'"):
        load_mesh(tmp_path / "pts.ply")
    with pytest.raises(ValueError, match="unsupported"):
        (tmp_path / "a.xyzw").write_text("1")
        load_cloud(tmp_path / "a.xyzw")
    (tmp_path / "plantdir").mkdir()
    (tmp_path / "plantdir" / "plant.json").write_text("{not json")
    with pytest.raises(ValueError, match="plant.json.*corrupt"):
        load_plant(tmp_path / "plantdir")


# ------------------------------------------------------------------------------------------------ CLI


def test_cli_dispatcher_and_errors(tmp_path, capsys):
    from safflower_cli import main

    assert main(["plant", "--seed", "2", "--preset", "field", "--out", str(tmp_path), "--no-preview"]) == 0
    assert "plant.json" in capsys.readouterr().out
    assert load_plant(tmp_path).config == PRESETS["field"]
    assert main(["plant", "--seed", "-1", "--out", str(tmp_path / "x")]) == 2
    assert "seed" in capsys.readouterr().err


def test_cli_writes_export_and_preview(tmp_path, capsys):
    from safflower_cli import plant as cli

    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(["--seed", "3", "--stage", "bloom", "--out", str(tmp_path), "--points", "2000"])
    assert cli.run(args) == 0
    out = capsys.readouterr().out
    for name in ("preview.png", "plant.json", "plant_labelled.ply", "plant.txt", "stem.ply"):
        assert (tmp_path / name).is_file() and name in out
    import matplotlib.image

    img = matplotlib.image.imread(tmp_path / "preview.png")
    assert img.shape[0] > 300 and img.shape[1] > 2 * img.shape[0]
    assert img[..., :3].std() > 0.05  # not a blank picture
    q = load_plant(tmp_path)
    assert {h.stage for h in q.heads} == {"bloom"}
