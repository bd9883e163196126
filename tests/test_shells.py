"""Open and zero-volume surfaces are shells: a wall of ``shell_thickness`` around the surface, inside within half
of it on either side. Signed distances against float64 analytic references (a plane sheet, an open hemisphere, a
thin-walled cylinder); the loader's repairs of triangle soups; large, millimetre and multi-piece meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import hostile_meshes as H
from ifg_warp.objects import SHELL_HOLE_FRACTION, ObjectMeshError, hole_area, load_object

T = 0.003  # the default shell thickness [m]


# ---------------------------------------------------------------------------------------------- analytic distances
def sheet_distance(p, a=0.15, b=0.10):
    """Distance to the rectangle [-a/2, a/2] x [-b/2, b/2] in z = 0 and its closest point (float64)."""
    c = np.stack([np.clip(p[:, 0], -a / 2, a / 2), np.clip(p[:, 1], -b / 2, b / 2), np.zeros(len(p))], 1)
    return np.linalg.norm(p - c, axis=1), c


def hemisphere_distance(p, r=0.06):
    """Distance to the lower half (z <= 0) of the sphere of radius r at the origin, and its closest point."""
    n = np.linalg.norm(p, axis=1)
    radial = r * p / np.maximum(n, 1e-30)[:, None]
    rho = np.hypot(p[:, 0], p[:, 1])
    rim = np.stack([r * p[:, 0] / np.maximum(rho, 1e-30), r * p[:, 1] / np.maximum(rho, 1e-30), np.zeros(len(p))], 1)
    c = np.where((p[:, 2] <= 0)[:, None], radial, rim)
    return np.linalg.norm(p - c, axis=1), c


def tube_distance(p, r=0.03, h=0.10):
    """Distance to the side of the cylinder of radius r about the z axis, z in [0, h], and its closest point."""
    rho = np.maximum(np.hypot(p[:, 0], p[:, 1]), 1e-30)
    c = np.stack([r * p[:, 0] / rho, r * p[:, 1] / rho, np.clip(p[:, 2], 0.0, h)], 1)
    return np.linalg.norm(p - c, axis=1), c


CASES = {  # name: (mesh, analytic distance, tolerance [m]: the faces' chord error)
    "sheet": (lambda: H.sheet(), sheet_distance, 1e-6),
    "hemisphere": (lambda: H.open_hemisphere(n_lat=48, n_lon=128), hemisphere_distance, 3e-5),
    "tube": (lambda: H.open_tube(sections=256), tube_distance, 1e-5),
}


def _probe_points(obj, rng, n_box=1500, n_wall=1500):
    """Points in the padded bounding box and points within 4 mm of the wall on both sides."""
    lo, hi = obj.bounds
    box = rng.uniform(lo - 0.02, hi + 0.02, (n_box, 3))
    s, fid = trimesh.sample.sample_surface(obj.trimesh, n_wall, seed=rng)
    wall = s + obj.trimesh.face_normals[fid] * rng.uniform(-0.004, 0.004, (n_wall, 1))
    return np.concatenate([box, wall])


@pytest.mark.parametrize("name", list(CASES))
def test_shell_signed_distance_matches_analytic(name):
    make, dist, tol = CASES[name]
    obj = load_object(make(), name=name)
    assert obj.sign_mode == "shell" and obj.shell_thickness == T and obj.half_thickness == T / 2
    assert obj.report.shell_thickness == T and any("shell" in r for r in obj.report.repairs)
    rng = np.random.default_rng(0)
    p = _probe_points(obj, rng)
    ref, c = dist(p)  # float64 distance to the mid-surface
    r = obj.sdf(p)
    np.testing.assert_allclose(r.distance, ref - T / 2, rtol=0, atol=tol + 1e-6)
    # inside exactly within half the wall of the surface, on either side
    clear = np.abs(ref - T / 2) > 2 * tol + 1e-6
    np.testing.assert_array_equal((r.distance < 0)[clear], (ref < T / 2)[clear])
    assert (r.distance < 0).sum() > 200 and (r.distance > 0).sum() > 200
    # the gradient points away from the surface, on the side of the point: a finger in the wall is pushed back out
    # on the side it came from, never through
    far = ref > 1e-3
    u = (p - c) / ref[:, None]
    assert np.all(np.einsum("ij,ij->i", r.gradient[far], u[far]) > 0.999)
    np.testing.assert_allclose(np.linalg.norm(r.gradient, axis=1), 1.0, atol=1e-5)
    assert np.all(np.einsum("ij,ij->i", r.normal[far], r.gradient[far]) > 0.999)  # the wall's outward normal
    np.testing.assert_allclose(np.linalg.norm(r.closest - p, axis=1), np.abs(r.distance), atol=2e-6)


def test_both_sides_of_a_sheet_are_alike():
    """1 mm above and below a sheet: inside (-0.5 mm), 2 mm: outside (+0.5 mm), gradients away from the sheet."""
    obj = load_object(H.sheet())
    p = np.array([[0.01, 0.02, 0.001], [0.01, 0.02, -0.001], [0.01, 0.02, 0.002], [0.01, 0.02, -0.002]])
    r = obj.sdf(p)
    np.testing.assert_allclose(r.distance, [-5e-4, -5e-4, 5e-4, 5e-4], atol=1e-6)
    np.testing.assert_allclose(r.gradient[:, 2], [1, -1, 1, -1], atol=1e-6)


def test_bowl_cavity_is_outside():
    """The winding number of an open bowl is about 1/2 in its cavity (neither inside nor outside); as a shell the
    cavity is free space at its distance from the wall."""
    obj = load_object(H.open_hemisphere(n_lat=48, n_lon=128))
    r = obj.sdf([[0.0, 0.0, -0.03], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(r.distance, [0.03 - T / 2, 0.06 - T / 2], atol=3e-5)


def test_shell_thickness_option_and_refusals():
    obj = load_object(H.sheet(), shell_thickness=0.01)
    assert obj.half_thickness == 0.005
    assert obj.sdf([[0.0, 0.0, 0.004]]).distance[0] == pytest.approx(-0.001, abs=1e-6)
    for bad in (0.0, -0.001, float("nan"), "3mm"):
        with pytest.raises(ObjectMeshError, match="shell_thickness"):
            load_object(H.sheet(), shell_thickness=bad)
    solid = load_object(trimesh.creation.box((0.05, 0.05, 0.05)))
    assert solid.half_thickness == 0.0 and solid.report.shell_thickness == 0.0
    with pytest.raises(ObjectMeshError, match="shell_thickness > 0"):
        solid.sign_mode = "shell"  # a solid has no wall thickness to stand for


@pytest.mark.parametrize("make,mode,hole", [
    (H.open_hemisphere, "shell", 0.5),
    (H.sheet, "shell", 1.0),
    (H.disc, "shell", 1.0),
    (H.open_tube, "shell", 0.3),
    (H.closed_flat_sheet, "shell", 0.0),  # closed, but without volume
    (H.thin_cup, "normal", 0.0),  # closed 1 mm walls: a solid
])
def test_which_meshes_are_shells(make, mode, hole):
    obj = load_object(make())
    assert obj.sign_mode == mode
    assert hole_area(obj.trimesh) / obj.trimesh.area == pytest.approx(hole, abs=0.01)


def test_a_solid_with_a_small_hole_stays_a_solid():
    """A sphere missing a cap of 4 % of its area: the winding number still has an inside."""
    s = trimesh.creation.icosphere(4, radius=0.04)
    m = trimesh.Trimesh(s.vertices, s.faces[s.triangles_center[:, 2] < 0.037], process=False)
    frac = hole_area(m) / m.area
    assert 0.01 < frac < SHELL_HOLE_FRACTION
    obj = load_object(m)
    assert obj.sign_mode == "winding"
    assert obj.sdf([[0.0, 0.0, 0.0]]).distance[0] == pytest.approx(-0.04, abs=5e-4)


# ---------------------------------------------------------------------------------------------- soups and scans
def test_stl_soup_becomes_one_closed_mesh():
    capsule = trimesh.creation.capsule(height=0.08, radius=0.025, count=[16, 16])
    obj = load_object(H.triangle_soup(capsule))
    assert obj.report.watertight and obj.sign_mode == "normal"
    assert len(obj.trimesh.vertices) == len(capsule.vertices) and obj.trimesh.body_count == 1
    assert obj.trimesh.volume == pytest.approx(capsule.volume, rel=1e-9)


def test_noisy_soup_is_merged_oriented_and_deduplicated():
    """Copies of a vertex 0.1 um apart, a tenth of the faces flipped, 12 duplicated: one closed, outward-wound
    mesh, and the report says what was done."""
    capsule = trimesh.creation.capsule(height=0.08, radius=0.025, count=[16, 16])
    obj = load_object(H.noisy_soup())
    m = obj.trimesh
    assert obj.report.watertight and m.is_winding_consistent and m.volume > 0 and m.body_count == 1
    assert len(m.faces) == len(capsule.faces) and len(m.vertices) == len(capsule.vertices)
    assert m.volume == pytest.approx(capsule.volume, rel=1e-5)
    text = " | ".join(obj.report.repairs)
    assert "within" in text and "closing" in text and "dropped 12 duplicate faces" in text and "re-oriented" in text
    assert any("float noise" in i for i in obj.report.issues)
    with pytest.raises(ObjectMeshError, match="boundary edges"):  # without repairs the seams are refused
        load_object(H.noisy_soup(), repair=False)


def test_hole_filling_never_closes_a_face_onto_itself():
    """A stray triangle next to a box is not a hole: it keeps one side (no zero-volume double layer)."""
    box = trimesh.creation.box((0.04, 0.04, 0.04))
    stray = trimesh.Trimesh([[0.05, 0, 0], [0.06, 0, 0], [0.05, 0.01, 0]], [[0, 1, 2]], process=False)
    obj = load_object(trimesh.util.concatenate([box, stray]))
    f = np.sort(obj.trimesh.faces, axis=1)
    assert len(np.unique(f, axis=0)) == len(f) == len(box.faces) + 1


def test_large_scan_loads_and_decimates_on_request():
    scan = H.noisy_scan()
    assert len(scan.faces) == 81_920
    obj = load_object(scan)
    assert obj.report.watertight and obj.sign_mode == "normal"
    small = load_object(scan, simplify_to=20_000)
    assert 19_000 <= len(small.trimesh.faces) <= 20_000
    assert any("simplified 81920 ->" in r for r in small.report.repairs)
    assert small.trimesh.volume == pytest.approx(obj.trimesh.volume, rel=2e-3)
    with pytest.raises(ObjectMeshError, match="simplify_to"):
        load_object(scan, max_faces=50_000)


def test_millimetres_and_disconnected_pieces():
    cup = H.thin_cup()
    with pytest.raises(ObjectMeshError, match="millimetres"):
        load_object(H.in_millimetres(cup))
    obj = load_object(H.in_millimetres(cup), units="mm")
    np.testing.assert_allclose(obj.trimesh.vertices, load_object(cup).trimesh.vertices, rtol=0, atol=1e-15)
    parts = load_object(H.disconnected_pieces())
    assert parts.report.watertight and parts.trimesh.body_count == 3 and parts.sign_mode == "normal"
    r = parts.sdf([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.0, 0.08, 0.0], [0.04, 0.04, 0.0]])
    assert np.all(r.distance[:3] < -0.015) and r.distance[3] > 0.01
