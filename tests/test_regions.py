"""Region proposal: IoU with the true part under corrupted masks, 2-means view filter, exact deprojection, errors."""

import numpy as np
import pytest
import trimesh

from ifg_warp.builtin_objects import builtin_object
from ifg_warp.regions import (
    RegionCfg, RegionError, clean_masks, deproject, propose_regions, select_faces, smooth_face_scores,
    two_means_filter,
)
from ifg_warp.render import Cameras, look_at, render
from ifg_warp.segment import MaskCorruption, PartLabelSegmenter, labelled_mesh

CORRUPT = MaskCorruption(erode_px=2, dilate_px=1, occluder_prob=0.3, blob_prob=0.2, drop_prob=0.15, seed=3)


def _area_iou(sel, truth, area):
    return float(area[sel & truth].sum() / area[sel | truth].sum())


@pytest.mark.parametrize("obj,label,part", [
    ("mug", "handle", "handle"),
    ("hammer", "grip", "handle"),       # synonym
    ("knife", "the blade", "blade"),
    ("bottle", "neck", "neck"),
])
def test_iou_with_true_part_under_corrupted_masks(obj, label, part):
    tm = builtin_object(obj)
    seg = PartLabelSegmenter(tm, corruption=CORRUPT)
    truth = seg.face_mask(part)
    res = propose_regions(tm, label, segmenter=seg, n_views=32, cfg=RegionCfg(width=128, height=128))
    assert res.parts[label] == [part]
    sel = res.face_mask(label)
    iou = _area_iou(sel, truth, tm.area_faces)
    assert iou >= 0.8, f"{obj}/{label}: area IoU {iou:.3f}"
    # the region indexes faces of this mesh, int32, sorted, no duplicates
    f = res.region_faces[label]
    assert f.dtype == np.int32 and np.all(np.diff(f) > 0) and f.max() < len(tm.faces)
    # dropped views (empty masks) are never kept
    assert np.all(res.mask_sizes[label][res.kept_views[label]] > 0)


def test_paper_rule_selects_top_60_percent_of_voted_faces():
    tm = builtin_object("mug")
    seg = PartLabelSegmenter(tm, corruption=CORRUPT)
    truth = seg.face_mask("handle")
    res = propose_regions(tm, "handle", segmenter=seg, n_views=16, cfg=RegionCfg.paper(width=96, height=96))
    voted = (res.votes["handle"] > 0).sum()
    assert len(res.region_faces["handle"]) == int(np.ceil(0.6 * voted))
    # the selection is the best-voted core: almost entirely inside the true part
    sel = res.face_mask("handle")
    assert (sel & truth).sum() / sel.sum() > 0.9
    np.testing.assert_array_equal(res.scores["handle"], res.votes["handle"].astype(float))


def test_planted_bad_views_are_dropped_by_two_means():
    tm = builtin_object("mug")
    good = PartLabelSegmenter(tm)
    n = 16
    bad_views = {2: "empty", 5: "tiny", 11: "tiny", 13: "empty", 8: "wrong"}

    def planted(rgb, label, *, depth=None, face_ids=None):
        m = good(rgb, label, face_ids=face_ids)  # the mug body: large in every view
        for v, kind in bad_views.items():
            m[v] = False
            ys, xs = np.nonzero(face_ids[v] >= 0)
            if kind == "tiny":
                m[v, ys[:6], xs[:6]] = True  # a 6-pixel speck on the object
            elif kind == "wrong":  # a small blob in a corner of the object's bounding box
                m[v, ys.min() : ys.min() + 4, xs.min() : xs.min() + 4] = face_ids[v, ys.min() : ys.min() + 4, xs.min() : xs.min() + 4] >= 0
        return m

    cfg = RegionCfg(width=96, height=96, min_component_px=0, min_component_frac=0.0, kmeans_merge_ratio=0.3)
    res = propose_regions(tm, "body", segmenter=planted, n_views=n, cfg=cfg)
    sizes = res.mask_sizes["body"]
    good_views = [v for v in range(n) if v not in bad_views]
    assert sizes[good_views].min() > 0.4 * sizes.max()  # the good views really are similar
    np.testing.assert_array_equal(res.kept_views["body"], good_views)
    # the paper's rule (no merge ratio) also drops every planted view
    res2 = propose_regions(tm, "body", segmenter=planted, views=res.render,
                           cfg=RegionCfg(min_component_px=0, min_component_frac=0.0))
    assert not set(res2.kept_views["body"].tolist()) & set(bad_views)
    assert len(res2.kept_views["body"]) >= len(good_views) // 2


