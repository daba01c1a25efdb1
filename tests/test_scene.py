"""Tests of the arm MJCF and the scene builder (safflower_env.scene)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from plant_fixtures import make_test_plant

from safflower_env.labels import CLASS_NAMES, FILAMENT, FRUIT_BALL, LEAF, STEM
from safflower_env.robot import arm_scene_xml_path, arm_xml_path
from safflower_env.scene import SceneConfig, build_scene, names
from safflower_env.sensors import SensorRigConfig

# Imported after safflower_env: MuJoCo picks its GL backend at import, and safflower_env sets the headless
# default (MUJOCO_GL=egl) first, so later rendering tests in the same process keep working.
mujoco = pytest.importorskip("mujoco")

DH_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
DH_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def _dh_flange(q: np.ndarray) -> np.ndarray:
    """(4, 4) flange pose in the base frame from the standard DH product."""
    t = np.eye(4)
    for theta, d, a, alpha in zip(q, DH_D, DH_A, DH_ALPHA):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        t = t @ np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
        )
    return t


def _warnings(data: mujoco.MjData) -> list[int]:
    return [int(w.number) for w in data.warning]


def _translated(plant, offset):
    """Copy of `plant` moved by `offset` (plant frame), ground truth and colliders included."""
    off = np.asarray(offset, dtype=np.float64)
    heads = [
        dataclasses.replace(h, picking_point=h.picking_point + off, ball_center=h.ball_center + off)
        for h in plant.heads
    ]
    cols = [dataclasses.replace(c, pos=c.pos + off) for c in plant.colliders]
    return dataclasses.replace(
        plant, vertices=(plant.vertices + off).astype(np.float32), heads=heads, colliders=cols
    )


@pytest.fixture(scope="module")
def plant():
    return make_test_plant()


@pytest.fixture(scope="module")
def scene(plant):
    return build_scene(plant)


def test_assets_locate_and_compile():
    for path in (arm_xml_path(), arm_scene_xml_path()):
        model = mujoco.MjModel.from_xml_path(str(path))
        assert model.nu == 6 and model.nkey == 1
    with pytest.raises(FileNotFoundError, match="nope.xml"):
        from safflower_env.assets import asset_path

        asset_path("assets.arms.ur5e_cutter", "nope.xml")


def test_arm_kinematics_match_ur5e_dh():
    model = mujoco.MjModel.from_xml_path(str(arm_xml_path()))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    flange = model.body("flange").id
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 6)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        t = _dh_flange(q)
        np.testing.assert_allclose(data.xpos[flange], t[:3, 3], atol=1e-6)
        np.testing.assert_allclose(data.xmat[flange].reshape(3, 3), t[:3, :3], atol=1e-6)
    # The TCP lies 0.11 m along the tool axis (flange +z).
    tcp = model.site("tcp").id
    np.testing.assert_allclose(
        data.site_xpos[tcp], data.xpos[flange] + 0.11 * data.xmat[flange].reshape(3, 3)[:, 2]
    )


def test_arm_ctrlrange_equals_joint_range_and_classes(scene):
    m, arm = scene.model, scene.robot.names
    for j, a in zip(arm.joints, arm.actuators):
        np.testing.assert_allclose(m.actuator(a).ctrlrange, m.joint(j).range)
    arm_geoms = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith(arm.prefix)]
    assert len(arm_geoms) > 10
    for g in arm_geoms:
        if m.geom_group[g] == 2:
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
        else:
            assert m.geom_group[g] == 3 and m.geom_contype[g] == 2 and m.geom_conaffinity[g] == 5


def test_home_keyframe_faces_the_plant(scene):
    tcp = scene.tcp_pos()
    az = scene.config.arm_azimuth_rad
    arm_dir = np.array([math.cos(az), math.sin(az)])
    rel = (tcp - scene.plant_positions[0])[:2]
    # TCP on the plant's side of the arm, on the line from the plant to the arm, tool axis toward the plant.
    assert 0.1 < rel @ arm_dir < scene.config.arm_distance_m - 0.2
    assert abs(rel[0] * arm_dir[1] - rel[1] * arm_dir[0]) < 0.005
    assert scene.tcp_axis()[:2] @ -arm_dir > 0.99
    heights = [scene.plant_positions[0, 2] + h.picking_point[2] for h in scene.plants[0].heads]
    assert min(heights) - 0.15 < tcp[2] < max(heights) + 0.15


def test_position_servos_track_at_20hz(scene):
    m, d = scene.model, scene.data
    scene.reset()
    q0 = d.qpos[scene.arm_qpos_adr].copy()
    d.ctrl[scene.arm_actuators] = q0 + 0.05
    peak = np.zeros(6)
    for k in range(100):  # 0.2 s = 4 control steps at 20 Hz
        mujoco.mj_step(m, d)
        frac = (d.qpos[scene.arm_qpos_adr] - q0) / 0.05
        peak = np.maximum(peak, frac)
        if k == 24:  # one 50 ms control step
            assert np.all(frac > 0.85), frac
    assert np.all(np.abs(frac - 1) < 0.02), frac
    assert np.all(peak < 1.1), peak
    scene.reset()


@pytest.mark.parametrize(
    "config",
    [
        SceneConfig(),
        SceneConfig(wind_joints=True),
        SceneConfig(wind_joints=True, timestep_s=0.01),  # the env's default: 20 Hz x frame_skip 5
        SceneConfig(layout="row", rig=SensorRigConfig.preset("rig3_wrist")),
    ],
    ids=["potted", "wind", "wind_10ms", "row"],
)
def test_one_second_of_random_control_has_no_warnings(plant, config):
    plants = [plant] if config.layout == "potted" else [make_test_plant(i) for i in range(5)]
    scene = build_scene(plants, config)
    m, d = scene.model, scene.data
    rng = np.random.default_rng(1)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    home = d.ctrl.copy()
    steps_per_ctrl = round(0.05 / m.opt.timestep)  # 20 Hz control
    for _ in range(20):  # 1 s
        # Pseudo-random targets around home (+-0.5 rad) within the ctrl range, held for one control step.
        d.ctrl[:] = np.clip(home + rng.uniform(-0.5, 0.5, m.nu), lo, hi)
        mujoco.mj_step(m, d, nstep=steps_per_ctrl)
    assert _warnings(d) == [0] * len(d.warning)
    assert np.all(np.isfinite(d.qpos))


def test_scene_names_and_lookup_arrays(scene, plant):
    m, arm = scene.model, scene.robot.names
    for name in (
        names.FLOOR_GEOM,
        names.POT_GEOM,
        names.PEDESTAL_GEOM,
        names.SOIL_GEOM,
        *arm.cutter_geoms,
    ):
        scene.id("geom", name)
    for name in (*arm.bodies, names.ARM_MOUNT_BODY, names.POT_BODY, names.plant_body(0)):
        scene.id("body", name)
    for j in arm.joints:
        scene.id("joint", j)
        scene.id("actuator", j)
    for name in (arm.tcp_site, *(names.head_site(0, h.id) for h in plant.heads)):
        scene.id("site", name)
    assert scene.sensor_cameras == ("sensor0",)
    assert scene.camera_ids == {n: scene.id("camera", n) for n in ("sensor0", names.RENDER_CAMERA)}
    scene.id("camera", names.RENDER_CAMERA)
    assert names.RENDER_CAMERA not in scene.sensor_cameras
    with pytest.raises(KeyError, match="no geom named 'nope'"):
        scene.id("geom", "nope")
    # One mesh geom per (organ, head) group, visual only, textured with the plant's vertex colours.
    groups = set(zip(plant.face_label.tolist(), plant.face_instance.tolist()))
    meshes = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    assert len(meshes) == len(groups)
    for g in meshes:
        organ, head = int(scene.geom_organ[g]), int(scene.geom_head[g])
        assert (organ, head) in groups
        assert m.geom(g).name == names.organ_geom(0, organ, head)
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
        mat = m.geom_matid[g]
        assert m.material(mat).name == f"plant0_{CLASS_NAMES[organ]}"
        assert m.texture(m.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB]).name == "plant0_colors"
        if head >= 0:
            assert m.geom_bodyid[g] == scene.head_bodies[(0, head)]
    # Colliders: one per Plant.colliders entry, named by organ, colliding with the arm only.
    cols = np.flatnonzero(scene.geom_is_collider)
    assert len(cols) == len(plant.colliders)
    for g in cols:
        assert CLASS_NAMES[scene.geom_organ[g]] in m.geom(g).name
        assert m.geom_contype[g] == 4 and m.geom_conaffinity[g] == 2
    assert np.all(scene.geom_organ[scene.geom_plant < 0] == -1)
    assert set(scene.geom_organ[cols].tolist()) == {FILAMENT, FRUIT_BALL, LEAF, STEM}


def test_picking_sites_match_ground_truth(scene, plant):
    pts, axes = scene.picking_points(0)
    for h, p, a in zip(plant.heads, pts, axes):
        np.testing.assert_allclose(p, scene.plant_positions[0] + h.picking_point, atol=1e-9)
        np.testing.assert_allclose(a, h.axis, atol=1e-9)
    t = scene.plant_to_world(0)
    np.testing.assert_allclose(t[:3, 3], [0.0, 0.0, scene.config.pot_height_m])


def test_arm_contact_with_filament_collider_is_classified(plant):
    probe = build_scene(plant)
    tcp_plant = probe.tcp_pos() - probe.plant_positions[0]
    # Move the plant so that head 0's filament collider centre sits on the home TCP.
    fil = next(c for c in plant.colliders if c.organ == FILAMENT and c.head == 0)
    scene = build_scene(_translated(plant, tcp_plant - fil.pos))
    mujoco.mj_forward(scene.model, scene.data)
    contacts = scene.arm_contacts()
    assert ("filament", 0, 0) in contacts
    assert all(organ in CLASS_NAMES for organ, _, _ in contacts)
    # Plant colliders never touch each other, the pot or the floor.
    m, d = scene.model, scene.data
    for c in d.contact[: d.ncon]:
        bodies = {m.body(m.geom_bodyid[g]).name for g in (c.geom1, c.geom2)}
        assert any(b.startswith(scene.robot.prefix) for b in bodies), bodies


def _arm_plant_pairs(scene) -> set[tuple[int, int]]:
    d = scene.data
    return {
        tuple(sorted((int(g1), int(g2))))
        for g1, g2 in d.contact.geom[: d.ncon]
        if (scene.geom_organ[g1] >= 0) != (scene.geom_organ[g2] >= 0)
    }


def test_sensed_plant_contacts_are_found_but_never_simulated(plant):
    """plant_contact="sensed": the physics skips arm-plant pairs (no constraint, no force), and the sensing
    pass finds exactly the pairs the compliant physics finds at the same pose."""
    probe = build_scene(plant)
    fil = next(c for c in plant.colliders if c.organ == FILAMENT and c.head == 0)
    moved = _translated(plant, probe.tcp_pos() - probe.plant_positions[0] - fil.pos)
    compliant = build_scene(moved)
    sensed = build_scene(moved, SceneConfig(plant_contact="sensed"))
    masks = [a.copy() for a in (sensed.model.geom_contype, sensed.model.geom_conaffinity)]
    mujoco.mj_forward(compliant.model, compliant.data)
    mujoco.mj_forward(sensed.model, sensed.data)
    want = _arm_plant_pairs(compliant)
    assert want  # the cutter sits in head 0's florets
    assert not _arm_plant_pairs(sensed)  # the physics never tests them ...
    sensed.sense_contacts()
    assert _arm_plant_pairs(sensed) == want  # ... the sensing pass finds the same pairs
    assert sorted(sensed.arm_contacts()) == sorted(compliant.arm_contacts())  # the order may differ
    # The physics' masks are back after the pass (the next step skips the plant again).
    np.testing.assert_array_equal(sensed.model.geom_contype, masks[0])
    np.testing.assert_array_equal(sensed.model.geom_conaffinity, masks[1])
    c = mujoco.mjtConstraint
    contact_rows = (c.mjCNSTR_CONTACT_FRICTIONLESS, c.mjCNSTR_CONTACT_PYRAMIDAL, c.mjCNSTR_CONTACT_ELLIPTIC)
    for _ in range(3):
        mujoco.mj_step(sensed.model, sensed.data, 5)
        assert not _arm_plant_pairs(sensed)
        assert not np.isin(sensed.data.efc_type[: sensed.data.nefc], [int(r) for r in contact_rows]).any()
    mujoco.mj_step(compliant.model, compliant.data, 5)
    assert np.isin(compliant.data.efc_type[: compliant.data.nefc], [int(r) for r in contact_rows]).any()
    # Compliant and rigid scenes have nothing to sense: the call leaves their contacts as the physics found.
    before = _arm_plant_pairs(compliant)
    compliant.sense_contacts()
    assert _arm_plant_pairs(compliant) == before
    with pytest.raises(ValueError, match="plant_contact"):
        SceneConfig(plant_contact="soft")


def test_wind_joints_spring_back(plant):
    scene = build_scene(plant, SceneConfig(wind_joints=True))
    m, d = scene.model, scene.data
    jid = scene.id("joint", names.head_wind_joint(0, 0, "x"))
    np.testing.assert_allclose(d.qpos[scene.arm_qpos_adr], m.key_qpos[scene.home_key][scene.arm_qpos_adr])
    rest, _ = scene.picking_points(0)
    d.qpos[m.jnt_qposadr[jid]] = 0.3
    mujoco.mj_forward(m, d)
    moved, _ = scene.picking_points(0)
    assert np.linalg.norm(moved[0] - rest[0]) > 0.005
    mujoco.mj_step(m, d, nstep=1000)  # 2 s: the damped spring settles (gravity sags it slightly)
    settled, _ = scene.picking_points(0)
    assert np.linalg.norm(settled[0] - rest[0]) < 0.005
    assert _warnings(d) == [0] * len(d.warning)


def test_row_layout_spacing_and_target_in_middle():
    plants = [make_test_plant(i) for i in range(7)]
    config = SceneConfig(layout="row", row_spacing_m=0.35, in_row_spacing_m=0.12, row_count=2)
    scene = build_scene(plants, config)
    xy = scene.plant_positions[:, :2]
    np.testing.assert_allclose(xy[0], 0.0)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
    assert d.min() == pytest.approx(0.12)
    # Neighbours on both sides of the target in its row; nothing between the target and the arm.
    arm_dir = np.array([math.cos(config.arm_azimuth_rad), math.sin(config.arm_azimuth_rad)])
    along_row = xy @ np.array([-arm_dir[1], arm_dir[0]])
    assert (along_row > 0.05).any() and (along_row < -0.05).any()
    assert np.all(xy @ arm_dir < 1e-9)
    scene.id("geom", names.BED_GEOM)


def test_config_validation():
    with pytest.raises(ValueError, match="row_spacing_m"):
        SceneConfig(row_spacing_m=0.5)
    with pytest.raises(ValueError, match="layout"):
        SceneConfig(layout="field")
    with pytest.raises(ValueError, match="arm_distance_m"):
        SceneConfig(arm_distance_m=2.0)
    with pytest.raises(ValueError, match="exactly one plant"):
        build_scene([make_test_plant(0), make_test_plant(1)])
    with pytest.raises(ValueError, match="at least one plant"):
        build_scene([])


# ------------------------------------------------------------------------------------------ user plants


def _write_obj(path, plant, with_instances):
    """OBJ with one object per run of faces of one (organ, head), in the plant's face order."""
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in plant.vertices]
    current = None
    for (a, b, c), label, inst in zip(plant.faces, plant.face_label, plant.face_instance):
        name = CLASS_NAMES[label] + (f"_{inst}" if with_instances and inst >= 0 else "")
        if name != current:
            lines.append(f"o {name}")
            current = name
        lines.append(f"f {a + 1} {b + 1} {c + 1}")
    path.write_text("\n".join(lines) + "\n")


