"""The units of work of a dataset: every (object, prompt, scale, seed) of a :class:`DatasetCfg`, each named by a
stable id (a hash of the object file's content, the mesh options, the prompt, the scale and the seed).

A unit is plain data (:class:`Unit`): what a worker needs besides the config to compute its shard, so the same
(config, unit) gives the same shard in any process, in any order.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from .config import MESH_SUFFIXES, SOURCE_KEYS, DatasetCfg, DatasetCfgError

#: the prefix of a built-in object source
BUILTIN = "builtin:"
#: the prefix of a scene unit's source (the scene file; the unit's prompt names its target)
SCENE = "scene:"


@dataclass(frozen=True)
class MeshSource:
    """One object of the dataset: where its mesh comes from and how it is read.

    Attributes:
        object_id: the object's name in the dataset (file stem or built-in name; made unique with a hash suffix
            when two sources share a stem).
        source: absolute mesh file path, or ``builtin:NAME``.
        file_sha256: SHA-256 (hex) of the mesh file's bytes (of the built-in mesh's float64 vertices and int64
            faces for a built-in object).
        units, up_axis, scale, simplify_to, mass: the mesh options (see :class:`DatasetCfg`); ``mass`` in kg.
    """

    object_id: str
    source: str
    file_sha256: str
    units: str
    up_axis: str
    scale: float
    simplify_to: int | None
    mass: float | None


@dataclass(frozen=True)
class Unit:
    """One unit of work: an object (its :class:`MeshSource` fields), a prompt, a scale factor and a seed.

    Attributes:
        unit_id: 16 hex digits of SHA-256 over the object's file hash and mesh options, the prompt, the scale and
            the seed (not over the path: moving the files keeps the ids).
        mesh: the object.
        prompt: the part to hold.
        scale: the dataset's scale factor for this unit (applied after ``mesh.units`` and ``mesh.scale``) [-].
        seed: the optimiser seed.
    """

    unit_id: str
    mesh: MeshSource
    prompt: str
    scale: float
    seed: int

    def to_dict(self) -> dict:
        """Plain data (the manifest's record of the unit)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Unit":
        return cls(d["unit_id"], MeshSource(**d["mesh"]), d["prompt"], float(d["scale"]), int(d["seed"]))


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def builtin_sha256(name: str) -> str:
    """SHA-256 (hex) of a built-in object's float64 vertices and int64 faces at scale 1."""
    from ..objects import builtin_object
    from ..objects.mesh import geometry_sha256

    return geometry_sha256(builtin_object(name)).hexdigest()


def expand_sources(cfg: DatasetCfg) -> list[MeshSource]:
    """The objects of ``cfg.objects`` in order: folders expanded to their mesh files (sorted by name), files hashed.
    A missing file or folder, a folder without mesh files, an unknown built-in name or a file of another format
    is a :class:`DatasetCfgError` naming the entry (a file that exists but does not load fails its units
    instead)."""
    from ..objects import list_builtin_objects

    defaults = {k: getattr(cfg, k) for k in SOURCE_KEYS[1:]}
    found: list[tuple[str, str, str, dict]] = []  # (stem, source, sha256, options)
    for i, entry in enumerate(cfg.objects):
        opts = dict(defaults)
        if isinstance(entry, dict):
            opts.update({k: v for k, v in entry.items() if k != "source"})
            entry = entry["source"]
        where = f"objects[{i}] {entry!r}"
        if entry.startswith(BUILTIN):
            name = entry[len(BUILTIN):]
            if name not in list_builtin_objects():
                raise DatasetCfgError(f"{where}: no built-in object {name!r}; choose one of {list_builtin_objects()}")
            found.append((name, entry, builtin_sha256(name), opts))
            continue
        p = Path(entry).expanduser().resolve()
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in MESH_SUFFIXES)
            if not files:
                raise DatasetCfgError(f"{where}: the folder holds no mesh file ({', '.join(MESH_SUFFIXES)})")
        elif p.is_file():
            if p.suffix.lower() not in MESH_SUFFIXES:
                raise DatasetCfgError(f"{where}: unsupported format {p.suffix or '(no suffix)'!r}; a dataset reads "
                                      f"{', '.join(s[1:].upper() for s in MESH_SUFFIXES)}")
            files = [p]
        else:
            raise DatasetCfgError(f"{where}: no such file or folder")
        found += [(f.stem, str(f), file_sha256(f), opts) for f in files]
    stems = [s for s, *_ in found]
    out, seen = [], set()
    for stem, source, sha, opts in found:
        oid = stem if stems.count(stem) == 1 else f"{stem}-{sha[:8]}"
        key = (oid, json.dumps(opts, sort_keys=True))
        if key in seen:  # the same file listed twice with the same options
            continue
        seen.add(key)
        out.append(MeshSource(oid, source, sha, opts["units"], opts["up_axis"], float(opts["scale"]),
                              opts["simplify_to"], None if opts["mass"] is None else float(opts["mass"])))
    if not out and not cfg.scenes:
        raise DatasetCfgError("DatasetCfg.objects is empty: list mesh files, folders or builtin:NAME entries "
                              "(or scene files in DatasetCfg.scenes)")
    return out


