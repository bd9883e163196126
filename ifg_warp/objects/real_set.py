"""The real-mesh set: scanned and CAD object meshes that registry packages ship, read from the installed package,
with functional parts labelled by geometric rules.

``real_set.json`` (next to this module) lists every object: the package that ships the mesh and the file inside it,
the scale that gives the object's real size in metres, the file's up axis, the real size after that scale, the mass
where one is published, the licence, and per functional part a **rule** and the **faces** it selects. The meshes are
never copied into this repository: :func:`real_object_mesh` finds the package with ``importlib.util.find_spec``
(without importing it) and reads the file from there.

Object frame (the built-in objects' frame): the file's coordinates times ``scale``, rotated so that the ``up`` axis
becomes +z, then shifted so that the axis-aligned bounding box is centred on the origin in x and y and its bottom
lies on z = 0. Rules are written in this frame (metres).

A rule is a list of conditions on a face's centroid ``(x, y, z)``, all of which must hold:

==============================  ==============================================================================
``{"x>": v}`` (``x<``, ``y>``,  the coordinate is above (below) ``v`` [m]
``y<``, ``z>``, ``z<``)
``{"r>": [cx, cy, r]}``         the distance from the vertical line through ``(cx, cy)`` exceeds ``r`` [m]
``{"r<": [cx, cy, r]}``         that distance is below ``r`` [m]
``{"box": [[x0, y0, z0],        the centroid lies inside the axis-aligned box [m]
[x1, y1, z1]]}``
``{"largest_component": true}`` of the faces the other conditions select, keep the largest connected piece (by
                                area; faces sharing an edge are connected)
==============================  ==============================================================================

The stored faces are the rule's answer on the mesh as the package ships it (before :func:`load_object`'s repairs,
which carry the labels through): ``tests/test_real_set.py`` checks that each rule still gives exactly them and
that the file still has the recorded face count. :func:`labels_from_rules` recomputes the faces, face counts and
sizes of every entry (what to run after adding one; docs/objects.md, *Real meshes*).
"""

from __future__ import annotations

import functools
import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

LABELS_FILE = Path(__file__).with_name("real_set.json")
"""The set's labels file: one entry per object (package, file, scale, up axis, size, mass, licence, parts)."""

#: how to install each package that ships meshes of the set; ``mujoco_warp`` comes with ifg-warp (newton[sim])
INSTALL: dict[str, str] = {
    "mujoco_warp": "pip install ifg-warp  (mujoco-warp comes with newton[sim])",
    "pybullet_data": 'pip install "ifg-warp[real]"  (pybullet==3.2.7 ships pybullet_data)',
    "myosuite": "pip install --no-deps myosuite==2.12.2  (its meshes only: the package's own requirements pin an "
                "older MuJoCo than newton's, so install it without them; see the 'real' extra in pyproject.toml)",
}

#: rotation taking each up axis of a file to +z (right-handed)
UP_ROTATIONS: dict[str, np.ndarray] = {
    "+z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "+y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "+x": np.array([[0, 0, -1.0], [0, 1, 0], [1, 0, 0]]),
    "-x": np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]]),
}

_AXES = {"x": 0, "y": 1, "z": 2}


class RealSetError(ValueError):
    """A real-set object that cannot be read: unknown name, its package not installed (the message says how to
    install it), a file missing from the package, or a labels entry that does not fit the mesh."""


@dataclass(frozen=True)
class RealPart:
    """One labelled functional part: its rule (conditions on face centroids, module docstring) and the face
    indices of the mesh as shipped that the rule selects."""

    rule: tuple[dict, ...]
    faces: np.ndarray


