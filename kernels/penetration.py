"""Penetration terms of the grasp energy: hand in the object, object in the hand, hand below the table,
hand in the scene.

* E_pen = sum_j max(0, depth_box(o_j)) over object surface samples o_j and hand collision boxes
        + sum_k max(0, -d(h_k)) over hand surface samples h_k   [m];
* E_table = sum_k max(0, offset - n_table . h_k)   [m];
* E_scene = sum_k,m max(0, -d_m(h_k)) over the scene meshes m (clutter)   [m];
* per-group tables (:func:`launch_group_tables`): E_table of a plane per group of grasps (scenes batched together,
  each grasp's table in its own object's frame).

d is the signed distance to a mesh, positive outside (:func:`ifg_warp.kernels.sdf.inside_query`). Hand
samples outside the object's bounding box, or proven outside by its coarse SDF grid
(:func:`surely_outside`), skip the BVH query; object samples first go through a bounding-sphere test of
the whole hand. Both halves of E_pen also track the deepest penetration per grasp (``max_pen_out``, a
validity metric). Term table and gradient conventions: :mod:`ifg_warp.kernels.common`.
"""

import warp as wp

from .common import TERM_PEN, TERM_SCENE, TERM_TABLE, ObjectBatch, add_point_grad, in_box
from .sdf import inside_query

NEAR_QUERY = wp.constant(0.01)  # [m] first-pass BVH radius of the penetration queries


@wp.func
def surely_outside(obj: ObjectBatch, o: int, p: wp.vec3) -> bool:
    """Exact cull from the coarse SDF grid: with c the node nearest to p, sdf(p) >= sdf(c) - |p - c|
    (the SDF is 1-Lipschitz), so ``sdf(c) > |p - c|`` proves p is outside the object."""
    dims = obj.grid_dims[o]
    u = (p - obj.grid_origin[o]) / obj.grid_h[o]
    i = wp.clamp(int(wp.round(u[0])), 0, dims[0] - 1)
    j = wp.clamp(int(wp.round(u[1])), 0, dims[1] - 1)
    k = wp.clamp(int(wp.round(u[2])), 0, dims[2] - 1)
    c = obj.grid_origin[o] + obj.grid_h[o] * wp.vec3(float(i), float(j), float(k))
    v = obj.grid[obj.grid_start[o] + (i * dims[1] + j) * dims[2] + k]
    return v > wp.length(p - c)


@wp.func
def box_depth(p: wp.vec3, pl: wp.vec3, Rl: wp.mat33, bpos: wp.vec3, Rb: wp.mat33, hh: wp.vec3):
    """(depth, gamma) of point p inside a box of half extents hh at (pl + Rl bpos, Rl Rb): depth =
    min_i (h_i - |y_i|) for the box-local y (<= 0 outside), gamma = d depth / d y."""
    y = wp.transpose(Rl * Rb) * (p - (pl + Rl * bpos))
    e0 = hh[0] - wp.abs(y[0])
    e1 = hh[1] - wp.abs(y[1])
    e2 = hh[2] - wp.abs(y[2])
    depth = e0
    gamma = wp.vec3(-wp.sign(y[0]), 0.0, 0.0)
    if e1 < depth:
        depth = e1
        gamma = wp.vec3(0.0, -wp.sign(y[1]), 0.0)
    if e2 < depth:
        depth = e2
        gamma = wp.vec3(0.0, 0.0, -wp.sign(y[2]))
    return depth, gamma


