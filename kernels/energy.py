"""Grasp energy terms with hand-written gradients, batched over grasps and objects.

One thread per elementary interaction (contact, hand sample, object sample x box, sphere pair, joint).
Each thread adds its term value into ``terms_out[b, TERM]`` and, when ``grad == 1``, the gradient of the
*weighted* term with respect to the pose of the link it touches into ``link_gpos_out[b, l]`` (d/dp, vec3)
and ``link_grot_out[b, l]`` (d/dR, mat33). Only active interactions (touching, penetrating, violating)
write, so the atomics stay uncontended; the link gradients then go through the adjoint of the FK kernel
(:func:`fk_backward`) to wrist translation, 6-D rotation and joints. For a point x = p + R a on a link
with dE/dx = g: dE/dp = g and dE/dR = g a^T.

Terms (object signed distance d positive outside; closest point c and face normal n from the object's
``wp.Mesh`` BVH, treated as constants by the envelope theorem, as DexGraspNet does):

* E_fc  = |sum_i w_i n_i|^2 + |sum_i w_i (x_i - c) x n_i / s|^2   (c centre of mass, s object size), with
  per-contact force magnitudes w_i >= w_min, sum_i w_i = n, chosen per grasp to minimise the residual
  (pairwise Frank-Wolfe; constant for the gradient, envelope theorem). w_min = 1 is DexGraspNet's equal
  unit forces; w_min < 1 lets a power grasp press harder with some contacts than with others;
* E_dis = sum_i |d(x_i)|;   E_align = sum_i (1 + n_hand_i . n_i) / 2   (0 when the hand faces the object);
* E_region = sum_i dist(x_i, region surface)   (unsigned, to the sub-mesh of ``region_faces``);
* E_pen = sum_j max(0, -sdf_box(o_j)) over object samples o_j and hand boxes
        + sum_k max(0, -d(h_k)) over hand surface samples h_k;
* E_spen = sum_pairs max(0, r_i + r_k - |c_i - c_k|);  E_joints = sum_j max(0, q - hi) + max(0, lo - q);
* E_table = sum_k max(0, offset - n_table . h_k);  E_scene = sum_k,m max(0, -d_m(h_k)).
"""

import warp as wp

from .fk import _fk_kernel

TERM_FC = wp.constant(0)
TERM_DIS = wp.constant(1)
TERM_PEN = wp.constant(2)
TERM_SPEN = wp.constant(3)
TERM_JOINTS = wp.constant(4)
TERM_TABLE = wp.constant(5)
TERM_SCENE = wp.constant(6)
TERM_REGION = wp.constant(7)
TERM_ALIGN = wp.constant(8)
N_TERMS = 9
TERM_NAMES = ("fc", "dis", "pen", "spen", "joints", "table", "scene", "region", "align")
NEAR_QUERY = wp.constant(0.01)  # [m] first-pass BVH radius of the penetration queries


@wp.struct
class ObjectBatch:
    """Objects of one launch; grasp b acts on object ``grasp_obj[b]``."""

    mesh: wp.array(dtype=wp.uint64)  # (O,) wp.Mesh ids
    winding: wp.array(dtype=int)  # (O,) 1: sign by winding number (open meshes), 0: by normals
    com: wp.array(dtype=wp.vec3)  # (O,) centre of mass [m]
    inv_size: wp.array(dtype=float)  # (O,) 1 / characteristic size [1/m]
    max_dist: wp.array(dtype=float)  # (O,) BVH query radius for inside tests [m]
    lower: wp.array(dtype=wp.vec3)  # (O,) AABB of the mesh [m]
    upper: wp.array(dtype=wp.vec3)
    region_mesh: wp.array(dtype=wp.uint64)  # (O,) region sub-mesh id, 0 = none
    region_face: wp.array(dtype=wp.uint8)  # 1 where a face of the object lies in its region, all objects concatenated
    face_start: wp.array(dtype=int)  # (O,) first face of each object in ``region_face``
    samples: wp.array2d(dtype=wp.vec3)  # (O, N_o) surface samples [m]
    grid: wp.array(dtype=float)  # coarse SDF node values of all objects, concatenated [m]
    grid_start: wp.array(dtype=int)  # (O,) first node of each object in ``grid``
    grid_dims: wp.array(dtype=wp.vec3i)  # (O,) node counts (x fastest last: index = (i*ny + j)*nz + k)
    grid_origin: wp.array(dtype=wp.vec3)  # (O,) position of node (0, 0, 0) [m]
    grid_h: wp.array(dtype=float)  # (O,) node spacing [m]
    grasp_obj: wp.array(dtype=int)  # (B,)


