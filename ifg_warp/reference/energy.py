"""Plain-PyTorch reference of the grasp energy (the Warp term kernels of :mod:`ifg_warp.kernels`), differentiable by
autograd.

:class:`TorchGraspEnergy` evaluates exactly the terms of :class:`ifg_warp.synthesis.GraspEnergy`
(same object surface samples, hand surface samples, contact pools, boxes, spheres, weights) with
ordinary tensor code: forward kinematics as batched matrix products over the hand's chain arrays,
the 6-D rotation by Gram-Schmidt, point-to-mesh distances by **brute force over all faces**
(vectorised, chunked over points; Ericson's closest-point-on-triangle regions, the same as Warp's
``closest_point_to_triangle``), box SDFs, sphere pairs, joint limits, table, scene and region terms.

It serves two purposes:

* **oracle**: ``tests/test_energy_oracle.py`` checks that per-term values and the gradients with respect
  to the wrist position, the wrist 6-D rotation and the joint angles agree with the Warp kernels;
* **baseline**: ``ifg-warp bench energy`` times it against the Warp kernels.

Conventions that mirror the Warp kernels (see :mod:`ifg_warp.kernels.common` and the term modules' docstrings):

* closest points and face normals are constants (``detach``), the envelope theorem gives the
  gradient of the distance; the object normal of a contact is the normal of the closest face;
* sign of the distance: for ``sign_mode="normal"`` objects the angle-weighted normal of the faces whose
  distance is within ``1e-3 * mean edge length`` of the minimum (what Warp's
  ``mesh_query_point_sign_normal`` does, closest-feature weights included); for ``"winding"`` objects
  the exact generalised winding number (inside when > 0.5); Warp uses a fast approximation of it,
  both agree away from the surface; ``"shell"`` objects: the distance to the surface minus half the wall
  thickness, the closest point and normal those of the wall on the point's side;
* query radii: contacts farther than ``cfg.max_contact_query`` get that distance and the normal (0, 0, 1);
  hand samples count as inside only within the object's ``size`` of its surface, scene meshes likewise;
* geometry is taken in float32 (what the Warp kernels see) and then computed in ``dtype``
  (float64 by default), so differences to Warp are float32 round-off, not input rounding.

When several faces are at the same distance (closest point on an edge or vertex) the choice of face,
hence the contact normal used by E_fc / E_align, is ambiguous: this module takes the lowest face index
within ``tie_tol`` of the minimum, Warp takes the first one its BVH traversal meets. ``forward`` accepts
``object_normals`` (e.g. ``GraspEnergy.obj_normal``) to evaluate with given normals, and
:meth:`TorchGraspEnergy.contact_queries` returns every tied face so a test can check Warp's choice.

Cost: the brute-force distance queries are O(points x faces); use decimated objects for large batches.
With ``aabb_prefilter=True`` hand samples outside an object's bounding box skip the query (exact for a
valid mesh: such a point is outside a closed mesh and has winding number < 1/2 for an open one); it is
off by default because on a self-intersecting "watertight" mesh (e.g. an over-decimated thin wall) the
pseudo-normal sign, in Warp and here alike, can call far-away points inside, and the oracle must
reproduce the kernels.
"""


from __future__ import annotations

import numpy as np
import torch

from ..hand import HandModel, load_hand
from ..synthesis.energy import TERM_NAMES, contact_pools
from ..synthesis.config import EnergyCfg
from .kinematics import as_float32, fk_torch
from .point_queries import NEAR_QUERY, TorchMesh, mesh_query, signed_distance, unsigned_distance

__all__ = ["TorchGraspEnergy", "fc_force_weights"]

N_TERMS = len(TERM_NAMES)
T = {n: i for i, n in enumerate(TERM_NAMES)}