def test_two_means_known_answers_and_degenerate_cases():
    np.testing.assert_array_equal(two_means_filter([100, 5, 98, 0, 102, 3]), [0, 2, 4])
    np.testing.assert_array_equal(two_means_filter([50, 50, 50]), [0, 1, 2])          # all equal
    np.testing.assert_array_equal(two_means_filter([7]), [0])                         # < 2 views
    np.testing.assert_array_equal(two_means_filter([0]), np.zeros(0, int))
    np.testing.assert_array_equal(two_means_filter([0, 0, 9]), [2])
    # paper split vs merge ratio: 80 vs 100 would be split by the paper, merged with ratio 0.5
    np.testing.assert_array_equal(two_means_filter([80, 100, 81, 99]), [1, 3])
    np.testing.assert_array_equal(two_means_filter([80, 100, 81, 99], merge_ratio=0.5), [0, 1, 2, 3])
    # brute force 2-means on random sizes: same split as exhaustive search over all partitions
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = rng.integers(1, 1000, size=7).astype(float)
        best, keep = np.inf, None
        for mask in range(1, 2**7 - 1):
            a = np.array([(mask >> i) & 1 for i in range(7)], bool)
            sse = ((s[a] - s[a].mean()) ** 2).sum() + ((s[~a] - s[~a].mean()) ** 2).sum()
            if sse < best - 1e-9:
                best, keep = sse, (a if s[a].mean() > s[~a].mean() else ~a)
        np.testing.assert_array_equal(two_means_filter(s), np.nonzero(keep)[0])
    with pytest.raises(RegionError, match="zero views"):
        two_means_filter([])


def test_deprojection_is_exact_on_a_cube():
    # unit cube seen face-on from +x: every foreground pixel sees one of the two +x triangles
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    plus_x = np.nonzero(cube.face_normals[:, 0] > 0.99)[0]
    eye = np.array([[3.0, 0.0, 0.0]])
    cams = Cameras(eye, look_at(eye, np.zeros(3)), fx=40.0, fy=40.0, cx=15.5, cy=15.5, width=32, height=32)
    views = render(cube, cams)
    fid = views.face_ids
    assert set(np.unique(fid[fid >= 0])) == set(plus_x)
    # pixel (i, j) -> camera ray hits x = 0.5 at y_world = -(j - cx) / fx * 2.5, z_world = -(i - cy) / fy * 2.5
    ii, jj = np.meshgrid(np.arange(32), np.arange(32), indexing="ij")
    y = -(jj - 15.5) / 40.0 * 2.5
    z = -(ii - 15.5) / 40.0 * 2.5
    inside = (np.abs(y) < 0.5) & (np.abs(z) < 0.5)
    np.testing.assert_array_equal(fid[0] >= 0, inside)
    # votes = exact pixel counts per face for an arbitrary mask
    rng = np.random.default_rng(1)
    mask = rng.random((1, 32, 32)) < 0.5
    votes = deproject(fid, mask, len(cube.faces))
    for f in range(len(cube.faces)):
        assert votes[f] == int(((fid == f) & mask).sum())
    assert votes.sum() == int((mask & (fid >= 0)).sum())