def _assert_same_plant(loaded, plant, atol=1e-5):
    np.testing.assert_allclose(loaded.vertices, plant.vertices, atol=atol)
    np.testing.assert_array_equal(loaded.face_label, plant.face_label)
    assert len(loaded.heads) == len(plant.heads)
    # Heads are numbered by height; match them by picking point.
    for h in plant.heads:
        best = min(loaded.heads, key=lambda g: np.linalg.norm(g.picking_point - h.picking_point))
        np.testing.assert_allclose(best.picking_point, h.picking_point, atol=1e-3)
        np.testing.assert_allclose(best.axis, h.axis, atol=0.02)
        np.testing.assert_allclose(best.ball_center, h.ball_center, atol=1e-3)
        assert best.fruit_ball_height_m == pytest.approx(h.fruit_ball_height_m, abs=1e-3)
        same = loaded.face_instance[plant.face_instance == h.id]
        assert np.all(same == best.id)
    assert {c.organ for c in loaded.colliders} == {FILAMENT, FRUIT_BALL, LEAF, STEM}


def test_plant_from_ply_with_face_or_vertex_labels(tmp_path, plant):
    import trimesh

    from safflower_env.scene import plant_from_mesh

    mesh = trimesh.Trimesh(plant.vertices, plant.faces, vertex_colors=plant.vertex_colors, process=False)
    mesh.face_attributes["label"] = plant.face_label.astype(np.uint8)
    mesh.export(tmp_path / "faces.ply")
    loaded = plant_from_mesh(tmp_path / "faces.ply")
    _assert_same_plant(loaded, plant)
    np.testing.assert_array_equal(loaded.vertex_colors, plant.vertex_colors)

    vmesh = trimesh.Trimesh(plant.vertices, plant.faces, process=False)
    vlabel = np.zeros(len(plant.vertices), np.uint8)
    vlabel[plant.faces.ravel()] = np.repeat(plant.face_label, 3)
    vmesh.vertex_attributes["label"] = vlabel
    vmesh.export(tmp_path / "vertices.ply")
    _assert_same_plant(plant_from_mesh(tmp_path / "vertices.ply"), plant)

    trimesh.Trimesh(plant.vertices, plant.faces, process=False).export(tmp_path / "bare.ply")
    with pytest.raises(ValueError, match="no organ labels"):
        plant_from_mesh(tmp_path / "bare.ply")


