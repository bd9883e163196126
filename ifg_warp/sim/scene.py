"""Newton scenes for grasp evaluation: the LEAP Hand URDF on a PD-driven 6-DoF wrist plus a free object.

One *trial* = one hand + one object (+ optional table). A batch of trials becomes one Newton model:

* CPU (MuJoCo C, ``SolverMuJoCo(use_mujoco_cpu=True)``): MuJoCo C simulates a single world, so the copies
  are packed into **one world** (``replicate(..., separate_worlds=False)``) on a grid ``SimCfg.backend.copy_spacing``
  apart. Copies never touch (the grid spacing is larger than hand + object + lift + shake travel, and a
  dropped object falls straight down), which ``tests/test_sim.py`` checks by comparing a trial run alone
  with the same trial run among others.
* GPU (MuJoCo Warp): one Newton world per trial (``separate_worlds=True``), all at the origin.

Both paths share this builder; only ``separate_worlds`` and the copy offsets differ.

Frames: each copy has its own "object frame" (the mesh frame, z up, gravity -z) placed at its grid offset;
the wrist D6 joint's parent transform is the grasp's palm pose in that frame, so D6 coordinates are
offsets **in the palm frame** (the evaluator rotates world-frame wrist motions into it).
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass

import numpy as np
import trimesh

HAND_NAME = "leap_hand_right"
#: ``GraspSet.hand`` values the simulator accepts: the simulated hand's config name and its built-in alias
SIM_HAND_NAMES = (HAND_NAME, "leap")


def hand_urdf_path() -> str:
    """Path of the project's LEAP Hand URDF (the file the optimiser uses)."""
    return str(importlib.resources.files("ifg_warp.assets.leap_hand") / "leap_hand_right.urdf")




def object_mass(pieces, object_cfg) -> float:
    """The simulated object's mass [kg]: ``ObjectCfg.mass`` where given, else its density times the volume of its
    convex pieces."""
    volume = float(sum(p.volume for p in pieces))
    return float(object_cfg.mass) if object_cfg.mass is not None else float(object_cfg.density) * volume


@dataclass
class Surroundings:
    """What stands around the simulated object of every trial (clutter), in the trial's object frame [m].

    Attributes:
        neighbours: per neighbour, its convex collision pieces already at its start pose in the object frame; each
            neighbour is a free body (density ``SimCfg.object.density``) whose body frame is the object frame at the
            start, so its pieces' points are its body-frame points.
        table_center: (3,) the centre of the table top [m] (its z is the top's height, which the caller also sets as
            ``SimCfg.object.table_height``). The table collides as the unbounded plane of its top: MuJoCo's plane
            contacts hold a thin convex piece still where a box's top rocks it (docs/scenes.md, *Neighbours at
            rest*); the scene generator keeps every object on the top.
        table_half: (2,) half side lengths of the top along x and y [m] (the extent of the top; the plane has
            none).
        names: the neighbours' names (reports).
    """

    neighbours: list
    table_center: tuple | None = None
    table_half: tuple | None = None
    names: list | None = None

    def corners(self) -> np.ndarray:
        """(M, 8, 3) the bounding-box corners of each neighbour's pieces (body frame): the points whose largest
        displacement measures how far a neighbour was moved (a turn moves them too)."""
        out = []
        for pieces in self.neighbours:
            v = np.concatenate([np.asarray(p.vertices, np.float64) for p in pieces])
            lo, hi = v.min(0), v.max(0)
            out.append(np.array([[(hi if (c >> a) & 1 else lo)[a] for a in range(3)] for c in range(8)]))
        return np.zeros((0, 8, 3)) if not out else np.stack(out)


