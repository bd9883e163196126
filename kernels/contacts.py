"""Contact terms of the grasp energy: distances, object normals and torques of the selected contacts, E_dis,
E_align and E_region.

One thread per (grasp b, contact i): contact i of grasp b is candidate ``contact_idx[b, i]`` of the hand's
contact set (a point ``a`` and an outward normal ``m`` fixed on link ``l``), at x = p_l + R_l a with hand
normal R_l m. Terms (d the signed distance of x to the object, positive outside; n the closest face's
normal; :mod:`ifg_warp.kernels.sdf`):

* E_dis = sum_i |d(x_i)|  [m];
* E_align = sum_i (1 + n_hand_i . n_i) / 2   (0 when the hand faces the object);
* E_region = sum_i dist(x_i, region surface)  [m]   (unsigned, to the sub-mesh of the object's region faces).

The contact positions, distances, normals and torques ((x - com) x n / size) it writes are the inputs of
the force-closure kernels (:mod:`ifg_warp.kernels.force_closure`). Term table and gradient conventions:
:mod:`ifg_warp.kernels.common`.
"""

import warp as wp

from .common import TERM_ALIGN, TERM_DIS, TERM_REGION, ObjectBatch, add_point_grad
from .sdf import signed_distance


@wp.kernel
def _contacts_kernel(
    link_pos_in: wp.array2d(dtype=wp.vec3),
    link_rot_in: wp.array2d(dtype=wp.mat33),
    cand_link_in: wp.array(dtype=int),
    cand_pos_in: wp.array(dtype=wp.vec3),
    cand_nrm_in: wp.array(dtype=wp.vec3),
    contact_idx_in: wp.array2d(dtype=int),
    obj: ObjectBatch,
    max_query: float,
    weights_in: wp.array(dtype=float),
    grad: int,
    contact_pos_out: wp.array2d(dtype=wp.vec3),
    contact_dist_out: wp.array2d(dtype=float),
    obj_normal_out: wp.array2d(dtype=wp.vec3),
    torque_out: wp.array2d(dtype=wp.vec3),
    terms_out: wp.array2d(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
):
    b, i = wp.tid()
    c = contact_idx_in[b, i]
    l = cand_link_in[c]
    R = link_rot_in[b, l]
    a = cand_pos_in[c]
    m = cand_nrm_in[c]
    x = link_pos_in[b, l] + R * a
    nh = R * m
    o = obj.grasp_obj[b]
    q = signed_distance(obj.mesh[o], obj.winding[o], obj.shell[o], x, max_query)
    n = q.n
    contact_pos_out[b, i] = x
    contact_dist_out[b, i] = q.d
    obj_normal_out[b, i] = n
    torque_out[b, i] = wp.cross(x - obj.com[o], n) * obj.inv_size[o]
    wp.atomic_add(terms_out, b, TERM_DIS, wp.abs(q.d))
    wp.atomic_add(terms_out, b, TERM_ALIGN, 0.5 * (1.0 + wp.dot(nh, n)))
    g = wp.vec3(0.0)
    if q.hit == 1:
        s = float(1.0)
        if q.d < 0.0:
            s = -1.0
        g = weights_in[TERM_DIS] * s * q.g
    rm = obj.region_mesh[o]
    if rm != wp.uint64(0):
        dr = max_query
        # the region is a subset of the mesh: when the mesh's closest face is a region face, its closest point is
        # also the region's (exact), and the second BVH query is skipped (most contacts of a seeded grasp)
        if q.hit == 1 and obj.region_face[obj.face_start[o] + q.face] != wp.uint8(0):
            dr = wp.abs(q.d)
            if dr > 1.0e-9:
                g += weights_in[TERM_REGION] * wp.where(q.d < 0.0, -1.0, 1.0) * q.g
        else:
            rq = wp.mesh_query_point_no_sign(rm, x, max_query)
            if rq.result:
                cr = wp.mesh_eval_position(rm, rq.face, rq.u, rq.v)
                r = wp.length(x - cr)
                dr = r
                sr = float(1.0)
                if obj.shell[o] > 0.0:  # a shell's region: distance to its wall, as q.d
                    dr = wp.abs(r - obj.shell[o])
                    sr = wp.where(r < obj.shell[o], -1.0, 1.0)
                if r > 1.0e-9:
                    g += weights_in[TERM_REGION] * sr * (x - cr) / r
        wp.atomic_add(terms_out, b, TERM_REGION, dr)
    if grad == 1:
        add_point_grad(link_gpos_out, link_grot_out, b, l, g, a)
        # alignment: d/dR of 0.5 (R m) . n = 0.5 n m^T
        wp.atomic_add(link_grot_out, b, l, (0.5 * weights_in[TERM_ALIGN]) * wp.outer(n, m))


def launch_contacts(link_pos_in, link_rot_in, cand_link_in, cand_pos_in, cand_nrm_in, contact_idx_in, obj: ObjectBatch,
                    max_query: float, weights_in, grad: bool, contact_pos_out, contact_dist_out, obj_normal_out,
                    torque_out, terms_out, link_gpos_out, link_grot_out, device=None):
    """Contacts of B grasps x n contacts: E_dis, E_align, E_region and the contact geometry.

    Args:
        link_pos_in, link_rot_in: (B, L) link poses [m] (:func:`ifg_warp.kernels.kinematics.launch_fk`).
        cand_link_in: (C,) int link, cand_pos_in: (C,) ``wp.vec3`` point [m] and cand_nrm_in: (C,) ``wp.vec3``
            outward normal (link frame) of the contact candidates.
        contact_idx_in: (B, n) int selected candidate per contact slot.
        obj: the objects of the batch. max_query: BVH query radius [m] (farther contacts get d = max_query).
        weights_in: (N_TERMS,) term weights. grad: also accumulate the link pose gradients.
        contact_pos_out: (B, n) ``wp.vec3`` world contact points [m]; contact_dist_out: (B, n) signed distances [m];
            obj_normal_out: (B, n) ``wp.vec3`` object normals; torque_out: (B, n) ``wp.vec3`` (x - com) x n / size.
        terms_out: (B, N_TERMS), added into (E_dis, E_align, E_region).
        link_gpos_out, link_grot_out: (B, L) link pose gradients, added into when ``grad``.
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_contacts_kernel, dim=contact_idx_in.shape, device=device,
              inputs=[link_pos_in, link_rot_in, cand_link_in, cand_pos_in, cand_nrm_in, contact_idx_in, obj,
                      float(max_query), weights_in, int(grad)],
              outputs=[contact_pos_out, contact_dist_out, obj_normal_out, torque_out, terms_out, link_gpos_out,
                       link_grot_out])