def test_plant_from_obj_groups_and_organ_files(tmp_path, plant):
    import trimesh

    from safflower_env.scene import plant_from_mesh

    _write_obj(tmp_path / "plant.obj", plant, with_instances=True)
    loaded = plant_from_mesh(tmp_path / "plant.obj")
    _assert_same_plant(loaded, plant)
    np.testing.assert_array_equal(loaded.face_instance, plant.face_instance)  # ids given in the group names

    organ_dir = tmp_path / "organs"
    organ_dir.mkdir()
    for label, name in enumerate(CLASS_NAMES):
        v, f = plant.submesh(label)
        trimesh.Trimesh(v, f, process=False).export(organ_dir / f"{name}.ply")
    per_organ = plant_from_mesh(organ_dir)
    assert len(per_organ.heads) == 2
    assert np.bincount(per_organ.face_label).tolist() == np.bincount(plant.face_label).tolist()

    # Millimetres, y up: the same plant once scaled and rotated back.
    mm_y_up = plant.vertices[:, [0, 2, 1]] * np.array([1000.0, 1000.0, -1000.0])
    loaded_mm = plant_from_arrays_helper(mm_y_up, plant)
    np.testing.assert_allclose(loaded_mm.vertices, plant.vertices, atol=1e-5)
    # Any other up axis (-x: the plant's z turned onto -x) comes back the same way; unknown ones are refused.
    from perception.frames import up_rotation
    from safflower_env.scene import plant_from_arrays

    x_down = plant.vertices @ up_rotation("-x")  # rows v @ R = R.T v: the z-up plant as a -x-up file
    back = plant_from_arrays(x_down, plant.faces, plant.face_label, up_axis="-x")
    np.testing.assert_allclose(back.vertices, plant.vertices, atol=1e-6)
    with pytest.raises(ValueError, match="up_axis must be one of z, -z, y"):
        plant_from_arrays(plant.vertices, plant.faces, plant.face_label, up_axis="w")


