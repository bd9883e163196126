"""Forward kinematics of a tree of revolute/fixed joints, batched over hands, differentiable.

Each (hand, link) thread composes its own chain root -> link (depth <= MAX_DEPTH), so no thread reads
another thread's output and the generated adjoint (``wp.Tape``) is exact. Chains are padded with
identity steps (``active = 0``), which keeps the loop branch-free with a constant trip count.
Rotation of the wrist is the 6-D representation (first two columns of R, Gram-Schmidt inside).
"""

import warp as wp

MAX_DEPTH = wp.constant(8)


@wp.func
def rot6d_to_matrix(a0: float, a1: float, a2: float, a3: float, a4: float, a5: float) -> wp.mat33:
    """Columns b1, b2, b3 from the two 3-vectors (a0, a1, a2) and (a3, a4, a5) (Zhou et al. 2019)."""
    c1 = wp.vec3(a0, a1, a2)
    c2 = wp.vec3(a3, a4, a5)
    b1 = wp.normalize(c1)
    b2 = wp.normalize(c2 - wp.dot(b1, c2) * b1)
    b3 = wp.cross(b1, b2)
    return wp.matrix_from_cols(b1, b2, b3)


@wp.func
def axis_angle_matrix(axis: wp.vec3, angle: float) -> wp.mat33:
    """Rodrigues: I + sin(a) K + (1 - cos(a)) K^2 for a unit axis."""
    k = wp.skew(axis)
    return wp.identity(n=3, dtype=float) + wp.sin(angle) * k + (1.0 - wp.cos(angle)) * (k * k)


@wp.func
def wrist_frame(pos_in: wp.array(dtype=wp.vec3), rot6_in: wp.array2d(dtype=float), b: int):
    R = rot6d_to_matrix(rot6_in[b, 0], rot6_in[b, 1], rot6_in[b, 2], rot6_in[b, 3], rot6_in[b, 4], rot6_in[b, 5])
    return pos_in[b], R


@wp.kernel
def _fk_kernel(
    wrist_pos_in: wp.array(dtype=wp.vec3),
    wrist_rot6_in: wp.array2d(dtype=float),
    q_in: wp.array2d(dtype=float),
    step_rot_in: wp.array2d(dtype=wp.mat33),
    step_pos_in: wp.array2d(dtype=wp.vec3),
    step_axis_in: wp.array2d(dtype=wp.vec3),
    step_joint_in: wp.array2d(dtype=int),
    step_active_in: wp.array2d(dtype=float),
    link_pos_out: wp.array2d(dtype=wp.vec3),
    link_rot_out: wp.array2d(dtype=wp.mat33),
):
    b, l = wp.tid()
    p, R = wrist_frame(wrist_pos_in, wrist_rot6_in, b)
    for k in range(MAX_DEPTH):
        p = p + R * step_pos_in[l, k]
        R = R * step_rot_in[l, k]
        angle = q_in[b, step_joint_in[l, k]] * step_active_in[l, k]
        R = R * axis_angle_matrix(step_axis_in[l, k], angle)
    link_pos_out[b, l] = p
    link_rot_out[b, l] = R


@wp.kernel
def _link_points_kernel(
    link_pos_in: wp.array2d(dtype=wp.vec3),
    link_rot_in: wp.array2d(dtype=wp.mat33),
    point_link_in: wp.array(dtype=int),
    point_local_in: wp.array(dtype=wp.vec3),
    normal_local_in: wp.array(dtype=wp.vec3),
    point_out: wp.array2d(dtype=wp.vec3),
    normal_out: wp.array2d(dtype=wp.vec3),
):
    b, i = wp.tid()
    l = point_link_in[i]
    R = link_rot_in[b, l]
    point_out[b, i] = link_pos_in[b, l] + R * point_local_in[i]
    normal_out[b, i] = R * normal_local_in[i]


def forward_kinematics(wrist_pos, wrist_rot6, q, step_rot, step_pos, step_axis, step_joint, step_active,
                       link_pos_out, link_rot_out, device=None):
    """Launch FK for all (hand, link) pairs; arrays as documented on :class:`ifg_warp.HandModel`."""
    wp.launch(_fk_kernel, dim=link_pos_out.shape, device=device,
              inputs=[wrist_pos, wrist_rot6, q, step_rot, step_pos, step_axis, step_joint, step_active],
              outputs=[link_pos_out, link_rot_out])


def link_points(link_pos, link_rot, point_link, point_local, normal_local, point_out, normal_out, device=None):
    """World positions/normals of points fixed on links (contact candidates, sphere centres, ...)."""
    wp.launch(_link_points_kernel, dim=point_out.shape, device=device,
              inputs=[link_pos, link_rot, point_link, point_local, normal_local], outputs=[point_out, normal_out])