@dataclass
class SceneLayout:
    """Per-copy indices into the finalized model (all arrays have one row per copy)."""

    n: int
    bodies_per_copy: int
    coords_per_copy: int
    dofs_per_copy: int
    palm_body: np.ndarray  # (n,) body index of palm_lower
    object_body: np.ndarray  # (n,) body index of the object
    wrist_coords: np.ndarray  # (n, 6) D6 coords (x, y, z offsets in the palm frame, 3 angles)
    finger_coords: np.ndarray  # (n, J) finger coords in the order of ``joint_names``
    hand_box_shapes: np.ndarray  # (S,) collision box shape indices of copy 0 (add k*shapes_per_copy)
    shapes_per_copy: int
    offsets: np.ndarray  # (n, 3) world position of each copy's object frame
    wrist_joint: np.ndarray | None = None  # (n,) joint index of each copy's D6 wrist
    neighbour_body: np.ndarray | None = None  # (n, M) body index of each copy's neighbours (Surroundings)


class HandObjectTemplate:
    """The per-trial builder (hand + object [+ table]) built once and replicated per batch."""

    def __init__(self, pieces: list[trimesh.Trimesh], cfg, joint_names: list[str],
                 surroundings: Surroundings | None = None):
        import newton
        import warp as wp

        self.cfg = cfg
        self.pieces = pieces
        b = newton.ModelBuilder()
        # contact detection distance of every shape (MuJoCo generates contacts this far apart; only touching ones
        # enter the solver): SimCfg.contact.gap
        b.rigid_gap = float(cfg.contact.gap)
        newton.solvers.SolverMuJoCo.register_custom_attributes(b)
        J = newton.ModelBuilder.JointDofConfig
        dr = cfg.drives
        lin = [J(axis=a, target_ke=dr.wrist_ke_lin, target_kd=dr.wrist_kd_lin, armature=dr.wrist_armature)
               for a in ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
        ang = [J(axis=a, target_ke=dr.wrist_ke_ang, target_kd=dr.wrist_kd_ang, armature=dr.wrist_armature)
               for a in ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
        b.default_shape_cfg.mu = cfg.contact.hand_friction
        b.add_urdf(hand_urdf_path(), xform=wp.transform_identity(), hide_visuals=True, enable_self_collisions=True, collapse_fixed_joints=True,
                   base_joint={"joint_type": newton.JointType.D6, "linear_axes": lin, "angular_axes": ang})
        hand_bodies = b.body_count
        # Hand-hand contacts off through a shared *negative* collision group (negative groups collide with
        # every other group but not with themselves). ``enable_self_collisions=False`` would instead emit
        # one MuJoCo exclude per body pair, whose conversion cost grows ~quadratically with packed copies.
        for s_ in range(b.shape_count):
            b.shape_collision_group[s_] = -1
        # ... which makes the importer's parent/child filter pairs redundant; each would become a MuJoCo
        # exclude whose conversion cost also grows with the number of packed copies.
        b.shape_collision_filter_pairs = []
        labels = [s.split("/")[-1] for s in b.joint_label]
        self.urdf_joint_names = [labels[j] for j in range(b.joint_count) if b.joint_type[j] == newton.JointType.REVOLUTE]
        missing = [n for n in joint_names if n not in labels]
        if missing or sorted(joint_names) != sorted(self.urdf_joint_names):
            raise ValueError(f"grasp joint_names {joint_names} do not match the hand URDF's revolute joints "
                             f"{self.urdf_joint_names}")
        self.lower = np.zeros(len(joint_names))
        self.upper = np.zeros(len(joint_names))
        finger_coords = []
        for k, name in enumerate(joint_names):
            j = labels.index(name)
            d = b.joint_qd_start[j]
            # Override URDF dynamics (Newton takes URDF <dynamics> literally) and set
            # realistic LEAP position servos: PD gains + 0.95 N*m effort limit (Dynamixel XC330).
            b.joint_target_ke[d] = cfg.drives.finger_ke
            b.joint_target_kd[d] = cfg.drives.finger_kd
            b.joint_target_mode[d] = int(newton.JointTargetMode.POSITION)
            b.joint_armature[d] = cfg.drives.finger_armature
            b.joint_damping[d] = cfg.drives.finger_damping
            b.joint_friction[d] = cfg.drives.finger_friction
            b.joint_effort_limit[d] = cfg.drives.finger_effort
            self.lower[k], self.upper[k] = b.joint_limit_lower[d], b.joint_limit_upper[d]
            finger_coords.append(b.joint_q_start[j])
        self.wrist_coords = np.arange(b.joint_q_start[0], b.joint_q_start[0] + 6)
        self.finger_coords = np.array(finger_coords)
        # gravity compensation of the hand links (the real arm holds the hand; the wrist PD only tracks)
        gc = b.custom_attributes.get("mujoco:gravcomp")
        if gc is not None and cfg.drives.hand_gravcomp:
            for i in range(hand_bodies):
                gc.values[i] = 1.0
        self.palm_body = [i for i in range(hand_bodies) if b.body_label[i].endswith("palm_lower")][0]
        self.hand_box_shapes = np.array([s for s in range(b.shape_count)
                                         if b.shape_body[s] < hand_bodies and int(b.shape_type[s]) == int(newton.GeoType.BOX)
                                         and (int(b.shape_flags[s]) & int(newton.ShapeFlags.COLLIDE_SHAPES))])
        # object: free body, one convex mesh shape per piece
        self.object_mass = object_mass(pieces, cfg.object)
        density = self.object_mass / float(sum(p.volume for p in pieces))
        obj = b.add_body(xform=wp.transform_identity(), label="object")
        scfg = newton.ModelBuilder.ShapeConfig(density=density, mu=cfg.contact.object_friction)
        hull_kw = {} if cfg.object.hull_max_vertices is None else {"maxhullvert": int(cfg.object.hull_max_vertices)}
        for p in pieces:
            b.add_shape_mesh(obj, mesh=newton.Mesh(np.asarray(p.vertices, np.float32),
                                                   np.asarray(p.faces, np.int32).reshape(-1), **hull_kw), cfg=scfg)
        self.object_body = obj
        self.surroundings = surroundings
        self.neighbour_bodies = []
        for k, nb_pieces in enumerate(surroundings.neighbours if surroundings is not None else []):
            nb = b.add_body(xform=wp.transform_identity(), label=f"neighbour_{k}")
            for p in nb_pieces:
                b.add_shape_mesh(nb, mesh=newton.Mesh(np.asarray(p.vertices, np.float32),
                                                      np.asarray(p.faces, np.int32).reshape(-1), **hull_kw),
                                 cfg=newton.ModelBuilder.ShapeConfig(density=cfg.object.density,
                                                                     mu=cfg.contact.object_friction))
            self.neighbour_bodies.append(nb)
        table_height = cfg.object.table_height
        table_cfg = newton.ModelBuilder.ShapeConfig(mu=cfg.contact.object_friction)
        self.table_plane, self._table_cfg = None, table_cfg
        if table_height is not None and surroundings is not None and surroundings.table_center is not None:
            # a scene's table: the plane of its top (MuJoCo's plane-convex contacts, as the scene settling's), where
            # a box's general convex contacts rock a thin piece resting on it (a knife's blade) and can throw it.
            # Added once, after the copies (:meth:`build`): an unbounded plane in every packed copy would stack
            # coincident planes under every body of the one MuJoCo C world
            self.table_plane = float(table_height)
        elif table_height is not None:
            lo, hi = np.min([p.bounds[0] for p in pieces], 0), np.max([p.bounds[1] for p in pieces], 0)
            c = 0.5 * (lo + hi)
            half = (0.35, 0.35, 0.02)
            b.add_shape_box(-1, xform=wp.transform(wp.vec3(float(c[0]), float(c[1]), table_height - half[2]),
                                                   wp.quat_identity()),
                            hx=half[0], hy=half[1], hz=half[2], cfg=table_cfg)
        for s_ in range(b.shape_count):
            self._set_shape_contact(b, s_)
        self._custom_values = self._detach_custom_values(b)
        self.builder = b
        self.joint_names = list(joint_names)

    @property
    def n_collision_pieces(self) -> int:
        """Convex collision pieces of one trial: the object's and every neighbour's (MuJoCo Warp's per-world contact
        buffer is sized by them, :func:`~ifg_warp.sim.solver.gpu_capacity`)."""
        return len(self.pieces) + self.n_neighbour_pieces

    @property
    def n_neighbour_pieces(self) -> int:
        """Convex collision pieces of the neighbours of one trial (0 without surroundings)."""
        nbs = self.surroundings.neighbours if self.surroundings is not None else []
        return sum(len(p) for p in nbs)

    def _set_shape_contact(self, b, shape: int) -> None:
        """The contact settings of ``SimCfg.contact`` (MuJoCo's solref time constant, condim) on one shape of
        builder ``b``."""
        import warp as wp

        c = self.cfg.contact
        if c.timeconst is not None and "mujoco:solref" in b.custom_attributes:
            # (time constant, damping ratio); Newton's SOLREF_MODE_RAW (1): take solref as given
            b.custom_attributes["mujoco:solref"].values[shape] = wp.vec2(float(c.timeconst), 1.0)
            b.custom_attributes["mujoco:solref_mode"].values[shape] = 1
        if c.condim is not None and "mujoco:condim" in b.custom_attributes:
            b.custom_attributes["mujoco:condim"].values[shape] = int(c.condim)

    @staticmethod
    def _detach_custom_values(b) -> dict:
        """Move the per-shape / per-body / per-joint values of the builder's custom (MuJoCo) attributes out of
        the builder: ``{key: (per-copy count, indices, values)}``, written into the finalized model by
        :meth:`build` as whole arrays, where ``ModelBuilder.replicate`` would remap every custom value of every copy
        in Python (docs/simulation.md, *Building many worlds*); attributes of other frequencies stay on the
        builder."""
        import newton

        F = newton.Model.AttributeFrequency
        counts = {F.SHAPE: b.shape_count, F.BODY: b.body_count, F.JOINT: b.joint_count,
                  F.JOINT_DOF: b.joint_dof_count, F.JOINT_COORD: b.joint_coord_count}
        out = {}
        for key, attr in b.custom_attributes.items():
            if not isinstance(attr.values, dict) or not attr.values or attr.frequency not in counts:
                continue
            if attr.references is not None or attr.reference_value_transformer is not None:
                continue  # values that are indices into other entities need the builder's remapping
            idx = np.fromiter(attr.values.keys(), dtype=np.int64, count=len(attr.values))
            out[key] = (counts[attr.frequency], idx, [attr.values[i] for i in idx])
            attr.values = {}
        return out

    def _attach_custom_values(self) -> None:
        """Undo :meth:`_detach_custom_values`: the values back on the builder, for Newton's per-copy remapping
        (the reference path of the tests and of ``ifg-warp bench scene-build``)."""
        for key, (_, idx, vals) in self._custom_values.items():
            self.builder.custom_attributes[key].values = dict(zip(idx.tolist(), vals))
        self._custom_values = {}

    def _write_custom_values(self, model, n: int) -> None:
        """The detached custom values of every copy into the model's arrays (copies are contiguous blocks)."""
        for key, (per_copy, idx, vals) in self._custom_values.items():
            ns, name = key.split(":", 1)
            arr = getattr(getattr(model, ns), name)
            a = arr.numpy()
            if a.shape[0] < n * per_copy or a.shape[0] > n * per_copy + 1:  # + the shared table plane
                raise RuntimeError(f"custom attribute {key}: {a.shape[0]} rows for {n} copies of {per_copy}")
            v = np.asarray([np.asarray(x, dtype=a.dtype) for x in vals]).reshape((len(idx),) + a.shape[1:])
            a[: n * per_copy].reshape((n, per_copy) + a.shape[1:])[:, idx] = v[None]
            arr.assign(a)

    def build(self, wrist_pos: np.ndarray, wrist_rot: np.ndarray, pregrasp_q: np.ndarray, *, separate_worlds: bool,
              device):
        """Replicate the template for n trials and finalize. Returns (model, layout)."""
        import newton
        import warp as wp

        n = len(wrist_pos)
        self._check_trials(wrist_pos, wrist_rot, pregrasp_q)
        t = self.builder
        if separate_worlds:
            offsets = np.zeros((n, 3))
        else:
            side = int(np.ceil(np.sqrt(n)))
            k = np.arange(n)
            spacing = self.cfg.backend.copy_spacing
            offsets = np.stack([(k % side) * spacing, (k // side) * spacing, np.zeros(n)], 1)
        scene = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(scene)
        # packed copies (one MuJoCo C world) sit on a grid; separate worlds all at the origin (no transforms to
        # build in Python)
        xforms = None if separate_worlds else [wp.transform(wp.vec3(*map(float, o)), wp.quat_identity()) for o in offsets]
        scene.replicate(t, n, separate_worlds=separate_worlds, xforms=xforms)
        if self.table_plane is not None:  # one plane shared by every copy (world -1), after the copies' shapes
            k = scene.add_shape_plane(plane=(0.0, 0.0, 1.0, -self.table_plane), width=0.0, length=0.0, body=-1,
                                      cfg=self._table_cfg)
            self._set_shape_contact(scene, k)
        nb, nc, nd, ns, nj = t.body_count, t.joint_coord_count, t.joint_dof_count, t.shape_count, t.joint_count
        # the trials' wrist frames and start coordinates go in after finalize, as whole arrays (:meth:`place`), not
        # through a Python loop over the builder's lists
        model = scene.finalize(device=device)
        self._write_custom_values(model, n)
        layout = SceneLayout(
            n=n, bodies_per_copy=nb, coords_per_copy=nc, dofs_per_copy=nd,
            palm_body=np.arange(n) * nb + self.palm_body, object_body=np.arange(n) * nb + self.object_body,
            wrist_coords=np.arange(n)[:, None] * nc + self.wrist_coords[None],
            finger_coords=np.arange(n)[:, None] * nc + self.finger_coords[None],
            hand_box_shapes=self.hand_box_shapes, shapes_per_copy=ns, offsets=offsets, wrist_joint=np.arange(n) * nj,
            neighbour_body=np.arange(n)[:, None] * nb + np.asarray(self.neighbour_bodies, np.int64).reshape(1, -1))
        self.place(model, layout, wrist_pos, wrist_rot, pregrasp_q)  # the D6 wrist is the first joint of each copy
        return model, layout

    @staticmethod
    def _check_trials(wrist_pos, wrist_rot, pregrasp_q):
        n = len(wrist_pos)
        if np.shape(wrist_pos) != (n, 3) or np.shape(wrist_rot) != (n, 3, 3) or len(pregrasp_q) != n:
            raise ValueError(f"wrist_pos (n,3), wrist_rot (n,3,3), pregrasp_q (n,J) expected, got "
                             f"{np.shape(wrist_pos)}, {np.shape(wrist_rot)}, {np.shape(pregrasp_q)}")

    def place(self, model, layout: SceneLayout, wrist_pos: np.ndarray, wrist_rot: np.ndarray,
              pregrasp_q: np.ndarray) -> None:
        """Put new trials into a model from :meth:`build` (same n): the wrist frames (``joint_X_p`` of the
        D6 joints) and the finger start coordinates (``joint_q``). The caller tells the solver
        (``notify_model_changed(ModelFlags.JOINT_PROPERTIES)``) and resets its states. Saves the build for every
        batch after the first."""
        from scipy.spatial.transform import Rotation

        self._check_trials(wrist_pos, wrist_rot, pregrasp_q)
        if len(wrist_pos) != layout.n:
            raise ValueError(f"place: {len(wrist_pos)} trials for a model of {layout.n}")
        X = model.joint_X_p.numpy()
        X[layout.wrist_joint, :3] = np.asarray(wrist_pos, np.float64) + layout.offsets
        X[layout.wrist_joint, 3:] = Rotation.from_matrix(np.asarray(wrist_rot, np.float64)).as_quat()
        model.joint_X_p.assign(X)
        q = model.joint_q.numpy()
        q[layout.finger_coords.reshape(-1)] = np.asarray(pregrasp_q, np.float64).reshape(-1)
        model.joint_q.assign(q)
