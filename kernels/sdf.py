"""Signed distance to a triangle mesh (``wp.Mesh`` BVH queries): the one signed mesh query every kernel uses,
its variants, and the batched SDF kernel.

Sign convention: distance is **positive outside, negative inside** (trimesh's
``proximity.signed_distance`` is the opposite: positive inside). Distances in metres, mesh frame.

:func:`mesh_query_signed` is the shared core: the closest point within a radius, signed by the closest
face's pseudo-normal (``winding == 0``: watertight, consistently wound meshes;
``wp.mesh_query_point_sign_normal``) or by the generalised winding number (``winding != 0``: open or
non-manifold meshes; ``wp.mesh_query_point_sign_winding_number``), with the face normal and the
distance; or, for a **shell** (``shell > 0``: an open or zero-volume surface standing for a wall of thickness
``2 * shell``), the distance to that wall: ``|p - c| - shell`` with c the closest point of the surface
(``wp.mesh_query_point_no_sign``), negative within ``shell`` of the surface on either side. The variants built on
it:

* :func:`sdf_query`, the exact SDF of :meth:`ifg_warp.ObjectMesh.sdf` (:func:`launch_mesh_sdf`): in normal
  mode, when the closest point lies on an edge or a vertex, the sign comes from the winding number of a
  second, local query, because the pseudo-normal sign alone fails on exact ties; in winding mode the
  normal is oriented along the distance gradient (open meshes may be wound inconsistently);
* :func:`signed_distance`, the energy kernels' query (:class:`~ifg_warp.kernels.common.MeshQuery`): the
  sign as the BVH query reports it, gradient (x - c) / |x - c| times the sign;
* :func:`inside_query`, the penetration kernels' query: a small radius first, the large one only for
  points that may be inside.

All modes need a ``wp.Mesh`` built with ``support_winding_number=True`` (``ObjectMesh.warp_mesh`` does);
otherwise Warp silently falls back to a 3-ray vote for the winding-number sign.
"""

from __future__ import annotations

import warp as wp

from .common import MeshQuery

# Below this distance [m] a point counts as "on the surface" for sdf_query: the gradient falls back to the face
# normal (the direction (p - closest) / |p - closest| is meaningless there).
SURFACE_EPS = wp.constant(1.0e-6)
# |cos| between (p - closest) and the closest face's normal above which that face alone decides the sign.
FACE_COS = wp.constant(0.9999)


@wp.func
def mesh_query_signed(mesh: wp.uint64, p: wp.vec3, max_dist: float, winding: int, shell: float):
    """Closest point of the mesh to ``p`` within ``max_dist`` [m], with the BVH query's sign.

    ``shell > 0``: the mesh is the mid-surface of a wall of half thickness ``shell`` [m]: the closest point is on
    the wall's face on the side of ``p`` (``c + shell * u``, u the unit direction from the surface point c to p; the
    face normal when p lies on the surface), the sign is negative within ``shell`` of the surface and the normal is
    u (the wall's outward normal there). Otherwise ``winding != 0``: sign by generalised winding number, else by
    the closest feature's pseudo-normal.
    Returns ``(found, face, sign, closest, normal, dist)``: whether a face lies within ``max_dist``, the
    closest face, the query's sign (+-1, positive outside), the closest surface point, the unit face normal
    of the closest face as wound (shells: u), and |p - closest|; when nothing was found: face -1, sign 1, closest p,
    zero normal, dist ``max_dist``.
    """
    found = bool(False)
    sign = float(1.0)
    face = int(-1)
    u = float(0.0)
    v = float(0.0)
    if shell > 0.0:
        qs = wp.mesh_query_point_no_sign(mesh, p, max_dist)
        found = qs.result
        face = qs.face
        u = qs.u
        v = qs.v
    elif winding != 0:
        qw = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
        found = qw.result
        sign = qw.sign
        face = qw.face
        u = qw.u
        v = qw.v
    else:
        qn = wp.mesh_query_point_sign_normal(mesh, p, max_dist)
        found = qn.result
        sign = qn.sign
        face = qn.face
        u = qn.u
        v = qn.v
    closest = p
    normal = wp.vec3(0.0, 0.0, 0.0)
    dist = max_dist
    if found:
        closest = wp.mesh_eval_position(mesh, face, u, v)
        normal = wp.mesh_eval_face_normal(mesh, face)
        dist = wp.length(p - closest)
        if shell > 0.0:
            if dist > SURFACE_EPS:
                normal = (p - closest) / dist
            closest = closest + shell * normal
            sign = wp.where(dist < shell, -1.0, 1.0)
            dist = wp.abs(dist - shell)
    else:
        face = int(-1)
        sign = float(1.0)
    return found, face, sign, closest, normal, dist


@wp.func
def sdf_query(mesh_id: wp.uint64, p: wp.vec3, max_dist: float, use_winding: int, shell: float):
    """Signed distance from ``p`` to the mesh, positive outside, with the exact sign (``shell > 0``: to the wall of
    half thickness ``shell`` [m] around the surface, see :func:`mesh_query_signed`).

    Returns ``(distance, closest, normal, gradient, face)``:

    * ``distance``: signed distance [m] (``max_dist`` when no face lies within ``max_dist``);
    * ``closest``: closest surface point (``p`` when nothing was found);
    * ``normal``: unit outward face normal of the closest face (zero when nothing was found);
    * ``gradient``: d distance / d p = sign * (p - closest) / |p - closest|, the face normal when ``p``
      is within ``SURFACE_EPS`` of the surface (zero when nothing was found); for a shell the unit direction
      from the surface to ``p``;
    * ``face``: index of the closest face (-1 when nothing was found).
    """
    found, face, sign, closest, normal, dist = mesh_query_signed(mesh_id, p, max_dist, use_winding, shell)
    distance = max_dist
    gradient = wp.vec3(0.0, 0.0, 0.0)
    if found:
        s = wp.where(sign < 0.0, -1.0, 1.0)
        delta = p - closest
        if use_winding == 0 and shell <= 0.0 and dist > SURFACE_EPS:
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
        if shell > 0.0:
            gradient = normal  # the unit direction away from the surface (exact; delta / dist loses digits near the wall)
        elif dist > SURFACE_EPS:
            gradient = delta * (s / dist)
            # Open meshes (winding-number mode) may be wound inconsistently: orient the normal with the
            # (reliable) distance gradient. For consistently wound meshes dot(normal, gradient) >= 0 anyway.
            if use_winding != 0 and wp.dot(normal, gradient) < 0.0:
                normal = -normal
        else:
            gradient = normal
    return distance, closest, normal, gradient, face