@wp.struct
class Query:
    d: float  # signed distance (positive outside)
    n: wp.vec3  # outward face normal at the closest point
    g: wp.vec3  # d(d)/dx: sign * (x - c) / |x - c|, the face normal on the surface
    hit: int
    face: int  # closest face (valid when hit == 1)


@wp.func
def signed_distance(mesh: wp.uint64, winding: int, p: wp.vec3, max_dist: float) -> Query:
    out = Query()
    out.d = max_dist
    out.n = wp.vec3(0.0, 0.0, 1.0)
    out.g = wp.vec3(0.0, 0.0, 0.0)
    out.hit = 0
    found = bool(False)
    face = int(0)
    u = float(0.0)
    v = float(0.0)
    sign = float(1.0)
    if winding == 1:
        q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
        found = q.result
        face = q.face
        u = q.u
        v = q.v
        sign = q.sign
    else:
        q = wp.mesh_query_point_sign_normal(mesh, p, max_dist)
        found = q.result
        face = q.face
        u = q.u
        v = q.v
        sign = q.sign
    if found:
        c = wp.mesh_eval_position(mesh, face, u, v)
        n = wp.mesh_eval_face_normal(mesh, face)
        r = wp.length(p - c)
        out.n = n
        out.hit = 1
        out.face = face
        if r > 1.0e-9:
            out.d = sign * r
            out.g = (p - c) * (sign / r)
        else:
            out.d = 0.0
            out.g = n
    return out


@wp.func
def inside_query(mesh: wp.uint64, winding: int, p: wp.vec3, near: float, far: float) -> Query:
    """Signed distance for penetration tests: a query with the small radius ``near`` settles the common
    cases (outside, or within ``near`` of the surface). Farther points matter only when inside: for
    closed meshes one ray's crossing parity decides that cheaply and only inside points pay for the
    query with radius ``far`` (open meshes, signed by winding number, always do)."""
    q = signed_distance(mesh, winding, p, near)
    if q.hit == 0:
        inside = int(1)
        if winding == 0:
            inside = wp.mesh_query_ray_count_intersections(mesh, p, wp.vec3(0.26726124, 0.53452248, 0.80178373), -1) % 2
        if inside == 1:
            q = signed_distance(mesh, winding, p, far)
    return q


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
def in_box(p: wp.vec3, lo: wp.vec3, hi: wp.vec3) -> bool:
    return p[0] >= lo[0] and p[1] >= lo[1] and p[2] >= lo[2] and p[0] <= hi[0] and p[1] <= hi[1] and p[2] <= hi[2]


@wp.func
def add_point_grad(gpos: wp.array2d(dtype=wp.vec3), grot: wp.array2d(dtype=wp.mat33), b: int, l: int,
                   g: wp.vec3, a: wp.vec3):
    """Accumulate dE/dx = g of a point x = p_l + R_l a into the link's pose gradient."""
    wp.atomic_add(gpos, b, l, g)
    wp.atomic_add(grot, b, l, wp.outer(g, a))


# --------------------------------------------------------------------------- contacts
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
    q = signed_distance(obj.mesh[o], obj.winding[o], x, max_query)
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
                if r > 1.0e-9:
                    g += weights_in[TERM_REGION] * (x - cr) / r
        wp.atomic_add(terms_out, b, TERM_REGION, dr)
    if grad == 1:
        add_point_grad(link_gpos_out, link_grot_out, b, l, g, a)
        # alignment: d/dR of 0.5 (R m) . n = 0.5 n m^T
        wp.atomic_add(link_grot_out, b, l, (0.5 * weights_in[TERM_ALIGN]) * wp.outer(n, m))


