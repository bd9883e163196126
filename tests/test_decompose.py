"""Convex decomposition (CoACD) with its on-disk cache."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import ifg_warp.objects.decomposition as dec
from ifg_warp.objects.decomposition import convex_decomposition, default_cache_dir
from ifg_warp.objects import load_object


def _l_shape():
    """An L from two 3 cm thick bars (32 faces after the union): clearly non-convex."""
    a = trimesh.creation.box((0.10, 0.03, 0.03))
    b = trimesh.creation.box((0.03, 0.10, 0.03))
    b.apply_translation((-0.035, 0.035, 0.0))
    m = trimesh.boolean.union([a, b], engine="manifold")
    assert m.is_volume
    return m


def _torus():
    return trimesh.creation.torus(major_radius=0.04, minor_radius=0.012, major_sections=16, minor_sections=8)


def _points_inside(mesh, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    p = rng.uniform(lo, hi, size=(4 * n, 3))
    return p[mesh.contains(p)][:n]


def _inside_any(parts, pts, tol=1e-9):
    """A point is inside a convex hull when it is behind every face plane."""
    inside = np.zeros(len(pts), dtype=bool)
    for part in parts:
        n = part.face_normals
        off = np.einsum("ij,ij->i", n, part.triangles[:, 0])
        inside |= np.all(pts @ n.T - off <= tol, axis=1)
    return inside


@pytest.mark.parametrize("make,kwargs", [(_l_shape, {}), (_torus, {"threshold": 0.1, "max_convex_hull": 8})])
def test_concave_mesh_decomposes_into_convex_parts(tmp_path, make, kwargs):
    mesh = make()
    parts = convex_decomposition(mesh, cache_dir=tmp_path, **kwargs)
    assert len(parts) > 1
    assert len(parts) <= kwargs.get("max_convex_hull", 16)
    for p in parts:
        assert p.is_convex and p.is_volume and p.volume > 0
    # the parts cover the mesh: points inside the mesh are inside some part
    pts = _points_inside(mesh, 2000)
    assert len(pts) > 500
    assert _inside_any(parts, pts, tol=1e-4 * mesh.scale).mean() >= 0.95
    # and do not bloat it much: total part volume close to the mesh volume
    vol = sum(p.volume for p in parts)
    assert 0.9 * mesh.volume < vol < 1.5 * mesh.volume
    # an ObjectMesh gives the same (cached) answer
    again = convex_decomposition(load_object(mesh), cache_dir=tmp_path, **kwargs)
    assert len(again) == len(parts)
    for a, b in zip(parts, again):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)


def test_cache_hit_and_miss(tmp_path, monkeypatch):
    mesh = _l_shape()
    calls = []
    real = dec._run_coacd

    def counting(*args, **kw):
        calls.append(args[1:])
        return real(*args, **kw)

    monkeypatch.setattr(dec, "_run_coacd", counting)
    first = convex_decomposition(mesh, cache_dir=tmp_path, threshold=0.05)
    assert len(calls) == 1
    files = sorted(tmp_path.glob("*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp"))
    # the file holds plain arrays (no pickle)
    with np.load(files[0], allow_pickle=False) as z:
        assert set(z.files) >= {"vertices", "faces", "vertex_counts", "face_counts"}
        assert z["vertex_counts"].sum() == len(z["vertices"])

    def no_coacd(*a, **k):
        raise AssertionError("cache miss: CoACD was called again")

    monkeypatch.setattr(dec, "_run_coacd", no_coacd)
    second = convex_decomposition(mesh.copy(), cache_dir=tmp_path, threshold=0.05)
    assert len(second) == len(first)
    for a, b in zip(first, second):
        np.testing.assert_allclose(a.vertices, b.vertices, rtol=0, atol=0)

    monkeypatch.setattr(dec, "_run_coacd", counting)
    convex_decomposition(mesh, cache_dir=tmp_path, threshold=0.08)  # changed parameter
    convex_decomposition(mesh, cache_dir=tmp_path, threshold=0.05, seed=1)  # changed seed
    moved = mesh.copy()
    moved.apply_translation((0.001, 0.0, 0.0))
    convex_decomposition(moved, cache_dir=tmp_path, threshold=0.05)  # changed geometry
    assert len(calls) == 4
    assert len(list(tmp_path.glob("*.npz"))) == 4


def test_corrupt_cache_entry_is_recomputed(tmp_path, monkeypatch):
    mesh = _l_shape()
    convex_decomposition(mesh, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.npz")
    path.write_bytes(b"not an npz")
    calls = []
    real = dec._run_coacd
    monkeypatch.setattr(dec, "_run_coacd", lambda *a, **k: calls.append(1) or real(*a, **k))
    parts = convex_decomposition(mesh, cache_dir=tmp_path)
    assert calls == [1] and len(parts) > 1
    assert dec._load(path) is not None  # rewritten


def test_convex_mesh_short_circuits_to_hull(tmp_path, monkeypatch):
    monkeypatch.setattr(dec, "_run_coacd", lambda *a, **k: pytest.fail("CoACD must not run for a convex mesh"))
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    parts = convex_decomposition(sphere, cache_dir=tmp_path)
    assert len(parts) == 1 and parts[0].is_convex
    assert parts[0].volume == pytest.approx(sphere.volume, rel=1e-9)
    assert not list(tmp_path.iterdir())


def test_default_cache_dir_and_bad_input(tmp_path, monkeypatch):
    monkeypatch.setenv("IFG_WARP_CACHE", str(tmp_path))
    assert default_cache_dir() == tmp_path / "coacd"
    monkeypatch.delenv("IFG_WARP_CACHE")
    assert str(default_cache_dir()).endswith("ifg_warp/coacd")
    with pytest.raises(ValueError, match="empty"):
        convex_decomposition(trimesh.Trimesh(), cache_dir=tmp_path)
    with pytest.raises(ValueError, match="threshold"):
        convex_decomposition(_l_shape(), cache_dir=tmp_path, threshold=0.0)
    with pytest.raises(ValueError, match="max_convex_hull"):
        convex_decomposition(_l_shape(), cache_dir=tmp_path, max_convex_hull=0)
    with pytest.raises(ValueError, match="ObjectMesh or trimesh"):
        convex_decomposition("mesh.obj", cache_dir=tmp_path)


# ------------------------------------------------------------------------------------------ bounded decomposition
import time  # noqa: E402
import warnings  # noqa: E402

import hostile_meshes as H  # noqa: E402
from ifg_warp.objects import DecompositionWarning  # noqa: E402
from ifg_warp.sim import object_pieces  # noqa: E402


def _wall_points_inside(parts, obj, n=3000, seed=0):
    """Share of points in the wall (up to 0.9 of the half thickness on either side of the surface) inside a part."""
    s, fid = trimesh.sample.sample_surface(obj.trimesh, n, seed=seed)
    off = np.random.default_rng(seed).uniform(-0.9, 0.9, (n, 1)) * obj.half_thickness
    return _inside_any(parts, s + obj.trimesh.face_normals[fid] * off, tol=1e-9).mean()


@pytest.mark.parametrize("make", [H.open_hemisphere, H.sheet, H.disc, H.open_tube, H.closed_flat_sheet])
def test_shells_decompose_into_wall_slabs_at_once(tmp_path, monkeypatch, make):
    """An open bowl (598 faces), sheets and a tube become convex slabs of their 3 mm wall in well under a second,
    without CoACD (which spends minutes on an open bowl) and without a cache entry."""
    monkeypatch.setattr(dec, "_run_coacd", lambda *a, **k: pytest.fail("a shell must not reach CoACD"))
    obj = load_object(make())
    assert obj.sign_mode == "shell"
    t0 = time.perf_counter()
    pieces = object_pieces(obj, threshold=0.02, max_convex_hull=32, cache_dir=str(tmp_path))  # SimCfg's settings
    assert time.perf_counter() - t0 < 10.0
    assert not list(tmp_path.iterdir())  # a shell's slabs are not cached
    assert len(pieces) <= 32  # max_convex_hull
    for p in pieces:
        assert p.is_convex and p.is_volume and p.volume > 1e-9
    assert _wall_points_inside(pieces, obj) == 1.0  # every point of the wall is in a piece
    sides = 2 if make is H.closed_flat_sheet else 1  # a sheet closed onto its back: both sides in one place
    wall = obj.trimesh.area / sides * obj.shell_thickness
    vol = sum(p.volume for p in pieces)
    assert wall * (1 - 1e-9) < vol < 2.5 * wall  # the slabs bulge by their patch's curvature, no more
    if make in (H.sheet, H.disc, H.closed_flat_sheet):  # flat: one slab, exactly the wall
        assert len(pieces) == 1 and vol == pytest.approx(wall, rel=1e-9)
    never = object_pieces(obj, decompose="never")  # one hull of the whole wall, never a flat Qhull error
    assert len(never) == 1 and never[0].volume >= vol * (1 - 1e-9)


def test_raw_open_trimesh_is_a_shell_too(tmp_path, monkeypatch):
    monkeypatch.setattr(dec, "_run_coacd", lambda *a, **k: pytest.fail("a shell must not reach CoACD"))
    parts = convex_decomposition(H.sheet(), cache_dir=tmp_path)
    assert len(parts) == 1 and parts[0].volume == pytest.approx(0.15 * 0.10 * 0.003, rel=1e-9)
    with pytest.raises(ValueError, match="shell_thickness"):
        convex_decomposition(H.sheet(), cache_dir=tmp_path, shell_thickness=-1.0)


def _fake_worker(tmp_path, body: str):
    """A stand-in for coacd_process.py: a script that runs ``body`` (and writes a marker file first)."""
    script = tmp_path / "worker.py"
    marker = tmp_path / "worker_ran"
    script.write_text(f"import os, sys, time, signal\nopen({str(marker)!r}, 'a').write('x')\n{body}\n")
    return script, marker


@pytest.mark.parametrize("body,why", [("time.sleep(60)", "did not finish within 1 s"),
                                      ("os.kill(os.getpid(), signal.SIGSEGV)", "killed by signal 11"),
                                      ("sys.exit(3)", "exit status 3")])
def test_coacd_that_hangs_or_crashes_falls_back_to_grid_cells(tmp_path, monkeypatch, body, why):
    script, marker = _fake_worker(tmp_path, body)
    monkeypatch.setattr(dec, "WORKER", script)
    mesh = _l_shape()
    cache = tmp_path / "cache"
    t0 = time.perf_counter()
    with pytest.warns(DecompositionWarning, match=why) as rec:
        parts = convex_decomposition(mesh, cache_dir=cache, timeout=1.0)
    assert time.perf_counter() - t0 < 15.0  # the limit, the child's start and the grid cells
    assert "SimCfg.object.decompose_timeout" in str(rec[0].message)
    assert 2 <= len(parts) <= 16  # an L needs two convex pieces at least; max_convex_hull's default bounds them
    for p in parts:
        assert p.is_convex and p.volume > 0
    pts = _points_inside(mesh, 2000)
    assert _inside_any(parts, pts, tol=1e-9).mean() >= 0.9
    vol = sum(p.volume for p in parts)
    assert 0.8 * mesh.volume < vol < 1.6 * mesh.volume
    # the fallback is cached under the time limit: no second run, the warning again
    marker.unlink()
    with pytest.warns(DecompositionWarning, match="cached"):
        again = convex_decomposition(mesh, cache_dir=cache, timeout=1.0)
    assert not marker.exists() and len(again) == len(parts)


def test_coacd_runs_in_a_child_within_its_limit(tmp_path):
    """The real worker: CoACD's parts come back from the child process within the limit, with no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DecompositionWarning)
        parts = convex_decomposition(_l_shape(), cache_dir=tmp_path, timeout=60.0)
    assert len(parts) >= 2 and all(p.is_convex and p.volume > 0 for p in parts)


