"""Regions without part labels: the shape diameter's ray cast, the part decomposition, the naming rules, the default
segmenter switch of propose_regions and the demo's --segmenter flag."""

import numpy as np
import pytest
import trimesh

from ifg_warp.cli import Demo, main, run_demo
from ifg_warp.objects import (PartSegmentationCfg, PartSegmentationError, builtin_object, load_object, segment_parts,
                              shape_diameter)
from ifg_warp.objects.shape_diameter import cone_directions, inward_ray_lengths
from ifg_warp.regions import GeometricSegmenter, RegionCfg, RegionError, SegmenterError, propose_regions


def _hidden(name):
    """The built-in object with its labels stripped, and the true labels / part names."""
    tm = builtin_object(name)
    labels, names = tm.metadata.pop("face_labels"), tm.metadata.pop("part_names")
    return tm, np.asarray(labels), list(names)


def _iou(tm, sel, truth):
    a = tm.area_faces
    return float(a[sel & truth].sum() / a[sel | truth].sum())


def _manifold_mesh(solid) -> trimesh.Trimesh:
    m = solid.to_mesh()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3] * 1e-3, np.asarray(m.tri_verts), process=True)


def test_inward_rays_of_a_sphere_are_its_chords():
    """A ray leaving a sphere of radius R at angle a from the inward normal crosses it along the chord 2 R cos a."""
    R = 0.05
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=R)
    dirs = cone_directions(9, 50.0)
    d = inward_ray_lengths(sphere, n_rays=9, half_angle_deg=50.0)
    chord = 2 * R * dirs[:, 2]  # the directions' z is cos a in the face frame
    assert np.isfinite(d).all()
    np.testing.assert_allclose(np.median(d, axis=0), chord, rtol=0.01)
    np.testing.assert_allclose(d, np.broadcast_to(chord, d.shape), rtol=0.03)
    # a slab of thickness t: every ray from a face far from the rim crosses it along t / cos a; the diameter is the
    # median of those lengths after the outlier rule (within a factor 2 of their median)
    t = 0.008
    slab = trimesh.creation.box((0.1, 0.1, t)).subdivide().subdivide().subdivide()
    sdf = shape_diameter(slab, smooth_iters=0)
    c = slab.triangles_center
    inner = (np.abs(slab.face_normals[:, 2]) > 0.99) & (np.abs(c[:, :2]).max(axis=1) < 0.03)
    lengths = t / cone_directions(24)[:, 2]
    med = np.median(lengths)
    ref = np.median(lengths[(lengths <= 2 * med) & (lengths >= med / 2)])
    assert inner.sum() >= 8
    np.testing.assert_allclose(sdf[inner], ref, rtol=1e-3)
    with pytest.raises(ValueError, match="n_rays"):
        cone_directions(0)


def test_decomposition_finds_the_mug_handle_and_the_bottle_neck_with_labels_hidden():
    mug, labels, names = _hidden("mug")
    seg = GeometricSegmenter(mug)
    assert set(seg.part_names) == {"body", "handle"}
    assert _iou(mug, seg.face_mask("handle"), labels == names.index("handle")) >= 0.95
    assert seg.resolve("grip") == ["handle"]  # a synonym of the found part
    bottle, labels, names = _hidden("bottle")
    seg = GeometricSegmenter(bottle)
    assert _iou(bottle, seg.face_mask("neck"), labels == names.index("neck")) >= 0.9
    assert _iou(bottle, seg.face_mask("the lid"), labels == names.index("cap")) >= 0.9
    parts = segment_parts(bottle)
    assert parts.n_parts == len(parts.areas) and np.all(np.diff(parts.areas) <= 0)  # largest first
    assert parts.adjacency.shape == (parts.n_parts,) * 2 and np.allclose(parts.adjacency, parts.adjacency.T)


def test_naming_rules_on_synthetic_shapes():
    """A box with a bar handle on its side, a cylinder with a neck and a cap on top: each part found and named."""
    import manifold3d as m3d

    box = m3d.Manifold.cube((80.0, 80.0, 100.0), center=True).translate((0.0, 0.0, 50.0))
    bar = m3d.Manifold.batch_boolean([
        m3d.Manifold.cube((30.0, 12.0, 12.0), center=True).translate((50.0, 0.0, 80.0)),
        m3d.Manifold.cube((30.0, 12.0, 12.0), center=True).translate((50.0, 0.0, 20.0)),
        m3d.Manifold.cube((12.0, 12.0, 72.0), center=True).translate((59.0, 0.0, 50.0))], m3d.OpType.Add)
    tm = _manifold_mesh(box + bar)
    tm = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(tm.vertices, tm.faces, 0.01))
    seg = GeometricSegmenter(tm)
    truth = tm.triangles_center[:, 0] > 0.0401
    assert "handle" in seg.part_names
    assert _iou(tm, seg.face_mask("handle"), truth) >= 0.9
    body = m3d.Manifold.cylinder(150.0, 35.0, -1.0, 64)
    neck = m3d.Manifold.cylinder(30.0, 12.0, -1.0, 48).translate((0.0, 0.0, 150.0))
    cap = m3d.Manifold.cylinder(20.0, 15.0, -1.0, 48).translate((0.0, 0.0, 180.0))
    tm = _manifold_mesh(body + neck + cap)
    tm = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(tm.vertices, tm.faces, 0.01))
    seg = GeometricSegmenter(tm)
    z = tm.triangles_center[:, 2]
    assert {"body", "neck", "cap"} <= set(seg.part_names)
    assert _iou(tm, seg.face_mask("neck"), (z > 0.1501) & (z < 0.1799)) >= 0.9
    assert _iou(tm, seg.face_mask("cap"), z > 0.1801) >= 0.9


