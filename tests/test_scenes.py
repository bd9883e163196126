"""Tabletop scenes: scene files, the merged mesh, the random generator and Newton settling, prompts naming an object
and its part, and regions among neighbours (votes only on the target, occluded views voting nothing)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from ifg_warp.objects.real_set import package_available
from ifg_warp.rendering import Cameras, look_at, render
from ifg_warp.scenes import (TABLE_INDEX, SceneError, SceneGenCfg, SceneObject, SceneRegionCfg, Table, TableScene,
                             TargetSegmenter, build_scene_mesh, dump_scene, footprint, footprints_apart, load_scene,
                             load_scene_object, parse_scene_prompt, random_scene, rest_report, save_scene,
                             scene_region, settle_scene, yaw_quaternion)
from ifg_warp.scenes.placement import separation

SMALL = SceneRegionCfg(n_views=16, regions=dict(width=128, height=128, elevation_deg=(25.0, 75.0)))


def handles_scene() -> TableScene:
    """A mug among two other objects that have a handle too (the built-in pan and hammer)."""
    return TableScene(Table(), [
        SceneObject(id="mug", builtin="mug", position=(0.02, -0.03, 0.0), quaternion=yaw_quaternion(0.4)),
        SceneObject(id="pan", builtin="pan", position=(-0.05, 0.16, 0.0), quaternion=yaw_quaternion(-0.3)),
        SceneObject(id="hammer", builtin="hammer", position=(0.05, -0.17, 0.0), quaternion=yaw_quaternion(2.6)),
    ], name="handles")


def area_scores(mesh, sel: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    a = mesh.trimesh.area_faces
    inter = a[sel & truth].sum()
    return inter / a[sel | truth].sum(), inter / max(a[sel].sum(), 1e-12), inter / a[truth].sum()


# ---------------------------------------------------------------------------------------------------------------------
# scene files


def test_scene_file_round_trip_yaml_and_json(tmp_path):
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.1))
    (tmp_path / "meshes").mkdir()
    box.export(tmp_path / "meshes" / "box.stl")
    pose = np.eye(4)
    pose[:3, :3] = trimesh.transformations.rotation_matrix(0.7, (0, 0, 1))[:3, :3]
    pose[:3, 3] = (0.2, -0.1, 0.0)
    scene = TableScene(Table(height=0.75, size=(1.0, 0.7)), [
        SceneObject(id="mug", builtin="mug", scale=0.9, position=(0.0, 0.0, 0.75), quaternion=yaw_quaternion(1.0)),
        SceneObject(id="kettle", real="teapot", category="kettle", position=(-0.2, 0.1, 0.75)),
        SceneObject(id="box", file="meshes/box.stl", units="m", parts={"top": "8-11", "sides": [0, 1, 2, 3]}).with_pose(pose),
    ], name="round_trip")
    for suffix in (".yaml", ".json"):
        path = save_scene(scene, tmp_path / f"scene{suffix}")
        back = load_scene(path)
        assert dump_scene(back) == dump_scene(scene)
        assert back.name == "round_trip" and back.table == scene.table
        assert np.allclose(back.object("box").pose, pose, atol=1e-12)
        assert back.object("box").parts == {"top": "8-11", "sides": "0,1,2,3"}
    # a 4x4 pose in the file is the same as position + quaternion; relative files are read from the file's folder
    text = (tmp_path / "scene.json").read_text()
    data = json.loads(text)
    o = data["objects"][2]
    del o["position"], o["quaternion"]
    o["pose"] = pose.tolist()
    (tmp_path / "posed.json").write_text(json.dumps(data))
    posed = load_scene(tmp_path / "posed.json")
    assert np.allclose(posed.object("box").pose, pose, atol=1e-9)
    box_mesh = load_scene_object(posed, posed.object("box"))
    assert box_mesh.part_names == ["top", "sides"] and (box_mesh.face_labels == 0).sum() == 4
    assert np.allclose(box_mesh.bounds[0], (-0.025, -0.02, 0.0)), "file objects are put in the object frame"


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["objects"][1].update(scale=-1.0), r"objects\[1\] \('pan'\).*scale"),
    (lambda d: d["objects"][1].update(id="mug"), "unique.*mug"),
    (lambda d: d.update(tables={}), "unknown key.*tables"),
    (lambda d: d["objects"][0].update(real="teapot"), "exactly one mesh source"),
    (lambda d: d["objects"][0].pop("builtin"), "exactly one mesh source"),
    (lambda d: d["objects"][0].update(builtin="kettle"), "builtin must be one of"),
    (lambda d: d.update(format="other 2"), "format must be"),
    (lambda d: d["objects"][2].update(quaternion=[0, 0, 0, 0]), r"objects\[2\].*quaternion"),
    (lambda d: d["objects"][2].update(pose=np.diag([1.0, 1.0, -1.0, 1.0]).tolist()), "both|rotation"),
    (lambda d: d["objects"][0].update(colour="red"), "no field 'colour'"),
    (lambda d: d["table"].update(size=[0.5]), r"table.*size"),
    (lambda d: d.update(objects=[]), "objects must be a non-empty list"),
    (lambda d: d["objects"][0].update(units="mm"), "file objects only"),
])
def test_bad_scene_files_name_the_field(tmp_path, edit, message):
    data = json.loads(dump_scene(handles_scene(), json_format=True))
    edit(data)
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(SceneError, match=message):
        load_scene(tmp_path / "bad.json")


def test_unreadable_scene_files_are_refused(tmp_path):
    (tmp_path / "s.yaml").write_text("objects: [unclosed\n")
    with pytest.raises(SceneError, match="not valid YAML"):
        load_scene(tmp_path / "s.yaml")
    (tmp_path / "s.txt").write_text("{}")
    with pytest.raises(SceneError, match="suffix"):
        load_scene(tmp_path / "s.txt")
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "missing.yaml")
    scene = TableScene(Table(), [SceneObject(id="b", file="nowhere.stl")], base_dir=str(tmp_path))
    with pytest.raises(SceneError, match="'b'.*not found"):
        build_scene_mesh(scene)


# ---------------------------------------------------------------------------------------------------------------------
# the merged mesh


def test_scene_mesh_keeps_each_faces_object_and_part():
    scene = handles_scene()
    sm = build_scene_mesh(scene)
    n_obj = [len(o.trimesh.faces) for o in sm.objects]
    assert sm.n_faces == sum(n_obj) + 12  # the table's box
    assert (sm.object_index[-12:] == TABLE_INDEX).all()
    names = sm.trimesh.metadata["part_names"]
    labels = sm.trimesh.metadata["face_labels"]
    for i, oid in enumerate(sm.ids):
        f = sm.object_faces(oid)
        assert (sm.object_index[f] == i).all() and len(f) == n_obj[i]
        handle = sm.objects[i].face_mask("handle")
        assert (labels[f][handle] == names.index(f"{oid}/handle")).all()
        assert np.array_equal(sm.to_object_faces(sm.to_scene_faces(np.flatnonzero(handle), oid), oid),
                              np.flatnonzero(handle))
        # vertices moved by the pose: the merged faces are the object's faces posed
        tri = sm.trimesh.triangles[f[:5]]
        own = sm.objects[i].trimesh.triangles[:5] @ sm.poses[i, :3, :3].T + sm.poses[i, :3, 3]
        assert np.allclose(tri, own)
    with pytest.raises(SceneError, match="outside object 'pan'"):
        sm.to_object_faces(sm.object_faces("mug")[:3], "pan")
    target = sm.target_mesh("pan").metadata["face_labels"]
    assert (target[sm.object_index != 1] == -1).all() and (target[sm.object_faces("pan")] >= 0).any()


# ---------------------------------------------------------------------------------------------------------------------
# the generator and settling


def test_generator_same_seed_same_scene_apart_on_the_table():
    cfg = SceneGenCfg(settle=False)
    a, b, c = random_scene(cfg, 7), random_scene(cfg, 7), random_scene(cfg, 8)
    assert dump_scene(a) == dump_scene(b)
    assert dump_scene(a) != dump_scene(c)
    for scene in (a, c):
        assert 3 <= len(scene.objects) <= 4 and len(set(o.name for o in scene.objects)) == len(scene.objects)
        sm = build_scene_mesh(scene, table=False)
        fps = []
        for i, om in enumerate(sm.objects):
            v = np.asarray(om.trimesh.vertices) @ sm.poses[i, :3, :3].T + sm.poses[i, :3, 3]
            assert abs(v[:, 2].min() - scene.table.height) < 1e-9, "each object stands on the table top"
            assert (np.abs(v[:, :2]) <= 0.5 * np.asarray(cfg.area) + 1e-9).all(), "inside the placement area"
            fps.append(footprint(v[:, :2]))
        for i in range(len(fps)):
            for j in range(i):
                assert footprints_apart(fps[i], fps[j], cfg.gap - 1e-9)
        assert rest_report(scene, scene_mesh=sm, samples=300).max_penetration == 0.0


def test_settling_uses_the_cpu_device_where_warp_has_one(monkeypatch):
    # a GPU-only Warp build has no "cpu" device: the settling model then goes to Warp's default device
    import warp as wp

    from ifg_warp.scenes.settle import settle_device

    monkeypatch.setattr(wp, "is_cpu_available", lambda: True)
    assert settle_device() == "cpu"
    monkeypatch.setattr(wp, "is_cpu_available", lambda: False)
    assert settle_device() is None


def test_footprint_separation_finds_overlap_and_gap():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert np.isclose(separation(sq, sq + [1.5, 0]), 0.5)
    assert separation(sq, sq + [0.5, 0.5]) < 0
    assert not footprints_apart(sq, sq + [1.2, 0], 0.3) and footprints_apart(sq, sq + [1.2, 0], 0.19)


def test_generator_refuses_what_cannot_fit():
    with pytest.raises(SceneError, match="could not place"):
        random_scene(SceneGenCfg(n_objects=(4, 4), objects=("pan", "hammer", "drill", "knife"), area=(0.3, 0.3),
                                 table=(0.3, 0.3), settle=False, max_restarts=2, max_tries=20), 0)
    with pytest.raises(SceneError, match="area"):
        SceneGenCfg(area=(1.0, 0.5))
    with pytest.raises(SceneError, match="names no object"):
        SceneGenCfg(objects=("kettle",))


def test_settled_objects_rest_on_the_table_without_interpenetrating():
    cfg = SceneGenCfg(settle=False, objects=("mug", "bottle", "hammer", "spoon"), n_objects=(3, 3))
    scene = random_scene(cfg, 2)
    dropped = scene.with_objects([o.with_pose(position=np.asarray(o.position) + [0, 0, 0.02]) for o in scene.objects])
    res = settle_scene(dropped, cfg.settling.override(drop_height=0.0))
    assert res.settled.all(), (res.speed, res.angular_speed)
    assert (res.displacement > 0.015).all(), "the objects fell the 2 cm onto the table"
    rep = rest_report(res.scene, samples=500)
    assert (np.abs(rep.height_above_table) < 1e-3).all(), rep.height_above_table
    assert rep.max_penetration < 1e-3 and rep.inside_table.all()
    for o0, o1 in zip(scene.objects, res.scene.objects):  # near where they were put, tipped at most onto a stable side
        assert o1.rotation[2, 2] > np.cos(np.deg2rad(15)) and np.linalg.norm(np.subtract(o1.position, o0.position)) < 0.02


# ---------------------------------------------------------------------------------------------------------------------
# prompts


def test_prompts_name_the_object_and_its_part():
    scene = TableScene(Table(), [SceneObject(id="mug", builtin="mug"), SceneObject(id="kettle", real="teapot"),
                                 SceneObject(id="fp", real="frying_pan", position=(0.3, 0, 0))])
    assert parse_scene_prompt(scene, "the handle of the mug") == ("mug", "handle")
    assert parse_scene_prompt(scene, "The mug's handle") == ("mug", "handle")
    assert parse_scene_prompt(scene, "kettle lid") == ("kettle", "lid")
    assert parse_scene_prompt(scene, "the teapot's handle") == ("kettle", "handle")
    assert parse_scene_prompt(scene, "grasp the frying pan by its handle") == ("fp", "handle")
    with pytest.raises(SceneError, match="names no object.*mug"):
        parse_scene_prompt(scene, "the handle of the hammer")
    with pytest.raises(SceneError, match="no part"):
        parse_scene_prompt(scene, "the mug")
    two = TableScene(Table(), [SceneObject(id="mug", builtin="mug"), SceneObject(id="mug_2", builtin="mug")])
    with pytest.raises(SceneError, match="several objects"):
        parse_scene_prompt(two, "the handle of the cup")
    assert parse_scene_prompt(two, "handle of mug 2") == ("mug_2", "handle")


# ---------------------------------------------------------------------------------------------------------------------
# regions in scenes


def test_the_mugs_handle_is_found_among_objects_with_handles():
    scene = handles_scene()
    res = scene_region(scene, "the handle of the mug", cfg=SMALL)
    sm = res.scene_mesh
    mug = sm.objects[res.target_index]
    sel = np.zeros(len(mug.trimesh.faces), bool)
    sel[res.faces] = True
    iou, precision, recall = area_scores(mug, sel, mug.face_mask("handle"))
    assert res.target == "mug" and res.parts == ["handle"]
    assert iou > 0.75 and precision > 0.95, (iou, precision, recall)
    assert res.votes_elsewhere == 0
    votes = np.asarray(res.regions.votes[res.label])
    assert votes[sm.object_index != res.target_index].sum() == 0 and votes[sm.object_faces("mug")].sum() > 0
    assert np.array_equal(sm.to_object_faces(res.scene_faces, "mug"), res.faces)
    # the other handles were in view (the same part name), yet got nothing
    fid = np.asarray(res.regions.render.face_ids)
    shown = np.unique(fid[fid >= 0])
    labels, names = sm.trimesh.metadata["face_labels"], sm.trimesh.metadata["part_names"]
    for other in ("pan", "hammer"):
        their_handle = np.flatnonzero(labels == names.index(f"{other}/handle"))
        assert np.isin(their_handle, shown).sum() > 50
    # "the pan's handle" in the same scene lands on the pan
    pan = scene_region(scene, "the pan's handle", cfg=SMALL, scene_mesh=sm)
    assert pan.target == "pan" and pan.votes_elsewhere == 0 and len(pan.faces) > 0
    assert pan.regions.votes[pan.label][sm.object_faces("mug")].sum() == 0


def test_a_fully_occluded_view_contributes_nothing(tmp_path):
    wall = trimesh.creation.box(extents=(0.02, 0.5, 0.4))
    wall.export(tmp_path / "wall.stl")
    scene = TableScene(Table(), [SceneObject(id="mug", builtin="mug"),
                                 SceneObject(id="wall", file="wall.stl", position=(-0.15, 0.0, 0.0))],
                       base_dir=str(tmp_path))
    c = np.array([0.0, 0.0, 0.05])
    eyes = np.array([[0.45, 0.0, 0.15], [0.3, 0.3, 0.2], [-0.5, 0.0, 0.08]])  # the last one behind the wall
    f = 0.5 * 96 / np.tan(np.deg2rad(15))
    cams = Cameras(eyes, look_at(eyes, c), f, f, 47.5, 47.5, 96, 96)
    cfg = SceneRegionCfg(regions=dict(kmeans=False, smooth_iters=0))
    full = scene_region(scene, "the mug's handle", cfg=cfg, cameras=cams)
    seen = scene_region(scene, "the mug's handle", cfg=cfg, cameras=cams.subset([0, 1]), scene_mesh=full.scene_mesh)
    assert full.target_pixels[2] == 0 and full.regions.mask_sizes[full.label][2] == 0
    assert np.array_equal(full.votes, seen.votes) and np.array_equal(full.faces, seen.faces)
    alone = render(full.scene_mesh.objects[0].trimesh, cams.subset([2]), outputs=("face_ids",))
    assert (np.asarray(alone.face_ids) >= 0).sum() > 500, "without the wall the last camera sees the mug"


def test_target_segmenter_keeps_the_targets_pixels_only():
    scene = handles_scene()

    def everything(rgb, label, *, depth=None, face_ids=None):
        return np.asarray(face_ids) >= 0

    res = scene_region(scene, "handle", target="hammer", segmenter=everything, cfg=SMALL)
    sm = res.scene_mesh
    votes = np.asarray(res.regions.votes[res.label])
    assert res.votes_elsewhere == 0 and votes[sm.object_faces("hammer")].sum() > 0
    assert res.regions.segmenter.startswith("target(")
    seg = TargetSegmenter(everything, sm.object_index, 2)
    fid = np.asarray(res.regions.render.face_ids)
    assert np.array_equal(seg(None, "x", face_ids=fid), np.isin(fid, sm.object_faces("hammer")))
    with pytest.raises(SceneError, match="no object 'kettle'"):
        scene_region(scene, "handle", target="kettle", cfg=SMALL, scene_mesh=sm)
    with pytest.raises(SceneError, match="matches no part"):
        scene_region(scene, "the blade of the mug", cfg=SMALL, scene_mesh=sm)


@pytest.mark.skipif(not package_available("myosuite"),
                    reason="needs myosuite: pip install --no-deps myosuite==2.12.2 (docs/objects.md), like the real set")
def test_the_kettles_handle_among_real_meshes():
    scene = TableScene(Table(), [
        SceneObject(id="mug", real="mug", position=(0.0, 0.0, 0.0)),
        SceneObject(id="kettle", real="teapot", category="kettle", position=(-0.2, 0.05, 0.0),
                    quaternion=yaw_quaternion(0.5)),
        SceneObject(id="pan", real="frying_pan", position=(0.17, 0.12, 0.0), quaternion=yaw_quaternion(2.0))])
    res = scene_region(scene, "the handle of the kettle", cfg=SMALL)
    kettle = res.scene_mesh.objects[res.target_index]
    sel = np.zeros(len(kettle.trimesh.faces), bool)
    sel[res.faces] = True
    iou, precision, _ = area_scores(kettle, sel, kettle.face_mask("handle"))
    assert res.target == "kettle" and res.votes_elsewhere == 0
    assert iou > 0.55 and precision > 0.9, (iou, precision)


# ---------------------------------------------------------------------------------------------------------------------
# the commands


def test_scene_commands_write_their_files(tmp_path):
    from ifg_warp.cli import main

    assert main(["scene-generate", "--seed", "4", "--no-settle", "--objects", "mug", "pan", "hammer", "spoon",
                 "--out", str(tmp_path / "gen"), "--no-progress"]) == 0
    scene = load_scene(tmp_path / "gen" / "scene.yaml")
    assert (tmp_path / "gen" / "scene.png").stat().st_size > 1000
    assert dump_scene(scene) == dump_scene(random_scene(SceneGenCfg(objects=("mug", "pan", "hammer", "spoon"),
                                                                    settle=False), 4))
    save_scene(handles_scene(), tmp_path / "handles.yaml")
    assert main(["scene-regions", str(tmp_path / "handles.yaml"), "--prompt", "the handle of the mug", "--n-views",
                 "8", "--size", "64", "--out", str(tmp_path / "reg"), "--no-progress"]) == 0
    doc = json.loads((tmp_path / "reg" / "region.json").read_text())
    assert doc["target"] == "mug" and doc["faces"] and (tmp_path / "reg" / "region.png").is_file()
    mug = build_scene_mesh(handles_scene()).objects[0]
    assert mug.face_mask("handle")[doc["faces"]].mean() > 0.9
    assert main(["scene-regions", str(tmp_path / "handles.yaml"), "--prompt", "the lid of the kettle", "--out",
                 str(tmp_path / "bad"), "--no-progress"]) == 1


def test_scene_settings_round_trip_and_name_bad_fields():
    from ifg_warp.scenes import SettleCfg

    for cfg in (SceneGenCfg(objects=("mug", "real:teapot"), rest="stable", settling=SettleCfg(dt=0.001)),
                SceneRegionCfg(aim="scene", n_views=8), SettleCfg(rolling_friction=0.0)):
        C = type(cfg)
        assert C.from_yaml(cfg.to_yaml()) == cfg and C.from_json(cfg.to_json()) == cfg
    with pytest.raises(SceneError, match="SceneRegionCfg.aim must be one of"):
        SceneRegionCfg(aim="up")
    with pytest.raises(SceneError, match="SettleCfg.dt"):
        SettleCfg(dt=2.0)
