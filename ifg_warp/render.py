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

Camera layouts: :func:`sphere_cameras` (Fibonacci sphere around the object, for single objects) and
:func:`dome_cameras` (a spherical cap above the table, elevation range, for clutter). Both look at the
bounding-sphere centre with world +z as "up" and place the cameras far enough for the bounding sphere
to fit the field of view.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from . import _wp

__all__ = [
    "Cameras",
    "RenderCfg",
    "RenderResult",
    "render",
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
            1 = one launch. On CUDA all views always go in one launch.
    """

    ambient: float = 0.3
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    use_colors: bool = True
    max_depth: float | None = None
    cpu_threads: int | None = None


@dataclass
class RenderResult:
    """Per-view images, all (V, H, W[, C]) NumPy arrays.

    Attributes:
        rgb: uint8 (V, H, W, 3) shaded colour.
        depth: float32 (V, H, W) camera-frame z [m], 0 on background.
        face_ids: int32 (V, H, W) face index, -1 on background.
        normals: float32 (V, H, W, 3) world-frame unit face normal, 0 on background.
        cameras: the cameras that produced them.
    """

    rgb: np.ndarray
    depth: np.ndarray
    face_ids: np.ndarray
    normals: np.ndarray
    cameras: Cameras
    meta: dict = field(default_factory=dict)

    @property
    def n_views(self) -> int:
        return int(self.face_ids.shape[0])

    @property
    def foreground(self) -> np.ndarray:
        return self.face_ids >= 0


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
           to_numpy: bool = True) -> RenderResult:
    """Ray-cast all views of ``mesh`` in one Warp launch (dim = views x H x W).

    Args:
        mesh: ``trimesh.Trimesh`` or anything with a ``.trimesh`` (e.g. ``ObjectMesh``).
        cameras: the views (:func:`sphere_cameras`, :func:`dome_cameras` or your own :class:`Cameras`).
        device: Warp device (None -> ``ifg_warp._wp.device`` default).
        cfg: shading options.
        wp_mesh: a prebuilt ``wp.Mesh`` of the same vertices/faces on ``device`` (skips the BVH build).
        to_numpy: copy the images to host NumPy arrays (always True for now; kept for a device-side path).
    """
    from .kernels import render as _k

    cfg = cfg or RenderCfg()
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

    mode, vc, fc = mesh_colors(tm) if cfg.use_colors else (0, None, None)
    dummy = np.zeros((1, 3), dtype=np.float32)
    vc_arr = wp.array(vc if vc is not None else dummy, dtype=wp.vec3, device=dev)
    fc_arr = wp.array(fc if fc is not None else dummy, dtype=wp.vec3, device=dev)

    V, H, W = cameras.n_views, cameras.height, cameras.width
    pos = wp.array(cameras.positions.astype(np.float32), dtype=wp.vec3, device=dev)
    rot = wp.array(cameras.rotations.astype(np.float32), dtype=wp.mat33, device=dev)
    depth = wp.empty((V, H, W), dtype=float, device=dev)
    face = wp.empty((V, H, W), dtype=wp.int32, device=dev)
    normal = wp.empty((V, H, W), dtype=wp.vec3, device=dev)
    rgb = wp.empty((V, H, W, 3), dtype=wp.uint8, device=dev)
    K4 = wp.vec4(cameras.fx, cameras.fy, cameras.cx, cameras.cy)
    bg = wp.vec3(*[float(x) for x in cfg.background])

    def launch(a: int, b: int) -> None:
        wp.launch(
            _k._raycast_kernel,
            dim=(b - a, H, W),
            inputs=[wm.id, pos[a:b], rot[a:b], K4, max_depth, vc_arr, fc_arr, int(mode), float(cfg.ambient), bg],
            outputs=[depth[a:b], face[a:b], normal[a:b], rgb[a:b]],
            device=dev,
        )

    n_thr = 1
    if dev.is_cpu:
        n_thr = int(cfg.cpu_threads) if cfg.cpu_threads is not None else (os.cpu_count() or 1)
        n_thr = max(1, min(n_thr, V))
    if n_thr == 1:
        launch(0, V)  # one launch over (V, H, W)
    else:
        from concurrent.futures import ThreadPoolExecutor

        cuts = np.linspace(0, V, n_thr + 1).round().astype(int)
        with ThreadPoolExecutor(n_thr) as ex:
            list(ex.map(lambda ab: launch(*ab), zip(cuts[:-1], cuts[1:])))
    # CPU .numpy() is a view of Warp's buffer (copy it); from CUDA it is already a fresh host array
    host = (lambda a: a.numpy().copy()) if dev.is_cpu else (lambda a: a.numpy())
    out = RenderResult(
        rgb=host(rgb), depth=host(depth), face_ids=host(face),
        normals=host(normal).reshape(V, H, W, 3), cameras=cameras,
        meta={"device": str(dev), "color_mode": int(mode)},
    )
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
