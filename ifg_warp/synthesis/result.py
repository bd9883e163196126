"""What the grasp-synthesis stage returns."""

from __future__ import annotations

import numpy as np
from dataclasses import dataclass

from ..hand import GraspSet
from .config import ValidityCfg


@dataclass
class GraspResult:
    """Optimised grasps (B of them) with everything needed downstream.

    Attributes:
        grasps: :class:`GraspSet` (wrist pose in the object frame, grasp/pregrasp/squeeze joints + names).
        energy: (B,) total energy; terms: {name: (B,)} weighted-free per-term energies.
        contact_points, contact_normals: (B, n, 3) contact positions on the hand and the object's outward
            normals at their closest points (object frame).
        contact_distance: (B, n) signed distances of the contacts [m].
        contact_on_region: (B, n) whether the closest object face of each contact is in ``region_faces``.
        max_penetration: (B,) deepest interpenetration [m], measured with the dense samples of ``validity``
            (``check_hand_spacing``, ``check_object_samples``), not the optimiser's sparser ones.
        valid: (B,) bool against ``validity`` thresholds; validity: the thresholds used.
        region_faces: the region used (None = whole object).
        timings: seconds spent in init / optimisation / evaluation; history: (n_iters//10+1,) mean energy.
        scene_penetration: (B,) deepest depth [m] of the hand in the obstacles (a scene's neighbours, below its
            table) by the dense check, or None when optimised without obstacles.
    """

    grasps: GraspSet
    energy: np.ndarray
    terms: dict
    contact_points: np.ndarray
    contact_normals: np.ndarray
    contact_distance: np.ndarray
    contact_on_region: np.ndarray
    max_penetration: np.ndarray
    valid: np.ndarray
    validity: ValidityCfg
    region_faces: np.ndarray | None
    timings: dict
    history: np.ndarray
    contact_idx: np.ndarray
    scene_penetration: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.energy)

    def best_first(self) -> np.ndarray:
        """Grasp indices, valid grasps first, each group by increasing energy (ties keep their order)."""
        return np.lexsort((np.arange(len(self)), self.energy, ~self.valid))

    def subset(self, idx) -> "GraspResult":
        """The grasps ``idx`` (integer indices or a (B,) boolean mask), in that order; ``timings``, ``history``,
        ``validity`` and ``region_faces`` are the batch's and stay as they are."""
        a = np.asarray(idx)
        if a.dtype == bool:
            if a.shape != (len(self),):
                raise ValueError(f"subset: a boolean mask must have shape ({len(self)},), got {a.shape}")
            a = np.nonzero(a)[0]
        a = a.astype(np.int64).reshape(-1)
        if a.size and (a.min() < 0 or a.max() >= len(self)):
            raise ValueError(f"subset: indices out of range [0, {len(self)})")
        return GraspResult(
            grasps=self.grasps.subset(a), energy=self.energy[a], terms={k: v[a] for k, v in self.terms.items()},
            contact_points=self.contact_points[a], contact_normals=self.contact_normals[a],
            contact_distance=self.contact_distance[a], contact_on_region=self.contact_on_region[a],
            max_penetration=self.max_penetration[a], valid=self.valid[a], validity=self.validity,
            region_faces=self.region_faces, timings=dict(self.timings), history=self.history,
            contact_idx=self.contact_idx[a],
            scene_penetration=None if self.scene_penetration is None else self.scene_penetration[a])

    def summary(self) -> dict:
        v = self.valid
        on = self.contact_on_region[v].mean() if v.any() else float("nan")
        return {
            "n_grasps": int(len(v)), "n_valid": int(v.sum()),
            "median_max_penetration_mm": float(np.median(self.max_penetration) * 1e3),
            "median_contact_distance_mm": float(np.median(np.abs(self.contact_distance)) * 1e3),
            "valid_contacts_on_region": float(on),
            "median_fc": float(np.median(self.terms["fc"])),
            "seconds": dict(self.timings),
        }