def fc_force_weights(force: torch.Tensor, torque: torch.Tensor, w_min: float, iters: int) -> torch.Tensor:
    """Torch twin of ``kernels.force_closure.launch_fc_weights``: (B,n,3), (B,n,3) -> (B,n) force magnitudes
    w = w_min + n (1 - w_min) lam, lam on the simplex, by pairwise Frank-Wolfe with exact line search (no grad)."""
    with torch.no_grad():
        B, n, _ = force.shape
        s = n * (1.0 - w_min)
        lam = torch.full((B, n), 1.0 / n, dtype=force.dtype, device=force.device)
        a = torch.cat([force, torque], -1)  # (B, n, 6)
        r0 = w_min * a.sum(1)
        u = a.mean(1)
        if s > 0:
            ar = torch.arange(B, device=force.device)
            for _ in range(iters):  # pairwise Frank-Wolfe, as the kernel
                p = r0 + s * u
                g = (a * p[:, None]).sum(-1)
                j = torch.argmin(g, dim=1)
                m = torch.argmax(torch.where(lam > 0, g, torch.full_like(g, -1e30)), dim=1)
                d = s * (a[ar, j] - a[ar, m])
                den = (d * d).sum(-1)
                gamma = torch.where(den > 1e-20, -(p * d).sum(-1) / den.clamp_min(1e-20), torch.zeros_like(den))
                gamma = torch.minimum(gamma.clamp_min(0), lam[ar, m])
                gamma = torch.where(m == j, torch.zeros_like(gamma), gamma)
                u = u + gamma[:, None] * (a[ar, j] - a[ar, m])
                lam[ar, j] += gamma
                lam[ar, m] -= gamma
        return w_min + s * lam