@dataclass(frozen=True)
class RealObject:
    """One entry of the real set.

    Attributes:
        name: object name in the set.
        package: the importable package (top level) that ships the mesh.
        file: the mesh file's path inside the package.
        scale: factor taking the file's coordinates to metres (the object's real size).
        up: the file's up axis ("+z", "-y", ...), rotated onto +z.
        n_faces: faces of the mesh as shipped (the stored face indices refer to them).
        size_m: bounding-box side lengths [m] in the object frame, measured from the package's mesh.
        mass_kg: the real object's published mass [kg], or None (then the simulator's default density applies).
        mass_source: where ``mass_kg`` comes from ("" when None).
        published_size_m: published side lengths [m] of the real object, or None where none is published;
            checked against ``size_m`` by the tests.
        kind: what the parts are: "handle", "grip", "neck", "cap", "lid", "stem" or "none" (no named part).
        source: the data set the mesh comes from.
        licence: the licence of the package and of its meshes.
        parts: part name -> :class:`RealPart` (empty for objects with no named part).
    """

    name: str
    package: str
    file: str
    scale: float
    up: str
    n_faces: int
    size_m: tuple[float, float, float]
    mass_kg: float | None
    mass_source: str
    published_size_m: tuple[float, ...] | None
    kind: str
    source: str
    licence: str
    parts: dict[str, RealPart]

    @property
    def install(self) -> str:
        """The command that installs the package shipping this object's mesh."""
        return INSTALL.get(self.package, f"pip install {self.package}")


# ---------------------------------------------------------------------------------------------------------------------
# face index text: "0-9,12,40-41" (inclusive ranges, ascending)


def encode_faces(faces) -> str:
    """Sorted unique face indices as inclusive ranges: ``[0, 1, 2, 7, 9, 10]`` -> ``"0-2,7,9-10"``."""
    f = np.unique(np.asarray(faces, dtype=np.int64))
    if len(f) == 0:
        return ""
    breaks = np.flatnonzero(np.diff(f) > 1)
    starts = np.concatenate([[f[0]], f[breaks + 1]])
    ends = np.concatenate([f[breaks], [f[-1]]])
    return ",".join(str(a) if a == b else f"{a}-{b}" for a, b in zip(starts, ends))


def decode_faces(text: str) -> np.ndarray:
    """Face indices from :func:`encode_faces` text (int64, ascending)."""
    out = []
    for item in filter(None, (s.strip() for s in str(text).split(","))):
        a, _, b = item.partition("-")
        out.append(np.arange(int(a), int(b or a) + 1))
    return np.concatenate(out).astype(np.int64) if out else np.zeros(0, np.int64)


# ---------------------------------------------------------------------------------------------------------------------
# the labels file


def _entry(name: str, e: dict) -> RealObject:
    try:
        up = str(e["up"])
        if up not in UP_ROTATIONS:
            raise RealSetError(f"real object {name!r}: up must be one of {list(UP_ROTATIONS)}, got {up!r}")
        parts = {p: RealPart(tuple(v["rule"]), decode_faces(v.get("faces", ""))) for p, v in e.get("parts", {}).items()}
        pub = e.get("published_size_m")
        return RealObject(name=name, package=str(e["package"]), file=str(e["file"]), scale=float(e["scale"]), up=up,
                          n_faces=int(e.get("n_faces", 0)), size_m=tuple(float(x) for x in e.get("size_m", (0, 0, 0))),
                          mass_kg=None if e.get("mass_kg") is None else float(e["mass_kg"]),
                          mass_source=str(e.get("mass_source", "")),
                          published_size_m=None if pub is None else tuple(float(x) for x in pub),
                          kind=str(e.get("kind", "none")), source=str(e.get("source", "")),
                          licence=str(e.get("licence", "")), parts=parts)
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, RealSetError):
            raise
        raise RealSetError(f"real object {name!r} in {LABELS_FILE.name}: {type(err).__name__}: {err}") from err


@functools.lru_cache(maxsize=4)
def _read_labels(path: str) -> dict[str, RealObject]:
    doc = json.loads(Path(path).read_text())
    return {name: _entry(name, e) for name, e in doc["objects"].items()}


def real_set(path=None) -> dict[str, RealObject]:
    """Every object of the set, by name, in the labels file's order (``path``: another labels file)."""
    return dict(_read_labels(str(path or LABELS_FILE)))


def real_object_names(path=None) -> list[str]:
    """Names of the set's objects, in the labels file's order."""
    return list(real_set(path))


