"""Shaded pictures of a scene: every object in its own colour on the table (the renderer's floor, at the table
height), a region's faces orange."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .meshes import SceneMesh

#: RGB [0-1] the objects take in turn
OBJECT_COLOURS = ((0.55, 0.66, 0.83), (0.56, 0.78, 0.60), (0.85, 0.75, 0.52), (0.74, 0.62, 0.82),
                  (0.52, 0.78, 0.80), (0.84, 0.60, 0.60))
#: RGB of a region's faces
REGION_COLOUR = (0.89, 0.34, 0.18)


def scene_picture(scene_mesh: SceneMesh, path, *, region_faces=None, title: str | None = None,
                  views=((35.0, -60.0), (35.0, 120.0), (85.0, -90.0)), size: int = 320, device=None) -> Path:
    """Write a PNG of the scene's objects from a few views (``(elevation, azimuth)`` [deg] each, ``size`` px square)
    with each view captioned; ``region_faces`` (merged-mesh face indices) orange. Returns the path."""
    from ..rendering import Scene, render_scenes, write_png
    from ..rendering.cameras import view_cameras
    from ..viz import compose_grid

    end = int(scene_mesh.face_offsets[-1])
    tm = scene_mesh.objects_only()
    idx = scene_mesh.object_index[:end]
    fc = np.asarray(OBJECT_COLOURS)[idx % len(OBJECT_COLOURS)]
    if region_faces is not None:
        rf = np.asarray(region_faces, np.int64).reshape(-1)
        if rf.size and (rf.min() < 0 or rf.max() >= end):
            raise ValueError(f"region_faces out of range for the scene's {end} object faces")
        fc[rf] = REGION_COLOUR
    scene = Scene(tm.vertices, tm.faces, fc, idx.astype(np.int64))
    cams, captions = view_cameras(tm, views, size=size, fov_deg=35.0)
    img = compose_grid(render_scenes(scene, cams, device=device), captions, title=title, cols=len(captions))
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    write_png(p, img)
    return p