def plant_from_arrays_helper(vertices, plant):
    from safflower_env.scene import plant_from_arrays

    return plant_from_arrays(vertices, plant.faces, plant.face_label, scale=0.001, up_axis="y")


def test_user_plant_builds_a_scene(tmp_path, plant):
    from safflower_env.scene import plant_from_arrays

    user = plant_from_arrays(plant.vertices + np.array([0.3, -0.2, 0.1]), plant.faces, plant.face_label)
    np.testing.assert_allclose(user.vertices, plant.vertices, atol=1e-6)  # recentred to the stem base
    scene = build_scene(user)
    assert len(scene.head_sites) == 2
    assert np.count_nonzero(scene.geom_is_collider) == len(user.colliders)
    with pytest.raises(ValueError, match="class ids"):
        plant_from_arrays(plant.vertices, plant.faces, np.full(len(plant.faces), 7))


def test_plant_from_exported_generated_plant(tmp_path):
    try:
        from safflower_env.plant import export_plant, generate_plant
    except ImportError:
        pytest.skip("safflower_env.plant generator not available yet")
    from safflower_env.scene import plant_from_mesh

    plant = generate_plant(rng=1)
    export_plant(plant, tmp_path)  # one PLY per organ (+ plant.json, ignored here)
    loaded = plant_from_mesh(tmp_path)
    assert len(loaded.heads) == len(plant.heads)
    truth = np.array([h.picking_point for h in plant.heads])
    found = np.array([h.picking_point for h in loaded.heads])
    err = np.linalg.norm(truth[:, None] - found[None], axis=-1).min(axis=1)
    assert np.all(err < 0.005), err  # measured from the mesh: top of the ball on the head axis
    assert len(build_scene(loaded).head_sites) == len(plant.heads)