def test_large_meshes_are_decimated_for_coacd(tmp_path, monkeypatch):
    seen = []

    def fake(mesh, threshold, max_convex_hull, seed, timeout=None):
        seen.append(len(mesh.faces))
        half = mesh.vertices[:, 0] < np.median(mesh.vertices[:, 0])
        return [(mesh.vertices[half], np.zeros((1, 3), np.int64)), (mesh.vertices[~half], np.zeros((1, 3), np.int64))]

    monkeypatch.setattr(dec, "_run_coacd", fake)
    torus = trimesh.creation.torus(major_radius=0.04, minor_radius=0.012, major_sections=96, minor_sections=48)
    assert len(torus.faces) == 9216
    parts = convex_decomposition(torus, cache_dir=tmp_path, max_faces=2000)
    assert 1800 <= seen[-1] <= 2000 and len(parts) == 2
    convex_decomposition(torus, cache_dir=tmp_path, max_faces=None)  # another key: decomposed again, in full
    assert seen[-1] == 9216 and len(list(tmp_path.glob("*.npz"))) == 2
    for bad in ({"timeout": 0.0}, {"timeout": float("nan")}, {"max_faces": 3}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            convex_decomposition(torus, cache_dir=tmp_path, **bad)


def _bottle():
    """A closed bottle: a 4 cm body 15 cm tall with a 1.2 cm neck 4 cm tall on top (nearly convex by volume)."""
    body = trimesh.creation.cylinder(radius=0.04, height=0.15, sections=48)
    body.apply_translation([0, 0, 0.075])
    neck = trimesh.creation.cylinder(radius=0.012, height=0.04, sections=32)
    neck.apply_translation([0, 0, 0.165])
    return trimesh.boolean.union([body, neck], engine="manifold")


def test_grid_cell_fallback_keeps_a_neck_out_of_the_body_hull():
    """The volume test alone leaves a bottle one hull (its neck adds < 30 % to the hull), which fills the shoulder
    around the neck where fingers grasp; the overhang bound splits it until no piece reaches more than a grid cell
    (19 cm / 32 = 6 mm) outside the surface."""
    from ifg_warp.objects.cells import _WindingQuery, hull_overhang, solid_cell_pieces

    tm = _bottle()
    assert tm.is_volume
    q = _WindingQuery(tm)
    old = solid_cell_pieces(tm, 32, max_overhang=np.inf)
    assert len(old) == 1 and hull_overhang(old[0], q) > 0.01  # the hull of body and neck: ~1.5 cm off the shoulder
    new = solid_cell_pieces(tm, 32)
    cell = float(np.ptp(tm.vertices, axis=0).max()) / 32
    assert len(new) <= 32 and all(p.is_convex and p.volume > 0 for p in new)
    neck = [p for p in new if p.contains([[0.0, 0.0, 0.175]])[0]]  # the pieces holding the neck's axis
    assert neck and all(np.abs(p.vertices[:, :2]).max() < 0.02 for p in neck)  # none reaches out to the body
    assert max(hull_overhang(p, q) for p in new) <= 1.5 * cell
    assert sum(p.volume for p in new) == pytest.approx(tm.volume, rel=0.15)
