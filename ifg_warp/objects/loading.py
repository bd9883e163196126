"""Loading object meshes: validation, documented repairs, units and part labels.

``load_object`` turns a mesh file (anything trimesh reads; scenes are concatenated) or a
``trimesh.Trimesh`` into an :class:`ObjectMesh`: a cleaned, float64, metre-scaled mesh plus a
:class:`MeshReport` that lists every problem found and every repair applied.

Validation (each failure raises :class:`ObjectMeshError`, a ``ValueError``, whose message names the
problem and the option that fixes it):

* no faces / empty mesh, face indices out of range;
* NaN or inf vertex coordinates (``repair=True`` drops the faces that touch them);
* degenerate (zero-area) faces, duplicate faces (``repair=True`` drops them);
* non-manifold edges (edges shared by more than two faces; ``repair=True`` keeps the mesh and signs
  distances with the generalised winding number);
* inconsistent or inverted winding (``repair=True`` re-orients faces with ``trimesh.repair.fix_normals``);
* not watertight (``repair=True`` first merges vertices closer than ``MERGE_TOLERANCE`` (1e-5) of the
  bounding-box diagonal when that closes seams, as in a triangle soup with float noise; then fills small holes:
  ``trimesh.repair.fill_holes`` for triangle and quad holes, then a triangle fan for simple boundary loops of at
  most ``MAX_FILL_HOLE_EDGES`` edges, never closing an isolated face onto its own back side; larger holes leave
  the mesh open, and signed distance then uses the winding number: ``sign_mode="winding"``);
* a shell (:mod:`ifg_warp.objects.shells`: holes over 5 % of the surface area, or closed without volume) has no
  inside of its own: it stands for a wall of ``shell_thickness`` (3 mm) around the surface,
  ``sign_mode="shell"``, and points within half the thickness of the surface are inside on either side;
* an enclosed cavity (:mod:`ifg_warp.objects.cavity`: a closed hollow container, space inside that a 4 mm probe
  cannot reach from outside; ``repair=True`` drops the faces lining it, so the cavity is solid, signs by winding
  number, and records the walls' volume, ``MeshReport.wall_volume``, which the simulator weighs);
* a size that suggests the wrong units: bounding-box diagonal above :data:`MAX_DIAGONAL_M` (2 m:
  "looks like millimetres, pass scale=0.001") or below :data:`MIN_DIAGONAL_M` (5 mm);
* more than ``max_faces`` faces (pass ``simplify_to=`` to decimate with quadric error metrics).

Always applied, also with ``repair=False``: the mesh is rebuilt from its vertices and faces only
(textures, vertex normals and colours are dropped) and coincident vertices (within trimesh's
``tol.merge``, 1e-8 m) are merged: STL and other formats store one vertex per face corner, and merging
them is lossless. ``repair=True`` also removes unreferenced vertices.

Part labels: ``mesh.metadata["face_labels"]`` (int array, one per face, -1 = unlabelled) and
``mesh.metadata["part_names"]`` (list of str) are carried through every repair: dropped faces drop
their label, faces added by hole filling take the label of an adjacent face, faces produced by
simplification take the label of the nearest original face. A scene with several geometries and no
labels of its own gets one label per geometry (``part_names`` = geometry names).
"""

from __future__ import annotations

import os

import numpy as np
import trimesh

from ..enums import SignMode
from ..runtime import resolve_device
from .cavity import CAVITY_PROBE_RADIUS, cached_cavity_lining
from .mesh import MeshReport, ObjectMesh, ObjectMeshError
from .repair import FaceLabels, cleanup, decimate, drop_refilled_faces, edge_counts, fan_fill_small_holes
from .shells import DEFAULT_SHELL_THICKNESS, shell_reason

MAX_DIAGONAL_M = 2.0
"""Largest accepted bounding-box diagonal [m]; larger meshes are almost surely in millimetres."""
MIN_DIAGONAL_M = 0.005
"""Smallest accepted bounding-box diagonal [m] (5 mm)."""

_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}

#: ``up_axis`` -> rotation that turns that axis of the input coordinates into +z (the object frame's up)
UP_AXIS_ROTATIONS = {
    "+z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "+y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "+x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "-x": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
}


