"""Random tabletop scenes: 3-4 objects drawn from the built-in (and real-set) objects, each turned onto a resting
pose, placed on the table with a gap between their footprints, then (optionally) dropped and settled in Newton."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config_io import Checks, ConfigIO
from ..enums import RestPose
from ..objects import list_builtin_objects
from ..objects.real_set import package_available, real_object, real_object_names
from .meshes import load_scene_object, object_frame_shift
from .placement import footprint, footprints_apart
from .scene import SceneCfgError, SceneError, SceneObject, Table, TableScene
from .settle import SettleCfg, settle_scene


@dataclass
class SceneGenCfg(ConfigIO):
    """Options of :func:`random_scene`.

    Attributes:
        n_objects: (min, max) objects per scene (the paper's clutter: 3-4).
        objects: the pool, entries ``"builtin:<name>"``, ``"real:<name>"`` or a bare built-in name; empty: every
            built-in object.
        real: also draw from every real-set object whose package is installed (:mod:`ifg_warp.objects.real_set`).
        repeat: an object of the pool may appear more than once in a scene.
        scale: (min, max) of the uniform scale drawn per object [-].
        table: the table.
        area: (x, y) side lengths of the rectangle, centred on the table, that the footprints must lie in [m].
        gap: least distance between two footprints (convex hulls seen from above) [m].
        rest: "natural" (the object frame's upright pose, then a random yaw) or "stable" (a resting pose of
            ``trimesh.poses.compute_stable_poses`` drawn by its probability, then a random yaw).
        max_tries: positions tried per object before the whole scene is drawn again.
        max_restarts: scenes drawn again before :func:`random_scene` gives up (a :class:`SceneError`).
        settle: drop the objects and let them settle on the table in Newton (:func:`settle_scene`).
        settling: the settling options.
    """

    n_objects: tuple[int, int] = (3, 4)
    objects: tuple[str, ...] = ()
    real: bool = False
    repeat: bool = False
    scale: tuple[float, float] = (1.0, 1.0)
    table: tuple[float, float] = (0.8, 0.6)
    area: tuple[float, float] = (0.6, 0.45)
    gap: float = 0.02
    rest: RestPose = RestPose.NATURAL
    max_tries: int = 200
    max_restarts: int = 20
    settle: bool = True
    settling: SettleCfg = field(default_factory=SettleCfg)

    error_type = SceneCfgError

    def __post_init__(self) -> None:
        c = Checks(self)
        c.interval("n_objects", lo=1, hi=64)
        lo, hi = self.n_objects
        if lo != int(lo) or hi != int(hi):
            c.fail("n_objects", self.n_objects, "(min, max) integers")
        c.set("n_objects", (int(lo), int(hi)))
        if isinstance(self.objects, str):
            c.fail("objects", self.objects, "a list of object names")
        c.set("objects", tuple(self.objects))
        for entry in self.objects:
            pool_entry(entry)  # raises naming the entry
        c.flag("real", "repeat", "settle")
        c.interval("scale", lo=1e-3)
        if self.scale[0] <= 0:
            c.fail("scale", self.scale, "(min, max) with 0 < min <= max")
        c.vector("table", 2, lo=1e-3)
        c.vector("area", 2, lo=1e-3)
        if self.area[0] > self.table[0] + 1e-12 or self.area[1] > self.table[1] + 1e-12:
            c.fail("area", self.area, f"side lengths within the table's {self.table}")
        c.nonnegative("gap")
        c.option("rest", RestPose)
        c.integer("max_tries", "max_restarts", lo=1)
        c.nested("settling", SettleCfg)

    def pool(self) -> list[tuple[str, str]]:
        """The objects to draw from as ``(source, name)`` pairs, ``source`` "builtin" or "real"."""
        out = [pool_entry(e) for e in self.objects] or [("builtin", n) for n in list_builtin_objects()]
        if self.real:
            out += [("real", n) for n in real_object_names() if package_available(real_object(n).package)]
        seen, uniq = set(), []
        for e in out:
            if e not in seen:
                seen.add(e)
                uniq.append(e)
        return uniq


def pool_entry(entry) -> tuple[str, str]:
    """``"builtin:mug"`` / ``"real:teapot"`` / ``"mug"`` (a built-in) -> ``(source, name)``; a
    :class:`SceneError` naming the entry when no such object exists."""
    if not isinstance(entry, str) or not entry:
        raise SceneCfgError(f"SceneGenCfg.objects entries must be 'builtin:<name>', 'real:<name>' or a built-in "
                            f"name, got {entry!r}")
    src, _, name = entry.rpartition(":")
    src = src or "builtin"
    if src == "builtin" and name in list_builtin_objects():
        return src, name
    if src == "real" and name in real_object_names():
        return src, name
    raise SceneCfgError(f"SceneGenCfg.objects entry {entry!r} names no object; built-in: {list_builtin_objects()}, "
                        f"real (prefix 'real:'): {real_object_names()}")


def rest_rotation(mesh, rest: RestPose, rng: np.random.Generator) -> np.ndarray:
    """(3, 3) rotation that puts ``mesh`` (object frame) on a resting pose: upright (identity) or one of trimesh's
    stable poses drawn by probability, turned by a uniform random yaw."""
    R = np.eye(3)
    if rest == RestPose.STABLE:
        import trimesh

        tm = getattr(mesh, "trimesh", mesh)
        transforms, probs = trimesh.poses.compute_stable_poses(tm.convex_hull, n_samples=1)
        if len(probs):
            k = int(rng.choice(len(probs), p=np.asarray(probs) / np.sum(probs)))
            R = np.asarray(transforms[k])[:3, :3]
    yaw = float(rng.uniform(-math.pi, math.pi))
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R


def random_scene(cfg: SceneGenCfg | None = None, seed: int = 0, *, name: str | None = None,
                 device=None) -> TableScene:
    """A random tabletop scene: ``cfg.n_objects`` objects of ``cfg.pool()`` on resting poses, their footprints
    ``cfg.gap`` apart inside ``cfg.area``, settled in Newton when ``cfg.settle``. The same ``cfg`` and ``seed``
    give the same scene.

    Raises :class:`SceneError` when the objects do not fit (a larger ``area``, fewer objects or a smaller ``gap``
    helps)."""
    from ..runtime.args import check_cfg, check_seed

    cfg = check_cfg(cfg, SceneGenCfg, error=SceneError)
    seed = check_seed(seed, "seed", error=SceneError)
    pool = cfg.pool()
    lo, hi = cfg.n_objects
    if not cfg.repeat and len(pool) < lo:
        raise SceneError(f"the pool holds {len(pool)} objects, fewer than n_objects min {lo} (set repeat=True or "
                         "add objects)")
    rng = np.random.default_rng(seed)
    table = Table(size=cfg.table)
    half = 0.5 * np.asarray(cfg.area)
    centre = np.asarray(table.center)
    meshes: dict = {}
    for _ in range(cfg.max_restarts):
        n = int(rng.integers(lo, hi + 1))
        if not cfg.repeat:
            n = min(n, len(pool))
        picks = rng.choice(len(pool), size=n, replace=cfg.repeat)
        draws = []
        for k in picks:
            src, nm = pool[int(k)]
            scale = float(rng.uniform(*cfg.scale))
            probe = SceneObject(id="probe", **{src: nm}, scale=scale)
            key = (src, nm, scale)
            if key not in meshes:
                meshes[key] = load_scene_object(TableScene(table, [probe]), probe, device=device)
            mesh = meshes[key]
            R = rest_rotation(mesh, cfg.rest, rng)
            v = np.asarray(mesh.trimesh.vertices) @ R.T
            shift = object_frame_shift(v)
            fp = footprint((v + shift)[:, :2])
            draws.append((src, nm, scale, R, shift, fp))
        draws.sort(key=lambda d: -float(np.prod(np.ptp(d[5], axis=0))))  # the largest footprint first
        placed = _place(draws, half, centre, cfg, rng)
        if placed is not None:
            break
    else:
        raise SceneError(f"could not place {lo}-{hi} objects {cfg.gap} m apart in an area of {cfg.area} m after "
                         f"{cfg.max_restarts} draws; enlarge SceneGenCfg.area / table, lower gap or n_objects")
    ids: dict[str, int] = {}
    objects = []
    for (src, nm, scale, R, shift, _), xy in zip(draws, placed):
        ids[nm] = ids.get(nm, 0) + 1
        oid = nm if ids[nm] == 1 else f"{nm}_{ids[nm]}"
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = shift + np.array([xy[0], xy[1], table.height])
        objects.append(SceneObject(id=oid, **{src: nm}, scale=scale).with_pose(T))
    scene = TableScene(table, objects, name or f"scene_{seed}")
    if cfg.settle:
        scene = settle_scene(scene, cfg.settling).scene
    return scene


def _place(draws, half, centre, cfg: SceneGenCfg, rng) -> list[np.ndarray] | None:
    """Footprint positions (x, y) for every draw, or None when one does not fit in ``cfg.max_tries`` tries."""
    placed_fp, out = [], []
    for *_, fp in draws:
        lo_fp, hi_fp = fp.min(0), fp.max(0)
        lo, hi = centre - half - lo_fp, centre + half - hi_fp  # footprint inside the area
        if np.any(lo > hi):
            return None
        for _ in range(cfg.max_tries):
            xy = rng.uniform(lo, hi)
            cand = fp + xy
            if all(footprints_apart(cand, other, cfg.gap) for other in placed_fp):
                placed_fp.append(cand)
                out.append(xy)
                break
        else:
            return None
    return out