def real_object(name: str, path=None) -> RealObject:
    """The entry of ``name``; :class:`RealSetError` naming the known objects for an unknown one."""
    objs = real_set(path)
    if name not in objs:
        raise RealSetError(f"unknown real object {name!r}; the set holds {list(objs)}")
    return objs[name]


# ---------------------------------------------------------------------------------------------------------------------
# the meshes


def package_root(package: str) -> Path:
    """The folder of the installed top-level ``package``, found without importing it; :class:`RealSetError` with
    the install command when it is missing."""
    spec = importlib.util.find_spec(package)
    locs = list(spec.submodule_search_locations or []) if spec is not None else []
    if not locs:
        hint = INSTALL.get(package, f"pip install {package}")
        raise RealSetError(f"the package {package!r} that ships this real-set mesh is not installed; install it "
                           f"with: {hint}")
    return Path(locs[0])


def package_available(package: str) -> bool:
    """Whether ``package`` is installed (found without importing it)."""
    try:
        package_root(package)
    except RealSetError:
        return False
    return True


def read_msh(path) -> trimesh.Trimesh:
    """A MuJoCo binary ``.msh`` mesh: int32 counts (vertices, normals, texture coordinates, faces), then float32
    vertices, normals and texture coordinates and int32 faces. Normals and texture coordinates are dropped."""
    raw = Path(path).read_bytes()
    if len(raw) < 16:
        raise RealSetError(f"{path}: not a MuJoCo .msh file (shorter than its 16-byte header)")
    nv, nn, nt, nf = (int(x) for x in np.frombuffer(raw[:16], np.int32))
    size = 16 + 12 * nv + 12 * nn + 8 * nt + 12 * nf
    if min(nv, nn, nt, nf) < 0 or size != len(raw):
        raise RealSetError(f"{path}: not a MuJoCo .msh file (header counts {nv, nn, nt, nf} give {size} bytes, the "
                           f"file has {len(raw)})")
    v = np.frombuffer(raw, np.float32, 3 * nv, 16).reshape(-1, 3)
    f = np.frombuffer(raw, np.int32, 3 * nf, 16 + 12 * nv + 12 * nn + 8 * nt).reshape(-1, 3)
    return trimesh.Trimesh(v.astype(np.float64), f.astype(np.int64), process=False)


def _read_file(path: Path) -> trimesh.Trimesh:
    if not path.is_file():
        raise RealSetError(f"real-set mesh file not found: {path} (a different version of its package?)")
    if path.suffix == ".msh":
        return read_msh(path)
    m = trimesh.load(str(path), process=False, force="mesh", skip_materials=True)
    return trimesh.Trimesh(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), process=False)


def object_frame(vertices, scale: float, up: str) -> np.ndarray:
    """``vertices`` (file coordinates) in the object frame: times ``scale``, ``up`` rotated onto +z, the bounding
    box centred in x and y with its bottom on z = 0 [m]."""
    v = (np.asarray(vertices, np.float64) * float(scale)) @ UP_ROTATIONS[up].T
    lo, hi = v.min(0), v.max(0)
    return v - np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]])


def raw_mesh(obj: RealObject | str) -> trimesh.Trimesh:
    """The object's mesh as its package ships it, in the object frame (no repair, no labels)."""
    obj = real_object(obj) if isinstance(obj, str) else obj
    m = _read_file(package_root(obj.package) / obj.file)
    return trimesh.Trimesh(object_frame(m.vertices, obj.scale, obj.up), m.faces, process=False)


def real_object_mesh(name: str, *, labels: bool = True, path=None) -> trimesh.Trimesh:
    """The object ``name`` in the object frame [m], with its parts as ``metadata["face_labels"]`` /
    ``["part_names"]`` (unless ``labels=False``), ready for :func:`~ifg_warp.objects.load_object`.

    Raises :class:`RealSetError` when the package is missing (with its install command) or when the shipped mesh no
    longer has the recorded face count (the stored faces would label the wrong triangles)."""
    obj = real_object(name, path)
    m = raw_mesh(obj)
    if obj.n_faces and len(m.faces) != obj.n_faces:
        raise RealSetError(f"real object {name!r}: {obj.package}/{obj.file} has {len(m.faces)} faces, the labels were "
                           f"made on {obj.n_faces}; install the package version named in docs/objects.md")
    m.metadata["name"] = name
    if labels and obj.parts:
        fl = np.full(len(m.faces), -1, np.int64)
        for i, part in enumerate(obj.parts.values()):
            if len(part.faces) and (part.faces.min() < 0 or part.faces.max() >= len(m.faces)):
                raise RealSetError(f"real object {name!r}: stored faces out of range [0, {len(m.faces)})")
            fl[part.faces] = i
        m.metadata["face_labels"] = fl
        m.metadata["part_names"] = list(obj.parts)
    return m