def expand_scenes(cfg: DatasetCfg) -> list[tuple[MeshSource, tuple]]:
    """The scenes of ``cfg.scenes`` in order, each as a :class:`MeshSource` (``scene:PATH``, the scene file's hash,
    its stem as the object id) with its prompts; a missing file or another format is a :class:`DatasetCfgError`
    naming the entry (a scene file that exists but does not load fails its units instead)."""
    out = []
    for i, entry in enumerate(cfg.scenes):
        prompts = tuple(cfg.prompts)
        if isinstance(entry, dict):
            prompts = tuple(entry.get("prompts", prompts))
            entry = entry["source"]
        p = Path(entry).expanduser().resolve()
        where = f"scenes[{i}] {entry!r}"
        if not p.is_file():
            raise DatasetCfgError(f"{where}: no such file")
        if p.suffix.lower() not in (".yaml", ".yml", ".json"):
            raise DatasetCfgError(f"{where}: a scene file is .yaml, .yml or .json, got {p.suffix or '(no suffix)'!r}")
        stems = [Path(e["source"] if isinstance(e, dict) else e).stem for e in cfg.scenes]
        oid = p.stem if stems.count(p.stem) == 1 else f"{p.stem}-{file_sha256(p)[:8]}"
        out.append((MeshSource(oid, SCENE + str(p), file_sha256(p), "m", "+z", 1.0, None, None), prompts))
    return out


def unit_id(mesh: MeshSource, prompt: str, scale: float, seed: int) -> str:
    """The stable id of a unit (see :class:`Unit`)."""
    key = {"file_sha256": mesh.file_sha256, "object_id": mesh.object_id, "units": mesh.units,
           "up_axis": mesh.up_axis, "object_scale": repr(float(mesh.scale)), "simplify_to": mesh.simplify_to,
           "mass": None if mesh.mass is None else repr(float(mesh.mass)), "prompt": prompt,
           "scale": repr(float(scale)), "seed": int(seed)}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def plan_units(cfg: DatasetCfg) -> list[Unit]:
    """Every unit of ``cfg``: objects x prompts x scales x seeds, in that nesting order, then scenes x their
    prompts x seeds (scale 1)."""
    units = [Unit(unit_id(m, p, s, k), m, p, float(s), int(k))
             for m in expand_sources(cfg) for p in cfg.prompts for s in cfg.scales for k in cfg.seeds]
    return units + [Unit(unit_id(m, p, 1.0, k), m, p, 1.0, int(k))
                    for m, prompts in expand_scenes(cfg) for p in prompts for k in cfg.seeds]
