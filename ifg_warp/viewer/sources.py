"""Reading what the viewer shows: a dataset folder (``ifg-warp dataset``: manifest + HDF5 shards, one
:class:`~ifg_warp.viewer.data.ViewUnit` per finished unit) or a grasp file (``grasps.npz`` of ``ifg-warp demo`` /
``optimize`` / ``generate``: one unit, with the ``region.json``, ``evaluation.npz`` and ``summary.json`` beside it).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .data import ViewerError, ViewUnit

#: grasp file suffix
GRASP_SUFFIX = ".npz"


def load_view_units(path, *, mesh=None, evaluation=None, device=None) -> list[ViewUnit]:
    """The units to show for ``path``: a dataset folder (with ``manifest.json``) or a grasp file (``.npz``).

    Args:
        path: the dataset folder or grasp file.
        mesh: a grasp file's mesh file, when the one it records cannot be found (read with the units, scale
            and up axis the grasp file records).
        evaluation: a grasp file's ``evaluation.npz`` (default: the one beside it, if any).
        device: Warp device of the mesh's signed distance (contacts near the surface).

    Raises :class:`~ifg_warp.viewer.data.ViewerError` naming the path when it is missing, of another kind, or
    holds nothing to show.
    """
    p = Path(path)
    if not p.exists():
        raise ViewerError(f"PATH {str(p)!r}: no such file or folder")
    if p.is_dir():
        if mesh is not None or evaluation is not None:
            raise ViewerError(f"PATH {str(p)!r} is a dataset folder: --mesh and --evaluation are for grasp files")
        return dataset_units(p, device=device)
    if p.suffix.lower() != GRASP_SUFFIX:
        raise ViewerError(f"PATH {str(p)!r} is neither a dataset folder (with manifest.json) nor a grasp file (.npz)")
    return [grasp_file_unit(p, mesh=mesh, evaluation=evaluation, device=device)]


# ---------------------------------------------------------------------------------------------------------------------
# dataset folders


def dataset_units(folder: Path, device=None) -> list[ViewUnit]:
    """One unit per finished unit of the dataset ``folder``, in manifest order (meshes load when first shown)."""
    from ..dataset import DONE, Manifest, ManifestError, ShardError, Unit, read_shard

    try:
        man = Manifest.load(folder)
    except ManifestError as e:
        raise ViewerError(f"PATH {str(folder)!r}: {e}") from e
    if man is None:
        raise ViewerError(f"PATH {str(folder)!r} is a folder without manifest.json, not a dataset of `ifg-warp dataset`")
    done = [(uid, rec) for uid, rec in man.units.items() if rec.get("state") == DONE]
    if not done:
        raise ViewerError(f"dataset {str(folder)!r} has no finished unit ({len(man.units)} units listed)")
    meshes: dict = {}
    units = []
    for uid, rec in done:
        try:
            shard = read_shard(folder / rec["shard"], uid)
        except ShardError as e:
            raise ViewerError(f"dataset {str(folder)!r}: {e}") from e
        units.append(shard_unit(shard, Unit.from_dict(rec["unit"]), meshes, device))
    return units


def shard_unit(shard, unit, meshes: dict, device=None) -> ViewUnit:
    """The :class:`ViewUnit` of a dataset shard; ``meshes`` caches the loaded meshes by source and scale."""
    from ..hand import GraspSet

    a, at = shard.arrays, shard.attrs
    grasps = GraspSet(str(at.get("hand", "leap_hand_right")), [str(n) for n in a["joint_names"]], a["wrist_pos"],
                      a["wrist_rot"], a["grasp_q"], a["pregrasp_q"], a["squeeze_q"])
    n = len(grasps)
    title = f"{unit.mesh.object_id} / {unit.prompt} / x{unit.scale:g} / seed {unit.seed} ({n} grasps)"
    info = {"object": unit.mesh.object_id, "prompt": unit.prompt, "region label": str(at.get("label", "")),
            "segmenter": str(at.get("segmenter", "")), "scale": f"{unit.scale:g}", "seed": str(unit.seed),
            "unit": unit.unit_id, "source": unit.mesh.source}
    tasks = tuple(at.get("tasks") or ()) if at.get("evaluated") else ()
    out = ViewUnit(title, info, grasps, lambda: unit_object(unit, meshes, device),
                   region_faces=np.asarray(a["region_faces"], np.int64), region_source="the shard's region_faces",
                   contact_points=a.get("contact_points"), valid=a.get("valid"), energy=a.get("energy"),
                   grasp_index=a.get("grasp_index"))
    if tasks and "eval/label" in a:
        out.tasks, out.label = tasks, np.asarray(a["eval/label"], np.float64)
        out.success, out.reason = np.asarray(a["eval/success"], bool), np.asarray(a["eval/reason"]).astype(str)
    return out


def unit_object(unit, meshes: dict, device=None):
    """The ObjectMesh of a dataset unit, as the dataset loaded it (a mesh file that changed since is refused)."""
    from ..dataset.units import BUILTIN, SCENE, file_sha256
    from ..dataset.work import load_unit_object

    m = unit.mesh
    scene = m.source.startswith(SCENE)  # a scene unit: its target, named by the prompt, in its object frame
    key = (m.source, m.units, m.up_axis, m.scale, m.simplify_to, unit.scale, unit.prompt if scene else None)
    if key not in meshes:
        if not m.source.startswith(BUILTIN):
            src = Path(m.source[len(SCENE):] if scene else m.source)
            if not src.is_file():
                raise ViewerError(f"mesh {m.source!r} of object {m.object_id!r}: no such file")
            if file_sha256(src) != m.file_sha256:
                raise ViewerError(f"mesh {m.source!r} changed since the dataset was made (its SHA-256 differs)")
        meshes[key] = load_unit_object(unit, device)
    return meshes[key]


# ---------------------------------------------------------------------------------------------------------------------
# grasp files


def grasp_file_unit(path: Path, *, mesh=None, evaluation=None, device=None) -> ViewUnit:
    """The :class:`ViewUnit` of a grasp file: its mesh (the file it records, a built-in object, or ``mesh``),
    checked against the file's mesh fingerprint; the region of ``region.json`` beside it (or the mesh's part of
    the grasps' label); the simulation outcomes of ``evaluation`` or the ``evaluation.npz`` beside it."""
    from ..commands.evaluate import check_grasps_match
    from ..hand import GraspSet

    grasps = GraspSet.from_npz(path)
    if len(grasps) == 0:
        raise ViewerError(f"grasp file {str(path)!r} holds no grasps")
    meta = grasps.meta
    obj = grasp_file_object(path, grasps, mesh, device)
    check_grasps_match(grasps, obj, str(path))
    info = {"object": obj.name, "prompt": str(meta.get("prompt", "")), "region label": str(meta.get("label", "")),
            "file": str(path)}
    if "filter" in meta:
        info["filter"] = str(meta["filter"])
    unit = ViewUnit(f"{obj.name} / {meta.get('prompt', '')} ({len(grasps)} grasps)", info, grasps, lambda: obj)
    unit.region_faces, unit.region_source = grasp_file_region(path, grasps, obj, unit.notes)
    attach_evaluation(unit, path, evaluation)
    return unit