def test_smooth_hammer_and_a_cap_on_its_own_shell():
    """No crease left (a hammer-like bar and head, subdivided and smoothed): the width step splits the head off; a cap
    modelled as a separate shell just above its bottle still counts as sitting on it."""
    import manifold3d as m3d

    bar = m3d.Manifold.cube((200.0, 24.0, 20.0), center=True)
    head = m3d.Manifold.cube((30.0, 90.0, 28.0), center=True).translate((100.0, 0.0, 0.0))
    tm = _manifold_mesh(bar + head)
    tm = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(tm.vertices, tm.faces, 0.005))
    trimesh.smoothing.filter_taubin(tm, iterations=10)
    seg = GeometricSegmenter(tm)
    x = tm.triangles_center[:, 0]
    assert {"handle", "head"} <= set(seg.part_names)
    assert _iou(tm, seg.face_mask("head"), x > 0.084) >= 0.8
    assert _iou(tm, seg.face_mask("handle"), x < 0.084) >= 0.9
    body = _manifold_mesh(m3d.Manifold.cylinder(150.0, 35.0, -1.0, 64))
    cap = _manifold_mesh(m3d.Manifold.cylinder(15.0, 14.0, -1.0, 48).translate((0.0, 0.0, 150.5)))
    tm = trimesh.util.concatenate([body, cap])
    seg = GeometricSegmenter(tm)
    assert _iou(tm, seg.face_mask("cap"), tm.triangles_center[:, 2] > 0.1502) >= 0.95


def test_a_prompt_naming_no_part_found_is_refused():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    seg = GeometricSegmenter(box)
    assert seg.part_names == ["body"]
    with pytest.raises(SegmenterError, match=r"prompt 'handle' names no part .* found: body"):
        seg.face_mask("handle")
    with pytest.raises(SegmenterError, match="non-empty"):
        seg.face_mask("  ")
    with pytest.raises(RegionError, match="names no part the geometric segmenter found"):
        propose_regions(box, "handle", n_views=4, cfg=RegionCfg(width=32, height=32))
    with pytest.raises(SegmenterError, match="up must be"):
        GeometricSegmenter(box, up=(0.0, 0.0, 0.0))
    with pytest.raises(PartSegmentationError, match="crease_deg"):
        PartSegmentationCfg(crease_deg=0.0)
    with pytest.raises(PartSegmentationError, match="non-empty"):
        segment_parts(trimesh.Trimesh())


def test_default_segmenter_is_the_labels_when_present_else_geometric():
    cfg = RegionCfg(width=96, height=96)
    labelled = builtin_object("mug")
    res = propose_regions(labelled, "handle", n_views=24, cfg=cfg)
    assert res.segmenter == "labels" and res.parts["handle"] == ["handle"]
    mug, labels, names = _hidden("mug")
    obj = load_object(mug, name="mug")
    assert obj.face_labels is None
    res = propose_regions(obj, "grip", n_views=24, cfg=cfg)
    assert res.segmenter == "geometric" and res.parts["grip"] == ["handle"]
    assert _iou(mug, res.face_mask("grip"), labels == names.index("handle")) >= 0.85
    # the geometric segmenter's masks are the part-label segmenter's, from the device kernel too
    seg = GeometricSegmenter(mug)
    host = propose_regions(mug, "handle", segmenter=seg, n_views=24,
                           cfg=RegionCfg(width=96, height=96, device_pipeline=False))
    np.testing.assert_array_equal(host.region_faces["handle"], res.region_faces["grip"])


def test_demo_segmenter_flag(tmp_path, capsys):
    s = run_demo(Demo(object="mug", segmenter="geometric", n_grasps=2, iters=4, sim=False, out=tmp_path / "geo"))
    assert s["segmenter"] == "geometric" and s["stages"]["region"]["parts"] == ["handle"]
    assert s["stages"]["region"]["area_iou_vs_true_part"] >= 0.9
    assert main(["demo", "--segmenter", "transformers", "--out", str(tmp_path)]) == 1
    assert "--segmenter transformers needs --detector-dir" in capsys.readouterr().err
    assert main(["demo", "--segmenter", "labels", "--sam-dir", str(tmp_path), "--out", str(tmp_path)]) == 1
    assert "only go with --segmenter transformers" in capsys.readouterr().err
    assert main(["demo", "--segmenter", "transformers", "--detector-dir", str(tmp_path / "none"), "--sam-dir",
                 str(tmp_path), "--out", str(tmp_path)]) == 1
    assert "is not a folder" in capsys.readouterr().err
