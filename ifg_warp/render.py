"""Multi-view rendering of a mesh with a Warp ray caster: RGB, depth, face id and normal per pixel.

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

import os
from dataclasses import dataclass, replace

import numpy as np
import warp as wp

from . import _wp

__all__ = [
    "Cameras",
    "RenderCfg",
    "RenderResult",
    "OUTPUTS",
    "render",
    "launch_views",
    "view_chunks",
    "row_blocks",
    "sphere_cameras",
    "dome_cameras",
    "look_at",
    "save_pngs",
    "mesh_colors",
]


def _as_trimesh(mesh):
    tm = getattr(mesh, "trimesh", mesh)
    if not hasattr(tm, "faces") or not hasattr(tm, "vertices"):
        raise ValueError(f"mesh must be a trimesh.Trimesh or have a .trimesh attribute, got {type(mesh).__name__}")
    return tm


# --------------------------------------------------------------------------------------------- cameras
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


def _bounding_sphere(mesh) -> tuple[np.ndarray, float]:
    tm = _as_trimesh(mesh)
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
    c, r = _bounding_sphere(mesh)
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


# --------------------------------------------------------------------------------------------- render
@dataclass
class RenderCfg:
    """Renderer options.

    Attributes:
        ambient: ambient fraction of the Lambert shading, in [0, 1].
        background: RGB background colour in [0, 1].
        use_colors: use the mesh's vertex/face colours (textures are sampled to vertex colours) when present.
        max_depth: rays stop after this camera-frame depth [m]; None = far side of the bounding sphere.
        cpu_threads: on a CPU device only, split the views into this many chunks launched from worker
            threads (Warp CPU launches are single-threaded and release the GIL); None = all cores,
            1 = one launch. On CUDA all views always go in one launch. The device pipeline of
            :func:`~ifg_warp.regions.propose_regions` splits its mask/cleaning/vote kernels the same way.
    """

    ambient: float = 0.3
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    use_colors: bool = True
    max_depth: float | None = None
    cpu_threads: int | None = None


OUTPUTS = ("rgb", "depth", "face_ids", "normals")
# Warp dtype and host dtype of each output
_OUT_DTYPES = {"rgb": (wp.uint8, np.uint8), "depth": (wp.float32, np.float32), "face_ids": (wp.int32, np.int32),
               "normals": (wp.vec3, np.float32)}


def check_outputs(outputs) -> tuple[str, ...]:
    """Validated render outputs, in :data:`OUTPUTS` order; ``"face_ids"`` is always included."""
    if isinstance(outputs, str):
        outputs = (outputs,)
    bad = [o for o in outputs if o not in OUTPUTS]
    if bad:
        raise ValueError(f"unknown render output(s) {bad}; choose among {list(OUTPUTS)}")
    want = set(outputs) | {"face_ids"}
    return tuple(o for o in OUTPUTS if o in want)


class RenderResult:
    """Per-view images (V, H, W[, C]), kept on the Warp device that rendered them.

    The NumPy properties copy an image to the host on first access and cache it (treat them as
    read-only: the device copy is not updated); :meth:`device_array` gives the Warp array (uploaded
    once, from the host copy, for results built from NumPy arrays). An output that :func:`render`
    was told to skip (``outputs=``) is rendered on first access (all outputs, same cameras and cfg).

    Attributes:
        rgb: uint8 (V, H, W, 3) shaded colour.
        depth: float32 (V, H, W) camera-frame z [m], 0 on background.
        face_ids: int32 (V, H, W) face index, -1 on background.
        normals: float32 (V, H, W, 3) world-frame unit face normal, 0 on background.
        cameras: the cameras that produced them.
        meta: renderer facts (device, colour mode, outputs).

    ``RenderResult(rgb, depth, face_ids, normals, cameras)`` with NumPy arrays works as before
    (``None`` for an image you do not have).
    """

    def __init__(self, rgb=None, depth=None, face_ids=None, normals=None, cameras: Cameras | None = None,
                 meta: dict | None = None, *, device_arrays: dict | None = None, rerender=None):
        self.cameras = cameras
        self.meta = dict(meta or {})
        self._host: dict[str, np.ndarray] = {}
        self._dev: dict[str, wp.array] = dict(device_arrays or {})
        self._rerender = rerender
        for name, a in (("rgb", rgb), ("depth", depth), ("face_ids", face_ids), ("normals", normals)):
            if a is not None:
                self._host[name] = np.asarray(a)
        have = {**self._dev, **self._host}
        if "face_ids" not in have:
            raise ValueError("RenderResult needs the face-id buffer (face_ids)")
        fid = have["face_ids"]
        if len(fid.shape) != 3:
            raise ValueError(f"face_ids must be (V, H, W), got shape {tuple(fid.shape)}")
        self._shape = tuple(int(x) for x in fid.shape)

    # -- host views (lazy copies) --------------------------------------------------------------------
    def _get_host(self, name: str) -> np.ndarray:
        a = self._host.get(name)
        if a is not None:
            return a
        d = self._dev.get(name)
        if d is None:
            d = self._fill(name)
        h = d.numpy()
        if d.device.is_cpu:  # a CPU .numpy() is a view of Warp's buffer
            h = h.copy()
        if name == "normals":
            h = h.reshape(*self._shape, 3)
        self._host[name] = h
        return h

    def _set_host(self, name: str, value) -> None:
        a = np.asarray(value)
        if name == "face_ids":
            if a.ndim != 3:
                raise ValueError(f"face_ids must be (V, H, W), got shape {a.shape}")
            self._shape = tuple(int(x) for x in a.shape)
        self._host[name] = a
        self._dev.pop(name, None)

    def _fill(self, name: str) -> wp.array:
        if self._rerender is None:
            raise ValueError(f"this RenderResult holds no {name!r} image (rendered outputs: {self.outputs}); "
                             f"render with outputs including {name!r}")
        full = self._rerender()
        for k, arr in full._dev.items():
            self._dev.setdefault(k, arr)
        self.meta["outputs"] = list(self.outputs)
        return self._dev[name]

    rgb = property(lambda self: self._get_host("rgb"), lambda self, v: self._set_host("rgb", v))
    depth = property(lambda self: self._get_host("depth"), lambda self, v: self._set_host("depth", v))
    face_ids = property(lambda self: self._get_host("face_ids"), lambda self, v: self._set_host("face_ids", v))
    normals = property(lambda self: self._get_host("normals"), lambda self, v: self._set_host("normals", v))

    # -- device side ---------------------------------------------------------------------------------
    @property
    def outputs(self) -> tuple[str, ...]:
        """The images this result holds (on the host or the device), in :data:`OUTPUTS` order."""
        return tuple(o for o in OUTPUTS if o in self._host or o in self._dev)

    @property
    def device(self):
        """Warp device of the device arrays (None when the result was built from NumPy arrays only)."""
        d = self._dev.get("face_ids")
        if d is None:
            d = next(iter(self._dev.values()), None)
        return d.device if d is not None else None

    def device_array(self, name: str, device=None) -> wp.array:
        """The Warp array of image ``name`` on ``device`` (default: where it lives, else ``_wp.device()``).

        Rendered arrays are returned as they are (no copy); host images are uploaded once and cached.
        Dtypes: rgb uint8 (V, H, W, 3), depth float32, face_ids int32 (V, H, W), normals vec3 (V, H, W).
        """
        if name not in OUTPUTS:
            raise ValueError(f"unknown render output {name!r}; choose among {list(OUTPUTS)}")
        dev = _wp.device(device) if device is not None else self.device
        if dev is None:
            dev = _wp.device(None)
        d = self._dev.get(name)
        if d is not None and d.device == dev:
            return d
        if d is not None and name not in self._host:
            return d.to(dev)
        h = self._get_host(name)
        wdt, ndt = _OUT_DTYPES[name]
        if name == "face_ids" and h.size and (h.max() > np.iinfo(np.int32).max or h.min() < -1):
            raise ValueError("face_ids must lie in [-1, 2**31 - 1]")
        arr = np.ascontiguousarray(h, dtype=ndt)
        if name == "normals":
            arr = arr.reshape(*self._shape, 3)
        out = wp.array(arr, dtype=wdt, device=dev)
        if d is None:
            self._dev[name] = out
        return out

    @property
    def shape(self) -> tuple[int, int, int]:
        """(V, H, W)."""
        return self._shape

    @property
    def n_views(self) -> int:
        return int(self._shape[0])

    @property
    def foreground(self) -> np.ndarray:
        return self.face_ids >= 0

    def __repr__(self) -> str:
        where = str(self.device) if self._dev else "the host"
        return f"RenderResult(views={self._shape[0]}, size={self._shape[2]}x{self._shape[1]}, outputs={list(self.outputs)}, on {where})"


def view_chunks(device, n_views: int, threads: int | None = None) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` view ranges for launches: one range on CUDA; on a CPU device up to
    ``threads`` (None = all cores) ranges, one per worker thread (Warp CPU launches are single-threaded)."""
    n = 1
    if device.is_cpu:
        n = int(threads) if threads is not None else (os.cpu_count() or 1)
        n = max(1, min(n, int(n_views)))
    cuts = np.linspace(0, n_views, n + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]


