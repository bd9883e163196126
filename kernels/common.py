"""What the grasp-energy kernels share: the term table, the structs, the point-gradient rule.

Term table: every term kernel adds its value into ``terms_out[b, TERM_*]`` ((B, N_TERMS) float32, one row
per grasp, slots below, names in :data:`TERM_NAMES`); term weights travel as ``weights_in`` ((N_TERMS,),
same order) and the total is the weighted row sum (:mod:`ifg_warp.kernels.energy_total`). Distances and
depths are in metres, E_fc and E_align are dimensionless.

Gradients: with ``grad == 1`` a kernel adds the gradient of the *weighted* term with respect to the pose of
the link it touches into ``link_gpos_out[b, l]`` (d/dp, vec3) and ``link_grot_out[b, l]`` (d/dR, mat33);
the FK adjoint (:func:`ifg_warp.kernels.kinematics.launch_fk_adjoint`) takes them to the wrist translation,
the 6-D rotation and the joints. For a point x = p + R a on a link with dE/dx = g: dE/dp = g and
dE/dR = g a^T (:func:`add_point_grad`). Only active interactions (touching, penetrating, violating)
write, so the atomics stay uncontended.

Objects: one launch covers several objects; grasp b acts on object ``obj.grasp_obj[b]`` of the
:class:`ObjectBatch`. Object geometry (closest point c, face normal n, signed distance d, positive
outside) comes from the ``wp.Mesh`` BVH queries of :mod:`ifg_warp.kernels.sdf`, with c and n treated as
constants for the gradient (envelope theorem, as DexGraspNet does).
"""

import warp as wp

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


@wp.struct
class ObjectBatch:
    """Objects of one launch; grasp b acts on object ``grasp_obj[b]``."""

    mesh: wp.array(dtype=wp.uint64)  # (O,) wp.Mesh ids
    winding: wp.array(dtype=int)  # (O,) 1: sign by winding number (open meshes), 0: by normals
    shell: wp.array(dtype=float)  # (O,) half wall thickness of a shell mesh [m], 0 = a solid (kernels.sdf)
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
class MeshQuery:
    """Result of :func:`ifg_warp.kernels.sdf.signed_distance` / ``inside_query`` at a point x."""

    d: float  # signed distance (positive outside) [m]
    n: wp.vec3  # outward face normal at the closest point
    g: wp.vec3  # d(d)/dx: sign * (x - c) / |x - c|, the face normal on the surface
    hit: int
    face: int  # closest face (valid when hit == 1)


@wp.func
def in_box(p: wp.vec3, lo: wp.vec3, hi: wp.vec3) -> bool:
    """True when p lies in the axis-aligned box [lo, hi] (bounds included)."""
    return p[0] >= lo[0] and p[1] >= lo[1] and p[2] >= lo[2] and p[0] <= hi[0] and p[1] <= hi[1] and p[2] <= hi[2]


@wp.func
def add_point_grad(gpos: wp.array2d(dtype=wp.vec3), grot: wp.array2d(dtype=wp.mat33), b: int, l: int,
                   g: wp.vec3, a: wp.vec3):
    """Accumulate dE/dx = g of a point x = p_l + R_l a into the link's pose gradient."""
    wp.atomic_add(gpos, b, l, g)
    wp.atomic_add(grot, b, l, wp.outer(g, a))