@wp.kernel
def _fc_weights_kernel(
    force_in: wp.array2d(dtype=wp.vec3),
    torque_in: wp.array2d(dtype=wp.vec3),
    w_min: float,
    iters: int,
    w_out: wp.array2d(dtype=float),
):
    """Force magnitudes w = w_min + s * lam (lam on the simplex, s = n (1 - w_min)) minimising
    |sum w_i n_i|^2 + |sum w_i tau_i|^2, by pairwise Frank-Wolfe with exact line search."""
    b = wp.tid()
    n = force_in.shape[1]
    s = float(n) * (1.0 - w_min)
    f0 = wp.vec3(0.0)
    t0 = wp.vec3(0.0)
    for i in range(n):
        f0 += force_in[b, i]
        t0 += torque_in[b, i]
        w_out[b, i] = 1.0 / float(n)
    uf = f0 / float(n)
    ut = t0 / float(n)
    r0f = w_min * f0
    r0t = w_min * t0
    if s > 0.0:
        # pairwise Frank-Wolfe: move weight from the worst used contact to the best one (linear convergence)
        for k in range(iters):
            pf = r0f + s * uf
            pt = r0t + s * ut
            best = float(1.0e30)
            worst = float(-1.0e30)
            j = int(0)
            m = int(-1)
            for i in range(n):
                g = wp.dot(force_in[b, i], pf) + wp.dot(torque_in[b, i], pt)
                if g < best:
                    best = g
                    j = i
                if w_out[b, i] > 0.0 and g > worst:
                    worst = g
                    m = i
            if m >= 0 and m != j:
                df = s * (force_in[b, j] - force_in[b, m])
                dt = s * (torque_in[b, j] - torque_in[b, m])
                den = wp.dot(df, df) + wp.dot(dt, dt)
                gamma = float(0.0)
                if den > 1.0e-20:
                    gamma = wp.clamp(-(wp.dot(pf, df) + wp.dot(pt, dt)) / den, 0.0, w_out[b, m])
                uf = uf + gamma * (force_in[b, j] - force_in[b, m])
                ut = ut + gamma * (torque_in[b, j] - torque_in[b, m])
                w_out[b, j] = w_out[b, j] + gamma
                w_out[b, m] = w_out[b, m] - gamma
    for i in range(n):
        w_out[b, i] = w_min + s * w_out[b, i]


@wp.kernel
def _fc_kernel(
    force_in: wp.array2d(dtype=wp.vec3),
    torque_in: wp.array2d(dtype=wp.vec3),
    w_in: wp.array2d(dtype=float),
    wrench_out: wp.array2d(dtype=wp.vec3),
    terms_out: wp.array2d(dtype=float),
):
    """Net wrench of the weighted contact forces and E_fc (one thread per grasp, n is small)."""
    b = wp.tid()
    f = wp.vec3(0.0)
    t = wp.vec3(0.0)
    for i in range(force_in.shape[1]):
        f += w_in[b, i] * force_in[b, i]
        t += w_in[b, i] * torque_in[b, i]
    wrench_out[b, 0] = f
    wrench_out[b, 1] = t
    terms_out[b, TERM_FC] = wp.dot(f, f) + wp.dot(t, t)


