"""Hostile but realistic meshes, built in code (no downloads): open shells, zero-volume sheets, triangle soups,
thin walls, self-intersections, a large noisy scan, millimetre units and disconnected pieces, as scanned and CAD
meshes (YCB, Objaverse) bring them. Sizes in metres unless the name says otherwise."""

from __future__ import annotations

import numpy as np
import trimesh


def open_hemisphere(radius: float = 0.06, n_lat: int = 12, n_lon: int = 26) -> trimesh.Trimesh:
    """A bowl without a rim: the lower half of a sphere of ``radius`` centred at the origin, its open rim an exact
    circle at z = 0 (``2 * n_lon * (n_lat - 1) + n_lon`` faces: 598 by default)."""
    lat = np.linspace(-np.pi / 2, 0.0, n_lat + 1)[1:]  # rings from the pole upwards, the last one at z = 0
    lon = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    ring = np.stack([np.cos(lat)[:, None] * np.cos(lon), np.cos(lat)[:, None] * np.sin(lon),
                     np.sin(lat)[:, None] * np.ones_like(lon)], -1).reshape(-1, 3) * radius
    v = np.concatenate([[[0.0, 0.0, -radius]], ring])
    f = [[0, 1 + (j + 1) % n_lon, 1 + j] for j in range(n_lon)]
    for i in range(n_lat - 1):
        a, b = 1 + i * n_lon, 1 + (i + 1) * n_lon
        for j in range(n_lon):
            j1 = (j + 1) % n_lon
            f += [[a + j, a + j1, b + j1], [a + j, b + j1, b + j]]
    m = trimesh.Trimesh(v, np.asarray(f), process=False)
    m.fix_normals()
    return m


def sheet(a: float = 0.15, b: float = 0.10, n: int = 10) -> trimesh.Trimesh:
    """A flat rectangle [-a/2, a/2] x [-b/2, b/2] in z = 0 (zero volume), ``2 n^2`` faces."""
    xs, ys = np.meshgrid(np.linspace(-a / 2, a / 2, n + 1), np.linspace(-b / 2, b / 2, n + 1), indexing="ij")
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], -1)
    f = []
    for i in range(n):
        for j in range(n):
            k = i * (n + 1) + j
            f += [[k, k + n + 1, k + 1], [k + 1, k + n + 1, k + n + 2]]
    return trimesh.Trimesh(v, np.asarray(f), process=False)