def test_selection_rules():
    scores = np.array([5.0, 1.0, 3.0, 0.0, 4.0, 2.0])
    voted = scores > 0
    np.testing.assert_array_equal(select_faces(scores, voted, fraction=0.6), [0, 2, 4])     # ceil(0.6*5)=3
    np.testing.assert_array_equal(select_faces(scores, voted, fraction=0.6, selection="threshold"), [0, 2, 4])
    areas = np.array([1.0, 1.0, 1.0, 1.0, 10.0, 1.0])  # face 4 holds 10/16 of the voted area
    np.testing.assert_array_equal(select_faces(scores, voted, fraction=0.6, areas=areas), [0, 4])
    assert select_faces(scores, np.zeros(6, bool)).size == 0


def test_smoothing_fills_a_hole_and_mask_cleaning():
    m = trimesh.creation.icosphere(subdivisions=2)
    s = np.zeros(len(m.faces))
    nb = m.face_adjacency[m.face_adjacency[:, 0] == 0][:, 1]
    s[nb] = 1.0  # face 0 is an unvoted hole inside a voted patch
    out = smooth_face_scores(m, s, 1, 0.5)
    assert out[0] == pytest.approx(0.5)  # (1 - w) * 0 + w * mean(neighbours = 1)
    masks = np.zeros((1, 20, 20), bool)
    masks[0, 2:12, 2:12] = True
    masks[0, 16, 16] = True  # a speck
    c = clean_masks(masks, min_component_px=3)
    assert c[0, 16, 16] == False and c[0, 2:12, 2:12].all()  # noqa: E712


def test_dome_cameras_and_labelled_primitives():
    body = trimesh.creation.box(extents=(0.08, 0.08, 0.1))
    handle = trimesh.creation.cylinder(radius=0.01, height=0.08)
    handle.apply_translation([0.06, 0.0, 0.0])
    mesh = labelled_mesh({"body": body, "handle": handle})
    res = propose_regions(mesh, "grip", n_views=12, cameras="dome", cfg=RegionCfg(width=64, height=64))
    truth = mesh.metadata["face_labels"] == 1
    sel = res.face_mask("grip")
    assert _area_iou(sel, truth, mesh.area_faces) >= 0.8
    assert res.render.cameras.positions[:, 2].min() > mesh.bounds.mean(0)[2]  # all above the centre


def test_clear_errors():
    tm = builtin_object("mug")
    with pytest.raises(RegionError, match="empty"):
        propose_regions(trimesh.Trimesh(), "handle")
    with pytest.raises(RegionError, match="matches no part"):
        propose_regions(tm, "propeller", n_views=4, cfg=RegionCfg(width=32, height=32))
    with pytest.raises(RegionError, match="n_views"):
        propose_regions(tm, "handle", n_views=0)
    with pytest.raises(RegionError, match="no part labels"):
        propose_regions(trimesh.creation.box(), "handle", n_views=4)
    with pytest.raises(RegionError, match="cameras"):
        propose_regions(tm, "handle", n_views=4, cameras="orbit")
    with pytest.raises(RegionError, match="no pixel"):
        propose_regions(tm, "handle", n_views=4, segmenter=lambda rgb, label, **kw: np.zeros(rgb.shape[:3], bool),
                        cfg=RegionCfg(width=32, height=32))
    with pytest.raises(ValueError, match="shape"):
        propose_regions(tm, "handle", n_views=4, segmenter=lambda rgb, label, **kw: np.zeros((1, 2, 3), bool),
                        cfg=RegionCfg(width=32, height=32))
    with pytest.raises(RegionError, match="fraction"):
        propose_regions(tm, "handle", cfg=RegionCfg(fraction=0.0))


def test_object_mesh_duck_typing_and_multiple_labels():
    tm = builtin_object("bottle")

    class Obj:  # what ObjectMesh exposes
        trimesh = tm
        face_labels = tm.metadata["face_labels"]
        part_names = tm.metadata["part_names"]

    res = propose_regions(Obj(), ["cap", "neck"], n_views=8, cfg=RegionCfg(width=64, height=64))
    assert res.labels == ["cap", "neck"]
    assert not (res.face_mask("cap") & res.face_mask("neck")).any()
    assert set(res.all_faces.tolist()) == set(res.region_faces["cap"].tolist()) | set(res.region_faces["neck"].tolist())
