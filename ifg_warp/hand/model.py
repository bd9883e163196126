"""`HandModel`: one hand description (URDF + JSON config) for the optimiser and the simulator.

* The optimiser side parses the URDF with yourdfpy and runs batched, differentiable forward kinematics
  in a hand-written Warp kernel (:mod:`ifg_warp.kernels.kinematics`): B hands x all links in one launch,
  gradients through ``wp.Tape`` w.r.t. wrist translation, wrist rotation (6-D) and joint angles.
  The kernel is hand-written rather than Newton's ``eval_fk``: it needs no per-grasp Newton
  world, composes each chain in registers (no cross-thread dependency, so its adjoint is exact) and
  is fused with the contact-point transform that every energy term needs.
* The simulator side loads *the same file* through Newton's ``ModelBuilder.add_urdf``
  (:meth:`HandModel.add_to_newton`); ``tests/test_hand.py`` checks both agree.

Frames: the wrist pose is the pose of the URDF root link (``palm_lower`` for LEAP) in the world /
object frame. Joint arrays follow :attr:`HandModel.joint_names` (the URDF's actuated-joint order).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import warp as wp

from ..runtime import resolve_device
from .config import HandConfigError, load_config, load_urdf
from .rotations import axis_angle

BUILTIN_HANDS = {"leap": ("leap_hand", "leap_hand_right.json"), "leap_hand_right": ("leap_hand", "leap_hand_right.json")}


def builtin_hand_config(name: str) -> Path:
    if name not in BUILTIN_HANDS:
        raise HandConfigError(f"unknown built-in hand {name!r}; available: {sorted(BUILTIN_HANDS)} (or pass a config path)")
    pkg, fname = BUILTIN_HANDS[name]
    return Path(str(resources.files(f"ifg_warp.assets.{pkg}") / fname))


# ---------------------------------------------------------------------------------------------- data
@dataclass
class PointSet:
    """Points fixed on links (link frame): contact candidates or sphere centres."""

    link: np.ndarray  # (P,) int32 link index
    points: np.ndarray  # (P, 3) float64, link frame [m]
    normals: np.ndarray  # (P, 3) float64, link frame, unit, pointing out of the hand
    group: np.ndarray  # (P,) int32 index into HandModel.group_names (fingers..., "palm")
    radius: np.ndarray | None = None  # (P,) spheres only [m]

    def __len__(self) -> int:
        return len(self.link)


@dataclass
class FKResult:
    """Device-resident FK output: ``link_pos`` (B, L) vec3 and ``link_rot`` (B, L) mat33 (world frame)."""

    link_pos: wp.array
    link_rot: wp.array

    def numpy(self) -> tuple[np.ndarray, np.ndarray]:
        return self.link_pos.numpy().copy(), self.link_rot.numpy().copy()


@dataclass
class _DeviceData:
    step_rot: wp.array
    step_pos: wp.array
    step_axis: wp.array
    step_joint: wp.array
    step_active: wp.array
    point_sets: dict


class HandModel:
    """A hand loaded from its JSON config (which names the URDF next to it).

    Attributes:
        name: hand name from the config.
        joint_names: actuated joints, the order of every joint array.
        lower, upper: (J,) joint limits [rad]; canonical_q: (J,) open pose used for initialisation.
        link_names: all links, root first; link_parent: (L,) parent link index (-1 for the root).
        group_names: finger groups from the config, then "palm".
        contacts: {"power": PointSet, "precision": PointSet} contact candidates (link frame).
        spheres: PointSet of self-collision spheres (``radius`` set); sphere_pairs: (P, 2) checked pairs.
        boxes: collision boxes: ``box_link`` (K,), ``box_pos`` (K, 3), ``box_rot`` (K, 3, 3), ``box_half`` (K, 3).
        approach_axis, finger_axis: palm-frame directions of the grasping side and of the fingers.
    """

    def __init__(self, config: str | Path = "leap"):
        path = Path(config) if str(config).endswith(".json") else builtin_hand_config(str(config))
        self.config_path = path
        self.cfg = load_config(path)
        self.name = self.cfg["name"]
        urdf = load_urdf(self.cfg)
        self.urdf_path = Path(self.cfg["_dir"]) / self.cfg["urdf"]
        self._urdf = urdf
        root = self.cfg["root_link"]
        if root != urdf.base_link:
            raise HandConfigError(f"root_link {root!r} is not the URDF's base link {urdf.base_link!r}")
        self.joint_names = list(urdf.actuated_joint_names)
        for jn in self.joint_names:
            j = urdf.joint_map[jn]
            if j.type not in ("revolute", "continuous"):
                raise HandConfigError(f"joint {jn!r} is {j.type}; only revolute/continuous/fixed joints are supported")
            if j.mimic is not None:
                raise HandConfigError(f"joint {jn!r} is a mimic joint; not supported yet")
        self.lower = np.array([urdf.joint_map[n].limit.lower if urdf.joint_map[n].limit else -np.pi for n in self.joint_names])
        self.upper = np.array([urdf.joint_map[n].limit.upper if urdf.joint_map[n].limit else np.pi for n in self.joint_names])
        canon = self.cfg["canonical_pose"]
        unknown = set(canon) - set(self.joint_names)
        if unknown:
            raise HandConfigError(f"canonical_pose names unknown joints {sorted(unknown)}")
        self.canonical_q = np.array([float(canon.get(n, 0.0)) for n in self.joint_names])
        if np.any(self.canonical_q < self.lower - 1e-9) or np.any(self.canonical_q > self.upper + 1e-9):
            raise HandConfigError("canonical_pose violates the joint limits")

        # links in topological order (root first)
        child_joint = {j.child: j for j in urdf.joint_map.values()}
        order = [root]
        children = {}
        for j in urdf.joint_map.values():
            children.setdefault(j.parent, []).append(j.child)
        i = 0
        while i < len(order):
            order += children.get(order[i], [])
            i += 1
        self.link_names = order
        self.link_index = {n: k for k, n in enumerate(order)}
        self.link_parent = np.array([self.link_index[child_joint[n].parent] if n in child_joint else -1 for n in order], dtype=np.int32)
        L = len(order)
        D = 8
        self._steps = []  # per link: list of (R, t, axis, joint index or -1)
        for n in order:
            chain = []
            cur = n
            while cur in child_joint:
                j = child_joint[cur]
                o = j.origin if j.origin is not None else np.eye(4)
                axis = np.asarray(j.axis if j.axis is not None else (1, 0, 0), dtype=np.float64)
                axis = axis / np.linalg.norm(axis)
                ji = self.joint_names.index(j.name) if j.type != "fixed" else -1
                chain.append((o[:3, :3].copy(), o[:3, 3].copy(), axis, ji))
                cur = j.parent
            chain.reverse()
            if len(chain) > D:
                raise HandConfigError(f"link {n!r} is {len(chain)} joints deep; FK supports up to {D}")
            self._steps.append(chain)
        sr = np.tile(np.eye(3), (L, D, 1, 1)).astype(np.float32)
        sp = np.zeros((L, D, 3), np.float32)
        sa = np.tile(np.array([0, 0, 1.0]), (L, D, 1)).astype(np.float32)
        sj = np.zeros((L, D), np.int32)
        sact = np.zeros((L, D), np.float32)
        for li, chain in enumerate(self._steps):
            for k, (R, t, ax, ji) in enumerate(chain):
                sr[li, k], sp[li, k], sa[li, k] = R, t, ax
                if ji >= 0:
                    sj[li, k], sact[li, k] = ji, 1.0
        self._step_np = (sr, sp, sa, sj, sact)

        # groups and generated point sets
        self.group_names = list(self.cfg["fingers"]) + ["palm"]
        gen = self.cfg.get("generated")
        if gen is None:
            raise HandConfigError(f"{path} has no 'generated' block: run scripts/generate_hand_config.py {path}")
        self.contacts = {k: self._point_set(v) for k, v in gen["contact_candidates"].items()}
        sph = gen["self_collision_spheres"]
        self.spheres = PointSet(
            link=np.array([self.link_index[s[0]] for s in sph], np.int32),
            points=np.array([s[1:4] for s in sph], np.float64),
            normals=np.zeros((len(sph), 3)),
            group=np.array([self._group_of_link(s[0]) for s in sph], np.int32),
            radius=np.array([s[4] for s in sph], np.float64))
        checked = {tuple(sorted((self.link_index[a], self.link_index[b]))) for a, b in gen["self_collision_link_pairs"]}
        sl = self.spheres.link
        self.sphere_pairs = np.array([(i, k) for i in range(len(sl)) for k in range(i + 1, len(sl))
                                      if tuple(sorted((sl[i], sl[k]))) in checked], np.int32).reshape(-1, 2)
        # collision boxes (analytic SDF for the penetration energy; simulator uses the URDF directly)
        bl, bp, br, bh = [], [], [], []
        for n in order:
            for col in urdf.link_map[n].collisions:
                if col.geometry.box is None:
                    continue
                o = col.origin if col.origin is not None else np.eye(4)
                bl.append(self.link_index[n]); bp.append(o[:3, 3]); br.append(o[:3, :3])
                bh.append(np.asarray(col.geometry.box.size) / 2)
        self.box_link = np.array(bl, np.int32)
        self.box_pos = np.array(bp, np.float64).reshape(-1, 3)
        self.box_rot = np.array(br, np.float64).reshape(-1, 3, 3)
        self.box_half = np.array(bh, np.float64).reshape(-1, 3)
        self.closing_direction = np.array([float(self.cfg.get("closing_direction", {}).get(n, 1.0)) for n in self.joint_names])
        self.palm_center = np.asarray(self.cfg.get("palm_center", (0.0, 0.0, 0.0)), np.float64)
        self.approach_axis = np.asarray(self.cfg.get("approach_axis", (0, 0, -1)), np.float64)
        self.finger_axis = np.asarray(self.cfg.get("finger_axis", (1, 0, 0)), np.float64)
        self._dev: dict[str, _DeviceData] = {}

    # ------------------------------------------------------------------ opening and squeezing
    def open_q(self, q: np.ndarray, angle) -> np.ndarray:
        """Joint angles ``q`` (B, J) [rad] opened by ``angle`` [rad] (a number or one per grasp, (B,)) against each
        joint's closing direction, clipped to the joint limits: the pregrasp of a grasp."""
        a = np.asarray(angle, np.float64)
        return np.clip(q - (a[:, None] if a.ndim else a) * self.closing_direction, self.lower, self.upper)

    def squeeze_q(self, q: np.ndarray, angle: float) -> np.ndarray:
        """Joint angles ``q`` (B, J) [rad] closed by ``angle`` [rad] along each joint's closing direction, clipped
        to the joint limits: the squeeze targets that make the fingers press."""
        return np.clip(q + float(angle) * self.closing_direction, self.lower, self.upper)

    # ------------------------------------------------------------------ helpers
    def _group_of_link(self, link: str) -> int:
        for gi, g in enumerate(self.group_names):
            links = self.cfg["palm"]["links"] if g == "palm" else self.cfg["fingers"][g]["links"]
            if link in links:
                return gi
        return len(self.group_names) - 1  # links outside any group count as palm

    def _point_set(self, rows: list) -> PointSet:
        return PointSet(link=np.array([self.link_index[r[1]] for r in rows], np.int32),
                        points=np.array([r[2:5] for r in rows], np.float64).reshape(-1, 3),
                        normals=np.array([r[5:8] for r in rows], np.float64).reshape(-1, 3),
                        group=np.array([self.group_names.index(r[0]) for r in rows], np.int32))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_links(self) -> int:
        return len(self.link_names)

    def q_from_dict(self, values: dict[str, float], default: np.ndarray | None = None) -> np.ndarray:
        q = (self.canonical_q if default is None else default).copy()
        for k, v in values.items():
            if k not in self.joint_names:
                raise ValueError(f"unknown joint {k!r}; joints are {self.joint_names}")
            q[self.joint_names.index(k)] = v
        return q

    def surface_samples(self, spacing: float = 0.012) -> PointSet:
        """Points on every face of every collision box (edges and corners included), link frame.

        Used as the hand side of the penetration energy (hand points inside the object) and for the
        table/scene terms. Grid spacing in metres; deterministic.
        """
        key = round(float(spacing), 6)
        cache = self.__dict__.setdefault("_surface_cache", {})
        if key in cache:
            return cache[key]
        links, pts, nrms = [], [], []
        for k in range(len(self.box_link)):
            h = self.box_half[k]
            grids = [np.linspace(-h[a], h[a], max(2, int(np.ceil(2 * h[a] / spacing)) + 1)) for a in range(3)]
            for ax in range(3):
                u, v = [a for a in range(3) if a != ax]
                for sgn in (-1.0, 1.0):
                    for a in grids[u]:
                        for b in grids[v]:
                            loc = np.zeros(3)
                            loc[ax], loc[u], loc[v] = sgn * h[ax], a, b
                            n = np.zeros(3)
                            n[ax] = sgn
                            links.append(self.box_link[k])
                            pts.append(self.box_pos[k] + self.box_rot[k] @ loc)
                            nrms.append(self.box_rot[k] @ n)
        pts_a = np.array(pts)
        # edges are shared by two faces: drop exact duplicates per link
        key_rows = np.round(np.concatenate([np.array(links)[:, None], pts_a], 1), 9)
        _, first = np.unique(key_rows, axis=0, return_index=True)
        first = np.sort(first)
        ps = PointSet(link=np.array(links, np.int32)[first], points=pts_a[first], normals=np.array(nrms)[first],
                      group=np.array([self._group_of_link(self.link_names[l]) for l in np.array(links)[first]], np.int32))
        cache[key] = ps
        return ps

    def reach_sphere(self) -> tuple[np.ndarray, float]:
        """(centre, radius) in the root frame of a sphere holding every collision box over the joint range.

        Estimated from 512 seeded random configurations plus the limits and the canonical pose, then grown
        by 5 % + 5 mm (a culling bound for the penetration kernels, not a proof). Cached per hand."""
        if getattr(self, "_reach", None) is None:
            rng = np.random.default_rng(0)
            qs = np.concatenate([rng.uniform(self.lower, self.upper, (512, self.n_joints)), self.lower[None],
                                 self.upper[None], self.canonical_q[None]])
            pos, rot = self.fk_numpy(np.zeros((len(qs), 3)), np.tile(np.eye(3), (len(qs), 1, 1)), qs)
            signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
            pts = []
            for k in range(len(self.box_link)):
                corners = self.box_pos[k] + (signs * self.box_half[k]) @ self.box_rot[k].T
                li = self.box_link[k]
                pts.append(pos[:, li][:, None] + np.einsum("qij,cj->qci", rot[:, li], corners))
            pts = np.concatenate(pts, 1).reshape(-1, 3)
            c = 0.5 * (pts.min(0) + pts.max(0))
            self._reach = (c, float(np.linalg.norm(pts - c, axis=1).max() * 1.05 + 0.005))
        return self._reach[0].copy(), self._reach[1]

    # ------------------------------------------------------------------ NumPy float64 reference
    def fk_numpy(self, wrist_pos, wrist_rot, q) -> tuple[np.ndarray, np.ndarray]:
        """Float64 reference FK: (B,3), (B,3,3), (B,J) -> link_pos (B,L,3), link_rot (B,L,3,3)."""
        wrist_pos = np.asarray(wrist_pos, np.float64).reshape(-1, 3)
        B = wrist_pos.shape[0]
        wrist_rot = np.asarray(wrist_rot, np.float64).reshape(B, 3, 3)
        q = np.asarray(q, np.float64).reshape(B, self.n_joints)
        pos = np.zeros((B, self.n_links, 3))
        rot = np.zeros((B, self.n_links, 3, 3))
        for li, chain in enumerate(self._steps):
            p, R = wrist_pos.copy(), wrist_rot.copy()
            for Rs, t, ax, ji in chain:
                p = p + R @ t
                R = R @ Rs
                if ji >= 0:
                    R = R @ axis_angle(ax, q[:, ji])
            pos[:, li], rot[:, li] = p, R
        return pos, rot

    def points_numpy(self, link_pos, link_rot, ps: PointSet) -> tuple[np.ndarray, np.ndarray]:
        R = link_rot[:, ps.link]
        return link_pos[:, ps.link] + np.einsum("bpij,pj->bpi", R, ps.points), np.einsum("bpij,pj->bpi", R, ps.normals)

    # ------------------------------------------------------------------ Warp
    def device_data(self, device=None) -> _DeviceData:
        dev = resolve_device(device)
        key = str(dev)
        if key not in self._dev:
            sr, sp, sa, sj, sact = self._step_np
            sets = {}
            for name, ps in list(self.contacts.items()) + [("spheres", self.spheres)]:
                sets[name] = (wp.array(ps.link, dtype=int, device=dev), wp.array(ps.points.astype(np.float32), dtype=wp.vec3, device=dev),
                              wp.array(ps.normals.astype(np.float32), dtype=wp.vec3, device=dev))
            self._dev[key] = _DeviceData(
                wp.array(sr, dtype=wp.mat33, device=dev), wp.array(sp, dtype=wp.vec3, device=dev),
                wp.array(sa, dtype=wp.vec3, device=dev), wp.array(sj, dtype=int, device=dev),
                wp.array(sact, dtype=float, device=dev), sets)
        return self._dev[key]

    @staticmethod
    def _as_wp(x, dtype, device, shape_last=None):
        if isinstance(x, wp.array):
            return x
        x = np.ascontiguousarray(np.asarray(x, dtype=np.float32))
        return wp.array(x, dtype=dtype, device=device)

    def fk(self, wrist_pos, wrist_rot6, q, device=None, requires_grad: bool = False) -> FKResult:
        """Batched FK on a Warp device.

        Args:
            wrist_pos: (B, 3) wrist translation [m] (wp.array of vec3 or array-like).
            wrist_rot6: (B, 6) wrist rotation as 6-D (first two columns of R) (wp.array2d or array-like);
                use :func:`matrix_to_rot6d` to convert matrices.
            q: (B, J) joint angles [rad] in :attr:`joint_names` order.
            requires_grad: allocate outputs with gradients (inputs passed as wp arrays keep their own flag).
        Launches inside an active ``wp.Tape`` are differentiable end to end.
        """
        dev = resolve_device(device)
        wpos = self._as_wp(wrist_pos, wp.vec3, dev)
        wr6 = self._as_wp(wrist_rot6, float, dev)
        qq = self._as_wp(q, float, dev)
        B = wpos.shape[0]
        if wr6.shape != (B, 6) or qq.shape != (B, self.n_joints):
            raise ValueError(f"fk expects wrist_pos (B,3), wrist_rot6 (B,6), q (B,{self.n_joints}); "
                             f"got {wpos.shape}, {wr6.shape}, {qq.shape}")
        d = self.device_data(dev)
        from ..kernels import kinematics

        pos = wp.zeros((B, self.n_links), dtype=wp.vec3, device=dev, requires_grad=requires_grad)
        rot = wp.zeros((B, self.n_links), dtype=wp.mat33, device=dev, requires_grad=requires_grad)
        kinematics.launch_fk(wpos, wr6, qq, d.step_rot, d.step_pos, d.step_axis, d.step_joint, d.step_active,
                             pos, rot, device=dev)
        return FKResult(pos, rot)

    def points(self, fk: FKResult, which: str = "power", requires_grad: bool = False) -> tuple[wp.array, wp.array]:
        """World positions and normals (B, P) of a point set: "power", "precision" or "spheres"."""
        dev = fk.link_pos.device
        d = self.device_data(dev)
        if which not in d.point_sets:
            raise ValueError(f"unknown point set {which!r}; available: {sorted(d.point_sets)}")
        link, local, nrm = d.point_sets[which]
        B = fk.link_pos.shape[0]
        pos = wp.zeros((B, link.shape[0]), dtype=wp.vec3, device=dev, requires_grad=requires_grad)
        nout = wp.zeros((B, link.shape[0]), dtype=wp.vec3, device=dev, requires_grad=requires_grad)
        from ..kernels import kinematics

        kinematics.launch_link_points(fk.link_pos, fk.link_rot, link, local, nrm, pos, nout, device=dev)
        return pos, nout

    # ------------------------------------------------------------------ Newton
    def add_to_newton(self, builder, xform=None, **add_urdf_kwargs) -> dict[str, int]:
        """Add this hand to a ``newton.ModelBuilder`` from the same URDF; returns joint name -> coord index.

        ``add_urdf_kwargs`` go to ``ModelBuilder.add_urdf`` (``floating``, ``base_joint``, ...).
        """
        import newton

        if xform is None:
            xform = wp.transform_identity()
        j0 = builder.joint_count
        builder.add_urdf(str(self.urdf_path), xform=xform, **add_urdf_kwargs)
        out = {}
        for j in range(j0, builder.joint_count):
            label = builder.joint_label[j] if hasattr(builder, "joint_label") else builder.joint_key[j]
            short = str(label).split("/")[-1]
            if short in self.joint_names and builder.joint_type[j] == newton.JointType.REVOLUTE:
                out[short] = builder.joint_q_start[j]
        missing = set(self.joint_names) - set(out)
        if missing:
            raise HandConfigError(f"Newton's URDF import lacks joints {sorted(missing)}")
        return out


def load_hand(hand: str | Path | HandModel = "leap") -> HandModel:
    """A :class:`HandModel` from a built-in name ("leap"), a config path, or an existing model (cached)."""
    if isinstance(hand, HandModel):
        return hand
    key = str(hand)
    if key not in _HAND_CACHE:
        _HAND_CACHE[key] = HandModel(hand)
    return _HAND_CACHE[key]


_HAND_CACHE: dict[str, HandModel] = {}
