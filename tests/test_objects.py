"""Object mesh loading / validation / repair and the Warp signed-distance kernel.

References are float64 trimesh: brute-force closest points over every triangle
(``trimesh.triangles.closest_point``), the sign of ``trimesh.proximity.signed_distance`` (flipped: trimesh
is positive inside) and finite differences of the Warp distance for the gradient.
Note: ``trimesh.proximity.closest_point`` itself is approximate (errors up to ~2e-5 m measured on a
5 cm sphere), so it is only used with a loose tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp

from ifg_warp import runtime
from ifg_warp.objects import (
    MAX_DIAGONAL_M,
    ObjectMesh,
    ObjectMeshError,
    load_object,
)
from ifg_warp.objects.sampling import farthest_point_sampling

DIST_TOL = 1e-6  # m; float32 queries on ~0.1 m objects (measured ~1e-8)
POS_TOL = 1e-6  # m


# ---------------------------------------------------------------------- helpers


def _sphere():
    return trimesh.creation.icosphere(subdivisions=3, radius=0.05)


def _box():
    return trimesh.creation.box((0.10, 0.06, 0.04))


def _torus():
    return trimesh.creation.torus(major_radius=0.05, minor_radius=0.015, major_sections=32, minor_sections=16)


MESHES = {"sphere": _sphere, "box": _box, "torus": _torus}


def _brute_closest(mesh: trimesh.Trimesh, pts: np.ndarray):
    """Exact float64 closest point over all triangles -> (closest (N,3), dist (N,), face (N,))."""
    tri = mesh.triangles
    out_c = np.empty_like(pts)
    out_d = np.empty(len(pts))
    out_f = np.empty(len(pts), dtype=np.int64)
    chunk = max(1, 200_000 // len(tri))
    for s in range(0, len(pts), chunk):
        p = pts[s : s + chunk]
        pp = np.repeat(p, len(tri), axis=0)
        tt = np.tile(tri, (len(p), 1, 1))
        c = trimesh.triangles.closest_point(tt, pp).reshape(len(p), len(tri), 3)
        d = np.linalg.norm(c - p[:, None, :], axis=2)
        j = np.argmin(d, axis=1)
        out_c[s : s + chunk] = c[np.arange(len(p)), j]
        out_d[s : s + chunk] = d[np.arange(len(p)), j]
        out_f[s : s + chunk] = j
    return out_c, out_d, out_f


def _dist_to_faces(mesh: trimesh.Trimesh, pts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    c = trimesh.triangles.closest_point(mesh.triangles[faces], pts)
    return np.linalg.norm(c - pts, axis=1)


def _query_points(mesh: trimesh.Trimesh, seed: int = 0, n_box: int = 150, n_surf: int = 150) -> np.ndarray:
    """Random points in a padded bounding box plus points at +-1..8 mm off the surface."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    pad = 0.3 * (hi - lo)
    a = rng.uniform(lo - pad, hi + pad, size=(n_box, 3))
    s, fid = trimesh.sample.sample_surface(mesh, n_surf, seed=seed)
    off = rng.uniform(1e-3, 8e-3, n_surf) * rng.choice([-1.0, 1.0], n_surf)
    b = s + mesh.face_normals[fid] * off[:, None]
    return np.vstack([a, b])