@wp.func
def signed_distance(mesh: wp.uint64, winding: int, shell: float, p: wp.vec3, max_dist: float) -> MeshQuery:
    """The energy kernels' signed distance at ``p`` [m] within ``max_dist``: ``d`` = sign * |p - c| with the
    BVH query's sign (0 on the surface), ``g`` = d(d)/dp (the face normal on the surface), ``n`` the closest
    face's normal; nothing within ``max_dist``: ``d = max_dist``, ``n = (0, 0, 1)``, ``g = 0``, ``hit = 0``.
    ``shell > 0``: c, n and d of the wall of half thickness ``shell`` [m] around the surface
    (:func:`mesh_query_signed`)."""
    out = MeshQuery()
    out.d = max_dist
    out.n = wp.vec3(0.0, 0.0, 1.0)
    out.g = wp.vec3(0.0, 0.0, 0.0)
    out.hit = 0
    found, face, sign, c, n, r = mesh_query_signed(mesh, p, max_dist, winding, shell)
    if found:
        out.n = n
        out.hit = 1
        out.face = face
        if shell > 0.0:  # the unit direction away from the surface, exact on both sides of the wall
            out.d = sign * r
            out.g = n
        elif r > 1.0e-9:
            out.d = sign * r
            out.g = (p - c) * (sign / r)
        else:
            out.d = 0.0
            out.g = n
    return out


@wp.func
def inside_query(mesh: wp.uint64, winding: int, shell: float, p: wp.vec3, near: float, far: float) -> MeshQuery:
    """Signed distance for penetration tests: a query with the small radius ``near`` settles the common
    cases (outside, or within ``near`` of the surface). Farther points matter only when inside: for
    closed meshes one ray's crossing parity decides that cheaply and only inside points pay for the
    query with radius ``far`` (open meshes, signed by winding number, always do; a shell's inside lies
    within ``shell`` of its surface, so with ``shell < near`` a miss is outside)."""
    q = signed_distance(mesh, winding, shell, p, near)
    if q.hit == 0:
        inside = int(1)
        if shell > 0.0:
            inside = wp.where(shell < near, 0, 1)
        elif winding == 0:
            inside = wp.mesh_query_ray_count_intersections(mesh, p, wp.vec3(0.26726124, 0.53452248, 0.80178373), -1) % 2
        if inside == 1:
            q = signed_distance(mesh, winding, shell, p, far)
    return q


@wp.kernel
def _mesh_sdf_kernel(
    mesh_id: wp.uint64,
    points_in: wp.array(dtype=wp.vec3),
    max_dist: float,
    use_winding: int,
    shell: float,
    distance_out: wp.array(dtype=float),
    closest_out: wp.array(dtype=wp.vec3),
    normal_out: wp.array(dtype=wp.vec3),
    grad_out: wp.array(dtype=wp.vec3),
    face_out: wp.array(dtype=wp.int32),
):
    tid = wp.tid()
    d, c, n, g, f = sdf_query(mesh_id, points_in[tid], max_dist, use_winding, shell)
    distance_out[tid] = d
    closest_out[tid] = c
    normal_out[tid] = n
    grad_out[tid] = g
    face_out[tid] = f


def launch_mesh_sdf(
    mesh_id,
    points_in: wp.array,
    max_dist: float,
    use_winding: bool,
    shell: float,
    distance_out: wp.array,
    closest_out: wp.array,
    normal_out: wp.array,
    grad_out: wp.array,
    face_out: wp.array,
    device=None,
) -> None:
    """:func:`sdf_query` at every point of ``points_in``, one thread per point.

    Args:
        mesh_id: ``wp.Mesh.id`` (a mesh on the same device as the arrays).
        points_in: (N,) ``wp.vec3`` query points [m], mesh frame.
        max_dist: search radius [m]; points farther than this get ``distance = max_dist``, face -1.
        use_winding: sign by generalised winding number (mesh needs ``support_winding_number=True``)
            instead of the pseudo-normal.
        shell: half wall thickness [m] of a shell mesh (> 0: distance to the wall around the surface, negative
            within ``shell`` of it on either side; 0: a solid, signed as ``use_winding`` says).
        distance_out: (N,) float32 signed distance [m], positive outside.
        closest_out, normal_out, grad_out: (N,) ``wp.vec3`` closest point [m], unit face normal, d distance / dp.
        face_out: (N,) int32 closest face index.
        device: Warp device (None: the device of ``points_in``).
    """
    n = points_in.shape[0]
    if n == 0:
        return
    wp.launch(
        _mesh_sdf_kernel,
        dim=n,
        inputs=[wp.uint64(mesh_id), points_in, float(max_dist), int(bool(use_winding)), float(shell)],
        outputs=[distance_out, closest_out, normal_out, grad_out, face_out],
        device=points_in.device if device is None else device,
    )