def test_vertex_color_atlas_reproduces_vertex_colours():
    """Each face's corners sample exactly their vertex colours; the face centre gets their mean (Gouraud)."""
    from safflower_env.scene.plant_mjcf import vertex_color_atlas

    rng = np.random.default_rng(0)
    faces = rng.integers(0, 50, (37, 3))
    colors = rng.integers(40, 200, (50, 3)).astype(np.uint8)
    image, uv = vertex_color_atlas(faces, colors)
    h, w, _ = image.shape
    px = np.floor(uv * [w, h]).astype(int)  # texel of each corner (uv at texel centres)
    np.testing.assert_array_equal(image[px[..., 1], px[..., 0]], colors[faces])
    assert uv.shape == (37, 3, 2) and (uv > 0).all() and (uv < 1).all()
    # bilinear sample at a face's centroid in texel space = mean of the three corner colours
    fourth = colors[faces[:, 1]].astype(int) + colors[faces[:, 2]] - colors[faces[:, 0]]
    k = int(np.flatnonzero(((fourth >= 0) & (fourth <= 255)).all(axis=1))[0])  # a face without clipping
    centre = (uv[k] * [w, h] - 0.5).mean(axis=0)
    x0, y0 = np.floor(centre).astype(int)
    fx, fy = centre - [x0, y0]
    tex = image.astype(float)
    sample = (tex[y0, x0] * (1 - fx) * (1 - fy) + tex[y0, x0 + 1] * fx * (1 - fy)
              + tex[y0 + 1, x0] * (1 - fx) * fy + tex[y0 + 1, x0 + 1] * fx * fy)  # fmt: skip
    np.testing.assert_allclose(sample, colors[faces[k]].astype(float).mean(axis=0), atol=1e-6)


