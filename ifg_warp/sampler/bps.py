"""Basis point set (BPS) features of point clouds: a fixed set of basis points in a ball and, per basis point, the
distance to the nearest point of the cloud (Prokudin et al. 2019; Get a Grip's observation encoding).

The basis is drawn once from its seed (uniform in the ball) and travels with every checkpoint (:meth:`Bps.to_dict`),
so a model always sees the features of the basis it was trained on; :meth:`Bps.digest` names a basis in one string.
The encoding runs as a Warp kernel (:func:`ifg_warp.kernels.bps.launch_bps_encode`) on the CPU or a GPU.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from ..config_io import Checks, ConfigIO


class BpsError(ValueError):
    """A basis or a cloud that cannot be encoded (empty basis, NaN points, a basis that does not match)."""


@dataclass
class BpsCfg(ConfigIO):
    """The basis point set.

    Attributes:
        n_points: basis points (4,096 as Get a Grip).
        radius: radius of the ball the basis points are drawn in [m] (0.3 as Get a Grip).
        center: centre of the ball in the cloud's frame [m]. The sampler expresses clouds in a frame centred on
            the cloud (see :mod:`ifg_warp.sampler.observations`), hence the origin.
        seed: seed of the draw (the same seed gives the same basis on every machine).
        empty_value: the feature of every basis point for a cloud with no point [m].
    """

    n_points: int = 4096
    radius: float = 0.3
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0
    empty_value: float = 1.0

    def __post_init__(self) -> None:
        c = Checks(self)
        c.integer("n_points", lo=1)
        c.positive("radius")
        c.vector("center", 3)
        c.integer("seed", lo=0)
        c.positive("empty_value")


def ball_points(n: int, radius: float, center, seed: int) -> np.ndarray:
    """(n, 3) float64 points uniform in the ball of ``radius`` [m] around ``center``, drawn with NumPy's PCG64."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    r = radius * rng.random(n) ** (1.0 / 3.0)
    return np.asarray(center, np.float64) + d * r[:, None]


@dataclass
class BpsResult:
    """BPS features of B clouds: ``dist`` (B, N) float32 [m], ``offset`` (B, N, 3) float32 [m] (nearest point minus
    basis point) or None, ``counts`` (B,) points per cloud."""

    dist: np.ndarray
    offset: np.ndarray | None
    counts: np.ndarray


class Bps:
    """A basis point set and its encoder. ``Bps(cfg)`` draws the basis of ``cfg``; :meth:`from_dict` restores a
    stored one."""

    def __init__(self, cfg: BpsCfg | None = None, basis: np.ndarray | None = None):
        self.cfg = cfg or BpsCfg()
        if basis is None:
            basis = ball_points(self.cfg.n_points, self.cfg.radius, self.cfg.center, self.cfg.seed)
        basis = np.asarray(basis, np.float32)
        if basis.ndim != 2 or basis.shape[1] != 3 or len(basis) == 0:
            raise BpsError(f"a BPS basis is an (N, 3) array of N >= 1 points, got shape {basis.shape}")
        if not np.isfinite(basis).all():
            raise BpsError("the BPS basis holds NaN or inf")
        self.basis = basis
        self._device_basis: dict = {}

    @property
    def n_points(self) -> int:
        return int(len(self.basis))

    def digest(self) -> str:
        """SHA-256 (first 16 hex digits) of the basis coordinates: equal digests, equal features."""
        return hashlib.sha256(np.ascontiguousarray(self.basis, np.float32).tobytes()).hexdigest()[:16]

    def to_dict(self) -> dict:
        """The basis and its config as plain values (a checkpoint stores this)."""
        return {"cfg": self.cfg.to_dict(), "basis": self.basis.copy(), "digest": self.digest()}

    @classmethod
    def from_dict(cls, d: dict) -> Bps:
        """The basis stored by :meth:`to_dict`; a :class:`BpsError` when its digest does not match its points."""
        try:
            bps = cls(BpsCfg.from_dict(dict(d["cfg"])), np.asarray(d["basis"]))
        except KeyError as e:
            raise BpsError(f"a stored BPS needs 'cfg' and 'basis', missing {e}") from e
        if "digest" in d and str(d["digest"]) != bps.digest():
            raise BpsError(f"the stored BPS basis is corrupt: digest {bps.digest()} != recorded {d['digest']}")
        return bps

    def encode(self, clouds, *, offsets: bool = False, device=None) -> BpsResult:
        """BPS features of one cloud ((P, 3) array) or a list of clouds, in the basis' frame [m].

        Returns a :class:`BpsResult` with B = 1 for a single cloud. A cloud with NaN or inf points is a
        :class:`BpsError`; an empty cloud gets ``cfg.empty_value`` everywhere.
        """
        import warp as wp

        from ..kernels.bps import launch_bps_encode
        from ..runtime import init_warp, resolve_device

        if isinstance(clouds, np.ndarray) and clouds.ndim == 2:
            clouds = [clouds]
        arrs = []
        for i, c in enumerate(clouds):
            a = np.asarray(c, np.float32).reshape(-1, 3) if np.size(c) else np.zeros((0, 3), np.float32)
            if not np.isfinite(a).all():
                raise BpsError(f"cloud {i} holds NaN or inf points: drop them (e.g. a[np.isfinite(a).all(1)]) first")
            arrs.append(a)
        if not arrs:
            raise BpsError("no cloud to encode")
        init_warp()
        dev = resolve_device(device)
        counts = np.array([len(a) for a in arrs], np.int32)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
        pts = np.concatenate(arrs) if counts.sum() else np.zeros((1, 3), np.float32)
        key = str(dev)
        if key not in self._device_basis:
            self._device_basis[key] = wp.array(self.basis, dtype=wp.vec3, device=dev)
        B, N = len(arrs), self.n_points
        dist = wp.empty((B, N), dtype=float, device=dev)
        off = wp.empty((B, N), dtype=wp.vec3, device=dev) if offsets else None
        launch_bps_encode(wp.array(pts, dtype=wp.vec3, device=dev), wp.array(starts, dtype=wp.int32, device=dev),
                          wp.array(counts, dtype=wp.int32, device=dev), self._device_basis[key],
                          self.cfg.empty_value, dist, off, device=dev)
        return BpsResult(dist=dist.numpy(), offset=None if off is None else off.numpy(), counts=counts)