def grasp_file_object(path: Path, grasps, mesh, device=None):
    """The ObjectMesh of a grasp file: ``mesh`` when given, else the mesh file it records (``meta["mesh_file"]``,
    read with its units, scale and up axis), else the built-in object it names (``meta["object"]``)."""
    from ..commands.base import MESH_SUFFIXES, UNITS, UP_AXES
    from ..objects import builtin_object, list_builtin_objects, load_object

    meta = grasps.meta
    units, up_axis = str(meta.get("units", "m")), str(meta.get("up_axis", "+z"))
    scale = float(meta.get("scale", 1.0))
    if units not in UNITS or up_axis not in UP_AXES or not np.isfinite(scale) or scale <= 0:
        raise ViewerError(f"grasp file {str(path)!r} records unknown mesh options (units {units!r}, scale {scale!r}, "
                          f"up axis {up_axis!r})")
    recorded = meta.get("mesh_file")
    if mesh is not None:
        src = Path(mesh)
        if not src.is_file():
            raise ViewerError(f"--mesh {str(src)!r}: no such file")
        if src.suffix.lower() not in MESH_SUFFIXES:
            raise ViewerError(f"--mesh {str(src)!r}: unsupported format; the viewer reads "
                              f"{', '.join(s[1:].upper() for s in MESH_SUFFIXES)}")
    elif recorded and Path(recorded).is_file():
        src = Path(recorded)
    elif not recorded and meta.get("object") in list_builtin_objects():
        name = str(meta["object"])
        return load_object(builtin_object(name), name=name, device=device)
    else:
        what = f"mesh file {recorded!r}" if recorded else f"object {meta.get('object')!r}"
        raise ViewerError(f"grasp file {str(path)!r}: its {what} cannot be found; pass --mesh MESH")
    return load_object(str(src), scale=scale, units=units, up_axis=up_axis, device=device)


