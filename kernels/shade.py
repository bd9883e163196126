"""Shaded ray casting of one triangle mesh per view: key light with hard shadows, a head-light fill, ambient, and an
optional floor plane (``z = const``) that fades into the background and catches the shadows.

One thread per ray: ``dim = (V, H, W)`` of the (supersampled) image; the caller averages blocks of rays for
anti-aliasing. Camera conventions are those of :mod:`ifg_warp.kernels.raycast` (OpenCV pinhole, pixel centres at
integer coordinates, ``cam_rot_in[v]`` camera-to-world with columns x right, y down, z forward, depth = camera-frame
z, which is ``wp.mesh_query_ray``'s ``t`` because the ray direction has unit camera z).

Shading of a mesh hit (face colour ``c``, unit face normal ``n`` turned towards the camera: faces are two-sided,
unit view vector ``e`` from the hit to the camera, unit key-light direction ``l`` towards the light,
``s = 1`` when the shadow ray towards the light hits nothing, else 0)::

    c * (ambient + key * s * max(n . l, 0) + fill * |n . e|)

A floor hit (colour ``c_f``, normal +z) is ``c_f * (ambient + key * s * max(l_z, 0) + fill * e_z) / (ambient + key *
max(l_z, 0) + fill * e_z)`` (the lit floor shows ``c_f`` itself, its shadows are darker), mixed into the background
with weight ``clamp(1 - rho / floor_radius, 0, 1)`` (``rho``: horizontal distance from the floor centre).
Colours are linear RGB in [0, 1], not clamped here.
"""

from __future__ import annotations

import warp as wp

from .raycast import mesh_face_normal


@wp.kernel
def _shade_kernel(
    mesh_in: wp.array(dtype=wp.uint64),
    face_color_in: wp.array(dtype=wp.vec3),
    color_offset_in: wp.array(dtype=wp.int32),
    cam_pos_in: wp.array(dtype=wp.vec3),
    cam_rot_in: wp.array(dtype=wp.mat33),
    intrinsics_in: wp.vec4,
    max_depth_in: float,
    light_dir_in: wp.array(dtype=wp.vec3),
    lighting_in: wp.vec4,
    floor_in: wp.array(dtype=wp.vec4),
    floor_color_in: wp.vec3,
    background_in: wp.vec3,
    color_out: wp.array3d(dtype=wp.vec3),
    face_out: wp.array3d(dtype=wp.int32),
    depth_out: wp.array3d(dtype=float),
):
    v, i, j = wp.tid()
    d = cam_rot_in[v] * wp.vec3((float(j) - intrinsics_in[2]) / intrinsics_in[0],
                                (float(i) - intrinsics_in[3]) / intrinsics_in[1], 1.0)
    o = cam_pos_in[v]
    mesh = mesh_in[v]
    l_dir = light_dir_in[v]
    ambient = lighting_in[0]
    key = lighting_in[1]
    fill = lighting_in[2]
    eps = lighting_in[3]
    e = wp.normalize(-d)

    face = int(-1)
    depth = float(0.0)
    c = background_in
    t_max = max_depth_in
    # the floor plane z = floor_in[v][0] (weight 0 when its radius is 0)
    fl = floor_in[v]
    t_floor = float(-1.0)
    if fl[3] > 0.0 and d[2] < 0.0:
        t_floor = (fl[0] - o[2]) / d[2]
        if t_floor > 0.0 and t_floor < t_max:
            t_max = t_floor
        else:
            t_floor = -1.0
    q = wp.mesh_query_ray(mesh, o, d, t_max)
    if q.result:
        face = q.face
        depth = q.t
        p = o + d * q.t
        n = mesh_face_normal(mesh, face)
        if wp.dot(n, e) < 0.0:
            n = -n
        lam = wp.max(wp.dot(n, l_dir), 0.0)
        lit = float(0.0)
        if lam > 0.0:
            lit = 1.0
            if wp.mesh_query_ray(mesh, p + n * eps, l_dir, max_depth_in).result:
                lit = 0.0
        base = face_color_in[color_offset_in[v] + face]
        c = base * (ambient + key * lit * lam + fill * wp.abs(wp.dot(n, e)))
    elif t_floor > 0.0:
        depth = t_floor
        p = o + d * t_floor
        lit = float(0.0)
        if l_dir[2] > 0.0:
            lit = 1.0
            if wp.mesh_query_ray(mesh, p + wp.vec3(0.0, 0.0, eps), l_dir, max_depth_in).result:
                lit = 0.0
        lz = wp.max(l_dir[2], 0.0)
        full = ambient + key * lz + fill * e[2]
        shade = floor_color_in * ((ambient + key * lit * lz + fill * e[2]) / wp.max(full, 1.0e-6))
        dx = p[0] - fl[1]
        dy = p[1] - fl[2]
        w = wp.clamp(1.0 - wp.sqrt(dx * dx + dy * dy) / fl[3], 0.0, 1.0)
        c = background_in * (1.0 - w) + shade * w
    color_out[v, i, j] = c
    face_out[v, i, j] = wp.int32(face)
    depth_out[v, i, j] = depth


def launch_shade(mesh_in, face_color_in, color_offset_in, cam_pos_in, cam_rot_in, intrinsics_in, max_depth_in: float,
                 light_dir_in, lighting_in, floor_in, floor_color_in, background_in, color_out, face_out, depth_out,
                 device=None):
    """Shade V views of H x W rays, view ``v`` showing mesh ``mesh_in[v]``, one thread per ray (``dim = (V, H, W)``
    from ``face_out``).

    Args:
        mesh_in: (V,) ``wp.uint64`` ``wp.Mesh.id`` per view (views may share a mesh).
        face_color_in: (sum of the views' face counts,) ``wp.vec3`` linear RGB in [0, 1] per face;
            color_offset_in: (V,) int32 index in ``face_color_in`` of view ``v``'s face 0.
        cam_pos_in: (V,) ``wp.vec3`` camera centres [m]; cam_rot_in: (V,) ``wp.mat33`` camera-to-world rotations.
        intrinsics_in: ``wp.vec4`` (fx, fy, cx, cy) [px]; max_depth_in: length of camera and shadow rays
            [m of camera z for camera rays, m for shadow rays].
        light_dir_in: (V,) unit ``wp.vec3`` world direction towards the key light.
        lighting_in: ``wp.vec4`` (ambient, key, fill, shadow-ray offset [m] along the normal).
        floor_in: (V,) ``wp.vec4`` (height z [m], centre x [m], centre y [m], radius [m]; radius 0: no floor).
        floor_color_in, background_in: ``wp.vec3`` linear RGB.
        color_out: (V, H, W) ``wp.vec3`` shaded colour; face_out: (V, H, W) int32 face hit (-1: floor or
            background); depth_out: (V, H, W) float camera-frame z of the mesh or floor hit [m], 0 on background.
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_shade_kernel, dim=face_out.shape, device=device,
              inputs=[mesh_in, face_color_in, color_offset_in, cam_pos_in, cam_rot_in, intrinsics_in, max_depth_in,
                      light_dir_in, lighting_in, floor_in, floor_color_in, background_in],
              outputs=[color_out, face_out, depth_out])