@wp.kernel
def _fc_grad_kernel(
    contact_idx_in: wp.array2d(dtype=int),
    cand_link_in: wp.array(dtype=int),
    cand_pos_in: wp.array(dtype=wp.vec3),
    obj_normal_in: wp.array2d(dtype=wp.vec3),
    w_in: wp.array2d(dtype=float),
    wrench_in: wp.array2d(dtype=wp.vec3),
    obj: ObjectBatch,
    weights_in: wp.array(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
):
    """d E_fc / d x_i = 2 w_i / s * (n_i x T) (T the net normalised torque; n_i constant)."""
    b, i = wp.tid()
    c = contact_idx_in[b, i]
    o = obj.grasp_obj[b]
    g = (2.0 * weights_in[TERM_FC] * w_in[b, i] * obj.inv_size[o]) * wp.cross(obj_normal_in[b, i], wrench_in[b, 1])
    add_point_grad(link_gpos_out, link_grot_out, b, cand_link_in[c], g, cand_pos_in[c])


# --------------------------------------------------------------------------- penetration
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
        q = inside_query(obj.mesh[o], obj.winding[o], h, NEAR_QUERY, obj.max_dist[o])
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
    scene_max_dist_in: wp.array(dtype=float),
    weights_in: wp.array(dtype=float),
    grad: int,
    terms_out: wp.array2d(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
):
    """Hand surface samples inside other scene meshes (clutter)."""
    b, k, m = wp.tid()
    l = pt_link_in[k]
    a = pt_pos_in[k]
    h = link_pos_in[b, l] + link_rot_in[b, l] * a
    q = inside_query(scene_mesh_in[m], scene_winding_in[m], h, NEAR_QUERY, scene_max_dist_in[m])
    if q.hit == 1 and q.d < 0.0:
        wp.atomic_add(terms_out, b, TERM_SCENE, -q.d)
        if grad == 1:
            add_point_grad(link_gpos_out, link_grot_out, b, l, -weights_in[TERM_SCENE] * q.g, a)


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


@wp.kernel
def _self_penetration_kernel(
    link_pos_in: wp.array2d(dtype=wp.vec3),
    link_rot_in: wp.array2d(dtype=wp.mat33),
    sph_link_in: wp.array(dtype=int),
    sph_pos_in: wp.array(dtype=wp.vec3),
    sph_radius_in: wp.array(dtype=float),
    pairs_in: wp.array2d(dtype=int),
    weights_in: wp.array(dtype=float),
    grad: int,
    terms_out: wp.array2d(dtype=float),
    link_gpos_out: wp.array2d(dtype=wp.vec3),
    link_grot_out: wp.array2d(dtype=wp.mat33),
):
    b, p = wp.tid()
    i = pairs_in[p, 0]
    k = pairs_in[p, 1]
    li = sph_link_in[i]
    lk = sph_link_in[k]
    ai = sph_pos_in[i]
    ak = sph_pos_in[k]
    ci = link_pos_in[b, li] + link_rot_in[b, li] * ai
    ck = link_pos_in[b, lk] + link_rot_in[b, lk] * ak
    r = sph_radius_in[i] + sph_radius_in[k]
    diff = ci - ck
    d2 = wp.dot(diff, diff)
    if d2 < r * r:
        dist = wp.sqrt(d2)
        wp.atomic_add(terms_out, b, TERM_SPEN, r - dist)
        if grad == 1 and dist > 1.0e-9:
            u = diff * (weights_in[TERM_SPEN] / dist)
            add_point_grad(link_gpos_out, link_grot_out, b, li, -u, ai)
            add_point_grad(link_gpos_out, link_grot_out, b, lk, u, ak)


@wp.kernel
def _joint_limits_kernel(
    q_in: wp.array2d(dtype=float),
    lower_in: wp.array(dtype=float),
    upper_in: wp.array(dtype=float),
    weights_in: wp.array(dtype=float),
    terms_out: wp.array2d(dtype=float),
    q_grad_out: wp.array2d(dtype=float),
):
    b, j = wp.tid()
    q = q_in[b, j]
    hi = q - upper_in[j]
    lo = lower_in[j] - q
    g = float(0.0)
    if hi > 0.0:
        wp.atomic_add(terms_out, b, TERM_JOINTS, hi)
        g = weights_in[TERM_JOINTS]
    if lo > 0.0:
        wp.atomic_add(terms_out, b, TERM_JOINTS, lo)
        g = -weights_in[TERM_JOINTS]
    q_grad_out[b, j] = g


@wp.kernel
def _zero_contact_terms_kernel(terms_out: wp.array2d(dtype=float)):
    """Clear the terms that depend on the contact selection (E_fc, E_dis, E_region, E_align)."""
    b = wp.tid()
    terms_out[b, TERM_FC] = 0.0
    terms_out[b, TERM_DIS] = 0.0
    terms_out[b, TERM_REGION] = 0.0
    terms_out[b, TERM_ALIGN] = 0.0


@wp.kernel
def _total_kernel(terms_in: wp.array2d(dtype=float), weights_in: wp.array(dtype=float), energy_out: wp.array(dtype=float)):
    b = wp.tid()
    e = float(0.0)
    for t in range(N_TERMS):
        e += weights_in[t] * terms_in[b, t]
    energy_out[b] = e


@wp.kernel
def _nan_guard_kernel(energy_in: wp.array(dtype=float), grad_out: wp.array2d(dtype=float)):
    """Zero the gradient of grasps whose energy is not finite (never let NaN into the optimiser)."""
    b, p = wp.tid()
    if not wp.isfinite(energy_in[b]) or not wp.isfinite(grad_out[b, p]):
        grad_out[b, p] = 0.0


def fk_backward(wrist_pos, wrist_rot6, q, step_rot, step_pos, step_axis, step_joint, step_active, link_pos, link_rot,
                link_gpos, link_grot, wrist_pos_grad, wrist_rot6_grad, q_grad, device=None):
    """Adjoint of the FK kernel: link pose gradients -> wrist translation, 6-D rotation and joint gradients
    (accumulated into the *_grad arrays)."""
    wp.launch(_fk_kernel, dim=link_pos.shape, device=device,
              inputs=[wrist_pos, wrist_rot6, q, step_rot, step_pos, step_axis, step_joint, step_active],
              outputs=[link_pos, link_rot],
              adj_inputs=[wrist_pos_grad, wrist_rot6_grad, q_grad, None, None, None, None, None],
              adj_outputs=[link_gpos, link_grot], adjoint=True, record_tape=False)
