"""Cameras of the multi-view ray caster (:mod:`ifg_warp.rendering.raycast`: RGB, depth, face id and normal per
pixel) and their layouts around an object.

Conventions (OpenCV pinhole):

* **camera frame**: x right, y down, z forward (viewing direction);
* :class:`Cameras` stores, per view, the camera centre ``positions[v]`` (world, metres) and the
  camera-to-world rotation ``rotations[v]`` whose **columns** are the camera x, y, z axes in world
  coordinates; the world-to-camera extrinsics are ``R_wc = rotations[v].T``,
  ``t_wc = -rotations[v].T @ positions[v]`` (see :meth:`Cameras.extrinsics`);
* intrinsics ``fx, fy, cx, cy`` in pixels, shared by all views; pixel centres lie at integer
  coordinates, i.e. pixel ``(row i, col j)`` is the projection of camera-frame points with
  ``j = fx * x / z + cx`` and ``i = fy * y / z + cy`` (``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``);
* **depth** = camera-frame z of the first hit [m], 0 on background; **face id** = index into the
  mesh's faces, -1 on background; **normal** = unit geometric normal of the hit face in the world frame,
  oriented by the face winding (outward for a consistently wound closed mesh), zero on background.

Results stay on the rendering Warp device (:class:`RenderResult`): the NumPy images are copied to the
host on first access, and ``render(..., outputs=("face_ids",))`` writes only what a consumer needs (the
region pipeline's part-label segmenter reads face ids only); a skipped image is rendered when asked for.

Camera layouts: :func:`sphere_cameras` (Fibonacci sphere around the object, for single objects) and
:func:`dome_cameras` (a spherical cap above the table, elevation range, for clutter). Both look at the
bounding-sphere centre with world +z as "up" and place the cameras far enough for the bounding sphere
to fit the field of view.
"""

from __future__ import annotations

import numpy as np
from dataclasses import dataclass

from ..objects.mesh import as_trimesh


@dataclass
class Cameras:
    """V pinhole cameras sharing one set of intrinsics (OpenCV conventions, see module docstring).

    Attributes:
        positions: (V, 3) camera centres in the world frame [m].
        rotations: (V, 3, 3) camera-to-world rotations (columns = camera x right, y down, z forward).
        fx, fy: focal lengths [px].
        cx, cy: principal point [px] (pixel centres at integer coordinates).
        width, height: image size [px].
    """

    positions: np.ndarray
    rotations: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.rotations = np.asarray(self.rotations, dtype=np.float64).reshape(-1, 3, 3)
        if self.positions.shape[0] != self.rotations.shape[0]:
            raise ValueError(
                f"positions ({self.positions.shape[0]}) and rotations ({self.rotations.shape[0]}) disagree on the view count"
            )
        self.width, self.height = int(self.width), int(self.height)
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got width={self.width}, height={self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if not (np.isfinite(self.positions).all() and np.isfinite(self.rotations).all()):
            raise ValueError("camera positions/rotations contain NaN or inf")

    @property
    def n_views(self) -> int:
        return int(self.positions.shape[0])

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def extrinsics(self) -> tuple[np.ndarray, np.ndarray]:
        """World-to-camera ``(R_wc (V,3,3), t_wc (V,3))`` with ``x_cam = R_wc @ x_world + t_wc``."""
        r_wc = np.transpose(self.rotations, (0, 2, 1))
        t_wc = -np.einsum("vij,vj->vi", r_wc, self.positions)
        return r_wc, t_wc

    def ray_directions(self) -> np.ndarray:
        """(V, H, W, 3) world-frame ray directions with unit camera-frame z (float64), as the kernel uses."""
        jj, ii = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        d_cam = np.stack([(jj - self.cx) / self.fx, (ii - self.cy) / self.fy, np.ones_like(jj)], axis=-1)
        return np.einsum("vab,hwb->vhwa", self.rotations, d_cam)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 3) into every view: ``(uv (V, N, 2) as (col, row), z (V, N))``."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        r_wc, t_wc = self.extrinsics()
        pc = np.einsum("vij,nj->vni", r_wc, p) + t_wc[:, None, :]
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * pc[..., 0] / z + self.cx
            v = self.fy * pc[..., 1] / z + self.cy
        return np.stack([u, v], axis=-1), z

    def subset(self, idx) -> Cameras:
        idx = np.asarray(idx, dtype=np.int64)
        return Cameras(self.positions[idx], self.rotations[idx], self.fx, self.fy, self.cx, self.cy, self.width, self.height)


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world rotations (N, 3, 3) for cameras at ``eye`` (N,3) looking at ``target`` (3,) or (N,3).

    Columns: x right = normalise(z x up), y down = z x x, z forward = normalise(target - eye). When the
    viewing direction is (nearly) parallel to ``up``, world +x (or +y) serves as the up hint instead.
    """
    eye = np.asarray(eye, dtype=np.float64).reshape(-1, 3)
    target = np.broadcast_to(np.asarray(target, dtype=np.float64), eye.shape)
    z = target - eye
    nz = np.linalg.norm(z, axis=1, keepdims=True)
    if np.any(nz < 1e-12):
        raise ValueError("look_at: a camera sits on its target (zero viewing direction)")
    z = z / nz
    up = np.broadcast_to(np.asarray(up, dtype=np.float64), eye.shape).copy()
    x = np.cross(z, up)
    bad = np.linalg.norm(x, axis=1) < 1e-6
    if np.any(bad):
        alt = np.where(np.abs(z[bad, 0:1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
        x[bad] = np.cross(z[bad], alt)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _intrinsics_from_fov(width: int, height: int, fov_deg: float) -> tuple[float, float, float, float]:
    if not (0.0 < fov_deg < 179.0):
        raise ValueError(f"fov_deg must lie in (0, 179), got {fov_deg}")
    f = 0.5 * min(width, height) / np.tan(np.deg2rad(fov_deg) / 2.0)
    return f, f, (width - 1) / 2.0, (height - 1) / 2.0


def bounding_sphere(mesh) -> tuple[np.ndarray, float]:
    tm = as_trimesh(mesh)
    if len(tm.faces) == 0 or len(tm.vertices) == 0:
        raise ValueError("mesh is empty (no faces): nothing to render")
    v = np.asarray(tm.vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    c = 0.5 * (lo + hi)
    r = float(np.linalg.norm(v - c, axis=1).max())
    return c, max(r, 1e-9)


def _check_views(n_views: int) -> int:
    n = int(n_views)
    if n != n_views or n <= 0:
        raise ValueError(f"n_views must be a positive integer, got {n_views!r}")
    return n


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread uniformly over the sphere (Fibonacci / golden-angle lattice)."""
    n = _check_views(n)
    k = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * k + 1.0) / n
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    s = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def _place(mesh, dirs, width, height, fov_deg, distance, margin) -> Cameras:
    c, r = bounding_sphere(mesh)
    fx, fy, cx, cy = _intrinsics_from_fov(width, height, fov_deg)
    if distance is None:
        # the bounding sphere (inflated by `margin`) subtends exactly the smaller field of view
        distance = margin * r / np.sin(np.deg2rad(fov_deg) / 2.0)
    if not distance > 0:
        raise ValueError(f"camera distance must be positive, got {distance}")
    eye = c[None, :] + distance * dirs
    return Cameras(eye, look_at(eye, c), fx, fy, cx, cy, width, height)


