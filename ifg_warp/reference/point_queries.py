"""Brute-force point-to-mesh queries in PyTorch for the reference energy: closest points over every face
(Ericson's regions, as Warp's ``closest_point_to_triangle``), pseudo-normal and winding-number signs, and the
wall of a shell (``ObjectMesh.sign_mode == "shell"``: the distance to the surface minus half the wall thickness)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .kinematics import as_float32

NEAR_QUERY = 0.01  # [m] same first-pass radius as the Warp kernels (does not change results)


@dataclass
class TorchMesh:
    """Triangle mesh tensors for brute-force queries (float32-rounded vertices, in ``dtype``)."""

    tri: torch.Tensor  # (F,3,3) vertices of each face
    normal: torch.Tensor  # (F,3) unit face normals (normalize(cross(b - a, c - a)))
    sliver: torch.Tensor  # (F,) bool: faces Warp's signed queries skip
    eps: float  # Warp's epsilon_min_dist = 1e-3 * mean edge length [m]
    winding: bool
    lo: torch.Tensor  # (3,) bounding box (grown by ``shell``)
    hi: torch.Tensor
    shell: float = 0.0  # half wall thickness of a shell [m] (0: a solid, signed by normals or winding number)

    @classmethod
    def from_arrays(cls, vertices, faces, winding: bool, dtype, device, shell: float = 0.0) -> "TorchMesh":
        v = as_float32(vertices)
        f = np.asarray(faces, np.int64).reshape(-1, 3)
        tri = v[f]
        e0, e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], tri[:, 2] - tri[:, 1]
        cr = np.cross(e0, e1)
        ln = np.linalg.norm(cr, axis=1)
        esum = (e0 * e0).sum(1) + (e1 * e1).sum(1) + (e2 * e2).sum(1)
        sliver = ln / np.maximum(esum, 1e-300) < 1e-6
        nrm = cr / np.maximum(ln, 1e-300)[:, None]
        mean_edge = (np.linalg.norm(e0, axis=1) + np.linalg.norm(e1, axis=1) + np.linalg.norm(e2, axis=1)).sum() / (3 * len(f))
        t = lambda a: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
        h = float(np.float32(shell))
        return cls(t(tri), t(nrm), torch.as_tensor(sliver, device=device), float(mean_edge) * 1e-3, bool(winding),
                   t(v.min(0) - h), t(v.max(0) + h), h)

    @classmethod
    def from_object(cls, obj, dtype, device) -> "TorchMesh":
        m = obj.trimesh
        return cls.from_arrays(m.vertices, m.faces, obj.use_winding, dtype, device, shell=obj.half_thickness)

    @property
    def n_faces(self) -> int:
        return int(self.tri.shape[0])


def closest_point_triangles(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor, c: torch.Tensor):
    """Ericson's closest point on triangle (a, b, c) to p, broadcasting over leading dims.

    Returns barycentric weights (v, w) of b and c (the closest point is a + v (b - a) + w (c - a)),
    with the same region tests and order as Warp's ``closest_point_to_triangle``.
    """
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    return _ericson(d1, d2, d3, d4, d5, d6)


def _ericson(d1, d2, d3, d4, d5, d6):
    zero, one = torch.zeros_like(d1), torch.ones_like(d1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    den = va + vb + vc
    den = torch.where(den == 0, one, den)
    v, w = vb / den, vc / den  # interior (default)
    # edge bc
    dbc = (d4 - d3) + (d5 - d6)
    m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    wbc = (d4 - d3) / torch.where(dbc == 0, one, dbc)
    v, w = torch.where(m, 1.0 - wbc, v), torch.where(m, wbc, w)
    # edge ac
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    dac = d2 - d6
    v, w = torch.where(m, zero, v), torch.where(m, d2 / torch.where(dac == 0, one, dac), w)
    # vertex c
    m = (d6 >= 0) & (d5 <= d6)
    v, w = torch.where(m, zero, v), torch.where(m, one, w)
    # edge ab
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    dab = d1 - d3
    v, w = torch.where(m, d1 / torch.where(dab == 0, one, dab), v), torch.where(m, zero, w)
    # vertex b
    m = (d3 >= 0) & (d4 <= d3)
    v, w = torch.where(m, one, v), torch.where(m, zero, w)
    # vertex a
    m = (d1 <= 0) & (d2 <= 0)
    v, w = torch.where(m, zero, v), torch.where(m, zero, w)
    return v, w


@dataclass
class MeshQuery:
    """Result of :func:`mesh_query` for P points (constants: no autograd history).

    closest (P,3), face (P,) long, normal (P,3) face normal of ``face``, dist (P,) unsigned distance,
    sign (P,) +1 outside / -1 inside (1 for unsigned queries), hit (P,) bool (dist < max_dist),
    ties (P,K) long: faces within ``tie_tol`` of the minimum (-1 padded; ``face`` is the lowest of them).
    """

    closest: torch.Tensor
    face: torch.Tensor
    normal: torch.Tensor
    dist: torch.Tensor
    sign: torch.Tensor
    hit: torch.Tensor
    ties: torch.Tensor


@torch.no_grad()
def mesh_query(points: torch.Tensor, mesh: TorchMesh, max_dist, signed: bool = True, k: int = 32,
               chunk_elems: int = 1 << 21, tie_tol: float = 1e-7) -> MeshQuery:
    """Brute-force closest point, face, normal and sign of ``points`` (P,3) on ``mesh``.

    ``max_dist`` is a float or a (P,) tensor. A first pass ranks all faces by a cheap expanded squared
    distance and keeps ``k`` candidates per point; the candidates are then evaluated exactly.
    """
    P = points.shape[0]
    dev, dt = points.device, points.dtype
    tri = mesh.tri
    F = tri.shape[0]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac = b - a, c - a
    ab2, ac2, abac = (ab * ab).sum(-1), (ac * ac).sum(-1), (ab * ac).sum(-1)
    aab, aac, bab, bac, cab, cac = ((a * ab).sum(-1), (a * ac).sum(-1), (b * ab).sum(-1), (b * ac).sum(-1),
                                    (c * ab).sum(-1), (c * ac).sum(-1))
    a2 = (a * a).sum(-1)
    big = torch.finfo(dt).max / 4
    kk = min(k, F)
    cand = torch.empty((P, kk), dtype=torch.long, device=dev)
    step = max(1, chunk_elems // max(F, 1))
    for s in range(0, P, step):
        x = points[s:s + step]
        pab, pac = x @ ab.T, x @ ac.T
        d1, d2 = pab - aab, pac - aac
        v, w = _ericson(d1, d2, pab - bab, pac - bac, pab - cab, pac - cac)
        ap2 = (x * x).sum(-1, keepdim=True) - 2.0 * (x @ a.T) + a2
        dist2 = ap2 - 2 * v * d1 - 2 * w * d2 + v * v * ab2 + 2 * v * w * abac + w * w * ac2
        if signed:
            dist2 = torch.where(mesh.sliver[None], big, dist2)
        cand[s:s + step] = torch.topk(dist2, kk, dim=1, largest=False).indices
    # exact evaluation of the candidates
    t = tri[cand]  # (P,kk,3,3)
    ta, tb, tc = t[..., 0, :], t[..., 1, :], t[..., 2, :]
    xp = points[:, None, :]
    v, w = closest_point_triangles(xp, ta, tb, tc)
    cl = ta + v[..., None] * (tb - ta) + w[..., None] * (tc - ta)
    dist = torch.linalg.vector_norm(xp - cl, dim=-1)
    if signed:
        dist = torch.where(mesh.sliver[cand], big, dist)
    dmin = dist.min(dim=1).values
    tied = dist <= dmin[:, None] + tie_tol
    face_of = torch.where(tied, cand, torch.full_like(cand, F + 1))
    j = face_of.argmin(dim=1)
    face = cand.gather(1, j[:, None])[:, 0]
    closest = cl[torch.arange(P, device=dev), j]
    ties = torch.where(tied, cand, torch.full_like(cand, -1))
    sign = torch.ones(P, dtype=dt, device=dev)
    normal = mesh.normal[face]
    if signed and mesh.shell > 0:  # the wall around a shell: as kernels.sdf.mesh_query_signed
        h = mesh.shell
        u = torch.where((dmin > 1e-6)[:, None], (points - closest) / dmin.clamp(min=1e-30)[:, None], normal)
        hit = dmin < max_dist
        sign = torch.where(dmin < h, -sign, sign)
        return MeshQuery(closest + h * u, face, u, (dmin - h).abs(), sign, hit, ties)
    if signed:
        if mesh.winding:
            wn = winding_number(points, mesh, chunk_elems)
            sign = torch.where(wn > 0.5, -sign, sign)
        else:
            eps = mesh.eps
            near = dist < dmin[:, None] + eps
            e0, e1, e2 = tb - ta, tc - ta, tc - tb
            cpa, cpb, cpc = cl - ta, cl - tb, cl - tc
            lpa, lpb, lpc = (cpa * cpa).sum(-1), (cpb * cpb).sum(-1), (cpc * cpc).sum(-1)

            def ang(x, y):
                x = x / torch.linalg.vector_norm(x, dim=-1, keepdim=True)
                y = y / torch.linalg.vector_norm(y, dim=-1, keepdim=True)
                return torch.arccos(torch.clamp((x * y).sum(-1), -1.0, 1.0))

            n0, n1, n2 = (e0 * e0).sum(-1), (e1 * e1).sum(-1), (e2 * e2).sum(-1)
            on_edge = ((lpa * n0 - (e0 * cpa).sum(-1) ** 2 < eps * eps * n0)
                       | (lpb * n2 - (e2 * cpb).sum(-1) ** 2 < eps * eps * n2)
                       | (lpa * n1 - (e1 * cpa).sum(-1) ** 2 < eps * eps * n1))
            wgt = torch.where(on_edge, math.pi, 2.0 * math.pi)
            wgt = torch.where(lpc < eps * eps, ang(-e1, -e2), wgt)
            wgt = torch.where(lpb < eps * eps, ang(e2, -e0), wgt)
            wgt = torch.where(lpa < eps * eps, ang(e0, e1), wgt)
            wgt = torch.where(near, wgt, torch.zeros_like(wgt))
            awn = (wgt[..., None] * mesh.normal[cand]).sum(1)
            sign = torch.where(((awn * (points - closest)).sum(-1)) > 0, sign, -sign)
    hit = dmin < max_dist
    return MeshQuery(closest, face, normal, dmin, sign, hit, ties)


@torch.no_grad()
def winding_number(points: torch.Tensor, mesh: TorchMesh, chunk_elems: int = 1 << 21) -> torch.Tensor:
    """Exact generalised winding number (sum of signed solid angles / 4 pi, Van Oosterom-Strackee) of (P,3) points."""
    P, F = points.shape[0], mesh.n_faces
    out = torch.empty(P, dtype=points.dtype, device=points.device)
    step = max(1, chunk_elems // max(F, 1))
    for s in range(0, P, step):
        x = points[s:s + step, None, None, :]
        r = mesh.tri[None] - x  # (p,F,3,3)
        ra, rb, rc = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        la, lb, lc = (torch.linalg.vector_norm(u, dim=-1) for u in (ra, rb, rc))
        det = (ra * torch.linalg.cross(rb, rc, dim=-1)).sum(-1)
        den = la * lb * lc + (ra * rb).sum(-1) * lc + (rb * rc).sum(-1) * la + (rc * ra).sum(-1) * lb
        out[s:s + step] = (2.0 * torch.atan2(det, den)).sum(-1) / (4.0 * math.pi)
    return out


def signed_distance(x: torch.Tensor, q: MeshQuery) -> torch.Tensor:
    """d = sign |x - c| with c constant (envelope theorem); on the surface d = (x - c) . n, as in the kernels."""
    diff = x - q.closest
    r2 = (diff * diff).sum(-1)
    r = torch.sqrt(torch.clamp(r2, min=1e-30))
    on = r2 < 1e-18
    return torch.where(on, (diff * q.normal).sum(-1), q.sign * r)


def unsigned_distance(x: torch.Tensor, q: MeshQuery) -> torch.Tensor:
    diff = x - q.closest
    r2 = (diff * diff).sum(-1)
    r = torch.sqrt(torch.clamp(r2, min=1e-30))
    return torch.where(r2 < 1e-18, torch.zeros_like(r), r)


