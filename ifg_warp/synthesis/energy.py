"""The grasp energy E = E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joints E_joints (+ table,
scene, region, alignment), evaluated by the Warp kernels of :mod:`ifg_warp.kernels` (contacts, force_closure,
penetration, self_collision, energy_total; term conventions in :mod:`ifg_warp.kernels.common`).

:class:`GraspEnergy` owns every device buffer for a fixed batch (B grasps over one or several objects),
so an optimisation loop allocates nothing and launches the same kernels with the same shapes each
step (CUDA-graph capturable). Gradients are hand-written in the term kernels (only active interactions
write, which avoids the atomic contention of generated adjoints; docs/pipeline.md, *Why hand-written Warp
kernels*) and go to the wrist/joints through the adjoint of the FK kernel.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ..hand import load_hand
from ..kernels import contacts, energy_total, force_closure, kinematics, penetration, self_collision
from ..runtime import resolve_device
from .config import EnergyCfg
from .contacts import contact_pools
from .object_set import ObjectSet

TERM_NAMES = ("fc", "dis", "pen", "spen", "joints", "table", "scene", "region", "align")



class GraspEnergy:
    """Energy + gradient for a fixed batch of B grasps.

    Args:
        hand: HandModel or built-in hand name.
        objects: list of ObjectMesh (O >= 1).
        grasp_obj: (B,) object index of every grasp.
        region_faces: per object, face indices of the useful region (or None).
        scene: optional list of ObjectMesh obstacles (clutter), shared by all grasps.
        obstacles: optional list with one :class:`~ifg_warp.synthesis.Obstacles` (or None) per object: its meshes
            act on the grasps of that object only (E_scene), its table plane too (E_table); several scenes in one
            batch, each in its own object's frame.
    """

    def __init__(self, hand, objects: list, grasp_obj, cfg: EnergyCfg | None = None, *, region_faces=None,
                 scene=None, obstacles=None, device=None, seed: int = 0):
        self.cfg = cfg = cfg or EnergyCfg()
        cfg.validate()
        self.hand = load_hand(hand)
        self.device = dev = resolve_device(device)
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
        self._scene_objects = list(scene or [])
        self.obstacles = list(obstacles) if obstacles is not None else [None] * len(objects)
        if len(self.obstacles) != len(objects):
            raise ValueError(f"obstacles has {len(self.obstacles)} entries for {len(objects)} objects")
        self.grasp_group = wp.array(grasp_obj, dtype=int, device=dev)
        meshes = [(o, -1) for o in self._scene_objects] + [(m, k) for k, ob in enumerate(self.obstacles) if ob
                                                            for m in ob.meshes]
        self.scene = None
        if meshes:
            pad = lambda o: o.half_thickness + 1e-4  # noqa: E731  (the inside query's reach beyond the surface)
            self.scene = (wp.array([o.warp_mesh(dev).id for o, _ in meshes], dtype=wp.uint64, device=dev),
                          wp.array([1 if o.use_winding else 0 for o, _ in meshes], dtype=int, device=dev),
                          wp.array([o.half_thickness for o, _ in meshes], dtype=float, device=dev),
                          wp.array([o.size for o, _ in meshes], dtype=float, device=dev),
                          wp.array([g for _, g in meshes], dtype=int, device=dev),
                          wp.array(np.array([o.trimesh.bounds[0] - pad(o) for o, _ in meshes], np.float32),
                                   dtype=wp.vec3, device=dev),
                          wp.array(np.array([o.trimesh.bounds[1] + pad(o) for o, _ in meshes], np.float32),
                                   dtype=wp.vec3, device=dev))
        self.group_tables = None
        if any(ob is not None and ob.table is not None for ob in self.obstacles):
            tabs = [(ob.table[0], ob.table[1], 1) if ob is not None and ob.table is not None else ((0, 0, 1), 0.0, 0)
                    for ob in self.obstacles]
            self.group_tables = (wp.array(np.array([t[0] for t in tabs], np.float32), dtype=wp.vec3, device=dev),
                                 wp.array(np.array([t[1] for t in tabs], np.float32), dtype=float, device=dev),
                                 wp.array(np.array([t[2] for t in tabs], np.int32), dtype=int, device=dev))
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
        self.scene_pen = z(B)

    # ------------------------------------------------------------------ per-stage launches
    # One stage of :meth:`forward` each (what the benchmark times term by term): every stage adds its terms into
    # :attr:`terms` and, with ``grad``, its link pose gradients into :attr:`link_gpos` / :attr:`link_grot`, at the
    # link poses of the last :meth:`launch_fk`; clearing those buffers is the caller's (``forward`` does).
    def launch_fk(self, wrist_pos: wp.array, wrist_rot6: wp.array, q: wp.array) -> None:
        """Link poses of the B hands into :attr:`link_pos` / :attr:`link_rot` (wrist (B,) vec3 [m], (B, 6), (B, J) [rad])."""
        d = self.fk_data
        kinematics.launch_fk(wrist_pos, wrist_rot6, q, d.step_rot, d.step_pos, d.step_axis, d.step_joint,
                             d.step_active, self.link_pos, self.link_rot, device=self.device)

    def launch_fk_adjoint(self, wrist_pos: wp.array, wrist_rot6: wp.array, q: wp.array) -> None:
        """Link pose gradients -> :attr:`grad_pos`, :attr:`grad_rot6`, :attr:`grad_q` (added into)."""
        d = self.fk_data
        kinematics.launch_fk_adjoint(wrist_pos, wrist_rot6, q, d.step_rot, d.step_pos, d.step_axis, d.step_joint,
                                     d.step_active, self.link_pos, self.link_rot, self.link_gpos, self.link_grot,
                                     self.grad_pos, self.grad_rot6, self.grad_q, device=self.device)

    def launch_contacts(self, contact_idx: wp.array, grad: bool) -> None:
        """E_dis, E_align, E_region and E_fc of the contact selection ``contact_idx`` (B, n)."""
        dev = self.device
        lp, lr, gp, gr = self.link_pos, self.link_rot, self.link_gpos, self.link_grot
        contacts.launch_contacts(lp, lr, *self.cand, contact_idx, self.obj_struct, float(self.cfg.max_contact_query),
                                 self.weights, grad, self.contact_pos, self.contact_dist, self.obj_normal, self.torque,
                                 self.terms, gp, gr, device=dev)
        force_closure.launch_fc_weights(self.obj_normal, self.torque, float(self.cfg.fc_min_force), int(self.cfg.fc_iters),
                                        self.fc_weights, device=dev)
        force_closure.launch_fc(self.obj_normal, self.torque, self.fc_weights, self.wrench, self.terms, device=dev)
        if grad:
            force_closure.launch_fc_grad(contact_idx, self.cand[0], self.cand[1], self.obj_normal, self.fc_weights,
                                         self.wrench, self.obj_struct, self.weights, gp, gr, device=dev)

    def launch_hand_points(self, grad: bool) -> None:
        """Hand samples in the object (E_pen) and below the table (E_table); deepest depth into :attr:`max_pen`."""
        penetration.launch_hand_points(self.link_pos, self.link_rot, *self.hand_pts, self.obj_struct, *self.table,
                                       self.weights, grad, self.terms, self.link_gpos, self.link_grot, self.max_pen,
                                       device=self.device)

    def launch_object_in_boxes(self, grad: bool) -> None:
        """Object samples in the hand collision boxes (E_pen); deepest depth into :attr:`max_pen`."""
        penetration.launch_object_in_boxes(self.link_pos, self.link_rot, *self.boxes, *self.hand_sphere, self.obj_struct,
                                           self.weights, grad, self.terms, self.link_gpos, self.link_grot, self.max_pen,
                                           device=self.device)

    def launch_self_penetration(self, grad: bool) -> None:
        """Sphere pairs of the hand (E_spen)."""
        self_collision.launch_self_penetration(self.link_pos, self.link_rot, *self.spheres, self.weights, grad,
                                               self.terms, self.link_gpos, self.link_grot, device=self.device)

    def launch_joint_limits(self, q: wp.array) -> None:
        """Joint limits (E_joints) at ``q`` (B, J) [rad]; their gradient into :attr:`q_grad_limits`."""
        self_collision.launch_joint_limits(q, self.lower, self.upper, self.weights, self.terms, self.q_grad_limits,
                                           device=self.device)

    def launch_scene(self, grad: bool) -> None:
        """Hand samples in the scene meshes (E_scene) and below the per-object tables of the obstacles (E_table);
        deepest depth into :attr:`scene_pen`; nothing without a scene."""
        if self.scene is not None:
            penetration.launch_scene(self.link_pos, self.link_rot, *self.hand_pts, *self.scene, self.grasp_group,
                                     self.weights, grad, self.terms, self.link_gpos, self.link_grot, self.scene_pen,
                                     device=self.device)
        if self.group_tables is not None:
            penetration.launch_group_tables(self.link_pos, self.link_rot, *self.hand_pts, self.grasp_group,
                                            *self.group_tables, self.weights, grad, self.terms, self.link_gpos,
                                            self.link_grot, self.scene_pen, device=self.device)

    # ------------------------------------------------------------------ forward / gradient
    def forward(self, wrist_pos: wp.array, wrist_rot6: wp.array, q: wp.array, contact_idx: wp.array,
                grad: bool = False) -> wp.array:
        """Launch FK + every term; returns the (B,) total energy (device array). With ``grad`` the link
        pose gradients are accumulated too (see :meth:`value_and_grad`)."""
        self.terms.zero_()
        self.max_pen.zero_()
        self.scene_pen.zero_()
        if grad:
            self.link_gpos.zero_()
            self.link_grot.zero_()
        self.launch_fk(wrist_pos, wrist_rot6, q)
        self.launch_contacts(contact_idx, grad)
        self.launch_hand_points(grad)
        self.launch_object_in_boxes(grad)
        self.launch_self_penetration(grad)
        self.launch_joint_limits(q)
        self.launch_scene(grad)
        energy_total.launch_total(self.terms, self.weights, self.energy, device=self.device)
        return self.energy

    def forward_contacts(self, contact_idx: wp.array) -> wp.array:
        """Energy with another contact selection at the configuration of the last :meth:`forward` /
        :meth:`value_and_grad`: only the contact terms (E_fc, E_dis, E_region, E_align) are recomputed,
        the link poses and the other terms are reused (a contact-resampling proposal leaves them unchanged,
        and they are ~3/4 of a forward pass). Overwrites the contact buffers; returns :attr:`energy`."""
        energy_total.launch_zero_contact_terms(self.terms, device=self.device)
        self.launch_contacts(contact_idx, False)
        energy_total.launch_total(self.terms, self.weights, self.energy, device=self.device)
        return self.energy

    def value_and_grad(self, wrist_pos: wp.array, wrist_rot6: wp.array, q: wp.array, contact_idx: wp.array) -> wp.array:
        """Energy and its gradient w.r.t. wrist translation, 6-D rotation and joints.

        Gradients are hand-written per term (only active interactions write) and pushed through the FK
        kernel's adjoint. They land in :attr:`grad_pos` (B,) vec3, :attr:`grad_rot6` (B, 6), :attr:`grad_q`
        (B, J), and are also copied into the inputs' ``.grad`` when those exist."""
        self.forward(wrist_pos, wrist_rot6, q, contact_idx, grad=True)
        wp.copy(self.grad_q, self.q_grad_limits)
        self.grad_pos.zero_()
        self.grad_rot6.zero_()
        self.launch_fk_adjoint(wrist_pos, wrist_rot6, q)
        for a, g in ((wrist_pos, self.grad_pos), (wrist_rot6, self.grad_rot6), (q, self.grad_q)):
            if a.grad is not None:
                wp.copy(a.grad, g)
        return self.energy

    def max_penetration(self) -> np.ndarray:
        """(B,) deepest penetration [m] (hand samples in the object, object samples in hand boxes) at the
        last :meth:`forward` configuration (tracked by the penetration kernels themselves)."""
        return self.max_pen.numpy().copy()

    def max_scene_penetration(self) -> np.ndarray:
        """(B,) deepest depth [m] of the hand samples in the scene meshes or below the obstacles' tables at the last
        :meth:`forward` configuration (0 without a scene)."""
        return self.scene_pen.numpy().copy()

    def terms_numpy(self) -> dict[str, np.ndarray]:
        t = self.terms.numpy().copy()
        return {n: t[:, i] for i, n in enumerate(TERM_NAMES)}