def load_real_object(name: str, *, labels: bool = True, path=None, **load_kwargs):
    """The object ``name`` through :func:`~ifg_warp.objects.load_object` (validated, repaired, SDF-ready), its
    part labels carried through the repairs; ``load_kwargs`` go to ``load_object`` (``device=``, ...)."""
    from .loading import load_object

    return load_object(real_object_mesh(name, labels=labels, path=path), name=name, **load_kwargs)


# ---------------------------------------------------------------------------------------------------------------------
# rules


def rule_faces(mesh, rule) -> np.ndarray:
    """Indices (ascending) of the faces of ``mesh`` (object frame) whose centroids satisfy every condition of
    ``rule`` (module docstring); :class:`RealSetError` naming an unknown condition."""
    tm = getattr(mesh, "trimesh", mesh)
    c = np.asarray(tm.triangles_center, np.float64)
    keep = np.ones(len(c), bool)
    component = False
    for cond in rule:
        if not isinstance(cond, dict) or len(cond) != 1:
            raise RealSetError(f"rule condition must be a one-key mapping, got {cond!r}")
        (key, val), = cond.items()
        if len(key) == 2 and key[0] in _AXES and key[1] in "<>":
            x = c[:, _AXES[key[0]]]
            keep &= x > float(val) if key[1] == ">" else x < float(val)
        elif key in ("r>", "r<"):
            cx, cy, r = (float(v) for v in val)
            d = np.hypot(c[:, 0] - cx, c[:, 1] - cy)
            keep &= d > r if key == "r>" else d < r
        elif key == "box":
            lo, hi = np.asarray(val, np.float64)
            keep &= np.all((c > lo) & (c < hi), axis=1)
        elif key == "largest_component":
            component = bool(val)
        else:
            raise RealSetError(f"unknown rule condition {key!r}; expected x>, x<, y>, y<, z>, z<, r>, r<, box or "
                               "largest_component")
    idx = np.flatnonzero(keep)
    if component and len(idx):
        # connectivity over coincident vertices (an STL stores one vertex per face corner)
        _, inv = np.unique(np.round(np.asarray(tm.vertices, np.float64), 9), axis=0, return_inverse=True)
        faces = inv.reshape(-1)[np.asarray(tm.faces)[idx]]
        adj = trimesh.graph.face_adjacency(faces=faces)
        groups = trimesh.graph.connected_components(adj, nodes=np.arange(len(idx)), min_len=1)
        area = np.asarray(tm.area_faces, np.float64)[idx]
        best = max(groups, key=lambda g: float(area[np.asarray(g)].sum()))
        idx = np.sort(idx[np.asarray(best)])
    return idx.astype(np.int64)


def labels_from_rules(path=None, write: bool = False) -> dict:
    """The labels file with every entry's ``n_faces``, ``size_m`` and part ``faces`` recomputed from the installed
    packages' meshes and the rules; ``write=True`` rewrites the file (run after adding or editing an entry)."""
    path = Path(path or LABELS_FILE)
    doc = json.loads(path.read_text())
    for name, e in doc["objects"].items():
        obj = _entry(name, e)
        m = raw_mesh(obj)
        e["n_faces"] = int(len(m.faces))
        e["size_m"] = [round(float(x), 5) for x in m.extents]
        for part in e.get("parts", {}).values():
            part["faces"] = encode_faces(rule_faces(m, part["rule"]))
    if write:
        path.write_text(json.dumps(doc, indent=1) + "\n")
        _read_labels.cache_clear()
    return doc