def _read(path_or_trimesh):
    """-> (vertices, faces, face_labels | None, part_names | None, default name)."""
    if isinstance(path_or_trimesh, (str, os.PathLike)):
        path = os.fspath(path_or_trimesh)
        if not os.path.isfile(path):
            raise ObjectMeshError(f"object mesh file not found: {path}")
        try:
            loaded = trimesh.load(path, process=False)
        except Exception as e:  # trimesh raises many types for unreadable files
            raise ObjectMeshError(f"could not read object mesh file {path}: {type(e).__name__}: {e}") from e
        default_name = os.path.splitext(os.path.basename(path))[0]
    else:
        loaded = path_or_trimesh
        default_name = None

    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0]
        if not parts:
            raise ObjectMeshError("object mesh is empty: the scene holds no triangle geometry (no faces)")
        if len(parts) == 1:
            loaded = parts[0]
        else:
            verts, faces, labels, names = [], [], [], []
            off = 0
            for i, g in enumerate(parts):
                verts.append(np.asarray(g.vertices, dtype=np.float64))
                faces.append(np.asarray(g.faces, dtype=np.int64) + off)
                labels.append(np.full(len(g.faces), i, dtype=np.int64))
                names.append(str(g.metadata.get("name", f"part_{i}")))
                off += len(g.vertices)
            return np.concatenate(verts), np.concatenate(faces), np.concatenate(labels), names, default_name
    if not isinstance(loaded, trimesh.Trimesh):
        raise ObjectMeshError(
            f"expected a mesh file path or a trimesh.Trimesh, got {type(loaded).__name__} (no triangle faces)"
        )
    meta = loaded.metadata or {}
    labels = meta.get("face_labels")
    names = meta.get("part_names")
    if default_name is None:
        default_name = meta.get("name")
    return (
        np.array(loaded.vertices, dtype=np.float64).reshape(-1, 3),
        np.array(loaded.faces, dtype=np.int64).reshape(-1, 3),
        None if labels is None else np.asarray(labels),
        None if names is None else [str(x) for x in names],
        default_name,
    )



