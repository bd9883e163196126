"""Region proposal: IoU with the true part under corrupted masks, 2-means view filter, exact deprojection, errors."""

import numpy as np
import pytest
import trimesh

from conftest import DEVICES
from ifg_warp.objects import builtin_object
from ifg_warp.regions import (
    RegionCfg, RegionError, clean_masks, clean_masks_device, deproject, propose_regions, select_faces,
    smooth_face_scores, two_means_filter, vote_device,
)
from ifg_warp.rendering import Cameras, look_at, render, sphere_cameras
from ifg_warp.objects import labelled_mesh
from ifg_warp.regions import MaskCorruption, PartLabelSegmenter
from ifg_warp.regions.vote import views_tally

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
    with pytest.raises(RegionError, match=r"names no part the geometric segmenter found .* found: body"):
        propose_regions(trimesh.creation.box(), "handle", n_views=4)  # no labels: the geometric parts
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


# ------------------------------------------------------------------------------------- device pipeline
def _synthetic_views(seed, V=5, H=19, W=23, F=37):
    """Face ids in [-1, F) in small blocks (several pixels per face per view) and blobby random masks."""
    rng = np.random.default_rng(seed)
    blocks = rng.integers(-1, F, size=(V, (H + 2) // 3, (W + 2) // 3))
    fid = np.repeat(np.repeat(blocks, 3, axis=1), 3, axis=2)[:, :H, :W].astype(np.int32)
    fid[rng.random(fid.shape) < 0.1] = -1
    masks = rng.random((V, H, W)) < 0.45  # near the 8-connectivity percolation threshold: tangled components
    return fid, masks


@pytest.mark.parametrize("device", DEVICES)
def test_device_vote_equals_numpy_reference(device):
    F = 37
    fid, masks = _synthetic_views(0, F=F)
    V = fid.shape[0]
    for views in (None, [0, 2, 3], [4], [1, 1, 3]):
        for threads in (1, 3):
            votes, visible, n_views = vote_device(fid, masks, F, views, visible=True, views_tally=True, device=device,
                                                  threads=threads)
            np.testing.assert_array_equal(votes, deproject(fid, masks, F, views=views))
            np.testing.assert_array_equal(visible, deproject(fid, fid >= 0, F, views=views))
            np.testing.assert_array_equal(n_views, views_tally(fid, masks, F, range(V) if views is None else views))
            assert votes.dtype == np.int64 and votes.shape == (F,)
    only, none1, none2 = vote_device(fid, masks, F, device=device)
    assert none1 is None and none2 is None and only.sum() == int((masks & (fid >= 0)).sum())
    # out-of-range face ids are reported like deproject does
    bad = fid.copy()
    bad[0, 0, 0] = F + 4
    m = masks.copy()
    m[0, 0, 0] = True
    with pytest.raises(RegionError, match=f"face id {F + 4} out of range"):
        vote_device(bad, m, F, device=device)
    with pytest.raises(RegionError, match="out of range"):
        deproject(bad, m, F)
    with pytest.raises(RegionError, match="view index"):
        vote_device(fid, masks, F, [V], device=device)
    with pytest.raises(RegionError, match="must both be"):
        vote_device(fid, masks[:, :-1], F, device=device)


@pytest.mark.parametrize("device", DEVICES)
def test_device_cleaning_equals_opencv(device):
    fid, masks = _synthetic_views(1, V=6, H=41, W=53)
    fid[:, 10:30, 10:40] = 3  # a big foreground block, so that one component dominates some views
    masks[:3, 12:28, 12:38] = True
    ref_fg = masks & (fid >= 0)
    for min_px, frac in ((0, 0.0), (4, 0.0), (0, 0.05), (4, 0.05), (30, 0.5), (1, 1.5)):
        ref = clean_masks(ref_fg, min_component_px=min_px, min_component_frac=frac)
        for threads in (1, 4):
            out, sizes = clean_masks_device(masks, fid, min_component_px=min_px, min_component_frac=frac, device=device,
                                            threads=threads)
            got = out.numpy().view(bool)
            np.testing.assert_array_equal(got, ref, err_msg=f"min_px={min_px} frac={frac}")
            np.testing.assert_array_equal(sizes, ref.reshape(len(ref), -1).sum(axis=1))
    with pytest.raises(RegionError, match="must both be"):
        clean_masks_device(masks[:2], fid, device=device)


@pytest.mark.parametrize("device", DEVICES)
def test_device_pipeline_equals_host_path(device):
    tm = builtin_object("mug")
    views = render(tm, sphere_cameras(tm, 12, width=80, height=80), device=device, outputs=("face_ids",))
    cases = [  # (segmenter, cfg overrides): device masks, host corruption, morphology on the host, a plain callable
        (PartLabelSegmenter(tm), {}),
        (PartLabelSegmenter(tm, corruption=CORRUPT), {}),
        (PartLabelSegmenter(tm, corruption=CORRUPT), {"open_px": 1, "close_px": 1, "score": "views"}),
        (lambda rgb, label, **kw: PartLabelSegmenter(tm)(rgb, label, **kw) | (kw["face_ids"] % 7 == 0),
         {"score": "pixels", "selection": "top_fraction"}),
    ]
    for seg, kw in cases:
        fast = propose_regions(tm, "handle", segmenter=seg, views=views, cfg=RegionCfg(**kw))
        slow = propose_regions(tm, "handle", segmenter=seg, views=views, cfg=RegionCfg(device_pipeline=False, **kw))
        for key in ("region_faces", "votes", "scores", "mask_sizes", "kept_views"):
            np.testing.assert_array_equal(getattr(fast, key)["handle"], getattr(slow, key)["handle"], err_msg=key)
        np.testing.assert_array_equal(fast.masks["handle"], slow.masks["handle"])
        assert fast.masks["handle"].dtype == bool and fast.region_faces["handle"].size > 0


def test_fast_path_renders_only_face_ids_and_matches_slow_path_on_builtin():
    tm = builtin_object("hammer")
    cfg = RegionCfg(width=96, height=96)
    fast = propose_regions(tm, "grip", n_views=16, cfg=cfg)
    slow = propose_regions(tm, "grip", n_views=16, cfg=RegionCfg(width=96, height=96, device_pipeline=False))
    np.testing.assert_array_equal(fast.region_faces["grip"], slow.region_faces["grip"])
    np.testing.assert_array_equal(fast.votes["grip"], slow.votes["grip"])
    assert fast.render.meta["outputs"] == ["face_ids"]  # the part-label segmenter reads only face ids
    # images nobody rendered are rendered on first access, identical to a full render
    np.testing.assert_array_equal(fast.render.face_ids, slow.render.face_ids)
    full = render(tm, fast.render.cameras)
    np.testing.assert_array_equal(fast.render.rgb, full.rgb)
    np.testing.assert_array_equal(fast.render.depth, full.depth)


def test_device_masks_protocol_errors():
    tm = builtin_object("mug")

    class BadDevice:
        inputs = ("face_ids",)

        def __call__(self, rgb, label, **kw):  # pragma: no cover - never reached
            raise AssertionError

        def device_masks(self, face_ids, label, threads=None):
            return np.zeros(face_ids.shape, bool)  # NumPy, not a wp.array

    with pytest.raises(RegionError, match="device_masks must return"):
        propose_regions(tm, "handle", segmenter=BadDevice(), n_views=2, cfg=RegionCfg(width=16, height=16))

    class BadInputs:
        inputs = ("rgb", "mask")

        def __call__(self, rgb, label, **kw):  # pragma: no cover - never reached
            raise AssertionError

    with pytest.raises(RegionError, match="segmenter.inputs"):
        propose_regions(tm, "handle", segmenter=BadInputs(), n_views=2)
