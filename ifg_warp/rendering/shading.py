"""Shaded pictures of coloured triangle scenes with the Warp ray caster (:mod:`ifg_warp.kernels.shade`): a key light
with hard shadows, a head-light fill and ambient light, a floor that fades into the background and catches the
shadows, dark outlines where one part of the scene meets another, and supersampling for anti-aliasing.

:class:`Scene` is one view's triangles (vertices, faces, an RGB colour and a part id per face); :func:`render_scenes`
renders one scene per camera of a :class:`~ifg_warp.rendering.Cameras` and returns uint8 RGB images. Camera
conventions: :mod:`ifg_warp.rendering.cameras`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..config_io import Checks, ConfigIO
from ..runtime import resolve_device
from .cameras import Cameras
from .launch import launch_views


@dataclass
class ShadeCfg(ConfigIO):
    """Lighting and image options of :func:`render_scenes`.

    Attributes:
        ambient: light reaching every surface, a share of the base colour [0-1].
        key: strength of the key light (Lambert, casts shadows) [0-1].
        fill: strength of the head-light fill (Lambert towards the camera, no shadows) [0-1].
        samples: rays per pixel along each image axis (``samples**2`` rays averaged per pixel: anti-aliasing).
        outline: darkening of the pixels where two parts (or a part and the background) meet [0-1]; 0: no outline.
        background: RGB of the background [0-1].
        floor: draw a floor (z = the scene's lowest point, or the ``floors`` given) that catches the shadows.
        floor_color: RGB of the floor [0-1].
        cpu_threads: on a CPU device, split the views over this many threads (None: all cores).
    """

    ambient: float = 0.32
    key: float = 0.55
    fill: float = 0.22
    samples: int = 2
    outline: float = 0.55
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    floor: bool = True
    floor_color: tuple[float, float, float] = (0.95, 0.95, 0.95)
    cpu_threads: int | None = None

    def __post_init__(self) -> None:
        c = Checks(self)
        c.fraction("ambient", "key", "fill", "outline")
        c.integer("samples", lo=1, hi=8)
        c.vector("background", 3, lo=0, hi=1)
        c.flag("floor")
        c.vector("floor_color", 3, lo=0, hi=1)
        c.integer("cpu_threads", lo=1, optional=True)


@dataclass
class Scene:
    """Triangles of one view.

    Attributes:
        vertices: (N, 3) world positions [m].
        faces: (F, 3) vertex indices.
        face_colors: (F, 3) RGB in [0, 1] per face.
        parts: (F,) part id per face: outlines are drawn where the visible part changes (default: one part).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_colors: np.ndarray
    parts: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        F = len(self.faces)
        if F == 0:
            raise ValueError("Scene has no faces: nothing to render")
        if not np.isfinite(self.vertices).all():
            raise ValueError("Scene vertices contain NaN or inf")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise ValueError(f"Scene faces index vertices outside [0, {len(self.vertices)})")
        self.face_colors = np.asarray(self.face_colors, dtype=np.float64)
        if self.face_colors.shape != (F, 3) or not np.isfinite(self.face_colors).all():
            raise ValueError(f"Scene face_colors must be ({F}, 3) finite RGB, got shape {self.face_colors.shape}")
        self.parts = np.zeros(F, np.int64) if self.parts is None else np.asarray(self.parts, dtype=np.int64)
        if self.parts.shape != (F,):
            raise ValueError(f"Scene parts must be ({F},), got shape {self.parts.shape}")

    @staticmethod
    def concat(scenes) -> Scene:
        """One scene of several (faces re-indexed; part ids kept as they are)."""
        scenes = list(scenes)
        off = np.cumsum([0] + [len(s.vertices) for s in scenes[:-1]])
        return Scene(np.concatenate([s.vertices for s in scenes]),
                     np.concatenate([s.faces + o for s, o in zip(scenes, off)]),
                     np.concatenate([s.face_colors for s in scenes]), np.concatenate([s.parts for s in scenes]))


def default_light(cameras: Cameras) -> np.ndarray:
    """(V, 3) unit key-light directions: from above (world +z), a little towards the camera and from its left."""
    r = cameras.rotations
    right, fwd = r[:, :, 0], r[:, :, 2]
    towards = -fwd.copy()
    towards[:, 2] = 0.0
    l = 1.0 * np.array([0.0, 0.0, 1.0]) + 0.55 * towards - 0.5 * right
    return l / np.linalg.norm(l, axis=1, keepdims=True)


def default_floors(scenes) -> np.ndarray:
    """(V, 4) floors under each scene: (lowest z, centre x, centre y of the bounds, radius = 1.5 x the horizontal
    half-diagonal of the bounds, at least 1.5 mm) [m]."""
    out = np.zeros((len(scenes), 4))
    for v, s in enumerate(scenes):
        lo, hi = s.vertices.min(0), s.vertices.max(0)
        c = 0.5 * (lo + hi)
        out[v] = (lo[2], c[0], c[1], 1.5 * max(float(np.linalg.norm(hi[:2] - lo[:2]) / 2), 1e-3))
    return out


def _meshes(scenes, dev):
    """One ``wp.Mesh`` per distinct scene (a scene passed for several views is built once)."""
    built: dict[int, wp.Mesh] = {}
    for s in scenes:
        if id(s) not in built:
            built[id(s)] = wp.Mesh(points=wp.array(s.vertices.astype(np.float32), dtype=wp.vec3, device=dev),
                                   indices=wp.array(s.faces.astype(np.int32).reshape(-1), dtype=wp.int32, device=dev))
    return built


def render_scenes(scenes, cameras: Cameras, *, light_dirs=None, floors=None, cfg: ShadeCfg | None = None,
                  device=None, return_buffers: bool = False):
    """Shaded images of ``scenes[v]`` seen by camera ``v``: uint8 (V, H, W, 3) RGB.

    Args:
        scenes: V :class:`Scene` s (the same object may be passed for several views; it is uploaded once) or one
            scene for every view.
        cameras: V cameras (image size ``cameras.width x cameras.height``).
        light_dirs: (V, 3) or (3,) world directions towards the key light (default :func:`default_light`).
        floors: (V, 4) floors (z, centre x, centre y, radius) [m]; default :func:`default_floors` when
            ``cfg.floor``; ignored when ``cfg.floor`` is off.
        cfg: lighting and sampling (:class:`ShadeCfg`).
        device: Warp device (None: :func:`~ifg_warp.runtime.resolve_device`).
        return_buffers: also return the per-ray face ids and depths, ``(rgb, face_ids, depth)`` with face ids
            (V, H*s, W*s) (-1 off the scene) and camera-frame depths [m] (0 on background), ``s = cfg.samples``.
    """
    from ..kernels import shade as kshade

    cfg = cfg or ShadeCfg()
    if not isinstance(cameras, Cameras):
        raise ValueError(f"cameras must be a Cameras instance, got {type(cameras).__name__}")
    scenes = [scenes] * cameras.n_views if isinstance(scenes, Scene) else list(scenes)
    if len(scenes) != cameras.n_views:
        raise ValueError(f"{len(scenes)} scenes for {cameras.n_views} cameras: pass one scene per camera")
    if not all(isinstance(s, Scene) for s in scenes):
        raise ValueError("scenes must be Scene instances")
    V, s = cameras.n_views, int(cfg.samples)
    H, W = cameras.height * s, cameras.width * s
    light = default_light(cameras) if light_dirs is None else np.broadcast_to(
        np.asarray(light_dirs, dtype=np.float64), (V, 3)).copy()
    nl = np.linalg.norm(light, axis=1, keepdims=True)
    if not (np.isfinite(light).all() and (nl > 0).all()):
        raise ValueError("light_dirs must be finite nonzero directions")
    light /= nl
    if cfg.floor:
        fl = default_floors(scenes) if floors is None else np.asarray(floors, dtype=np.float64).reshape(V, 4)
        if not np.isfinite(fl).all() or (fl[:, 3] < 0).any():
            raise ValueError("floors must be finite (z, x, y, radius >= 0) rows")
    else:
        fl = np.zeros((V, 4))

    dev = resolve_device(device)
    meshes = _meshes(scenes, dev)
    # colours of every distinct scene, one table; view v reads from its scene's offset
    order, offsets, start = {}, [], 0
    for sc in scenes:
        if id(sc) not in order:
            order[id(sc)] = start
            start += len(sc.faces)
        offsets.append(order[id(sc)])
    uniq = {id(sc): sc for sc in scenes}
    colors = np.concatenate([uniq[k].face_colors for k in order]).astype(np.float32)
    lo = np.min([sc.vertices.min(0) for sc in uniq.values()], axis=0)
    hi = np.max([sc.vertices.max(0) for sc in uniq.values()], axis=0)
    reach = np.linalg.norm(cameras.positions[:, None, :] - np.stack([lo, hi])[None], axis=2).max()
    max_depth = float(2.0 * reach + 2.0 * np.linalg.norm(hi - lo) + (fl[:, 3].max() if cfg.floor else 0.0)) + 1e-3
    scale = float(max(np.linalg.norm(hi - lo), 1e-6))

    # supersampled intrinsics: sub-pixel centres of pixel (i, j) at (i + (a + 0.5) / s - 0.5)
    fx, fy = cameras.fx * s, cameras.fy * s
    cx, cy = (cameras.cx + 0.5) * s - 0.5, (cameras.cy + 0.5) * s - 0.5
    color = wp.empty((V, H, W), dtype=wp.vec3, device=dev)
    face = wp.empty((V, H, W), dtype=wp.int32, device=dev)
    depth = wp.empty((V, H, W), dtype=float, device=dev)
    args = [wp.array(np.array([meshes[id(sc)].id for sc in scenes], dtype=np.uint64), dtype=wp.uint64, device=dev),
            wp.array(colors, dtype=wp.vec3, device=dev),
            wp.array(np.asarray(offsets, np.int32), dtype=wp.int32, device=dev),
            wp.array(cameras.positions.astype(np.float32), dtype=wp.vec3, device=dev),
            wp.array(cameras.rotations.astype(np.float32), dtype=wp.mat33, device=dev),
            wp.vec4(fx, fy, cx, cy), max_depth, wp.array(light.astype(np.float32), dtype=wp.vec3, device=dev),
            wp.vec4(cfg.ambient, cfg.key, cfg.fill, 1e-4 * scale),
            wp.array(fl.astype(np.float32), dtype=wp.vec4, device=dev),
            wp.vec3(*cfg.floor_color), wp.vec3(*cfg.background), color, face, depth]
    launch_views(kshade.launch_shade, V, args, device=dev, threads=cfg.cpu_threads, shared=(1,))
    rgb = color.numpy().reshape(V, H, W, 3)
    fid = face.numpy()
    if dev.is_cpu:
        rgb, fid = rgb.copy(), fid.copy()
    if cfg.outline > 0:
        part = np.full(fid.shape, -1, np.int64)
        for v, sc in enumerate(scenes):
            hit = fid[v] >= 0
            part[v][hit] = sc.parts[fid[v][hit]]
        edge = np.zeros(fid.shape, bool)
        dx = part[:, :, 1:] != part[:, :, :-1]
        dy = part[:, 1:, :] != part[:, :-1, :]
        edge[:, :, 1:] |= dx
        edge[:, :, :-1] |= dx
        edge[:, 1:, :] |= dy
        edge[:, :-1, :] |= dy
        rgb[edge] *= 1.0 - cfg.outline
    img = rgb.reshape(V, cameras.height, s, cameras.width, s, 3).mean(axis=(2, 4))
    img = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if return_buffers:
        d = depth.numpy()
        return img, fid, (d.copy() if dev.is_cpu else d)
    return img
