"""Multi-view ray casting of meshes with a Warp kernel (RGB, depth, face ids, normals), the camera layouts, and shaded
pictures of coloured triangle scenes (key light, shadows, floor, outlines, supersampling)."""

from .cameras import Cameras, dome_cameras, fibonacci_sphere, look_at, sphere_cameras
from .images import face_id_colors, save_pngs, write_png
from .launch import launch_views, row_blocks, run_chunks, view_chunks
from .raycast import OUTPUTS, RenderCfg, RenderResult, check_outputs, mesh_colors, render, warp_mesh
from .shading import Scene, ShadeCfg, default_floors, default_light, render_scenes

__all__ = [
    "Cameras", "dome_cameras", "fibonacci_sphere", "look_at", "sphere_cameras",
    "face_id_colors", "save_pngs", "write_png",
    "launch_views", "row_blocks", "run_chunks", "view_chunks",
    "OUTPUTS", "RenderCfg", "RenderResult", "check_outputs", "mesh_colors", "render", "warp_mesh",
    "Scene", "ShadeCfg", "default_floors", "default_light", "render_scenes",
]
