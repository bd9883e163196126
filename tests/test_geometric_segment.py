"""Regions without part labels: the shape diameter's ray cast, the creases, the part decomposition, the naming rules,
plural prompts, the default segmenter switch of propose_regions and the demo's --segmenter flag."""

import numpy as np
import pytest
import trimesh

from ifg_warp.cli import Demo, main, run_demo
from ifg_warp.objects import (PartSegmentationCfg, PartSegmentationError, builtin_object, load_object, segment_parts,
                              shape_diameter)
from ifg_warp.objects.face_graph import FaceGraph
from ifg_warp.objects.shape_diameter import cone_directions, inward_ray_lengths
from ifg_warp.regions import GeometricSegmenter, RegionCfg, RegionError, SegmenterError, propose_regions
from ifg_warp.regions.segmenters import PartNameMatcher
from ifg_warp.regions.segmenters.part_labels import singular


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
    assert seg.resolve("handles") == ["handle"] and seg.resolve("the grips") == ["handle"]  # plurals
    bottle, labels, names = _hidden("bottle")
    seg = GeometricSegmenter(bottle)
    assert _iou(bottle, seg.face_mask("neck"), labels == names.index("neck")) >= 0.9
    assert _iou(bottle, seg.face_mask("the lid"), labels == names.index("cap")) >= 0.9
    parts = segment_parts(bottle)
    assert parts.n_parts == len(parts.areas) and np.all(np.diff(parts.areas) <= 0)  # largest first
    assert parts.adjacency.shape == (parts.n_parts,) * 2 and np.allclose(parts.adjacency, parts.adjacency.T)


def test_plural_prompts_match_the_singular_part_name():
    assert [singular(w) for w in ("handles", "bodies", "brushes", "caps", "glass", "bus", "lid", "axis")] == \
        ["handle", "body", "brush", "cap", "glass", "bus", "lid", "axis"]
    m = PartNameMatcher(["body", "handle", "head"], None, False, 0.5)
    assert m.match("handles") == ([1], "exact")
    assert m.match("scissor handles") == ([1], "exact")
    assert m.match("the grips") == ([1], "synonym")
    assert m.match("hammer heads") == ([2], "exact")
    with pytest.raises(SegmenterError, match="matches no part"):
        m.match("blades")


def test_creases_by_hysteresis_follow_weak_edges_from_a_sharp_one():
    """A weak concave edge counts as a crease only on a chain (shared vertices) that reaches a sharp one."""
    g = FaceGraph(trimesh.creation.box((0.1, 0.1, 0.1)).subdivide().subdivide())
    g.concave = np.zeros(len(g.pairs))
    e = g.edges
    a = 0
    b = next(i for i in range(len(e)) if i != a and len(set(e[i]) & set(e[a])) == 1)  # shares a vertex with a
    near = set(e[a]) | set(e[b])
    c = next(i for i in range(len(e)) if not (set(e[i]) & near)
             and not any(set(e[i]) & set(e[j]) for j in (a, b)))
    g.concave[[a, b, c]] = (30.0, 15.0, 15.0)
    cr = g.creases(25.0, 12.5)
    assert cr[a] and cr[b] and not cr[c] and cr.sum() == 2
    assert g.creases(25.0, 25.0).sum() == 1  # no hysteresis: the sharp edge alone
    g.concave[a] = 20.0
    assert not g.creases(25.0, 12.5).any()  # no sharp edge: no crease at all


def test_a_stray_island_merges_into_the_nearest_part():
    """A tiny closed shell beside a mug (a scan's stray fragment) joins the part nearest to it, not a part alone."""
    mug, labels, names = _hidden("mug")
    speck = trimesh.creation.icosphere(subdivisions=1, radius=0.001)
    speck.apply_translation(mug.bounds[1] + 0.002)
    tm = trimesh.util.concatenate([mug, speck])
    parts = segment_parts(tm)
    assert parts.areas.min() >= parts.cfg.min_part_frac * parts.areas.sum()
    island = np.arange(len(mug.faces), len(tm.faces))
    assert len(np.unique(parts.face_parts[island])) == 1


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
    # a flip-top: a wide base under a narrow spout, both narrower than the body, is one cap (no neck)
    base = m3d.Manifold.cylinder(20.0, 16.0, -1.0, 48).translate((0.0, 0.0, 150.0))
    spout = m3d.Manifold.cylinder(20.0, 7.0, -1.0, 32).translate((0.0, 0.0, 170.0))
    tm = _manifold_mesh(body + base + spout)
    tm = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(tm.vertices, tm.faces, 0.01))
    seg = GeometricSegmenter(tm)
    assert "neck" not in seg.part_names
    assert _iou(tm, seg.face_mask("cap"), tm.triangles_center[:, 2] > 0.1501) >= 0.9
    # a flashlight standing on its head: the wider part beyond the end of the long barrel is the head
    head = m3d.Manifold.cylinder(38.0, 17.0, -1.0, 48)
    barrel = m3d.Manifold.cylinder(100.0, 12.0, -1.0, 48).translate((0.0, 0.0, 38.0))
    tm = _manifold_mesh(head + barrel)
    tm = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(tm.vertices, tm.faces, 0.01))
    seg = GeometricSegmenter(tm)
    z = tm.triangles_center[:, 2]
    assert set(seg.part_names) == {"body", "head"}
    assert _iou(tm, seg.face_mask("barrel"), z > 0.0381) >= 0.9
    assert _iou(tm, seg.face_mask("head"), z < 0.0379) >= 0.9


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