def row_blocks(device, width: int, gpu_cols: int = 1) -> tuple[int, int]:
    """``(cols, blocks)``: pixels per thread along an image row and thread blocks per row for the image
    kernels of :mod:`ifg_warp.kernels.regions` (``gpu_cols`` on CUDA, a whole row on the CPU)."""
    cols = max(1, int(width)) if device.is_cpu else max(1, int(gpu_cols))
    return cols, max(1, -(-int(width) // cols))


def run_chunks(fn, chunks) -> list:
    """``[fn(*args) for args in chunks]`` (e.g. ``(start, stop)`` ranges), from worker threads when there
    are several chunks."""
    if len(chunks) == 1:
        return [fn(*chunks[0])]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(len(chunks)) as ex:
        return list(ex.map(lambda ab: fn(*ab), chunks))


def launch_views(kernel, dim, inputs, outputs, device, *, threads: int | None = None, shared=()) -> None:
    """``wp.launch(kernel, dim, inputs, outputs)`` with ``dim[0]`` = views, split over CPU threads.

    Each chunk gets the arrays sliced along their first (view) axis, except non-arrays and the
    arguments whose positions (in ``inputs + outputs``) are listed in ``shared``. Only for kernels that
    write nothing but their own views' slots.
    """
    n_in = len(inputs)
    args = list(inputs) + list(outputs)

    def launch(a: int, b: int) -> None:
        sl = [x[a:b] if isinstance(x, wp.array) and k not in shared else x for k, x in enumerate(args)]
        wp.launch(kernel, dim=(b - a, *dim[1:]), inputs=sl[:n_in], outputs=sl[n_in:], device=device)

    run_chunks(launch, view_chunks(device, dim[0], threads))


def mesh_colors(mesh) -> tuple[int, np.ndarray | None, np.ndarray | None]:
    """``(mode, vertex_rgb, face_rgb)``: mode 1 = per-vertex colours, 2 = per-face, 0 = none (floats in [0, 1])."""
    tm = _as_trimesh(mesh)
    vis = getattr(tm, "visual", None)
    if vis is None:
        return 0, None, None
    kind = getattr(vis, "kind", None)
    try:
        if kind == "texture":
            vis = vis.to_color()
            kind = vis.kind
        if kind == "vertex":
            vc = np.asarray(vis.vertex_colors)[:, :3].astype(np.float32) / 255.0
            if len(vc) == len(tm.vertices):
                return 1, vc, None
        elif kind == "face":
            fc = np.asarray(vis.face_colors)[:, :3].astype(np.float32) / 255.0
            if len(fc) == len(tm.faces):
                return 2, None, fc
    except Exception:  # malformed visuals: fall back to plain shading
        return 0, None, None
    return 0, None, None


def warp_mesh(mesh, device=None) -> wp.Mesh:
    """A ``wp.Mesh`` (BVH) of the mesh's vertices/faces on ``device`` (float32, face order kept)."""
    tm = _as_trimesh(mesh)
    if len(tm.faces) == 0:
        raise ValueError("mesh is empty (no faces): nothing to render")
    dev = _wp.device(device)
    v = np.ascontiguousarray(np.asarray(tm.vertices, dtype=np.float32))
    f = np.ascontiguousarray(np.asarray(tm.faces, dtype=np.int32).reshape(-1))
    if not np.isfinite(v).all():
        raise ValueError("mesh vertices contain NaN or inf")
    return wp.Mesh(points=wp.array(v, dtype=wp.vec3, device=dev), indices=wp.array(f, dtype=wp.int32, device=dev))


def render(mesh, cameras: Cameras, *, device=None, cfg: RenderCfg | None = None, wp_mesh: wp.Mesh | None = None,
           to_numpy: bool = False, outputs=OUTPUTS) -> RenderResult:
    """Ray-cast all views of ``mesh`` in one Warp launch (dim = views x H x W).

    Args:
        mesh: ``trimesh.Trimesh`` or anything with a ``.trimesh`` (e.g. ``ObjectMesh``).
        cameras: the views (:func:`sphere_cameras`, :func:`dome_cameras` or your own :class:`Cameras`).
        device: Warp device (None -> ``ifg_warp._wp.device`` default).
        cfg: shading options.
        wp_mesh: a prebuilt ``wp.Mesh`` of the same vertices/faces on ``device`` (skips the BVH build).
        to_numpy: copy every rendered image to the host now (default: on first access of each).
        outputs: the images to write, a subset of :data:`OUTPUTS` (``"face_ids"`` is always written;
            the kernel skips shading without ``"rgb"``). A skipped image is rendered when first asked for.

    The images stay on ``device`` as Warp arrays (:meth:`RenderResult.device_array`); the NumPy
    properties of the result copy them to the host lazily.
    """
    from .kernels import render as _k

    cfg = cfg or RenderCfg()
    outs = check_outputs(outputs)
    tm = _as_trimesh(mesh)
    if len(tm.faces) == 0:
        raise ValueError("mesh is empty (no faces): nothing to render")
    if not isinstance(cameras, Cameras):
        raise ValueError(f"cameras must be a Cameras instance, got {type(cameras).__name__}")
    if cameras.n_views == 0:
        raise ValueError("zero views: cameras hold no camera")
    if not 0.0 <= cfg.ambient <= 1.0:
        raise ValueError(f"ambient must lie in [0, 1], got {cfg.ambient}")
    dev = _wp.device(device)
    wm = wp_mesh if wp_mesh is not None else warp_mesh(tm, dev)

    if cfg.max_depth is None:
        c, r = _bounding_sphere(tm)
        max_depth = float(np.linalg.norm(cameras.positions - c, axis=1).max() + r) * 1.01 + 1e-6
    else:
        max_depth = float(cfg.max_depth)

    want_rgb = "rgb" in outs
    mode, vc, fc = mesh_colors(tm) if (cfg.use_colors and want_rgb) else (0, None, None)
    dummy = np.zeros((1, 3), dtype=np.float32)
    vc_arr = wp.array(vc if vc is not None else dummy, dtype=wp.vec3, device=dev)
    fc_arr = wp.array(fc if fc is not None else dummy, dtype=wp.vec3, device=dev)

    V, H, W = cameras.n_views, cameras.height, cameras.width
    pos = wp.array(cameras.positions.astype(np.float32), dtype=wp.vec3, device=dev)
    rot = wp.array(cameras.rotations.astype(np.float32), dtype=wp.mat33, device=dev)
    # skipped outputs: a one-pixel placeholder the kernel never touches (shared by every chunk)
    depth = wp.empty((V, H, W) if "depth" in outs else (1, 1, 1), dtype=float, device=dev)
    face = wp.empty((V, H, W), dtype=wp.int32, device=dev)
    normal = wp.empty((V, H, W) if "normals" in outs else (1, 1, 1), dtype=wp.vec3, device=dev)
    rgb = wp.empty((V, H, W, 3) if want_rgb else (1, 1, 1, 3), dtype=wp.uint8, device=dev)
    K4 = wp.vec4(cameras.fx, cameras.fy, cameras.cx, cameras.cy)
    bg = wp.vec3(*[float(x) for x in cfg.background])
    w_rgb, w_depth, w_normal = int(want_rgb), int("depth" in outs), int("normals" in outs)
    # arguments 5, 6 (colour tables) and the placeholders of skipped outputs (13 depth, 15 normal,
    # 16 rgb) are shared by the CPU chunks; the cameras and the written images are split by view
    shared = (5, 6) + tuple(k for k, on in ((13, w_depth), (15, w_normal), (16, w_rgb)) if not on)
    launch_views(
        _k._raycast_kernel, (V, H, W),
        inputs=[wm.id, pos, rot, K4, max_depth, vc_arr, fc_arr, int(mode), float(cfg.ambient), bg,
                w_rgb, w_depth, w_normal],
        outputs=[depth, face, normal, rgb], device=dev, threads=cfg.cpu_threads, shared=shared,
    )
    dev_arrays = {"face_ids": face}
    if want_rgb:
        dev_arrays["rgb"] = rgb
    if "depth" in outs:
        dev_arrays["depth"] = depth
    if "normals" in outs:
        dev_arrays["normals"] = normal
    cfg_copy = replace(cfg)

    def rerender() -> RenderResult:
        return render(tm, cameras, device=dev, cfg=cfg_copy, outputs=OUTPUTS)

    meta = {"device": str(dev), "outputs": list(outs)}
    if want_rgb:
        meta["color_mode"] = int(mode)
    out = RenderResult(cameras=cameras, meta=meta,
                       device_arrays=dev_arrays, rerender=None if outs == OUTPUTS else rerender)
    if to_numpy:
        for name in outs:
            out._get_host(name)
    return out


# ------------------------------------------------------------------------------------------- PNG export
def _imwrite(path: str, img: np.ndarray) -> None:
    import cv2

    tmp = path + ".tmp.png"
    if img.ndim == 3:
        img = img[..., ::-1]  # RGB -> BGR for OpenCV
    if not cv2.imwrite(tmp, np.ascontiguousarray(img)):
        raise OSError(f"could not write {path}")
    os.replace(tmp, path)


def face_id_colors(face_ids: np.ndarray) -> np.ndarray:
    """A stable pseudo-colour (uint8 RGB) per face id for viewing the face-id buffer; background black."""
    f = face_ids.astype(np.int64)
    h = (f + 1) * np.int64(2654435761) % np.int64(2**32)
    rgb = np.stack([(h >> 0) & 255, (h >> 8) & 255, (h >> 16) & 255], axis=-1).astype(np.uint8)
    rgb[f < 0] = 0
    return rgb


def save_pngs(result: RenderResult, out_dir: str, *, masks: np.ndarray | None = None, prefix: str = "view") -> list[str]:
    """Write per view ``{prefix}_{v:03d}_rgb.png``, ``_depth.png`` (uint16 millimetres, 0 = background),
    ``_faces.png`` (pseudo-colour face ids) and, with ``masks`` (V, H, W) bool, ``_mask.png`` (RGB with the
    mask tinted red). Writes are atomic. Returns the paths written."""
    os.makedirs(out_dir, exist_ok=True)
    paths: list[str] = []
    if masks is not None:
        masks = np.asarray(masks, dtype=bool)
        if masks.shape != result.face_ids.shape:
            raise ValueError(f"masks shape {masks.shape} != images {result.face_ids.shape}")
    fid_rgb = face_id_colors(result.face_ids)
    for v in range(result.n_views):
        base = os.path.join(out_dir, f"{prefix}_{v:03d}")
        _imwrite(base + "_rgb.png", result.rgb[v])
        d = np.clip(np.round(result.depth[v] * 1000.0), 0, 65535).astype(np.uint16)
        _imwrite(base + "_depth.png", d)
        _imwrite(base + "_faces.png", fid_rgb[v])
        paths += [base + "_rgb.png", base + "_depth.png", base + "_faces.png"]
        if masks is not None:
            tint = result.rgb[v].astype(np.float32)
            m = masks[v]
            tint[m] = 0.5 * tint[m] + 0.5 * np.array([255.0, 0.0, 0.0])
            _imwrite(base + "_mask.png", tint.astype(np.uint8))
            paths.append(base + "_mask.png")
    return paths