def _box_sdf(p: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    q = p.abs() - h
    outside = torch.linalg.vector_norm(torch.clamp(q, min=0.0) + 1e-12, dim=-1)
    inside = torch.clamp(q.max(dim=-1).values, max=0.0)
    return outside + inside


# ---------------------------------------------------------------------------------------------- energy
class TorchGraspEnergy:
    """Plain-torch twin of :class:`ifg_warp.synthesis.GraspEnergy` (same constructor information).

    Args:
        hand: HandModel or built-in hand name.
        objects: list of ObjectMesh (O >= 1).
        grasp_obj: (B,) object index of every grasp.
        cfg: EnergyCfg (default ``EnergyCfg()``).
        region_faces: per object, face indices of the useful region (or None).
        scene: optional list of ObjectMesh obstacles shared by all grasps.
        obstacles: optional list with one :class:`~ifg_warp.synthesis.Obstacles` (or None) per object: its meshes
            (E_scene) and table plane (E_table) act on that object's grasps only.
        device: torch device ("cpu", "cuda", ...).
        dtype: torch.float64 (default, the oracle) or torch.float32.
        seed: seed of the object surface samples (``GraspEnergy`` uses the same).
        chunk_elems: points x faces evaluated at once by the brute-force queries (memory bound).
        object_samples: optional (O, N, 3) samples to use instead of recomputing them
            (e.g. ``GraspEnergy.objects.samples_np``).
        aabb_prefilter: skip distance queries of hand samples outside the mesh's bounding box (faster;
            see the module docstring for when it differs from the kernels).
    """

    def __init__(self, hand, objects: list, grasp_obj, cfg: EnergyCfg | None = None, *, region_faces=None,
                 scene=None, obstacles=None, device="cpu", dtype=torch.float64, seed: int = 0,
                 chunk_elems: int = 1 << 21,
                 object_samples=None, aabb_prefilter: bool = False):
        self.cfg = cfg = cfg or EnergyCfg()
        self.aabb_prefilter = bool(aabb_prefilter)
        cfg.validate()
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if not objects:
            raise ValueError("TorchGraspEnergy needs at least one object")
        self.hand: HandModel = load_hand(hand)
        self.device = torch.device(device)
        self.dtype = dtype
        self.chunk_elems = int(chunk_elems)
        grasp_obj = np.asarray(grasp_obj, np.int64).reshape(-1)
        if len(grasp_obj) == 0 or grasp_obj.min() < 0 or grasp_obj.max() >= len(objects):
            raise ValueError(f"grasp_obj must index the {len(objects)} objects, got {grasp_obj}")
        self.grasp_obj = grasp_obj
        self.B = len(grasp_obj)
        if region_faces is None:
            region_faces = [None] * len(objects)
        if len(region_faces) != len(objects):
            raise ValueError(f"region_faces needs one entry per object ({len(objects)}), got {len(region_faces)}")
        t = self._t
        h = self.hand
        sr, sp, sa, sj, sact = h._step_np
        self.steps = (t(sr), t(sp), t(sa), torch.as_tensor(sj, dtype=torch.long, device=self.device), t(sact))
        self.pools = contact_pools(h, cfg)
        cset = h.contacts[cfg.contact_set]
        self.cand = (torch.as_tensor(cset.link, dtype=torch.long, device=self.device), t(cset.points), t(cset.normals))
        hs = h.surface_samples(cfg.hand_sample_spacing)
        self.hand_pts = (torch.as_tensor(hs.link, dtype=torch.long, device=self.device), t(hs.points))
        self.boxes = (torch.as_tensor(h.box_link, dtype=torch.long, device=self.device), t(h.box_pos), t(h.box_rot),
                      t(h.box_half))
        self.spheres = (torch.as_tensor(h.spheres.link, dtype=torch.long, device=self.device), t(h.spheres.points),
                        t(h.spheres.radius), torch.as_tensor(h.sphere_pairs, dtype=torch.long, device=self.device))
        self.lower, self.upper = t(h.lower), t(h.upper)
        self.weights = t(cfg.weights())
        if cfg.table is not None:
            n, off = cfg.table
            n = np.asarray(n, np.float64)
            self.table = (t(n / np.linalg.norm(n)), float(np.float32(off)))
        else:
            self.table = None
        # objects
        if object_samples is None:
            object_samples = np.stack([o.sample_surface(cfg.n_object_samples, seed=seed).points for o in objects])
        object_samples = np.asarray(object_samples)
        if object_samples.shape != (len(objects), cfg.n_object_samples, 3):
            raise ValueError(f"object_samples must be (O, n_object_samples, 3) = ({len(objects)}, "
                             f"{cfg.n_object_samples}, 3), got {object_samples.shape}")
        self.objects = objects
        self.meshes = [TorchMesh.from_object(o, dtype, self.device) for o in objects]
        self.samples = t(object_samples)
        self.com = t(np.array([o.center_of_mass for o in objects]))
        self.inv_size = [float(np.float32(1.0 / o.size)) for o in objects]
        self.max_dist = [float(np.float32(o.size)) for o in objects]
        self.region = []
        for o, rf in zip(objects, region_faces):
            if rf is None or len(rf) == len(o.trimesh.faces):
                self.region.append(None)
                continue
            sub = o.trimesh.submesh([np.asarray(rf)], append=True, repair=False)
            self.region.append(TorchMesh.from_arrays(sub.vertices, sub.faces, False, dtype, self.device))
        self.scene = [(TorchMesh.from_object(s, dtype, self.device), float(np.float32(s.size))) for s in (scene or [])]
        self.groups = [torch.as_tensor(np.where(grasp_obj == o)[0], device=self.device) for o in range(len(objects))]
        obstacles = list(obstacles) if obstacles is not None else [None] * len(objects)
        if len(obstacles) != len(objects):
            raise ValueError(f"obstacles needs one entry per object ({len(objects)}), got {len(obstacles)}")
        # per object: its obstacle meshes (with their inside-query radius) and its table (unit normal, offset)
        self.group_scene = [[(TorchMesh.from_object(m, dtype, self.device), float(np.float32(m.size)))
                             for m in (ob.meshes if ob is not None else [])] for ob in obstacles]
        self.group_table = [None if ob is None or ob.table is None else
                            (t(np.asarray(ob.table[0], np.float64)), float(np.float32(ob.table[1])))
                            for ob in obstacles]

    @classmethod
    def from_grasp_energy(cls, ge, *, device="cpu", dtype=torch.float64, chunk_elems: int = 1 << 21,
                          aabb_prefilter: bool = False):
        """The torch twin of an existing :class:`~ifg_warp.synthesis.GraspEnergy` (reuses its object samples)."""
        objs = ge.objects.objects
        return cls(ge.hand, objs, ge.grasp_obj, ge.cfg, region_faces=ge.objects.region_faces,
                   scene=getattr(ge, "_scene_objects", None) or None, obstacles=getattr(ge, "obstacles", None),
                   device=device,
                   dtype=dtype, chunk_elems=chunk_elems, object_samples=ge.objects.samples_np,
                   aabb_prefilter=aabb_prefilter)

    def _t(self, x) -> torch.Tensor:
        return torch.as_tensor(as_float32(x), dtype=self.dtype, device=self.device)

    # ------------------------------------------------------------------ stages (each mirrors one kernel)
    def fk(self, wrist_pos, wrist_rot6, q):
        """(B,3), (B,6), (B,J) -> link_pos (B,L,3), link_rot (B,L,3,3)."""
        return fk_torch(wrist_pos, wrist_rot6, q, *self.steps)

    def _per_object(self, fn, B: int, width: int, *args):
        """Run ``fn(o, idx, *args_sliced)`` per object group and reassemble (B, width) rows in grasp order."""
        rows, order = [], []
        for o, idx in enumerate(self.groups):
            if idx.numel() == 0:
                continue
            rows.append(fn(o, idx, *[a[idx] for a in args]))
            order.append(idx)
        out = torch.cat(rows, 0)
        inv = torch.argsort(torch.cat(order))
        return out[inv]

    def contact_queries(self, link_pos, link_rot, contact_idx):
        """World contact points (B,n,3) and hand normals (B,n,3), and the object query of every contact:
        a list (one per object group) of (grasp indices, :class:`MeshQuery` over the group's B_o*n contacts)."""
        cl, cp, cn = self.cand
        c = torch.as_tensor(contact_idx, dtype=torch.long, device=self.device)
        li = cl[c]  # (B,n)
        bidx = torch.arange(link_pos.shape[0], device=self.device)[:, None]
        R = link_rot[bidx, li]
        x = link_pos[bidx, li] + (R @ cp[c][..., None])[..., 0]
        nh = (R @ cn[c][..., None])[..., 0]
        qs = []
        for o, idx in enumerate(self.groups):
            if idx.numel() == 0:
                continue
            pts = x[idx].detach().reshape(-1, 3)
            qs.append((idx, mesh_query(pts, self.meshes[o], self.cfg.max_contact_query, chunk_elems=self.chunk_elems)))
        return x, nh, qs

    def contacts(self, link_pos, link_rot, contact_idx, object_normals=None):
        """(B,4): columns fc, dis, region, align (the ``_contacts_kernel`` + ``_fc_kernel`` terms)."""
        x, nh, qs = self.contact_queries(link_pos, link_rot, contact_idx)
        n = x.shape[1]
        mq = float(np.float32(self.cfg.max_contact_query))
        rows, order = [], []
        for idx, q in qs:
            o = int(self.grasp_obj[int(idx[0])])
            xo = x[idx].reshape(-1, 3)
            d = signed_distance(xo, q)
            d = torch.where(q.hit, d, torch.full_like(d, mq))
            nrm = torch.where(q.hit[:, None], q.normal, torch.tensor([0.0, 0.0, 1.0], dtype=x.dtype, device=x.device))
            nrm = nrm.reshape(-1, n, 3)
            if object_normals is not None:
                nrm = torch.as_tensor(object_normals, dtype=x.dtype, device=x.device)[idx]
            d = d.reshape(-1, n)
            xo = xo.reshape(-1, n, 3)
            tau = torch.linalg.cross(xo - self.com[o], nrm, dim=-1) * self.inv_size[o]
            w = fc_force_weights(nrm.detach(), tau.detach(), float(self.cfg.fc_min_force), int(self.cfg.fc_iters))
            f = (w[..., None] * nrm).sum(1)
            tq = (w[..., None] * tau).sum(1)
            fc = (f * f).sum(-1) + (tq * tq).sum(-1)
            dis = d.abs().sum(1)
            align = (0.5 * (1.0 + (nh[idx] * nrm).sum(-1))).sum(1)
            rm = self.region[o]
            if rm is not None:
                rq = mesh_query(xo.detach().reshape(-1, 3), rm, mq, signed=False, chunk_elems=self.chunk_elems)
                dr = unsigned_distance(xo.reshape(-1, 3), rq)
                if self.meshes[o].shell > 0:  # a shell's region: the distance to its wall
                    dr = (dr - self.meshes[o].shell).abs()
                dr = torch.where(rq.hit, dr, torch.full_like(dr, mq))
                region = dr.reshape(-1, n).sum(1)
            else:
                region = torch.zeros_like(dis)
            rows.append(torch.stack([fc, dis, region, align], 1))
            order.append(idx)
        return torch.cat(rows, 0)[torch.argsort(torch.cat(order))]

    def _world_hand_points(self, link_pos, link_rot):
        pl, pp = self.hand_pts
        return link_pos[:, pl] + (link_rot[:, pl] @ pp[:, :, None])[..., 0]  # (B,K,3)

    def _inside_depth(self, pts: torch.Tensor, mesh: TorchMesh, max_dist: float) -> torch.Tensor:
        """(P,) depth inside the mesh (0 outside or beyond ``max_dist`` from the surface)."""
        out = torch.zeros(pts.shape[0], dtype=pts.dtype, device=pts.device)
        if self.aabb_prefilter:
            inbox = ((pts.detach() >= mesh.lo) & (pts.detach() <= mesh.hi)).all(-1)
            sel = torch.nonzero(inbox)[:, 0]
            if sel.numel() == 0:
                return out + 0.0 * pts.sum()
            ps = pts[sel]
        else:
            sel, ps = None, pts
        q = mesh_query(ps.detach(), mesh, max(max_dist, NEAR_QUERY), chunk_elems=self.chunk_elems)
        d = signed_distance(ps, q)
        depth = torch.where(q.hit & (d < 0), -d, torch.zeros_like(d))
        return depth if sel is None else out.index_put((sel,), depth)

    def hand_points(self, link_pos, link_rot):
        """(B,2): hand samples inside the object (second half of E_pen) and below the table (E_table)."""
        h = self._world_hand_points(link_pos, link_rot)
        B, K = h.shape[:2]

        def pen(o, idx, hh):
            return self._inside_depth(hh.reshape(-1, 3), self.meshes[o], self.max_dist[o]).reshape(-1, K).sum(1, keepdim=True)

        pen_h = self._per_object(pen, B, 1, h)[:, 0]
        if self.table is not None:
            n, off = self.table
            s = (h * n).sum(-1) - off
            table = torch.clamp(-s, min=0.0).sum(1)
        else:
            table = torch.zeros_like(pen_h)
        for o, tab in enumerate(self.group_table):  # the obstacles' tables, each on its object's grasps
            idx = self.groups[o]
            if tab is None or idx.numel() == 0:
                continue
            s = (h[idx] * tab[0]).sum(-1) - tab[1]
            table = table.index_add(0, idx, torch.clamp(-s, min=0.0).sum(1))
        return torch.stack([pen_h, table], 1)

    def object_in_boxes(self, link_pos, link_rot):
        """(B,): object samples inside the hand boxes (first half of E_pen).

        The inside test runs without gradients over all (grasp, sample, box) triples; only inside triples
        are evaluated again with autograd (the Warp kernel's early return, in tensor form)."""
        bl, bp, br, bh = self.boxes
        B = link_pos.shape[0]
        Rl = link_rot[:, bl]  # (B,Kb,3,3)
        centre = link_pos[:, bl] + (Rl @ bp[:, :, None])[..., 0]
        M = Rl @ br  # (B,Kb,3,3)
        go = torch.as_tensor(self.grasp_obj, device=self.device)
        S = self.samples[go]  # (B,N,3)
        with torch.no_grad():
            loc = torch.einsum("bkji,bnkj->bnki", M, S[:, :, None, :] - centre[:, None])
            inside = _box_sdf(loc, bh) < 0  # (B,N,Kb)
        b, j, k = torch.nonzero(inside, as_tuple=True)
        out = torch.zeros(B, dtype=link_pos.dtype, device=self.device)
        if b.numel() == 0:
            return out + 0.0 * link_pos.sum()
        loc = (M[b, k].transpose(-1, -2) @ (S[b, j] - centre[b, k])[..., None])[..., 0]
        s = _box_sdf(loc, bh[k])
        return out.index_add(0, b, torch.clamp(-s, min=0.0))

    def self_penetration(self, link_pos, link_rot):
        """(B,): sum over checked sphere pairs of max(0, r_i + r_k - |c_i - c_k|)."""
        sl, sp, sr, pairs = self.spheres
        if pairs.shape[0] == 0:
            return torch.zeros(link_pos.shape[0], dtype=link_pos.dtype, device=self.device)
        c = link_pos[:, sl] + (link_rot[:, sl] @ sp[:, :, None])[..., 0]
        i, k = pairs[:, 0], pairs[:, 1]
        diff = c[:, i] - c[:, k]
        d2 = (diff * diff).sum(-1)
        r = sr[i] + sr[k]
        pen = r - torch.sqrt(d2 + 1e-18)
        return torch.where(d2 < r * r, pen, torch.zeros_like(pen)).sum(1)

    def joint_limits(self, q):
        """(B,): sum_j max(0, q - hi) + max(0, lo - q)."""
        return (torch.clamp(q - self.upper, min=0.0) + torch.clamp(self.lower - q, min=0.0)).sum(1)

    def scene_term(self, link_pos, link_rot):
        """(B,): hand samples inside the scene meshes."""
        h = self._world_hand_points(link_pos, link_rot)
        B, K = h.shape[:2]
        tot = torch.zeros(B, dtype=h.dtype, device=self.device)
        for mesh, md in self.scene:
            tot = tot + self._inside_depth(h.reshape(-1, 3), mesh, md).reshape(B, K).sum(1)
        for o, meshes in enumerate(self.group_scene):  # the obstacles' meshes, each on its object's grasps
            idx = self.groups[o]
            for mesh, md in meshes:
                if idx.numel():
                    hh = h[idx]
                    tot = tot.index_add(0, idx, self._inside_depth(hh.reshape(-1, 3), mesh, md).reshape(-1, K).sum(1))
        return tot

    # ------------------------------------------------------------------ full energy
    def forward(self, wrist_pos, wrist_rot6, q, contact_idx, *, object_normals=None):
        """Energy (B,) and terms (B, 9) in :data:`ifg_warp.kernels.common.TERM_NAMES` order.

        Args:
            wrist_pos: (B,3), wrist_rot6: (B,6), q: (B,J) tensors (gradients flow to them).
            contact_idx: (B,n) candidate indices (ints; any array-like).
            object_normals: optional (B,n,3) object normals of the contacts to use instead of the closest
                faces' (isolates E_fc / E_align from the face choice at ties; see the module docstring).
        """
        wrist_pos, wrist_rot6, q = self._check(wrist_pos, wrist_rot6, q, contact_idx)
        lp, lr = self.fk(wrist_pos, wrist_rot6, q)
        con = self.contacts(lp, lr, contact_idx, object_normals)
        hp = self.hand_points(lp, lr)
        zero = torch.zeros_like(con[:, 0])
        pen = hp[:, 0] + self.object_in_boxes(lp, lr)
        spen = self.self_penetration(lp, lr)
        joints = self.joint_limits(q)
        scene = self.scene_term(lp, lr) if self.scene or any(self.group_scene) else zero
        terms = torch.stack([con[:, 0], con[:, 1], pen, spen, joints, hp[:, 1], scene, con[:, 2], con[:, 3]], 1)
        return terms @ self.weights, terms

    __call__ = forward

    def _check(self, wrist_pos, wrist_rot6, q, contact_idx):
        B, J = self.B, self.hand.n_joints
        wrist_pos, wrist_rot6, q = (torch.as_tensor(a, device=self.device) for a in (wrist_pos, wrist_rot6, q))
        if tuple(wrist_pos.shape) != (B, 3) or tuple(wrist_rot6.shape) != (B, 6) or tuple(q.shape) != (B, J):
            raise ValueError(f"expected wrist_pos ({B},3), wrist_rot6 ({B},6), q ({B},{J}); got "
                             f"{tuple(wrist_pos.shape)}, {tuple(wrist_rot6.shape)}, {tuple(q.shape)}")
        ci = np.asarray(contact_idx.detach().cpu() if isinstance(contact_idx, torch.Tensor) else contact_idx)
        ncand = len(self.hand.contacts[self.cfg.contact_set])
        if ci.ndim != 2 or ci.shape[0] != B or ci.size == 0 or ci.min() < 0 or ci.max() >= ncand:
            raise ValueError(f"contact_idx must be ({B}, n) indices into the {ncand} '{self.cfg.contact_set}' "
                             f"candidates, got shape {ci.shape}")
        for a, name in ((wrist_pos, "wrist_pos"), (wrist_rot6, "wrist_rot6"), (q, "q")):
            if a.dtype != self.dtype:
                raise ValueError(f"{name} must be {self.dtype} (this TorchGraspEnergy's dtype), got {a.dtype}")
        return wrist_pos, wrist_rot6, q