def disc(radius: float = 0.05, n: int = 48) -> trimesh.Trimesh:
    """A single-sided disc in z = 0 (a triangle fan)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([radius * np.cos(t), radius * np.sin(t), 0 * t], -1)])
    return trimesh.Trimesh(v, np.asarray([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)]), process=False)


def open_tube(radius: float = 0.03, height: float = 0.10, sections: int = 256) -> trimesh.Trimesh:
    """A thin-walled cylinder modelled as one surface: the side of a cylinder (axis z, z in [0, height]), no caps."""
    c = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    keep = np.abs(c.face_normals[:, 2]) < 0.5
    c.update_faces(keep)
    c.remove_unreferenced_vertices()
    return trimesh.Trimesh(c.vertices + (0.0, 0.0, height / 2), c.faces, process=False)


def triangle_soup(mesh: trimesh.Trimesh | None = None) -> trimesh.Trimesh:
    """STL-like: every face with its own three vertices (a closed capsule unless given)."""
    mesh = mesh if mesh is not None else trimesh.creation.capsule(height=0.08, radius=0.025, count=[16, 16])
    tri = np.asarray(mesh.triangles).reshape(-1, 3)
    return trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False)


def noisy_soup(seed: int = 0, noise: float = 1e-7) -> trimesh.Trimesh:
    """A triangle soup whose copies of a vertex differ by float noise (``noise`` [m] std, about 1e-6 of the size),
    with a tenth of the faces wound the other way and 12 faces duplicated."""
    m = triangle_soup()
    rng = np.random.default_rng(seed)
    f = m.faces.copy()
    flip = rng.choice(len(f), len(f) // 10, replace=False)
    f[flip] = f[flip][:, ::-1]
    f = np.concatenate([f, f[rng.choice(len(f), 12, replace=False)]])
    return trimesh.Trimesh(m.vertices + rng.normal(0.0, noise, m.vertices.shape), f, process=False)


def thin_cup(radius: float = 0.04, height: float = 0.10, wall: float = 0.001) -> trimesh.Trimesh:
    """A closed, watertight cup whose wall and bottom are ``wall`` thick (two surfaces 1 mm apart)."""
    import manifold3d as mf

    outer = mf.Manifold.cylinder(height, radius, radius, 64)
    inner = mf.Manifold.cylinder(height, radius - wall, radius - wall, 64).translate((0.0, 0.0, wall))
    c = (outer - inner).to_mesh()
    return trimesh.Trimesh(np.asarray(c.vert_properties)[:, :3], np.asarray(c.tri_verts), process=False)


def self_intersecting() -> trimesh.Trimesh:
    """Two crossing 10 x 3 x 3 cm bars concatenated without a boolean union (each closed, surfaces intersecting)."""
    a = trimesh.creation.box((0.10, 0.03, 0.03))
    b = trimesh.creation.box((0.03, 0.10, 0.03))
    b.apply_translation((0.02, 0.0, 0.0))
    return trimesh.util.concatenate([a, b])


def noisy_scan(subdivisions: int = 6, seed: int = 0) -> trimesh.Trimesh:
    """A scan-like closed ellipsoid (8 x 5.6 x 11 cm) with 0.2 mm of radial noise: 81,920 faces by default."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.04)
    rng = np.random.default_rng(seed)
    v = s.vertices * np.array([1.0, 0.7, 1.4])
    v = v + s.vertex_normals * rng.normal(0.0, 2e-4, (len(v), 1))
    return trimesh.Trimesh(v, s.faces, process=False)


def in_millimetres(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The same mesh with its coordinates in millimetres."""
    return trimesh.Trimesh(np.asarray(mesh.vertices) * 1000.0, mesh.faces, process=False)


def disconnected_pieces() -> trimesh.Trimesh:
    """Two 4 cm cubes and a 2 cm sphere, apart, in one mesh."""
    a = trimesh.creation.box((0.04, 0.04, 0.04))
    b = trimesh.creation.box((0.04, 0.04, 0.04))
    b.apply_translation((0.08, 0.0, 0.0))
    c = trimesh.creation.icosphere(2, radius=0.02)
    c.apply_translation((0.0, 0.08, 0.0))
    return trimesh.util.concatenate([a, b, c])


def closed_flat_sheet(a: float = 0.08, b: float = 0.05) -> trimesh.Trimesh:
    """A rectangle closed onto its own back side: watertight, zero volume."""
    v = np.array([[-a / 2, -b / 2, 0], [a / 2, -b / 2, 0], [a / 2, b / 2, 0], [-a / 2, b / 2, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])  # the back side on the other diagonal
    return trimesh.Trimesh(v, f, process=False)


def vented_hollow_box(extents=(0.05, 0.09, 0.05), wall: float = 0.002, vent_radius: float = 0.001) -> trimesh.Trimesh:
    """A closed hollow box (a container printed with its walls): outer ``extents`` centred at the origin, walls of
    ``wall``, and a round vent of ``vent_radius`` through the top wall, so the inner and outer surfaces are one
    closed, connected surface (the teapot of the real set is one such, open only at its spout's tip)."""
    ext = np.asarray(extents, np.float64)
    outer = trimesh.creation.box(ext)
    inner = trimesh.creation.box(ext - 2 * wall)
    vent = trimesh.creation.cylinder(radius=vent_radius, height=4 * wall, sections=16)
    vent.apply_translation([0.0, 0.0, ext[2] / 2 - wall / 2])
    m = trimesh.boolean.difference([outer, inner, vent], engine="manifold")
    assert m.is_watertight and len(m.split(only_watertight=False)) == 1
    return m
