"""Batched pinhole ray casting of a triangle mesh (``wp.mesh_query_ray`` on a ``wp.Mesh`` BVH).

One launch covers every pixel of every view: ``dim = (V, H, W)``.

Camera conventions (OpenCV):

* camera frame: x right, y down, z forward (the viewing direction);
* ``cam_rot_in[v]`` is the camera-to-world rotation (its **columns** are the camera x, y, z axes in
  world coordinates), ``cam_pos_in[v]`` the camera centre in world coordinates [m];
* pinhole intrinsics ``(fx, fy, cx, cy)`` in pixels, pixel centres at integer coordinates: pixel
  ``(row i, column j)`` looks along the camera-frame direction ``((j - cx) / fx, (i - cy) / fy, 1)``;
* depth is the camera-frame **z** of the hit [m] (not the distance along the ray); because the ray
  direction has unit z, ``wp.mesh_query_ray``'s ``t`` (in multiples of the direction's length) *is*
  that depth.

Units: metres for positions and depth, pixels for the intrinsics.

Outputs per pixel: depth (0 on background), face id (-1 on background), unit geometric face normal
in the world frame as wound by the mesh (zero on background), shaded RGB as uint8. The face id is
always written; ``write_rgb_in`` / ``write_depth_in`` / ``write_normal_in`` = 0 skip the other outputs
(their arrays are then never touched and may be one-pixel placeholders; no shading without RGB).

Shading: base colour = per-vertex colour interpolated with the hit's barycentrics (``color_mode == 1``),
per-face colour (``color_mode == 2``) or a uniform grey (``color_mode == 0``), times
``ambient + (1 - ambient) * |n . l|`` with a head-light ``l`` (from the hit towards the camera).
"""

from __future__ import annotations

import warp as wp


@wp.func
def mesh_face_normal(mesh: wp.uint64, face: int) -> wp.vec3:
    """Unit geometric normal of ``face`` of ``mesh``, oriented by its winding (zero for a degenerate face)."""
    # mesh_get_point takes a face-vertex index (3 * face + k), like mesh_get_index
    p0 = wp.mesh_get_point(mesh, face * 3 + 0)
    p1 = wp.mesh_get_point(mesh, face * 3 + 1)
    p2 = wp.mesh_get_point(mesh, face * 3 + 2)
    cr = wp.cross(p1 - p0, p2 - p0)
    ln = wp.length(cr)
    if ln > 0.0:
        return cr / ln
    return wp.vec3(0.0, 0.0, 0.0)


@wp.kernel
def _raycast_kernel(
    mesh_in: wp.uint64,
    cam_pos_in: wp.array(dtype=wp.vec3),
    cam_rot_in: wp.array(dtype=wp.mat33),
    intrinsics_in: wp.vec4,
    max_depth_in: float,
    vertex_color_in: wp.array(dtype=wp.vec3),
    face_color_in: wp.array(dtype=wp.vec3),
    color_mode_in: int,
    ambient_in: float,
    background_in: wp.vec3,
    write_rgb_in: int,
    write_depth_in: int,
    write_normal_in: int,
    depth_out: wp.array3d(dtype=float),
    face_out: wp.array3d(dtype=wp.int32),
    normal_out: wp.array3d(dtype=wp.vec3),
    rgb_out: wp.array4d(dtype=wp.uint8),
):
    v, i, j = wp.tid()
    fx = intrinsics_in[0]
    fy = intrinsics_in[1]
    cx = intrinsics_in[2]
    cy = intrinsics_in[3]
    d_cam = wp.vec3((float(j) - cx) / fx, (float(i) - cy) / fy, 1.0)
    rot = cam_rot_in[v]
    d_world = rot * d_cam
    origin = cam_pos_in[v]

    depth = float(0.0)
    face = int(-1)
    n = wp.vec3(0.0, 0.0, 0.0)
    c = background_in
    q = wp.mesh_query_ray(mesh_in, origin, d_world, max_depth_in)
    if q.result:
        depth = q.t
        face = q.face
        if write_rgb_in != 0 or write_normal_in != 0:
            n = mesh_face_normal(mesh_in, face)
            if write_rgb_in != 0:
                base = wp.vec3(0.7, 0.7, 0.7)
                if color_mode_in == 1:
                    i0 = wp.mesh_get_index(mesh_in, face * 3 + 0)
                    i1 = wp.mesh_get_index(mesh_in, face * 3 + 1)
                    i2 = wp.mesh_get_index(mesh_in, face * 3 + 2)
                    # mesh_eval_position convention: p = u * p0 + v * p1 + (1 - u - v) * p2
                    base = (
                        q.u * vertex_color_in[i0]
                        + q.v * vertex_color_in[i1]
                        + (1.0 - q.u - q.v) * vertex_color_in[i2]
                    )
                elif color_mode_in == 2:
                    base = face_color_in[face]
                l_dir = wp.normalize(-d_world)
                lam = wp.abs(wp.dot(n, l_dir))
                c = base * (ambient_in + (1.0 - ambient_in) * lam)
    face_out[v, i, j] = wp.int32(face)
    if write_depth_in != 0:
        depth_out[v, i, j] = depth
    if write_normal_in != 0:
        normal_out[v, i, j] = n
    if write_rgb_in != 0:
        for k in range(3):
            x = wp.clamp(c[k], 0.0, 1.0) * 255.0 + 0.5
            rgb_out[v, i, j, k] = wp.uint8(int(x))


def launch_raycast(mesh_in, cam_pos_in, cam_rot_in, intrinsics_in, max_depth_in: float, vertex_color_in, face_color_in,
                   color_mode_in: int, ambient_in: float, background_in, write_rgb_in: int, write_depth_in: int,
                   write_normal_in: int, depth_out, face_out, normal_out, rgb_out, device=None):
    """Ray-cast V views of H x W pixels of one mesh, one thread per pixel (``dim = (V, H, W)``, V and H x W from
    ``cam_pos_in`` and ``face_out``).

    Args:
        mesh_in: ``wp.Mesh.id``.
        cam_pos_in: (V,) ``wp.vec3`` camera centres [m]; cam_rot_in: (V,) ``wp.mat33`` camera-to-world rotations.
        intrinsics_in: ``wp.vec4`` (fx, fy, cx, cy) [px]; max_depth_in: ray length [m].
        vertex_color_in: (N_v,) / face_color_in: (F,) ``wp.vec3`` RGB in [0, 1] (one-element placeholders when
            unused); color_mode_in: 0 grey, 1 per vertex, 2 per face; ambient_in: ambient share in [0, 1];
            background_in: ``wp.vec3`` background RGB in [0, 1].
        write_rgb_in, write_depth_in, write_normal_in: 1 to write that image (0: its array is never touched).
        depth_out: (V, H, W) float depth [m]; face_out: (V, H, W) int32 face id (-1 background);
            normal_out: (V, H, W) ``wp.vec3`` world face normals; rgb_out: (V, H, W, 3) uint8.
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_raycast_kernel, dim=(cam_pos_in.shape[0], face_out.shape[1], face_out.shape[2]), device=device,
              inputs=[mesh_in, cam_pos_in, cam_rot_in, intrinsics_in, max_depth_in, vertex_color_in, face_color_in,
                      color_mode_in, ambient_in, background_in, write_rgb_in, write_depth_in, write_normal_in],
              outputs=[depth_out, face_out, normal_out, rgb_out])