def load_object(
    path_or_trimesh,
    *,
    name: str | None = None,
    scale: float = 1.0,
    repair: bool = True,
    simplify_to: int | None = None,
    max_faces: int = 200_000,
    units: str = "m",
    up_axis: str = "+z",
    check_signs: bool = True,
    shell_thickness: float = DEFAULT_SHELL_THICKNESS,
    device=None,
) -> ObjectMesh:
    """Load, validate and (optionally) repair an object mesh; see the module docstring for every check.

    Args:
        path_or_trimesh: mesh file path (any format trimesh loads; scenes are concatenated) or a
            ``trimesh.Trimesh`` (not modified; part labels read from its ``metadata``).
        name: object name (default: file stem, ``metadata["name"]`` or "object").
        scale: factor applied to the coordinates (after the ``units`` conversion).
        repair: apply the documented repairs; with False any problem raises :class:`ObjectMeshError`.
        simplify_to: decimate to about this many faces (quadric decimation, fast-simplification) when the
            mesh has more.
        max_faces: refuse meshes with more faces (after simplification).
        units: unit of the input coordinates: "m", "cm", "mm" or "in" (inch, 25.4 mm).
        up_axis: the input's axis that points up ("+x", "-x", "+y", "-y", "+z", "-z"; many meshes are y-up): the
            mesh is rotated about the origin so that axis becomes +z, the object frame's up (against gravity in
            the simulator, the table below); :data:`UP_AXIS_ROTATIONS` holds the rotations.
        shell_thickness: wall thickness [m] a shell stands for (:mod:`ifg_warp.objects.shells`: an open surface
            with large holes or a closed one without volume): points within half of it of the surface are inside.
        device: default Warp device of the returned object (its ``wp.Mesh`` is built there now).
        ``check_signs``: probe 512 points and switch to winding-number signs when the pseudo-normal signs
    disagree on more than 2 % of them (self-intersecting surfaces, e.g. over-decimated thin walls).
    """
    if units not in _UNITS:
        raise ObjectMeshError(f"units must be one of {sorted(_UNITS)}, got {units!r}")
    if up_axis not in UP_AXIS_ROTATIONS:
        raise ObjectMeshError(f"up_axis must be one of {list(UP_AXIS_ROTATIONS)}, got {up_axis!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise ObjectMeshError(f"scale must be a positive finite number, got {scale!r}")
    if not (isinstance(shell_thickness, (int, float, np.floating, np.integer)) and np.isfinite(shell_thickness)
            and shell_thickness > 0):
        raise ObjectMeshError(f"shell_thickness must be a positive wall thickness [m], got {shell_thickness!r}")
    if int(max_faces) < 4:
        raise ObjectMeshError(f"max_faces must be >= 4, got {max_faces}")
    if simplify_to is not None:
        if int(simplify_to) < 4:
            raise ObjectMeshError(f"simplify_to must be >= 4 faces, got {simplify_to}")
        if int(simplify_to) > int(max_faces):
            raise ObjectMeshError(f"simplify_to={simplify_to} exceeds max_faces={max_faces}")
    total_scale = float(scale) * _UNITS[units]

    verts, faces, face_labels, part_names, default_name = _read(path_or_trimesh)
    name = str(name or default_name or "object")
    report = MeshReport()
    problems: list[str] = []

    def fail(msgs):
        raise ObjectMeshError(f"object mesh {name!r}: " + "; ".join(msgs))

    # ---- emptiness and indices
    if len(faces) == 0 or len(verts) == 0:
        fail(["mesh is empty (no faces)"])
    if faces.min() < 0 or faces.max() >= len(verts):
        fail([f"face indices out of range [0, {len(verts)})"])

    # ---- labels
    if face_labels is not None:
        face_labels = np.asarray(face_labels)
        if face_labels.shape != (len(faces),) or not np.issubdtype(face_labels.dtype, np.integer):
            fail([f"metadata['face_labels'] must be an int array of len(faces)={len(faces)}, "
                  f"got dtype {face_labels.dtype} shape {face_labels.shape}"])
        face_labels = face_labels.astype(np.int64)
        n_parts = int(face_labels.max()) + 1 if len(face_labels) else 0
        if part_names is None:
            part_names = [f"part_{i}" for i in range(n_parts)]
        elif n_parts > len(part_names):
            fail([f"face label {n_parts - 1} has no entry in metadata['part_names'] ({len(part_names)} names)"])
        if face_labels.min() < -1:
            fail(["face labels must be >= -1 (-1 = unlabelled)"])
    labels = FaceLabels(face_labels)

    # ---- NaN / inf vertices
    bad_v = ~np.all(np.isfinite(verts), axis=1)
    if bad_v.any():
        bad_f = bad_v[faces].any(axis=1)
        msg = f"{int(bad_v.sum())} vertices with NaN or inf coordinates (used by {int(bad_f.sum())} faces)"
        report.issues.append(msg)
        if not repair:
            fail([msg + " (repair=True drops the faces that use them)"])
        faces = faces[~bad_f]
        labels.keep(~bad_f)
        verts = np.where(bad_v[:, None], 0.0, verts)  # unreferenced now; removed below
        report.repairs.append(f"dropped {int(bad_f.sum())} faces touching NaN/inf vertices")
        if len(faces) == 0:
            fail(["mesh is empty (no faces) after dropping faces with NaN/inf vertices"])

    rot = UP_AXIS_ROTATIONS[up_axis]
    mesh = trimesh.Trimesh(vertices=(verts @ rot.T) * total_scale, faces=faces, process=False, validate=False)
    if total_scale != 1.0:
        report.repairs.append(f"scaled by {total_scale:g} (scale={scale:g}, units={units!r})")
    if up_axis != "+z":
        report.repairs.append(f"rotated so that the input's {up_axis} axis points up (+z)")
    if bad_v.any():
        nv = len(mesh.vertices)
        mesh.remove_unreferenced_vertices()
        report.repairs.append(f"removed {nv - len(mesh.vertices)} unreferenced vertices (NaN/inf)")

    # ---- size (units)
    diag = float(np.linalg.norm(mesh.extents))
    if diag > MAX_DIAGONAL_M:
        fail([f"bounding-box diagonal {diag:.4g} m looks like millimetres, pass scale=0.001 (or units='mm'); "
              f"objects larger than {MAX_DIAGONAL_M} m are refused"])
    if diag < MIN_DIAGONAL_M:
        fail([f"bounding-box diagonal {diag:.4g} m is below {MIN_DIAGONAL_M * 1000:g} mm: too small (wrong units?); "
              f"pass scale= to convert the coordinates to metres"])

    # ---- face budget
    if len(mesh.faces) > int(max_faces) and simplify_to is None:
        fail([f"too many faces: {len(mesh.faces)} > max_faces={max_faces}; pass simplify_to=N "
              f"(e.g. simplify_to={min(int(max_faces), 20_000)}) to decimate, or raise max_faces"])

    # ---- vertices / degenerate / duplicate faces
    cleanup(mesh, labels, repair, report, problems)
    if len(mesh.faces) == 0:
        fail(["mesh is empty (no faces) after dropping degenerate faces"])

    # ---- simplification
    if simplify_to is not None and len(mesh.faces) > int(simplify_to):
        n0 = len(mesh.faces)
        centers0 = mesh.triangles_center.copy()
        try:
            mesh = decimate(mesh, int(simplify_to))
        except ImportError as e:
            raise ObjectMeshError("simplify_to needs the 'fast-simplification' package (pip install fast-simplification)") from e
        if labels.a is not None:
            from scipy.spatial import cKDTree

            _, near = cKDTree(centers0).query(mesh.triangles_center)
            labels.a = labels.a[near]
        report.repairs.append(f"simplified {n0} -> {len(mesh.faces)} faces (quadric decimation)")
        cleanup(mesh, labels, True, report, problems, stage="after simplification")
        if len(mesh.faces) > int(max_faces):
            fail([f"too many faces after simplification: {len(mesh.faces)} > max_faces={max_faces}"])

    sign_mode = SignMode.NORMAL

    # ---- non-manifold edges
    counts = edge_counts(mesh)
    n_nm = int((counts > 2).sum())
    if n_nm:
        msg = f"{n_nm} non-manifold edges (shared by more than two faces)"
        report.issues.append(msg)
        if repair:
            sign_mode = SignMode.WINDING
            report.repairs.append("non-manifold: signed distance uses the generalised winding number")
        else:
            problems.append(msg + " (repair=True keeps the mesh and signs distances by winding number)")

    # ---- holes
    n_open = int((counts == 1).sum())
    if n_open:
        msg = f"not watertight: {n_open} boundary edges"
        report.issues.append(msg)
        if repair:
            nf = len(mesh.faces)
            trimesh.repair.fill_holes(mesh)  # triangle and quad holes
            fan_fill_small_holes(mesh)  # remaining simple loops of <= MAX_FILL_HOLE_EDGES edges
            drop_refilled_faces(mesh, nf)  # an isolated triangle or a flat pair is not a hole
            labels.extend(mesh)
            if len(mesh.faces) > nf:
                report.repairs.append(f"filled holes with {len(mesh.faces) - nf} faces")
        else:
            problems.append(msg + " (repair=True fills small holes and otherwise signs distances by winding number)")

    # ---- winding / orientation
    if repair:
        before = mesh.faces.copy()
        with np.errstate(invalid="ignore", divide="ignore"):  # a zero-volume body has no centre of mass
            trimesh.repair.fix_normals(mesh, multibody=True)
        n_re = int(np.any(before != mesh.faces, axis=1).sum())
        if n_re:
            report.issues.append(f"{n_re} faces wound inconsistently or inward")
            report.repairs.append(f"re-oriented {n_re} faces (trimesh.repair.fix_normals)")
    else:
        if not mesh.is_winding_consistent:
            problems.append("inconsistent face winding (repair=True re-orients faces)")
        elif mesh.is_watertight and mesh.volume < 0:
            problems.append("faces wound inward (negative volume) (repair=True inverts them)")

    # ---- enclosed cavities (a hollow container's inside, behind walls a finger could be pushed through)
    cavity = False
    if not problems and mesh.is_watertight:
        lining = cached_cavity_lining(mesh)
        if lining.any():
            msg = (f"an enclosed cavity: {int(lining.sum())} faces line space a {CAVITY_PROBE_RADIUS * 1e3:g} mm probe "
                   "cannot reach from outside")
            report.issues.append(msg)
            if not repair:
                problems.append(msg + " (repair=True drops that lining: the cavity becomes solid)")
            elif lining.all():
                fail([msg + ": every face does (a surface wound inward?)"])
            else:
                report.wall_volume = float(mesh.volume)  # the closed mesh's volume: its walls alone
                mesh.update_faces(~lining)
                mesh.remove_unreferenced_vertices()
                labels.keep(~lining)
                sign_mode, cavity = SignMode.WINDING, True
                report.repairs.append(f"dropped the cavity's lining ({int(lining.sum())} faces): the cavity is solid, "
                                      "signed distance uses the generalised winding number")

    if problems:
        fail(problems)

    watertight = bool(mesh.is_watertight)
    reason = None if cavity else shell_reason(mesh, float(shell_thickness))
    if not watertight:
        sign_mode = SignMode.WINDING
        if n_open and reason is None and not cavity:
            b = int((edge_counts(mesh) == 1).sum())
            report.repairs.append(
                f"still open after hole filling ({b} boundary edges): signed distance uses the generalised winding number"
            )
    if reason is not None:
        sign_mode = SignMode.SHELL
        t_mm = float(shell_thickness) * 1e3
        report.issues.append(f"a shell: {reason}")
        report.repairs.append(f"shell: points within {t_mm / 2:g} mm of the surface are inside (a wall of {t_mm:g} mm; "
                              "shell_thickness= sets it); the simulator collides that wall")

    report.watertight = watertight
    report.sign_mode = sign_mode
    report.shell_thickness = float(shell_thickness) if sign_mode == SignMode.SHELL else 0.0
    report.face_count = len(mesh.faces)
    report.vertex_count = len(mesh.vertices)
    report.extents = tuple(float(x) for x in mesh.extents)

    if labels.a is not None:
        mesh.metadata["face_labels"] = labels.a.copy()
        mesh.metadata["part_names"] = list(part_names)
    mesh.metadata["name"] = name

    obj = ObjectMesh(
        mesh,
        name=name,
        report=report,
        scale=total_scale,
        sign_mode=sign_mode,
        shell_thickness=report.shell_thickness,
        face_labels=labels.a,
        part_names=None if labels.a is None else list(part_names),
        device=device,
    )
    if sign_mode == SignMode.NORMAL and check_signs:
        bad = _sign_disagreement(obj)
        if bad > 0.02:
            # e.g. an over-decimated thin wall that intersects itself: pseudo-normal signs become wrong far
            # from the surface (phantom penetration in the energy); the winding number stays right
            obj.sign_mode = report.sign_mode = SignMode.WINDING
            report.issues.append(f"pseudo-normal inside/outside signs disagree with the winding number on {bad:.0%} "
                                 "of probe points (self-intersecting surface?)")
            report.repairs.append("signed distance uses the generalised winding number")
    if device is not None:
        obj.warp_mesh(device)
    return obj


def _sign_disagreement(obj: "ObjectMesh", n: int = 512, seed: int = 0) -> float:
    """Share of random probe points (bounding box grown by 10 %, at least 1 mm from the surface) whose
    pseudo-normal sign differs from the winding-number sign."""
    import warp as wp

    from ..kernels import sdf as ksdf

    lo, hi = obj.bounds
    pad = 0.1 * (hi - lo)
    pts = np.random.default_rng(seed).uniform(lo - pad, hi + pad, size=(n, 3))
    dev = resolve_device(obj.device)
    wm = obj.warp_mesh(dev)
    p = wp.array(pts.astype(np.float32), dtype=wp.vec3, device=dev)
    outs = []
    for winding in (False, True):
        d = wp.empty(n, dtype=wp.float32, device=dev)
        c, nrm, g = (wp.empty(n, dtype=wp.vec3, device=dev) for _ in range(3))
        f = wp.empty(n, dtype=wp.int32, device=dev)
        ksdf.launch_mesh_sdf(wm.id, p, 1.0e3, winding, 0.0, d, c, nrm, g, f)
        outs.append(d.numpy().copy())
    far = np.abs(outs[1]) > 1e-3
    if not far.any():
        return 0.0
    return float(np.mean(np.sign(outs[0][far]) != np.sign(outs[1][far])))