@wp.kernel
def _hand_points_kernel(
    link_pos_in: wp.array2d(dtype=wp.vec3),
    link_rot_in: wp.array2d(dtype=wp.mat33),
    pt_link_in: wp.array(dtype=int),
    pt_pos_in: wp.array(dtype=wp.vec3),
    obj: ObjectBatch,
    table_normal: wp.vec3,
    table_offset: float,
    use_table: int,
    weights_in: wp.array(dtype=float),
    grad: int,
    terms_out: wp.array2d(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
    max_pen_out: wp.array(dtype=float),
):
    """Hand surface samples inside the object (E_pen, second half) and below the table (E_table); the
    deepest penetration per grasp goes to ``max_pen_out`` (atomic max, a validity metric)."""
    b, k = wp.tid()
    l = pt_link_in[k]
    a = pt_pos_in[k]
    h = link_pos_in[b, l] + link_rot_in[b, l] * a
    o = obj.grasp_obj[b]
    g = wp.vec3(0.0)
    active = int(0)
    # outside the AABB, or proven outside by the coarse grid, nothing penetrates: skip the BVH
    if in_box(h, obj.lower[o], obj.upper[o]) and not surely_outside(obj, o, h):
        q = inside_query(obj.mesh[o], obj.winding[o], obj.shell[o], h, NEAR_QUERY, obj.max_dist[o])
        if q.hit == 1 and q.d < 0.0:
            wp.atomic_add(terms_out, b, TERM_PEN, -q.d)
            wp.atomic_max(max_pen_out, b, -q.d)
            g = -weights_in[TERM_PEN] * q.g
            active = 1
    if use_table == 1:
        s = wp.dot(table_normal, h) - table_offset
        if s < 0.0:
            wp.atomic_add(terms_out, b, TERM_TABLE, -s)
            g -= weights_in[TERM_TABLE] * table_normal
            active = 1
    if grad == 1 and active == 1:
        add_point_grad(link_gpos_out, link_grot_out, b, l, g, a)


@wp.kernel
def _scene_kernel(
    link_pos_in: wp.array2d(dtype=wp.vec3),
    link_rot_in: wp.array2d(dtype=wp.mat33),
    pt_link_in: wp.array(dtype=int),
    pt_pos_in: wp.array(dtype=wp.vec3),
    scene_mesh_in: wp.array(dtype=wp.uint64),
    scene_winding_in: wp.array(dtype=int),
    scene_shell_in: wp.array(dtype=float),
    scene_max_dist_in: wp.array(dtype=float),
    scene_group_in: wp.array(dtype=int),
    scene_lower_in: wp.array(dtype=wp.vec3),
    scene_upper_in: wp.array(dtype=wp.vec3),
    grasp_group_in: wp.array(dtype=int),
    weights_in: wp.array(dtype=float),
    grad: int,
    terms_out: wp.array2d(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
    scene_pen_out: wp.array(dtype=float),
):
    """Hand surface samples inside the scene meshes (clutter) of the grasp's group; the deepest depth per grasp
    goes to ``scene_pen_out`` (atomic max). Samples outside a mesh's (padded) bounding box skip its BVH."""
    b, k, m = wp.tid()
    grp = scene_group_in[m]
    if grp >= 0 and grp != grasp_group_in[b]:
        return
    l = pt_link_in[k]
    a = pt_pos_in[k]
    h = link_pos_in[b, l] + link_rot_in[b, l] * a
    if not in_box(h, scene_lower_in[m], scene_upper_in[m]):
        return
    q = inside_query(scene_mesh_in[m], scene_winding_in[m], scene_shell_in[m], h, NEAR_QUERY, scene_max_dist_in[m])
    if q.hit == 1 and q.d < 0.0:
        wp.atomic_add(terms_out, b, TERM_SCENE, -q.d)
        wp.atomic_max(scene_pen_out, b, -q.d)
        if grad == 1:
            add_point_grad(link_gpos_out, link_grot_out, b, l, -weights_in[TERM_SCENE] * q.g, a)


@wp.kernel
def _group_tables_kernel(
    link_pos_in: wp.array2d(dtype=wp.vec3),
    link_rot_in: wp.array2d(dtype=wp.mat33),
    pt_link_in: wp.array(dtype=int),
    pt_pos_in: wp.array(dtype=wp.vec3),
    grasp_group_in: wp.array(dtype=int),
    table_normal_in: wp.array(dtype=wp.vec3),
    table_offset_in: wp.array(dtype=float),
    table_use_in: wp.array(dtype=int),
    weights_in: wp.array(dtype=float),
    grad: int,
    terms_out: wp.array2d(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
    scene_pen_out: wp.array(dtype=float),
):
    """Hand surface samples below the table plane of the grasp's group (E_table); deepest depth per grasp into
    ``scene_pen_out`` (atomic max)."""
    b, k = wp.tid()
    grp = grasp_group_in[b]
    if table_use_in[grp] == 0:
        return
    l = pt_link_in[k]
    a = pt_pos_in[k]
    h = link_pos_in[b, l] + link_rot_in[b, l] * a
    n = table_normal_in[grp]
    s = wp.dot(n, h) - table_offset_in[grp]
    if s < 0.0:
        wp.atomic_add(terms_out, b, TERM_TABLE, -s)
        wp.atomic_max(scene_pen_out, b, -s)
        if grad == 1:
            add_point_grad(link_gpos_out, link_grot_out, b, l, -weights_in[TERM_TABLE] * n, a)


@wp.kernel
def _object_in_boxes_kernel(
    link_pos_in: wp.array2d(dtype=wp.vec3),
    link_rot_in: wp.array2d(dtype=wp.mat33),
    box_link_in: wp.array(dtype=int),
    box_pos_in: wp.array(dtype=wp.vec3),
    box_rot_in: wp.array(dtype=wp.mat33),
    box_half_in: wp.array(dtype=wp.vec3),
    hand_center: wp.vec3,
    hand_radius: float,
    obj: ObjectBatch,
    weights_in: wp.array(dtype=float),
    grad: int,
    terms_out: wp.array2d(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
    max_pen_out: wp.array(dtype=float),
):
    """Object surface samples inside hand collision boxes (E_pen, first half); one thread per sample,
    looping over the boxes after a bounding-sphere test of the whole hand; deepest depth -> max_pen_out.

    Inside a box the depth is min_i (h_i - |y_i|) with y = Q^T (o - C) the box-local point; with i* the
    face closest to the point, gamma = d depth / d y = -sign(y_i*) e_i*, and for the link pose (p, R):
    d/dp = -R Rb gamma, d/dR = (o - p) (Rb gamma)^T."""
    b, j = wp.tid()
    o = obj.grasp_obj[b]
    p = obj.samples[o, j]
    root_c = link_pos_in[b, 0] + link_rot_in[b, 0] * hand_center
    if wp.length_sq(p - root_c) > hand_radius * hand_radius:
        return
    total = float(0.0)
    for k in range(box_link_in.shape[0]):
        l = box_link_in[k]
        Rl = link_rot_in[b, l]
        pl = link_pos_in[b, l]
        hh = box_half_in[k]
        if wp.length_sq(p - (pl + Rl * box_pos_in[k])) <= wp.length_sq(hh):
            depth, gamma = box_depth(p, pl, Rl, box_pos_in[k], box_rot_in[k], hh)
            if depth > 0.0:
                total += depth
                wp.atomic_max(max_pen_out, b, depth)
                if grad == 1:
                    w = weights_in[TERM_PEN]
                    rg = box_rot_in[k] * gamma
                    wp.atomic_add(link_gpos_out, b, l, -w * (Rl * rg))
                    wp.atomic_add(link_grot_out, b, l, w * wp.outer(p - pl, rg))
    if total > 0.0:
        wp.atomic_add(terms_out, b, TERM_PEN, total)


def launch_hand_points(link_pos_in, link_rot_in, pt_link_in, pt_pos_in, obj: ObjectBatch, table_normal,
                       table_offset: float, use_table: bool, weights_in, grad: bool, terms_out, link_gpos_out,
                       link_grot_out, max_pen_out, device=None):
    """Hand surface samples in the object (E_pen, second half) and below the table (E_table), one thread per
    (grasp, sample).

    Args:
        link_pos_in, link_rot_in: (B, L) link poses [m].
        pt_link_in: (K,) int link and pt_pos_in: (K,) ``wp.vec3`` link-frame position [m] of the hand samples.
        obj: the objects of the batch.
        table_normal: ``wp.vec3`` unit table normal; table_offset: n . x of the table plane [m];
            use_table: with the table term.
        weights_in: (N_TERMS,) term weights; grad: also accumulate the link pose gradients.
        terms_out: (B, N_TERMS), added into (E_pen, E_table).
        link_gpos_out, link_grot_out: (B, L) link pose gradients, added into when ``grad``.
        max_pen_out: (B,) deepest penetration [m] (atomic max; zero it first).
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_hand_points_kernel, dim=(link_pos_in.shape[0], pt_link_in.shape[0]), device=device,
              inputs=[link_pos_in, link_rot_in, pt_link_in, pt_pos_in, obj, table_normal, float(table_offset),
                      int(use_table), weights_in, int(grad)],
              outputs=[terms_out, link_gpos_out, link_grot_out, max_pen_out])


def launch_scene(link_pos_in, link_rot_in, pt_link_in, pt_pos_in, scene_mesh_in, scene_winding_in, scene_shell_in,
                 scene_max_dist_in, scene_group_in, scene_lower_in, scene_upper_in, grasp_group_in, weights_in,
                 grad: bool, terms_out, link_gpos_out, link_grot_out, scene_pen_out, device=None):
    """Hand surface samples in the scene meshes (E_scene), one thread per (grasp, sample, mesh).

    Args:
        link_pos_in, link_rot_in: (B, L) link poses [m]; pt_link_in, pt_pos_in: (K,) hand samples as
            :func:`launch_hand_points`.
        scene_mesh_in: (M,) ``wp.uint64`` mesh ids; scene_winding_in: (M,) int 1 to sign by winding number;
            scene_shell_in: (M,) float half wall thickness of shell meshes [m] (0: solids);
            scene_max_dist_in: (M,) inside-query radius [m].
        scene_group_in: (M,) int group of each mesh: it acts on the grasps b with ``grasp_group_in[b]`` equal to
            it (-1: on every grasp); grasp_group_in: (B,) int group of every grasp.
        scene_lower_in, scene_upper_in: (M,) ``wp.vec3`` a box [m] holding each mesh and every point its inside
            query can call inside (the bounding box grown by the shell half thickness); samples outside skip it.
        weights_in: (N_TERMS,) term weights; grad: also accumulate the link pose gradients.
        terms_out: (B, N_TERMS), added into (E_scene).
        link_gpos_out, link_grot_out: (B, L) link pose gradients, added into when ``grad``.
        scene_pen_out: (B,) deepest hand depth in a scene mesh [m] (atomic max; zero it first).
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_scene_kernel, dim=(link_pos_in.shape[0], pt_link_in.shape[0], scene_mesh_in.shape[0]), device=device,
              inputs=[link_pos_in, link_rot_in, pt_link_in, pt_pos_in, scene_mesh_in, scene_winding_in,
                      scene_shell_in, scene_max_dist_in, scene_group_in, scene_lower_in, scene_upper_in,
                      grasp_group_in, weights_in, int(grad)],
              outputs=[terms_out, link_gpos_out, link_grot_out, scene_pen_out])


def launch_group_tables(link_pos_in, link_rot_in, pt_link_in, pt_pos_in, grasp_group_in, table_normal_in,
                        table_offset_in, table_use_in, weights_in, grad: bool, terms_out, link_gpos_out, link_grot_out,
                        scene_pen_out, device=None):
    """Hand surface samples below a table plane per group of grasps (E_table = sum_k max(0, offset - n . h_k)),
    one thread per (grasp, sample): the table of a scene in the frame of the object that group grasps.

    Args:
        link_pos_in, link_rot_in: (B, L) link poses [m]; pt_link_in, pt_pos_in: (K,) hand samples as
            :func:`launch_hand_points`.
        grasp_group_in: (B,) int group of every grasp, indexing the (G,) tables.
        table_normal_in: (G,) ``wp.vec3`` unit normals (towards the free side); table_offset_in: (G,) n . x of
            each plane [m]; table_use_in: (G,) int 0 = that group has no table.
        weights_in: (N_TERMS,) term weights; grad: also accumulate the link pose gradients.
        terms_out: (B, N_TERMS), added into (E_table).
        link_gpos_out, link_grot_out: (B, L) link pose gradients, added into when ``grad``.
        scene_pen_out: (B,) deepest depth below the plane [m] (atomic max).
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_group_tables_kernel, dim=(link_pos_in.shape[0], pt_link_in.shape[0]), device=device,
              inputs=[link_pos_in, link_rot_in, pt_link_in, pt_pos_in, grasp_group_in, table_normal_in,
                      table_offset_in, table_use_in, weights_in, int(grad)],
              outputs=[terms_out, link_gpos_out, link_grot_out, scene_pen_out])


def launch_object_in_boxes(link_pos_in, link_rot_in, box_link_in, box_pos_in, box_rot_in, box_half_in, hand_center,
                           hand_radius: float, obj: ObjectBatch, weights_in, grad: bool, terms_out, link_gpos_out,
                           link_grot_out, max_pen_out, device=None):
    """Object surface samples in the hand collision boxes (E_pen, first half), one thread per (grasp, sample).

    Args:
        link_pos_in, link_rot_in: (B, L) link poses [m].
        box_link_in: (S,) int link, box_pos_in: (S,) ``wp.vec3`` centre [m], box_rot_in: (S,) ``wp.mat33``
            rotation, box_half_in: (S,) ``wp.vec3`` half extents [m] of the boxes (link frame).
        hand_center: ``wp.vec3`` centre [m] (root frame) and hand_radius: radius [m] of a sphere holding the
            hand over its joint range (culls the samples).
        obj: the objects of the batch (their ``samples``: (O, N_o)).
        weights_in: (N_TERMS,) term weights; grad: also accumulate the link pose gradients.
        terms_out: (B, N_TERMS), added into (E_pen).
        link_gpos_out, link_grot_out: (B, L) link pose gradients, added into when ``grad``.
        max_pen_out: (B,) deepest penetration [m] (atomic max).
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_object_in_boxes_kernel, dim=(link_pos_in.shape[0], obj.samples.shape[1]), device=device,
              inputs=[link_pos_in, link_rot_in, box_link_in, box_pos_in, box_rot_in, box_half_in, hand_center,
                      float(hand_radius), obj, weights_in, int(grad)],
              outputs=[terms_out, link_gpos_out, link_grot_out, max_pen_out])
