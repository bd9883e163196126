"""The grasp energy E = E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joints E_joints (+ table,
scene, region, alignment), evaluated by the Warp kernels in :mod:`ifg_warp.kernels.energy`.

:class:`GraspEnergy` owns every device buffer for a fixed batch (B grasps over one or several objects),
so an optimisation loop allocates nothing and launches the same kernels with the same shapes each
step (CUDA-graph capturable). Gradients are hand-written in the term kernels (only active interactions
write, which avoids the atomic contention of generated adjoints: 10-50x faster backward on an H100) and
go to the wrist/joints through the adjoint of the FK kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from . import _wp
from .hand import HandModel, load_hand

TERM_NAMES = ("fc", "dis", "pen", "spen", "joints", "table", "scene", "region", "align")


@dataclass
class EnergyCfg:
    """Weights and sampling of the grasp energy (defaults: IFG power grasps on the LEAP Hand).

    Attributes:
        w_fc: force-closure residual weight (dimensionless; torque normalised by object size).
        w_dis: contact distance weight [1/m].
        w_pen: penetration weight [1/m] (object samples in hand boxes + hand samples in the object).
        w_spen: self-penetration weight [1/m] (sphere pairs of non-adjacent links); 50 (DexGraspNet: 10)
            removed the 8-14 % of grasps that failed the self-penetration threshold (CPU, B=64, 4 objects).
        w_joints: joint-limit violation weight [1/rad].
        w_table: hand-below-table weight [1/m] (used only when ``table`` is set).
        w_scene: hand-inside-scene-mesh weight [1/m] (clutter; used only with scene meshes).
        w_region: attraction of contacts to the useful region's surface [1/m] (IFG seeding keeps grasps
            on the region; this term holds them there when region_faces are given).
        w_align: hand contact normal vs object normal alignment (dimensionless, 0 = facing).
        fc_min_force: lower bound w_min of the per-contact force magnitudes in E_fc (mean magnitude 1);
            1.0 = DexGraspNet's equal unit forces, smaller lets contacts share the load unevenly.
        fc_iters: Frank-Wolfe iterations for the force magnitudes.
        contact_set: "power" (inner surfaces of all phalanges and the palm, IFG) or "precision" (pads).
        contacts_per_group: minimum number of contacts drawn from each finger group ("palm" allowed);
            None = no quotas (DexGraspNet).
        n_extra_contacts: contacts drawn from all groups on top of the quotas.
        extra_contact_groups: groups the ``n_extra_contacts`` free contacts draw from (None = every group).
        small_part_extent: [m] an object whose region (region_faces given) has an oriented bounding box with its
            longest side below this is optimised with :meth:`small_part_scheme` of this cfg (``optimize`` /
            ``optimize_batch`` split mixed batches; ``GraspSet.meta["contact_scheme"]`` says which); 0 = never.
            Default 0.115 = the LEAP finger row's outer span (2 x 45.4 mm finger pitch + a 24 mm pad): a shorter
            part cannot take a contact from each of index, middle and ring side by side, so per-finger quotas put
            contacts off the part (CPU, B=64: mug handle 37 %, drill grip 34 %, bottle neck 36 %, spoon 77 % of
            valid grasps' contacts on the part with quotas; 91 / 97 / 89 / 100 % with the scheme and its 5/3 steps). Triggers on the
            built-in mug handle (72 mm), bottle neck (37), spray-bottle neck (88), drill grip (93), screwdriver (106),
            knife (110) and spoon handle (111); the pan (204) and hammer (271) handles keep the quotas.
        small_part_palm_extent: [m] regions of the small-part scheme at least this long keep the palm's candidates in
            its free contacts; on shorter ones the palm's face meets the body next to the part (0.10 m, about the
            palm's length). CPU, B=64, 48 raw grasps simulated: with the palm the screwdriver, knife and spoon grasps
            hold as often as with quotas (Lift 96 / 71 / 69 % vs 85 / 58 / 69 % without the palm), 99-100 % on the
            part; on the mug handle and bottle neck the palm cost valid grasps (16 / 47 % vs 31 / 75 %) and the mug's
            contact distance (5.3 mm median).
        n_object_samples: object surface samples (farthest-point) for the penetration term. 2048 with
            ``hand_sample_spacing`` 0.01 (was 1024 / 0.015) cut the dense-check median penetration on the pan
            handle 2.8 -> 1.7 mm and on the mug handle 3.1 -> 2.3 mm (CPU, B=64) for ~20 % more time per step.
        region_sample_fraction: share of those samples placed on the region's faces when a region is given
            (off by default so the published benchmarks hold; 0.5 raised the hammer's valid share 59 -> 78 %
            in one CPU run, B=32).
        object_sample_method: "fps" (farthest-point, even coverage; the optimiser) or "uniform" (area-uniform
            random points, cheap for the many samples of the final penetration check).
        hand_sample_spacing: grid spacing of hand-surface samples on the collision boxes [m].
        table: (normal (3,), offset) plane in the object frame, hand must stay on the +normal side; None = off.
        max_contact_query: BVH query radius for contact distances [m] (larger inits are clamped to it).
    """

    w_fc: float = 1.0
    w_dis: float = 100.0
    w_pen: float = 100.0
    w_spen: float = 50.0
    w_joints: float = 1.0
    w_table: float = 100.0
    w_scene: float = 100.0
    w_region: float = 30.0
    w_align: float = 1.0
    fc_min_force: float = 0.5
    fc_iters: int = 24
    contact_set: str = "power"
    contacts_per_group: dict | None = field(default_factory=lambda: {"index": 1, "middle": 1, "ring": 1, "thumb": 1})
    n_extra_contacts: int = 2
    extra_contact_groups: tuple | None = None
    small_part_extent: float = 0.115
    small_part_palm_extent: float = 0.10
    n_object_samples: int = 2048
    region_sample_fraction: float = 0.0
    object_sample_method: str = "fps"
    hand_sample_spacing: float = 0.01
    table: tuple | None = None
    max_contact_query: float = 1.0

    @classmethod
    def dexgraspnet(cls) -> "EnergyCfg":
        """DexGraspNet-compatible preset (E_fc + 100 E_dis + 100 E_pen + 10 E_spen + E_joints, 4 contacts
        anywhere on the power set, no region/alignment terms, no small-part scheme) for like-for-like speed
        comparisons."""
        return cls(w_fc=1.0, w_dis=100.0, w_pen=100.0, w_spen=10.0, w_joints=1.0, w_region=0.0, w_align=0.0,
                   fc_min_force=1.0, contacts_per_group=None, n_extra_contacts=4, small_part_extent=0.0)

    def small_part_scheme(self, extent: float | None = None) -> "EnergyCfg":
        """This cfg with the contact scheme for regions shorter than the finger row (``small_part_extent``), for a
        region ``extent`` [m] long (None = shortest): a thumb quota and 5 free contacts on the fingers and thumb
        (and the palm where ``extent >= small_part_palm_extent``; on a shorter part the palm lands on the body
        next to it), contacts attracted to the region's surface only (the E_dis weight moved into E_region:
        w_dis 0, w_region 220), 3x the force-closure weight (which restored the valid share the other changes
        cost: drill 62 -> 81 %, bottle 61 -> 75 %) and 1.5x the penetration weight (mug handle median penetration
        1.72 -> 1.36 mm at B=64, 2.12 -> 1.52 mm at B=32, at the same valid share; 2x cost valid grasps: bottle 75 ->
        62 %). Measured against the session-9 opt-in preset it replaces (thumb quota, 5 free contacts anywhere,
        w_region 120): mug 77 -> 86 %, bottle 67 -> 84 % of valid grasps' contacts on the part (CPU, B=64, 300 steps;
        docs/benchmarks.md; ``OptimizeCfg.small_part_iters_scale`` then gives these objects 5/3 the steps)."""
        import dataclasses

        palm = extent is not None and extent >= self.small_part_palm_extent
        groups = ("index", "middle", "ring", "thumb") + (("palm",) if palm else ())
        return dataclasses.replace(self, contacts_per_group={"thumb": 1}, n_extra_contacts=5,
                                   extra_contact_groups=groups, w_dis=0.0,
                                   w_region=220.0, w_fc=3.0 * self.w_fc, w_pen=1.5 * self.w_pen, small_part_extent=0.0)

    def weights(self) -> np.ndarray:
        return np.array([self.w_fc, self.w_dis, self.w_pen, self.w_spen, self.w_joints, self.w_table, self.w_scene,
                         self.w_region, self.w_align], dtype=np.float32)

    def validate(self) -> None:
        for name in ("w_fc", "w_dis", "w_pen", "w_spen", "w_joints", "w_table", "w_scene", "w_region", "w_align"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"EnergyCfg.{name} must be a finite non-negative weight, got {v}")
        if not (0.0 <= self.fc_min_force <= 1.0):
            raise ValueError(f"EnergyCfg.fc_min_force must be in [0, 1], got {self.fc_min_force}")
        if self.object_sample_method not in ("fps", "uniform"):
            raise ValueError(f"EnergyCfg.object_sample_method must be 'fps' or 'uniform', got {self.object_sample_method!r}")
        for name in ("small_part_extent", "small_part_palm_extent"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"EnergyCfg.{name} must be a finite length >= 0, got {v}")
        if self.n_object_samples < 1 or self.hand_sample_spacing <= 0:
            raise ValueError("EnergyCfg.n_object_samples must be >= 1 and hand_sample_spacing > 0")


@dataclass
class ContactPools:
    """Per-slot candidate pools: slot s draws from ``pool[start[s] : start[s] + count[s]]``."""

    start: np.ndarray
    count: np.ndarray
    pool: np.ndarray

    @property
    def n(self) -> int:
        return len(self.start)


def contact_pools(hand: HandModel, cfg: EnergyCfg) -> ContactPools:
    cset = hand.contacts[cfg.contact_set] if cfg.contact_set in hand.contacts else None
    if cset is None:
        raise ValueError(f"unknown contact_set {cfg.contact_set!r}; hand has {sorted(hand.contacts)}")
    starts, counts, pool = [], [], []

    def candidates(groups, field, k):  # the contact candidates of hand groups named by cfg.<field>
        bad = [g for g in groups if g not in hand.group_names]
        if bad:
            raise ValueError(f"{field} names {bad}, not groups of {hand.name}: {hand.group_names}")
        idx = np.where(np.isin(cset.group, [hand.group_names.index(g) for g in groups]))[0]
        if len(idx) == 0 and k > 0:
            raise ValueError(f"{field} {list(groups)} has no {cfg.contact_set} contact candidates")
        return idx

    for g, k in (cfg.contacts_per_group or {}).items():
        idx = candidates([g], "contacts_per_group", k)
        for _ in range(int(k)):
            starts.append(len(pool)); counts.append(len(idx)); pool += list(idx)
    allidx = np.arange(len(cset)) if cfg.extra_contact_groups is None else candidates(
        cfg.extra_contact_groups, "extra_contact_groups", cfg.n_extra_contacts)
    for _ in range(int(cfg.n_extra_contacts)):
        starts.append(len(pool)); counts.append(len(allidx)); pool += list(allidx)
    if not starts:
        raise ValueError("the energy needs at least one contact (contacts_per_group / n_extra_contacts)")
    return ContactPools(np.array(starts, np.int32), np.array(counts, np.int32), np.array(pool, np.int32))


class ObjectSet:
    """Device data for the objects of one batch (mesh BVHs, samples, region sub-meshes)."""

    def __init__(self, objects: list, region_faces: list, cfg: EnergyCfg, device, seed: int = 0):
        from .kernels import energy as ke

        self.objects = objects
        self.device = device
        self.region_faces = region_faces
        n = cfg.n_object_samples
        samples = np.stack([self._samples(o, rf, n, cfg.region_sample_fraction, seed, cfg.object_sample_method)
                            for o, rf in zip(objects, region_faces)]).astype(np.float32)
        self._region_meshes = []
        ids = []
        for o, rf in zip(objects, region_faces):
            if rf is None or len(rf) == len(o.trimesh.faces):
                ids.append(0)
                self._region_meshes.append(None)
                continue
            sub = o.trimesh.submesh([np.asarray(rf)], append=True, repair=False)
            m = wp.Mesh(points=wp.array(np.asarray(sub.vertices, np.float32), dtype=wp.vec3, device=device),
                        indices=wp.array(np.asarray(sub.faces, np.int32).reshape(-1), dtype=wp.int32, device=device))
            self._region_meshes.append(m)
            ids.append(int(m.id))
        s = ke.ObjectBatch()
        s.mesh = wp.array([o.warp_mesh(device).id for o in objects], dtype=wp.uint64, device=device)
        s.winding = wp.array([1 if o.use_winding else 0 for o in objects], dtype=int, device=device)
        s.com = wp.array(np.array([o.center_of_mass for o in objects], np.float32), dtype=wp.vec3, device=device)
        s.inv_size = wp.array(np.array([1.0 / o.size for o in objects], np.float32), dtype=float, device=device)
        s.max_dist = wp.array(np.array([o.size for o in objects], np.float32), dtype=float, device=device)
        s.lower = wp.array(np.array([o.bounds[0] - 1e-4 for o in objects], np.float32), dtype=wp.vec3, device=device)
        s.upper = wp.array(np.array([o.bounds[1] + 1e-4 for o in objects], np.float32), dtype=wp.vec3, device=device)
        s.region_mesh = wp.array(np.array(ids, np.uint64), dtype=wp.uint64, device=device)
        flags = []
        for o, rf in zip(objects, region_faces):
            f = np.zeros(len(o.trimesh.faces), np.uint8)
            if rf is not None:
                f[np.asarray(rf)] = 1
            flags.append(f)
        s.region_face = wp.array(np.concatenate(flags), dtype=wp.uint8, device=device)
        s.face_start = wp.array(np.cumsum([0] + [len(f) for f in flags[:-1]]).astype(np.int32), dtype=int, device=device)
        s.samples = wp.array(samples, dtype=wp.vec3, device=device)
        grids = [o.coarse_sdf(device=device) for o in objects]
        starts = np.cumsum([0] + [g.values.size for g in grids[:-1]])
        s.grid = wp.array(np.concatenate([g.values.reshape(-1) for g in grids]), dtype=float, device=device)
        s.grid_start = wp.array(starts.astype(np.int32), dtype=int, device=device)
        s.grid_dims = wp.array(np.array([g.dims for g in grids], np.int32), dtype=wp.vec3i, device=device)
        s.grid_origin = wp.array(np.array([g.origin for g in grids], np.float32), dtype=wp.vec3, device=device)
        s.grid_h = wp.array(np.array([g.h for g in grids], np.float32), dtype=float, device=device)
        self.samples_np = samples
        self.struct = s

    @staticmethod
    def _samples(obj, region_faces, n: int, frac: float, seed: int, method: str = "fps") -> np.ndarray:
        """Surface samples (farthest-point or uniform); with a region, ``frac`` of them on the region's faces
        (where the hand is: thin parts such as a mug handle would otherwise get a few dozen samples)."""
        if region_faces is None or frac <= 0 or len(region_faces) == len(obj.trimesh.faces):
            return obj.sample_surface(n, seed=seed, method=method).points
        k = int(round(n * frac))
        reg = obj.sample_surface(k, seed=seed + 17, faces=region_faces, method=method).points
        return np.concatenate([reg, obj.sample_surface(n - k, seed=seed, method=method).points])

    def bind(self, grasp_obj: np.ndarray):
        from .kernels import energy as ke

        s = ke.ObjectBatch()
        for k in ("mesh", "winding", "com", "inv_size", "max_dist", "lower", "upper", "region_mesh", "region_face",
                  "face_start", "samples", "grid", "grid_start", "grid_dims", "grid_origin", "grid_h"):
            setattr(s, k, getattr(self.struct, k))
        s.grasp_obj = wp.array(np.asarray(grasp_obj, np.int32), dtype=int, device=self.device)
        return s


class GraspEnergy:
    """Energy + gradient for a fixed batch of B grasps.

    Args:
        hand: HandModel or built-in hand name.
        objects: list of ObjectMesh (O >= 1).
        grasp_obj: (B,) object index of every grasp.
        region_faces: per object, face indices of the useful region (or None).
        scene: optional list of ObjectMesh obstacles (clutter), shared by all grasps.
    """

    def __init__(self, hand, objects: list, grasp_obj, cfg: EnergyCfg | None = None, *, region_faces=None,
                 scene=None, device=None, seed: int = 0):
        self.cfg = cfg = cfg or EnergyCfg()
        cfg.validate()
        self.hand = load_hand(hand)
        self.device = dev = _wp.device(device)
        grasp_obj = np.asarray(grasp_obj, np.int32).reshape(-1)
        self.B = B = len(grasp_obj)
        if region_faces is None:
            region_faces = [None] * len(objects)
        self.objects = ObjectSet(objects, region_faces, cfg, dev, seed)
        self.obj_struct = self.objects.bind(grasp_obj)
        self.grasp_obj = grasp_obj
        h = self.hand
        d = h.device_data(dev)
        self.fk_data = d
        self.pools = contact_pools(h, cfg)
        cset = h.contacts[cfg.contact_set]
        self.cand = (wp.array(cset.link, dtype=int, device=dev), wp.array(cset.points.astype(np.float32), dtype=wp.vec3, device=dev),
                     wp.array(cset.normals.astype(np.float32), dtype=wp.vec3, device=dev))
        hs = h.surface_samples(cfg.hand_sample_spacing)
        self.hand_pts = (wp.array(hs.link, dtype=int, device=dev), wp.array(hs.points.astype(np.float32), dtype=wp.vec3, device=dev))
        self.boxes = (wp.array(h.box_link, dtype=int, device=dev), wp.array(h.box_pos.astype(np.float32), dtype=wp.vec3, device=dev),
                      wp.array(h.box_rot.astype(np.float32), dtype=wp.mat33, device=dev),
                      wp.array(h.box_half.astype(np.float32), dtype=wp.vec3, device=dev))
        self.spheres = (wp.array(h.spheres.link, dtype=int, device=dev), wp.array(h.spheres.points.astype(np.float32), dtype=wp.vec3, device=dev),
                        wp.array(h.spheres.radius.astype(np.float32), dtype=float, device=dev),
                        wp.array(h.sphere_pairs.astype(np.int32), dtype=int, device=dev))
        # bounding sphere of the hand in the root frame over the whole joint range (culls object samples)
        centre, radius = h.reach_sphere()
        self.hand_sphere = (wp.vec3(*centre.astype(np.float32)), radius)
        self.lower = wp.array(h.lower.astype(np.float32), dtype=float, device=dev)
        self.upper = wp.array(h.upper.astype(np.float32), dtype=float, device=dev)
        self.weights = wp.array(cfg.weights(), dtype=float, device=dev)
        if cfg.table is not None:
            n, off = cfg.table
            n = np.asarray(n, np.float64)
            self.table = (wp.vec3(*(n / np.linalg.norm(n)).astype(np.float32)), float(off), 1)
        else:
            self.table = (wp.vec3(0.0, 0.0, 1.0), 0.0, 0)
        self.scene = None
        if scene:
            self.scene = (wp.array([o.warp_mesh(dev).id for o in scene], dtype=wp.uint64, device=dev),
                          wp.array([1 if o.use_winding else 0 for o in scene], dtype=int, device=dev),
                          wp.array([o.size for o in scene], dtype=float, device=dev))
            self._scene_objects = scene
        n = self.pools.n
        L = h.n_links
        J = h.n_joints
        z = lambda shape, dt=float: wp.zeros(shape, dtype=dt, device=dev)  # noqa: E731
        self.link_pos, self.link_rot = z((B, L), wp.vec3), z((B, L), wp.mat33)
        self.link_gpos, self.link_grot = z((B, L), wp.vec3), z((B, L), wp.mat33)
        self.contact_pos, self.contact_dist = z((B, n), wp.vec3), z((B, n))
        self.obj_normal, self.torque = z((B, n), wp.vec3), z((B, n), wp.vec3)
        self.fc_weights = z((B, n))
        self.wrench = z((B, 2), wp.vec3)
        self.terms = z((B, len(TERM_NAMES)))
        self.energy = z(B)
        self.q_grad_limits = z((B, J))
        self.grad_pos, self.grad_rot6, self.grad_q = z(B, wp.vec3), z((B, 6)), z((B, J))
        self.max_pen = z(B)

    # ------------------------------------------------------------------ per-term launches
    def _launch_fk(self, wrist_pos, wrist_rot6, q):
        from .kernels import fk as kfk

        d = self.fk_data
        kfk.forward_kinematics(wrist_pos, wrist_rot6, q, d.step_rot, d.step_pos, d.step_axis, d.step_joint,
                               d.step_active, self.link_pos, self.link_rot, device=self.device)

    def _launch_contacts(self, contact_idx, grad: bool):
        from .kernels import energy as ke

        B, n, dev = self.B, contact_idx.shape[1], self.device
        lp, lr, gp, gr = self.link_pos, self.link_rot, self.link_gpos, self.link_grot
        wp.launch(ke._contacts_kernel, dim=(B, n), device=dev,
                  inputs=[lp, lr, *self.cand, contact_idx, self.obj_struct, float(self.cfg.max_contact_query), self.weights, int(grad)],
                  outputs=[self.contact_pos, self.contact_dist, self.obj_normal, self.torque, self.terms, gp, gr])
        wp.launch(ke._fc_weights_kernel, dim=B, device=dev,
                  inputs=[self.obj_normal, self.torque, float(self.cfg.fc_min_force), int(self.cfg.fc_iters)], outputs=[self.fc_weights])
        wp.launch(ke._fc_kernel, dim=B, device=dev, inputs=[self.obj_normal, self.torque, self.fc_weights], outputs=[self.wrench, self.terms])
        if grad:
            wp.launch(ke._fc_grad_kernel, dim=(B, n), device=dev,
                      inputs=[contact_idx, self.cand[0], self.cand[1], self.obj_normal, self.fc_weights, self.wrench, self.obj_struct, self.weights],
                      outputs=[gp, gr])

    def _launch_hand_points(self, grad: bool):
        from .kernels import energy as ke

        wp.launch(ke._hand_points_kernel, dim=(self.B, self.hand_pts[0].shape[0]), device=self.device,
                  inputs=[self.link_pos, self.link_rot, *self.hand_pts, self.obj_struct, *self.table, self.weights, int(grad)],
                  outputs=[self.terms, self.link_gpos, self.link_grot, self.max_pen])

    def _launch_object_in_boxes(self, grad: bool):
        from .kernels import energy as ke

        wp.launch(ke._object_in_boxes_kernel, dim=(self.B, self.cfg.n_object_samples), device=self.device,
                  inputs=[self.link_pos, self.link_rot, *self.boxes, *self.hand_sphere, self.obj_struct, self.weights, int(grad)],
                  outputs=[self.terms, self.link_gpos, self.link_grot, self.max_pen])

    def _launch_self_penetration(self, grad: bool):
        from .kernels import energy as ke

        if self.spheres[3].shape[0] > 0:
            wp.launch(ke._self_penetration_kernel, dim=(self.B, self.spheres[3].shape[0]), device=self.device,
                      inputs=[self.link_pos, self.link_rot, *self.spheres, self.weights, int(grad)],
                      outputs=[self.terms, self.link_gpos, self.link_grot])

    def _launch_joint_limits(self, q):
        from .kernels import energy as ke

        wp.launch(ke._joint_limits_kernel, dim=(self.B, self.hand.n_joints), device=self.device,
                  inputs=[q, self.lower, self.upper, self.weights], outputs=[self.terms, self.q_grad_limits])

    def _launch_scene(self, grad: bool):
        from .kernels import energy as ke

        if self.scene is not None:
            wp.launch(ke._scene_kernel, dim=(self.B, self.hand_pts[0].shape[0], self.scene[0].shape[0]), device=self.device,
                      inputs=[self.link_pos, self.link_rot, *self.hand_pts, *self.scene, self.weights, int(grad)],
                      outputs=[self.terms, self.link_gpos, self.link_grot])

    # ------------------------------------------------------------------ forward / gradient
    def forward(self, wrist_pos: wp.array, wrist_rot6: wp.array, q: wp.array, contact_idx: wp.array,
                grad: bool = False) -> wp.array:
        """Launch FK + every term; returns the (B,) total energy (device array). With ``grad`` the link
        pose gradients are accumulated too (see :meth:`value_and_grad`)."""
        from .kernels import energy as ke

        self.terms.zero_()
        self.max_pen.zero_()
        if grad:
            self.link_gpos.zero_()
            self.link_grot.zero_()
        self._launch_fk(wrist_pos, wrist_rot6, q)
        self._launch_contacts(contact_idx, grad)
        self._launch_hand_points(grad)
        self._launch_object_in_boxes(grad)
        self._launch_self_penetration(grad)
        self._launch_joint_limits(q)
        self._launch_scene(grad)
        wp.launch(ke._total_kernel, dim=self.B, device=self.device, inputs=[self.terms, self.weights], outputs=[self.energy])
        return self.energy

    def forward_contacts(self, contact_idx: wp.array) -> wp.array:
        """Energy with another contact selection at the configuration of the last :meth:`forward` /
        :meth:`value_and_grad`: only the contact terms (E_fc, E_dis, E_region, E_align) are recomputed,
        the link poses and the other terms are reused (a contact-resampling proposal leaves them unchanged,
        and they are ~3/4 of a forward pass). Overwrites the contact buffers; returns :attr:`energy`."""
        from .kernels import energy as ke

        wp.launch(ke._zero_contact_terms_kernel, dim=self.B, device=self.device, outputs=[self.terms])
        self._launch_contacts(contact_idx, False)
        wp.launch(ke._total_kernel, dim=self.B, device=self.device, inputs=[self.terms, self.weights], outputs=[self.energy])
        return self.energy

    def value_and_grad(self, wrist_pos: wp.array, wrist_rot6: wp.array, q: wp.array, contact_idx: wp.array) -> wp.array:
        """Energy and its gradient w.r.t. wrist translation, 6-D rotation and joints.

        Gradients are hand-written per term (only active interactions write) and pushed through the FK
        kernel's adjoint. They land in :attr:`grad_pos` (B,) vec3, :attr:`grad_rot6` (B, 6), :attr:`grad_q`
        (B, J), and are also copied into the inputs' ``.grad`` when those exist."""
        from .kernels import energy as ke

        self.forward(wrist_pos, wrist_rot6, q, contact_idx, grad=True)
        wp.copy(self.grad_q, self.q_grad_limits)
        self.grad_pos.zero_()
        self.grad_rot6.zero_()
        d = self.fk_data
        ke.fk_backward(wrist_pos, wrist_rot6, q, d.step_rot, d.step_pos, d.step_axis, d.step_joint, d.step_active,
                       self.link_pos, self.link_rot, self.link_gpos, self.link_grot,
                       self.grad_pos, self.grad_rot6, self.grad_q, device=self.device)
        for a, g in ((wrist_pos, self.grad_pos), (wrist_rot6, self.grad_rot6), (q, self.grad_q)):
            if a.grad is not None:
                wp.copy(a.grad, g)
        return self.energy

    def max_penetration(self) -> np.ndarray:
        """(B,) deepest penetration [m] (hand samples in the object, object samples in hand boxes) at the
        last :meth:`forward` configuration (tracked by the penetration kernels themselves)."""
        return self.max_pen.numpy().copy()

    def terms_numpy(self) -> dict[str, np.ndarray]:
        t = self.terms.numpy().copy()
        return {n: t[:, i] for i, n in enumerate(TERM_NAMES)}