def test_the_robot_description_matches_its_mjcf():
    from safflower_env.robot import UR5E_CUTTER as robot

    model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path()))
    for j in robot.joints:
        assert model.joint(j).id >= 0 and model.actuator(j).id >= 0
    assert robot.actuators == robot.joints and robot.n_joints == 6
    for name in (*robot.bodies, robot.base_body, robot.flange_body):
        assert model.body(name).id >= 0
    for g in robot.cutter.collision_geoms:
        assert model.geom(g).id >= 0
    assert model.key(robot.home_key).id >= 0
    left, right = model.geom("blade_left_collision"), model.geom("blade_right_collision")
    tcp = model.site(robot.tcp_site)
    assert abs(right.pos[0] - left.pos[0]) == pytest.approx(robot.cutter.blade_gap_m)
    assert 2 * left.size[1] == pytest.approx(robot.cutter.blade_width_m)
    assert left.pos[2] + left.size[2] - tcp.pos[2] == pytest.approx(robot.cutter.blade_reach_m)


def test_fruit_ball_spheres_keep_each_ball_volume_and_change_nothing_else(plant, scene):
    """SceneConfig(fruit_ball_collider="sphere") (SafflowerPick-v1): every fruit-ball ellipsoid becomes the
    sphere of the same volume at the same place; every other geom is as built."""
    import mujoco

    spheres = build_scene(plant, SceneConfig(fruit_ball_collider="sphere"))
    a, b = scene.model, spheres.model
    assert a.ngeom == b.ngeom
    ell, sph = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID), int(mujoco.mjtGeom.mjGEOM_SPHERE)
    balls = (scene.geom_organ == FRUIT_BALL) & scene.geom_is_collider & (a.geom_type == ell)
    assert balls.any()
    np.testing.assert_array_equal(b.geom_type[balls], sph)
    np.testing.assert_allclose(b.geom_size[balls, 0] ** 3, a.geom_size[balls].prod(axis=1), rtol=1e-12)
    np.testing.assert_array_equal(b.geom_pos, a.geom_pos)
    np.testing.assert_array_equal(b.geom_type[~balls], a.geom_type[~balls])
    np.testing.assert_array_equal(b.geom_size[~balls], a.geom_size[~balls])
    with pytest.raises(ValueError, match="fruit_ball_collider"):
        SceneConfig(fruit_ball_collider="box")
