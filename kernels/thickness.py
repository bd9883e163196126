"""Inward ray casts from every face of a mesh: the samples of the shape diameter function (Shapira et al. 2008).

For face f with centroid c_f and unit outward normal n_f (as the mesh is wound), ray k leaves
``c_f - eps n_f`` along the direction ``R_f d_k``, where ``d_k`` (unit, local z = inward normal) is the k-th
of a fixed cone of directions and ``R_f`` the face's local frame (columns: tangent t1, tangent t2, -n_f).
The ray's length is the distance to the first surface it meets **from the inside** (that face's outward
normal points along the ray, ``dot(n_hit, dir) > 0``); a ray that leaves the mesh through a face seen from
outside (an open or badly wound mesh), or meets nothing within ``max_dist_in``, is invalid and written as
-1. One thread per (face, ray): ``dim = (F, K)``. Units: metres.
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def _inward_rays_kernel(
    mesh_in: wp.uint64,
    centroid_in: wp.array(dtype=wp.vec3),
    frame_in: wp.array(dtype=wp.mat33),
    dirs_in: wp.array(dtype=wp.vec3),
    eps_in: float,
    max_dist_in: float,
    dist_out: wp.array2d(dtype=float),
):
    f, k = wp.tid()
    rot = frame_in[f]
    inward = wp.vec3(rot[0, 2], rot[1, 2], rot[2, 2])
    origin = centroid_in[f] + eps_in * inward
    d = rot * dirs_in[k]
    out = float(-1.0)
    q = wp.mesh_query_ray(mesh_in, origin, d, max_dist_in)
    if q.result:
        if q.face != f and wp.dot(q.normal, d) > 0.0:
            out = q.t + eps_in * wp.dot(inward, d)
    dist_out[f, k] = out


def launch_inward_rays(mesh_in, centroid_in, frame_in, dirs_in, eps_in: float, max_dist_in: float, dist_out,
                       device=None):
    """Cast K rays into the mesh from each of F faces; ``dist_out[f, k]`` = the ray's inside length [m] or -1.

    Args:
        mesh_in: ``wp.Mesh.id`` of the mesh (faces in the order of ``centroid_in``).
        centroid_in: (F,) ``wp.vec3`` face centroids [m].
        frame_in: (F,) ``wp.mat33`` face frames, columns (t1, t2, inward unit normal).
        dirs_in: (K,) ``wp.vec3`` unit ray directions in the face frame (z along the inward normal).
        eps_in: offset of the ray origin inside the face [m] (the reported length adds back its share).
        max_dist_in: longest ray [m].
        dist_out: (F, K) float32 inside length [m], -1 where invalid.
        device: Warp device (None: Warp's default, as ``wp.launch``).
    """
    wp.launch(_inward_rays_kernel, dim=(centroid_in.shape[0], dirs_in.shape[0]), device=device,
              inputs=[mesh_in, centroid_in, frame_in, dirs_in, float(eps_in), float(max_dist_in)], outputs=[dist_out])