def _check_sdf_against_reference(obj: ObjectMesh, device):
    mesh = obj.trimesh
    pts = _query_points(mesh)
    r = obj.sdf(pts, device=device)
    for a in (r.distance, r.closest, r.normal, r.gradient):
        assert a.dtype == np.float32 and np.all(np.isfinite(a))
    c_bf, d_bf, _ = _brute_closest(mesh, pts)
    sign_ref = np.sign(-trimesh.proximity.signed_distance(mesh, pts))  # trimesh: positive inside

    # sign: positive outside (checked away from the surface)
    far = d_bf > 1e-4
    assert np.all(np.sign(r.distance[far]) == sign_ref[far])
    assert (sign_ref[far] < 0).sum() > 30 and (sign_ref[far] > 0).sum() > 30  # both sides are exercised
    # magnitude vs exact float64 brute force
    np.testing.assert_allclose(np.abs(r.distance), d_bf, atol=DIST_TOL, rtol=0)
    # vs trimesh.proximity.signed_distance (approximate closest points: loose tolerance)
    np.testing.assert_allclose(r.distance, -trimesh.proximity.signed_distance(mesh, pts), atol=1e-4, rtol=0)

    # closest point: on the reported face, at the reported distance
    cl = r.closest.astype(np.float64)
    assert np.all(_dist_to_faces(mesh, cl, r.face) < POS_TOL)
    np.testing.assert_allclose(np.linalg.norm(pts - cl, axis=1), d_bf, atol=DIST_TOL, rtol=0)
    # and equal to the unique exact closest point where the query is well conditioned (near the surface)
    near = d_bf < 5e-3
    assert near.sum() > 50
    np.testing.assert_allclose(cl[near], c_bf[near], atol=1e-5, rtol=0)

    # normal: the (outward) unit normal of the closest face
    np.testing.assert_allclose(np.linalg.norm(r.normal, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(r.normal, mesh.face_normals[r.face], atol=1e-5)

    # gradient = sign * (p - c) / |p - c| with the exact closest point (away from ties: near the surface)
    # (float32 closest points carry ~1e-8 m of rounding: compare directions only 0.1 mm or more off the surface)
    g_ref = sign_ref[:, None] * (pts - c_bf) / d_bf[:, None]
    sel = near & (d_bf > 1e-4)
    np.testing.assert_allclose(r.gradient[sel], g_ref[sel], atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(r.gradient, axis=1), 1.0, atol=1e-4)


# ---------------------------------------------------------------------- SDF


@pytest.mark.parametrize("kind", list(MESHES))
def test_sdf_matches_float64_reference_cpu(kind):
    obj = load_object(MESHES[kind](), name=kind)
    assert obj.sign_mode == "normal" and obj.report.watertight
    _check_sdf_against_reference(obj, "cpu")


@pytest.mark.cuda
@pytest.mark.skipif(not runtime.cuda_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("kind", list(MESHES))
def test_sdf_matches_float64_reference_cuda(kind):
    obj = load_object(MESHES[kind](), name=kind)
    _check_sdf_against_reference(obj, "cuda:0")


@pytest.mark.parametrize("kind", list(MESHES))
def test_sdf_gradient_matches_finite_differences(kind):
    obj = load_object(MESHES[kind]())
    pts = _query_points(obj.trimesh, seed=1, n_box=100, n_surf=100)
    h = 3e-5  # central differences: truncation error ~ (h / |d|)^2, float32 noise ~ 1e-8 / h
    r = obj.sdf(pts)
    offs = np.concatenate([np.eye(3) * h, -np.eye(3) * h])  # +x +y +z -x -y -z
    shifted = (pts[:, None, :] + offs[None]).reshape(-1, 3)
    rs = obj.sdf(shifted)
    d = rs.distance.astype(np.float64).reshape(-1, 6)
    g_fd = (d[:, :3] - d[:, 3:]) / (2 * h)
    # skip points where the closest face changes within +-h (kinks of the distance to a faceted surface)
    smooth = np.all(rs.face.reshape(-1, 6) == r.face[:, None], axis=1)
    smooth &= np.abs(r.distance) > 3e-3
    assert smooth.sum() > 100
    np.testing.assert_allclose(r.gradient[smooth], g_fd[smooth], atol=2e-3)


def test_sdf_sign_at_exact_ties():
    # centre of a symmetric mesh, the torus axis (equidistant to a whole ring of faces), midway between parts
    sph = load_object(_sphere())
    assert sph.sdf([[0.0, 0.0, 0.0]]).distance[0] < -0.049
    tor = load_object(_torus())
    axis = np.c_[np.zeros(5), np.zeros(5), np.linspace(-0.01, 0.01, 5)]
    r = tor.sdf(axis)
    _, d_bf, _ = _brute_closest(tor.trimesh, axis)
    np.testing.assert_allclose(r.distance, d_bf, atol=DIST_TOL)  # outside (positive)
    a = trimesh.creation.box((0.04, 0.04, 0.04))
    b = a.copy()
    b.apply_translation((0.06, 0.0, 0.0))
    two = load_object(trimesh.util.concatenate([a, b]))
    mid = np.c_[np.full(4, 0.03), np.linspace(-0.01, 0.01, 4), np.zeros(4)]
    np.testing.assert_allclose(two.sdf(mid).distance, 0.01, atol=DIST_TOL)


def test_sdf_far_points_and_bad_input():
    obj = load_object(_sphere())
    r = obj.sdf(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.2]]), max_dist=0.5)
    assert r.face[0] == -1 and r.distance[0] == pytest.approx(0.5)
    assert np.all(r.gradient[0] == 0)
    assert r.face[1] >= 0 and r.distance[1] == pytest.approx(0.15, abs=2e-3)
    one = obj.sdf([0.0, 0.0, 0.1])  # a single point
    assert one.distance.shape == (1,)
    with pytest.raises(ValueError, match="NaN"):
        obj.sdf([[np.nan, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        obj.sdf(np.zeros((4, 2)))
    assert obj.sdf(np.zeros((0, 3))).distance.shape == (0,)


def test_sdf_query_on_surface_uses_face_normal():
    obj = load_object(_box())
    s = obj.sample_surface(50, seed=3, method="uniform")
    r = obj.sdf(s.points)
    assert np.all(np.abs(r.distance) < 1e-6)
    ok = np.abs(r.distance) < 1e-6
    np.testing.assert_allclose(r.gradient[ok], r.normal[ok], atol=1e-6)


def test_warp_mesh_is_cached_per_device():
    obj = load_object(_sphere(), device="cpu")
    assert obj.warp_mesh("cpu") is obj.warp_mesh("cpu")
    assert isinstance(obj.warp_mesh("cpu"), wp.Mesh)


# ---------------------------------------------------------------------- validation


def _unmerged(mesh):
    """Same surface, one vertex per face corner (like an STL file)."""
    tri = mesh.triangles.reshape(-1, 3)
    return trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False)


def _fin_mesh():
    """A box with an extra outward triangle (fin) on a vertical edge: that edge is shared by three faces."""
    box = _box()
    v = box.vertices
    e = [i for i in range(8) if v[i, 0] > 0 and v[i, 1] > 0]  # the edge x = +0.05, y = +0.03
    v = np.vstack([v, [[0.08, 0.06, 0.0]]])
    return trimesh.Trimesh(v, np.vstack([box.faces, [[e[0], e[1], 8]]]), process=False)


def _open_cylinder(radius=0.02, height=0.12, caps_kept=0):
    """A 32-sided cylinder without its end caps (``caps_kept=1``: without the top cap only)."""
    c = trimesh.creation.cylinder(radius=radius, height=height, sections=32)
    keep = np.abs(c.face_normals[:, 2]) < 0.5
    if caps_kept:
        keep |= c.face_normals[:, 2] < -0.5
    c.update_faces(keep)
    c.remove_unreferenced_vertices()
    return trimesh.Trimesh(c.vertices, c.faces, process=False)


def test_error_empty():
    with pytest.raises(ObjectMeshError, match="empty"):
        load_object(trimesh.Trimesh())
    assert issubclass(ObjectMeshError, ValueError)


def test_error_nan_vertices():
    m = _sphere()
    v = m.vertices.copy()
    v[3] = [np.nan, 0, 0]
    v[7] = [np.inf, 0, 0]
    with pytest.raises(ObjectMeshError, match="NaN or inf.*repair=True"):
        load_object(trimesh.Trimesh(v, m.faces, process=False), repair=False)


def test_error_degenerate_face():
    m = _box()
    f = np.vstack([m.faces, [[0, 1, 0]]])
    with pytest.raises(ObjectMeshError, match=r"1 degenerate \(zero-area\) faces"):
        load_object(trimesh.Trimesh(m.vertices, f, process=False), repair=False)


def test_error_non_manifold():
    with pytest.raises(ObjectMeshError, match="1 non-manifold edges"):
        load_object(_fin_mesh(), repair=False)


def test_error_open_mesh():
    m = _sphere()
    m.update_faces(np.arange(len(m.faces)) > 0)
    with pytest.raises(ObjectMeshError, match="not watertight: 3 boundary edges.*repair=True"):
        load_object(m, repair=False)


def test_error_millimetres_and_too_small():
    with pytest.raises(ObjectMeshError, match=r"looks like millimetres, pass scale=0\.001"):
        load_object(trimesh.creation.box((100.0, 60.0, 40.0)))
    # the same mesh with the suggested fix loads, as does units="mm"
    assert load_object(trimesh.creation.box((100.0, 60.0, 40.0)), scale=0.001).size == pytest.approx(
        np.linalg.norm([0.1, 0.06, 0.04])
    )
    o = load_object(trimesh.creation.box((100.0, 60.0, 40.0)), units="mm")
    assert o.scale == pytest.approx(0.001)
    np.testing.assert_allclose(o.extents, [0.1, 0.06, 0.04], atol=1e-12)
    with pytest.raises(ObjectMeshError, match="below 5 mm"):
        load_object(trimesh.creation.box((0.002, 0.002, 0.002)))
    assert MAX_DIAGONAL_M == 2.0


def test_error_too_many_faces_and_simplify():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 5120 faces
    with pytest.raises(ObjectMeshError, match="too many faces: 5120 > max_faces=1000; pass simplify_to"):
        load_object(m, max_faces=1000)
    o = load_object(m, max_faces=1000, simplify_to=600)
    assert 0 < len(o.trimesh.faces) <= 600
    assert any("simplified 5120" in r for r in o.report.repairs)
    # the simplified sphere is still a sphere: surface points within 1 mm of r = 5 cm
    s = o.sample_surface(200, seed=0, method="uniform")
    assert np.abs(np.linalg.norm(s.points, axis=1) - 0.05).max() < 1e-3
    with pytest.raises(ObjectMeshError, match="exceeds max_faces"):
        load_object(m, max_faces=1000, simplify_to=2000)


def test_error_bad_options_and_files(tmp_path):
    with pytest.raises(ObjectMeshError, match="units"):
        load_object(_box(), units="inch")
    with pytest.raises(ObjectMeshError, match="scale"):
        load_object(_box(), scale=-1.0)
    with pytest.raises(ObjectMeshError, match="not found"):
        load_object(tmp_path / "missing.obj")
    with pytest.raises(ObjectMeshError, match="expected a mesh"):
        load_object(trimesh.PointCloud(np.random.default_rng(0).normal(size=(10, 3))))
    m = _box()
    m.metadata["face_labels"] = np.zeros(5, dtype=int)
    with pytest.raises(ObjectMeshError, match="face_labels"):
        load_object(m)


def test_error_winding():
    inv = _box()
    inv.invert()
    with pytest.raises(ObjectMeshError, match="wound inward"):
        load_object(inv, repair=False)
    m = _box()
    f = m.faces.copy()
    f[0] = f[0][::-1]
    with pytest.raises(ObjectMeshError, match="inconsistent face winding"):
        load_object(trimesh.Trimesh(m.vertices, f, process=False), repair=False)


def test_all_problems_listed_in_one_message():
    m = _unmerged(_fin_mesh())
    f = np.vstack([m.faces, [[0, 1, 0]]])
    with pytest.raises(ObjectMeshError) as e:
        load_object(trimesh.Trimesh(m.vertices, f, process=False), repair=False)
    msg = str(e.value)
    assert "degenerate" in msg and "non-manifold" in msg and "not watertight" in msg


# ---------------------------------------------------------------------- repairs


def test_repair_duplicate_vertices_and_degenerate_face():
    m = _unmerged(_box())
    n = len(m.vertices)
    v = np.vstack([m.vertices, m.vertices[[0, 1]]])
    f = np.vstack([m.faces, [[n, n + 1, n]]])  # zero-area face on duplicated vertices
    bad = trimesh.Trimesh(v, f, process=False)
    assert not bad.is_watertight
    o = load_object(bad)
    assert o.report.watertight and o.trimesh.is_watertight and o.sign_mode == "normal"
    assert len(o.trimesh.faces) == 12 and len(o.trimesh.vertices) == 8
    assert any(r.startswith("merged") for r in o.report.repairs)
    assert "dropped 1 degenerate faces" in o.report.repairs
    assert o.trimesh.volume == pytest.approx(0.1 * 0.06 * 0.04, rel=1e-12)
    # the caller's mesh is untouched
    assert len(bad.faces) == 13


def test_unmerged_closed_mesh_loads_without_repair(tmp_path):
    path = tmp_path / "box.stl"
    _box().export(path)  # STL: one vertex per corner
    o = load_object(path, repair=False)
    assert o.name == "box" and o.report.watertight and len(o.trimesh.vertices) == 8


def test_repair_nan_vertex_drops_faces_and_fills_hole():
    m = _sphere()
    v = m.vertices.copy()
    v[5] = np.nan
    n_touch = int((m.faces == 5).any(axis=1).sum())
    o = load_object(trimesh.Trimesh(v, m.faces, process=False))
    assert f"dropped {n_touch} faces touching NaN/inf vertices" in o.report.repairs
    assert np.all(np.isfinite(o.trimesh.vertices))
    assert o.report.watertight and o.sign_mode == "normal"
    assert len(o.trimesh.faces) == len(m.faces) - n_touch + (n_touch - 2)  # fan over the n-gon hole


def test_repair_small_hole_and_winding():
    m = _sphere()
    f = m.faces.copy()
    f[10] = f[10][::-1]  # one flipped face
    m2 = trimesh.Trimesh(m.vertices, np.delete(f, 0, axis=0), process=False)  # and a triangular hole
    o = load_object(m2)
    assert o.report.watertight and o.trimesh.is_winding_consistent and o.trimesh.volume > 0
    assert any("filled holes" in r for r in o.report.repairs)
    assert any("re-oriented" in r for r in o.report.repairs)
    r = o.sdf([[0.0, 0.0, 0.0], [0.0, 0.0, 0.08]])
    assert r.distance[0] < -0.04 and r.distance[1] > 0.02


def test_repair_inverted_mesh():
    m = _box()
    m.invert()
    o = load_object(m)
    assert o.trimesh.volume > 0
    assert o.sdf([[0.0, 0.0, 0.0]]).distance[0] == pytest.approx(-0.02, abs=1e-6)


def test_open_cylinder_uses_winding_number_sign():
    """A cylinder missing its top cap (4 % of its area: a solid with a hole, not a shell) is signed by winding
    number: inside it is inside, beyond its open end outside."""
    R, H = 0.01, 0.12
    o = load_object(_open_cylinder(R, H, caps_kept=1))
    assert not o.report.watertight and o.sign_mode == "winding"
    assert any("winding number" in r for r in o.report.repairs)
    rng = np.random.default_rng(0)
    # well inside: radius < R/2, |z| < H/4 ; well outside: beyond 1.5 R or beyond the ends
    n = 100
    rad = rng.uniform(0, R / 2, n)
    ang = rng.uniform(0, 2 * np.pi, n)
    inside = np.c_[rad * np.cos(ang), rad * np.sin(ang), rng.uniform(-H / 4, H / 4, n)]
    rad = rng.uniform(1.5 * R, 3 * R, n)
    outside = np.c_[rad * np.cos(ang), rad * np.sin(ang), rng.uniform(-H, H, n)]
    ends = np.c_[np.zeros(10), np.zeros(10), np.linspace(0.9 * H, 1.5 * H, 10)]
    r_in, r_out, r_end = o.sdf(inside), o.sdf(outside), o.sdf(ends)
    assert np.all(r_in.distance < 0) and np.all(r_out.distance > 0) and np.all(r_end.distance > 0)
    # magnitudes are exact distances to the open surface
    np.testing.assert_allclose(-r_in.distance, R * np.cos(np.pi / 32) - np.hypot(inside[:, 0], inside[:, 1]), atol=2e-3)
    # normals point outward (radially), also for inside points
    radial = inside[:, :2] / np.linalg.norm(inside[:, :2], axis=1, keepdims=True)
    assert np.all(np.sum(r_in.normal[:, :2] * radial, axis=1) > 0.9)
    assert np.all(np.sum(r_in.gradient[:, :2] * radial, axis=1) > 0.9)


def test_non_manifold_repair_keeps_mesh_with_winding_sign():
    o = load_object(_fin_mesh())
    assert o.sign_mode == "winding"
    assert any("non-manifold" in i for i in o.report.issues)
    r = o.sdf([[0.0, 0.0, 0.0], [0.0, 0.0, 0.05]])
    assert r.distance[0] == pytest.approx(-0.02, abs=1e-6) and r.distance[1] == pytest.approx(0.03, abs=1e-6)


# ---------------------------------------------------------------------- part labels


def _labelled_box():
    m = _box()
    top = m.face_normals[:, 2] > 0.5
    m.metadata["face_labels"] = top.astype(np.int64)
    m.metadata["part_names"] = ["body", "top"]
    return m


def test_face_labels_survive_repairs():
    src = _labelled_box()
    lab0 = src.metadata["face_labels"]
    m = _unmerged(src)
    n = len(m.vertices)
    v = np.vstack([m.vertices, m.vertices[[0, 1]]])
    f = np.vstack([m.faces, [[n, n + 1, n]], m.faces[[4]]])  # a degenerate and a duplicate face
    labels = np.concatenate([lab0, [1, lab0[4]]])
    f[[0, 5]] = f[[0, 5]][:, ::-1]  # two faces wound wrongly
    bad = trimesh.Trimesh(v, f, process=False)
    bad.metadata["face_labels"] = labels
    bad.metadata["part_names"] = ["body", "top"]
    o = load_object(bad)
    assert o.report.watertight and len(o.trimesh.faces) == 12
    assert o.part_names == ["body", "top"]
    assert o.face_labels.shape == (12,)
    # each final face carries the label of the input face at the same place
    top = o.trimesh.face_normals[:, 2] > 0.5
    np.testing.assert_array_equal(o.face_labels, top.astype(np.int64))
    np.testing.assert_array_equal(o.trimesh.metadata["face_labels"], o.face_labels)
    assert o.face_mask("top").sum() == 2
    s = o.sample_surface(40, seed=0, parts="top")
    assert np.all(o.face_labels[s.face_ids] == 1)
    np.testing.assert_allclose(s.points[:, 2], 0.02, atol=1e-12)
    with pytest.raises(ObjectMeshError, match="no part named"):
        o.face_mask("lid")


def test_face_labels_through_hole_filling_and_simplification():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    lab = (m.triangles_center[:, 2] > 0).astype(np.int64)
    v = m.vertices.copy()
    top_vertex = int(np.argmax(v[:, 2]))
    v[top_vertex] = np.nan  # hole around the north pole, refilled by a fan
    bad = trimesh.Trimesh(v, m.faces, process=False)
    bad.metadata["face_labels"] = lab
    bad.metadata["part_names"] = ["south", "north"]
    o = load_object(bad)
    assert o.report.watertight
    assert np.all(o.face_labels >= 0)  # filled faces take their neighbours' label
    north = o.trimesh.triangles_center[:, 2] > 0
    np.testing.assert_array_equal(o.face_labels, north.astype(np.int64))
    o2 = load_object(bad, simplify_to=800)
    north2 = o2.trimesh.triangles_center[:, 2] > 0
    assert len(o2.face_labels) == len(o2.trimesh.faces)
    assert (o2.face_labels == north2).mean() > 0.95


def test_scene_file_concatenated_with_part_labels(tmp_path):
    a = trimesh.creation.box((0.04, 0.04, 0.04))
    b = trimesh.creation.box((0.04, 0.04, 0.04))
    b.apply_translation((0.06, 0.0, 0.0))
    scene = trimesh.Scene()
    scene.add_geometry(a, geom_name="left")
    scene.add_geometry(b, geom_name="right")
    path = tmp_path / "two.glb"
    scene.export(path)
    o = load_object(path)
    assert len(o.trimesh.faces) == 24 and o.report.watertight
    assert sorted(o.part_names) == ["left", "right"]
    right = o.face_mask("right")
    assert right.sum() == 12 and np.all(o.trimesh.triangles_center[right, 0] > 0.03)
    # two closed boxes: a point in each is inside, the gap between them is outside
    r = o.sdf([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0], [0.03, 0.0, 0.0]])
    np.testing.assert_allclose(r.distance, [-0.02, -0.02, 0.01], atol=1e-6)


# ---------------------------------------------------------------------- properties and sampling


def test_centroid_and_size():
    m = _box()
    m.apply_translation((0.01, -0.02, 0.03))
    o = load_object(m)
    np.testing.assert_allclose(o.centroid, [0.01, -0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(o.center_of_mass, o.centroid)
    assert o.size == pytest.approx(np.linalg.norm([0.10, 0.06, 0.04]), rel=1e-12)
    assert o.report.extents == pytest.approx((0.10, 0.06, 0.04))
    # open cylinder: area-weighted surface centroid (the tube is symmetric about the origin)
    c = load_object(_open_cylinder())
    np.testing.assert_allclose(c.centroid, 0.0, atol=1e-9)
    # a cone: volume centroid at h/4 from the base (surface centroid would differ)
    cone = load_object(trimesh.creation.cone(radius=0.03, height=0.08, sections=64))
    assert cone.centroid[2] == pytest.approx(0.02, abs=1e-9)


def test_sample_surface_fps():
    o = load_object(_torus())
    s1 = o.sample_surface(300, seed=7)
    s2 = o.sample_surface(300, seed=7)
    s3 = o.sample_surface(300, seed=8)
    np.testing.assert_array_equal(s1.points, s2.points)
    assert not np.allclose(s1.points, s3.points)
    assert s1.points.shape == (300, 3) and s1.normals.shape == (300, 3) and s1.face_ids.shape == (300,)
    # on the surface, with the outward normals of their faces
    r = o.sdf(s1.points)
    assert np.abs(r.distance).max() < 1e-6
    np.testing.assert_allclose(s1.normals, o.trimesh.face_normals[s1.face_ids])
    out = o.sdf(s1.points + 1e-3 * s1.normals).distance
    np.testing.assert_allclose(out, 1e-3, atol=2e-5)
    # farthest-point sampling spreads points: larger nearest-neighbour spacing than uniform sampling
    from scipy.spatial import cKDTree

    def min_nn(p):
        d, _ = cKDTree(p).query(p, k=2)
        return d[:, 1].min()

    u = o.sample_surface(300, seed=7, method="uniform")
    assert min_nn(s1.points) > 3 * min_nn(u.points)
    with pytest.raises(ValueError):
        o.sample_surface(0)
    with pytest.raises(ValueError, match="method"):
        o.sample_surface(10, method="poisson")


def test_farthest_point_sampling_known_answer():
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [0.1, 0, 0], [0.5, 0, 0], [0.9, 0, 0]])
    np.testing.assert_array_equal(farthest_point_sampling(pts, 3, start=0), [0, 1, 3])
    np.testing.assert_array_equal(farthest_point_sampling(pts, 10), np.arange(5))


def test_self_intersecting_surface_switches_to_winding_signs():
    """An over-decimated mug (thin walls cross each other) passes the watertight checks but its
    pseudo-normal signs go wrong; load_object notices and signs by winding number instead."""
    from ifg_warp import builtin_object
    from ifg_warp.objects.loading import _sign_disagreement

    good = load_object(builtin_object("mug"))
    assert good.sign_mode == "normal" and _sign_disagreement(good) < 0.005
    bad = load_object(builtin_object("mug"), simplify_to=400)
    assert bad.report.watertight
    assert bad.sign_mode == "winding"
    assert any("winding number" in r for r in bad.report.repairs)
    assert _sign_disagreement(load_object(builtin_object("mug"), simplify_to=400, check_signs=False)) > 0.02


def test_coarse_sdf_grid_is_a_valid_cull():
    """Node values are the signed distances at the nodes; the grid covers the padded bounds within the node
    budget; and the Lipschitz cull ``sdf(c) > |p - c|`` never flags a point that is inside (checked
    against trimesh's independent inside test on random points around the object)."""
    import trimesh

    from ifg_warp.objects import builtin_object

    obj = load_object(builtin_object("mug"), name="mug")
    g = obj.coarse_sdf()
    assert int(np.prod(g.dims)) <= 65536 and g.values.shape == tuple(g.dims)
    lo, hi = obj.bounds
    assert np.all(g.origin < lo) and np.all(g.origin + g.h * (g.dims - 1) > hi)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, g.dims, size=(200, 3))
    nodes = g.origin + g.h * idx
    np.testing.assert_allclose(g.values[idx[:, 0], idx[:, 1], idx[:, 2]], obj.sdf(nodes).distance, atol=1e-6)
    pts = rng.uniform(lo - 0.01, hi + 0.01, size=(4000, 3))
    k = np.clip(np.round((pts - g.origin) / g.h).astype(int), 0, g.dims - 1)
    c = g.origin + g.h * k
    culled = g.values[k[:, 0], k[:, 1], k[:, 2]] > np.linalg.norm(pts - c, axis=1)
    inside = trimesh.proximity.ProximityQuery(obj.trimesh).signed_distance(pts) > 1e-6  # trimesh: + inside
    assert culled.sum() > 1000 and inside.sum() > 100  # the test exercises both
    assert not np.any(culled & inside)
    assert obj.coarse_sdf() is g  # cached


def test_sample_surface_is_cached_and_copied():
    from ifg_warp.objects import builtin_object

    obj = load_object(builtin_object("hammer"), name="hammer")
    a = obj.sample_surface(128, seed=3)
    a.points[:] = 0.0  # callers may modify what they get
    b = obj.sample_surface(128, seed=3)
    assert np.abs(b.points).max() > 0.01
    c = obj.sample_surface(128, seed=4)
    assert not np.allclose(b.points, c.points)
    np.testing.assert_array_equal(b.points, obj._sample_surface(128, 3, "fps", None, 10, None).points)
