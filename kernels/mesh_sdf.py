"""Signed distance to a triangle mesh (``wp.Mesh`` BVH queries).

Sign convention: distance is **positive outside, negative inside** (trimesh's
``proximity.signed_distance`` is the opposite: positive inside).

``sdf_query`` is a ``@wp.func`` so that other kernels (energy terms) can evaluate the object's
signed distance inline; :func:`mesh_sdf` launches it over an array of points.

Two ways to decide the sign:

* ``use_winding == 0`` (watertight, consistently wound meshes): closest point from
  ``wp.mesh_query_point_sign_normal``; the sign is the closest face's side when the point lies along that
  face's normal, else (closest point on an edge or vertex) the winding number of a second, local query,
  because the pseudo-normal sign alone fails on exact ties (see ``sdf_query``);
* ``use_winding != 0``: generalised winding number (``wp.mesh_query_point_sign_winding_number``),
  robust for open / non-manifold meshes.

Both modes need a ``wp.Mesh`` built with ``support_winding_number=True`` (``ObjectMesh.warp_mesh`` does);
otherwise Warp silently falls back to a 3-ray vote for the winding-number sign.
"""

from __future__ import annotations

import warp as wp

# Below this distance [m] a point counts as "on the surface": the gradient falls back to the face normal
# (the direction (p - closest) / |p - closest| is meaningless there).
SURFACE_EPS = wp.constant(1.0e-6)
# |cos| between (p - closest) and the closest face's normal above which that face alone decides the sign.
FACE_COS = wp.constant(0.9999)


@wp.func
def sdf_query(mesh_id: wp.uint64, p: wp.vec3, max_dist: float, use_winding: int):
    """Signed distance from ``p`` to the mesh, positive outside.

    Returns ``(distance, closest, normal, gradient, face)``:

    * ``distance``: signed distance [m] (``max_dist`` when no face lies within ``max_dist``);
    * ``closest``: closest surface point (``p`` when nothing was found);
    * ``normal``: unit outward face normal of the closest face (zero when nothing was found);
    * ``gradient``: d distance / d p = sign * (p - closest) / |p - closest|, the face normal when ``p``
      is within ``SURFACE_EPS`` of the surface (zero when nothing was found);
    * ``face``: index of the closest face (-1 when nothing was found).
    """
    found = bool(False)
    sign = float(1.0)
    face = int(-1)
    u = float(0.0)
    v = float(0.0)
    if use_winding != 0:
        qw = wp.mesh_query_point_sign_winding_number(mesh_id, p, max_dist)
        found = qw.result
        sign = qw.sign
        face = qw.face
        u = qw.u
        v = qw.v
    else:
        qn = wp.mesh_query_point_sign_normal(mesh_id, p, max_dist)
        found = qn.result
        sign = qn.sign
        face = qn.face
        u = qn.u
        v = qn.v

    distance = max_dist
    closest = p
    normal = wp.vec3(0.0, 0.0, 0.0)
    gradient = wp.vec3(0.0, 0.0, 0.0)
    if found:
        s = wp.where(sign < 0.0, -1.0, 1.0)
        closest = wp.mesh_eval_position(mesh_id, face, u, v)
        normal = wp.mesh_eval_face_normal(mesh_id, face)
        delta = p - closest
        dist = wp.length(delta)
        if use_winding == 0 and dist > SURFACE_EPS:
            # Warp's pseudo-normal sign blends the normals of all features within its tie tolerance and
            # gets the sign wrong on exact ties between opposite-facing features (a point midway between
            # two parts, the centre or the axis of a symmetric mesh). Exact replacement:
            # * p along the closest face's normal (closest point inside the face): that face's side;
            # * otherwise (closest point on an edge/vertex): the winding number (second, local query).
            cosine = wp.dot(delta, normal) / dist
            if wp.abs(cosine) > FACE_COS:
                s = wp.where(cosine < 0.0, -1.0, 1.0)
            else:
                qs = wp.mesh_query_point_sign_winding_number(mesh_id, p, dist * 1.001 + SURFACE_EPS)
                if qs.result:
                    s = wp.where(qs.sign < 0.0, -1.0, 1.0)
        distance = s * dist
        if dist > SURFACE_EPS:
            gradient = delta * (s / dist)
            # Open meshes (winding-number mode) may be wound inconsistently: orient the normal with the
            # (reliable) distance gradient. For consistently wound meshes dot(normal, gradient) >= 0 anyway.
            if use_winding != 0 and wp.dot(normal, gradient) < 0.0:
                normal = -normal
        else:
            gradient = normal
    else:
        face = int(-1)
    return distance, closest, normal, gradient, face


@wp.kernel
def _mesh_sdf_kernel(
    mesh_id: wp.uint64,
    points_in: wp.array(dtype=wp.vec3),
    max_dist: float,
    use_winding: int,
    distance_out: wp.array(dtype=float),
    closest_out: wp.array(dtype=wp.vec3),
    normal_out: wp.array(dtype=wp.vec3),
    grad_out: wp.array(dtype=wp.vec3),
    face_out: wp.array(dtype=wp.int32),
):
    tid = wp.tid()
    d, c, n, g, f = sdf_query(mesh_id, points_in[tid], max_dist, use_winding)
    distance_out[tid] = d
    closest_out[tid] = c
    normal_out[tid] = n
    grad_out[tid] = g
    face_out[tid] = f


def mesh_sdf(
    mesh_id,
    points_in: wp.array,
    max_dist: float,
    use_winding: bool,
    distance_out: wp.array,
    closest_out: wp.array,
    normal_out: wp.array,
    grad_out: wp.array,
    face_out: wp.array,
) -> None:
    """Launch :func:`sdf_query` over ``points_in`` (N vec3) on the points' device.

    Args:
        mesh_id: ``wp.Mesh.id`` (a mesh on the same device as the arrays).
        points_in: (N,) ``wp.vec3`` query points [m], mesh frame.
        max_dist: search radius [m]; points farther than this get ``distance = max_dist``, face -1.
        use_winding: sign by generalised winding number (mesh needs ``support_winding_number=True``)
            instead of the pseudo-normal.
        distance_out: (N,) float32 signed distance, positive outside.
        closest_out, normal_out, grad_out: (N,) ``wp.vec3``.
        face_out: (N,) int32 closest face index.
    """
    n = points_in.shape[0]
    if n == 0:
        return
    wp.launch(
        _mesh_sdf_kernel,
        dim=n,
        inputs=[wp.uint64(mesh_id), points_in, float(max_dist), int(bool(use_winding))],
        outputs=[distance_out, closest_out, normal_out, grad_out, face_out],
        device=points_in.device,
    )