def grasp_file_region(path: Path, grasps, obj, notes: list) -> tuple[np.ndarray | None, str]:
    """The region of a grasp file: ``region.json`` beside it (of ``ifg-warp optimize`` / ``generate``), else the
    mesh's labelled part named by the grasps' label; (None, "") without either."""
    from ..commands.regions import read_region

    doc = path.with_name("region.json")
    if doc.is_file():
        try:
            return read_region(doc, obj)[1], "region.json"
        except ValueError as e:
            notes.append(f"region.json beside the grasp file not used: {' '.join(str(e).split())}")
    label = grasps.meta.get("label")
    if label and obj.part_names and label in obj.part_names:
        return np.nonzero(obj.face_mask(label))[0], f"the mesh's part '{label}'"
    return None, ""


def attach_evaluation(unit: ViewUnit, path: Path, evaluation=None) -> None:
    """The simulation outcomes of an ``evaluation.npz`` on the unit's grasps: row i of the file belongs to grasp
    ``grasp_indices[i]`` of the ``summary.json`` beside it (the demo and ``generate`` simulate the best grasps
    only; ``generate``'s grasps.npz keeps ``indices_in_grasps_all``), to grasp i without one."""
    from ..hand.files import GraspFileError
    from ..sim import EvalResult

    explicit = evaluation is not None
    ev_path = Path(evaluation) if explicit else path.with_name("evaluation.npz")
    if not ev_path.is_file():
        if explicit:
            raise ViewerError(f"--evaluation {str(ev_path)!r}: no such file")
        return
    try:
        ev = EvalResult.from_npz(ev_path)
    except GraspFileError as e:
        if explicit:
            raise ViewerError(f"--evaluation: {e}") from e
        unit.notes.append(f"evaluation.npz beside the grasp file not read: {e}")
        return
    rows = evaluation_rows(unit.grasps, len(ev.label), read_summary(ev_path.with_name("summary.json")))
    if rows is None:
        msg = f"{ev_path} holds {len(ev.label)} grasps, {len(unit.grasps)} in the grasp file, and no summary.json maps them"
        if explicit:
            raise ViewerError(f"--evaluation: {msg}")
        unit.notes.append(msg)
        return
    n, (_, t, d) = len(unit.grasps), ev.success.shape
    has = rows >= 0
    unit.tasks = tuple(ev.tasks)
    unit.label = np.full((n, t), np.nan)
    unit.success = np.zeros((n, t, d), bool)
    unit.reason = np.full((n, t, d), "", dtype=object)
    unit.label[has], unit.success[has] = ev.label[rows[has]], ev.success[rows[has]]
    unit.reason[has] = np.asarray(ev.reason).astype(str)[rows[has]]
    unit.reason = unit.reason.astype(str)
    unit.info["simulated"] = f"{int(has.sum())} of {n} grasps ({ev_path.name})"


def read_summary(path: Path) -> dict:
    """A ``summary.json`` as a dict ({} when missing or unreadable)."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def evaluation_rows(grasps, n_rows: int, summary: dict) -> np.ndarray | None:
    """(N,) the evaluation row of each grasp (-1: not simulated), or None when the rows cannot be matched."""
    sim = summary.get("simulate") or summary.get("stages", {}).get("simulate") or {}
    simulated = sim.get("grasp_indices") if isinstance(sim, dict) else None
    kept = grasps.meta.get("indices_in_grasps_all")
    n = len(grasps)
    if simulated is None:
        return np.arange(n) if n_rows == n and kept is None else None
    simulated = np.asarray(simulated, np.int64)
    if len(simulated) != n_rows:
        return None
    mine = np.asarray(kept, np.int64) if kept is not None else np.arange(n)
    where = {int(g): r for r, g in enumerate(simulated)}
    return np.array([where.get(int(g), -1) for g in mine], np.int64)