def sphere_cameras(
    mesh, n_views: int, *, width: int = 128, height: int = 128, fov_deg: float = 40.0,
    distance: float | None = None, margin: float = 1.1,
) -> Cameras:
    """``n_views`` cameras on a Fibonacci sphere around the mesh's bounding sphere, looking at its centre.

    ``distance`` [m] from the centre defaults to the one at which the bounding sphere, inflated by
    ``margin``, fills the field of view ``fov_deg`` (of the smaller image side).
    """
    return _place(mesh, fibonacci_sphere(n_views), width, height, fov_deg, distance, margin)


def dome_cameras(
    mesh, n_views: int, *, elevation_deg: tuple[float, float] = (20.0, 70.0), width: int = 128,
    height: int = 128, fov_deg: float = 40.0, distance: float | None = None, margin: float = 1.1,
) -> Cameras:
    """``n_views`` cameras on a dome (spherical cap) above the table (world +z up).

    Elevations (angle above the horizontal plane through the bounding-sphere centre) lie in
    ``elevation_deg = (lo, hi)`` degrees; directions are area-uniform on that band (uniform in
    sin(elevation), golden-angle azimuths).
    """
    n = _check_views(n_views)
    lo, hi = float(elevation_deg[0]), float(elevation_deg[1])
    if not (-90.0 <= lo <= hi <= 90.0):
        raise ValueError(f"elevation_deg must satisfy -90 <= lo <= hi <= 90, got {elevation_deg}")
    k = np.arange(n, dtype=np.float64)
    s_lo, s_hi = np.sin(np.deg2rad(lo)), np.sin(np.deg2rad(hi))
    z = s_hi - (k + 0.5) / n * (s_hi - s_lo)
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    s = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    dirs = np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)
    return _place(mesh, dirs, width, height, fov_deg, distance, margin)


def view_cameras(mesh, views, *, size: int, fov_deg: float = 30.0, margin: float = 1.1) -> tuple[Cameras, list[str]]:
    """Square ``size`` px picture cameras at the ``views`` ``(elevation, azimuth)`` [deg] around the mesh's bounding
    sphere, inflated by ``margin``, filling the field of view ``fov_deg``; with one caption per view."""
    el, az = np.deg2rad(np.asarray(views, np.float64).reshape(-1, 2)).T
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    cams = _place(mesh, dirs, int(size), int(size), float(fov_deg), None, margin)
    captions = [f"elevation {np.rad2deg(e):.0f} deg, azimuth {np.rad2deg(a):.0f} deg" for e, a in zip(el, az)]
    return cams, captions
