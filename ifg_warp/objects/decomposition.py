"""Approximate convex decomposition of object meshes with CoACD, bounded in time and cached on disk.

The simulator (MuJoCo contacts treat meshes as convex hulls) needs convex pieces for non-convex
objects. :func:`convex_decomposition` runs ``coacd`` in a process of its own (``coacd_process.py``), stopped after
``timeout`` seconds: a CoACD that runs out of time, crashes or returns nothing usable gives way to the grid-cell
decomposition of :func:`ifg_warp.objects.solid_cell_pieces` with a :class:`DecompositionWarning` that says what
happened and what to change. Meshes with more than ``max_faces`` faces are decimated (quadric error metrics)
before CoACD sees them. Shells (open or zero-volume surfaces, :mod:`ifg_warp.objects.shells`) never reach CoACD:
their wall is cut into convex slabs (:func:`ifg_warp.objects.shell_pieces`).

Results are stored in an ``.npz`` file (no pickle) named by a SHA-256 hash of the mesh (float64 vertices, int64
faces), the parameters, the CoACD version and a format version; a fallback is stored too (under a key that also
holds the time limit, so a longer limit tries CoACD again) and warns again when it is read back. Writes are atomic
(temporary file + ``os.replace``), so concurrent or interrupted runs never leave a half-written cache entry.

Cache directory: ``cache_dir`` if given, else ``$IFG_WARP_CACHE/coacd`` when the environment variable
``IFG_WARP_CACHE`` is set, else ``~/.cache/ifg_warp/coacd``.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh

from ..enums import SignMode
from .cells import shell_pieces, solid_cell_pieces
from .mesh import geometry_sha256
from .repair import decimate
from .shells import DEFAULT_SHELL_THICKNESS, shell_reason

_FORMAT_VERSION = 1
DEFAULT_TIMEOUT = 120.0
"""Default limit [s] of one CoACD run (wall clock); the built-in objects take 3 to 50 s on 2 CPU cores."""
DEFAULT_MAX_FACES = 20_000
"""Meshes with more faces are decimated to this many before CoACD (the built-in objects have at most 14k)."""

log = logging.getLogger(__name__)


class DecompositionWarning(UserWarning):
    """CoACD did not give the convex pieces (out of time, crashed or returned nothing usable) and a coarser
    decomposition stands in; the message says which and what to change."""


class CoacdFailure(RuntimeError):
    """One CoACD run that gave no result: out of time, a crash of its process, or no output."""


#: name of the grid-cell fallback's method in its cache key (cells split by volume excess and by overhang)
FALLBACK_METHOD = "cells-overhang"


def default_cache_dir() -> Path:
    """``$IFG_WARP_CACHE/coacd`` or ``~/.cache/ifg_warp/coacd``."""
    root = os.environ.get("IFG_WARP_CACHE")
    if root:
        return Path(root).expanduser() / "coacd"
    return Path("~/.cache/ifg_warp/coacd").expanduser()


def _as_trimesh(obj_or_trimesh) -> trimesh.Trimesh:
    mesh = getattr(obj_or_trimesh, "trimesh", obj_or_trimesh)  # ObjectMesh or Trimesh
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"convex_decomposition expects an ObjectMesh or trimesh.Trimesh, got {type(obj_or_trimesh).__name__}")
    if len(mesh.faces) == 0:
        raise ValueError("convex_decomposition: mesh is empty (no faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError("convex_decomposition: mesh has NaN or inf vertices (load it with load_object(repair=True))")
    return mesh


def _coacd_version() -> str:
    try:
        from importlib.metadata import version

        return version("coacd")
    except Exception:  # pragma: no cover - metadata missing
        return "unknown"


def cache_key(mesh: trimesh.Trimesh, params: dict) -> str:
    """SHA-256 of the mesh geometry, the decomposition parameters and the CoACD/format versions."""
    h = geometry_sha256(mesh)
    meta = {"params": params, "coacd": _coacd_version(), "format": _FORMAT_VERSION}
    h.update(json.dumps(meta, sort_keys=True).encode())
    return h.hexdigest()


def _save(path: Path, parts: list[trimesh.Trimesh], note: str = "") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    verts = [np.asarray(p.vertices, dtype=np.float64) for p in parts]
    faces = [np.asarray(p.faces, dtype=np.int64) for p in parts]
    vcount = np.array([len(v) for v in verts], dtype=np.int64)
    fcount = np.array([len(f) for f in faces], dtype=np.int64)
    extra = {"note": np.array(note)} if note else {}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(
                fh,
                vertices=np.concatenate(verts) if verts else np.zeros((0, 3)),
                faces=np.concatenate(faces) if faces else np.zeros((0, 3), dtype=np.int64),
                vertex_counts=vcount,
                face_counts=fcount,
                format_version=np.int64(_FORMAT_VERSION),
                **extra,
            )
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _split_parts(v, f, vc, fc) -> list[trimesh.Trimesh]:
    vo = np.concatenate([[0], np.cumsum(vc)]).astype(np.int64)
    fo = np.concatenate([[0], np.cumsum(fc)]).astype(np.int64)
    return [trimesh.Trimesh(v[vo[i]: vo[i + 1]], f[fo[i]: fo[i + 1]], process=False) for i in range(len(vc))]


def _load_entry(path: Path) -> tuple[list[trimesh.Trimesh], str] | None:
    """(parts, note) of a cache entry, or None for a missing, unreadable or outdated one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if int(z["format_version"]) != _FORMAT_VERSION:
                return None
            v, f = z["vertices"], z["faces"]
            vc, fc = z["vertex_counts"], z["face_counts"]
            note = str(z["note"]) if "note" in z.files else ""
    except Exception:  # unreadable / truncated entry: recompute
        return None
    return _split_parts(v, f, vc, fc), note


def _load(path: Path) -> list[trimesh.Trimesh] | None:
    entry = _load_entry(path)
    return None if entry is None else entry[0]


WORKER = Path(__file__).with_name("coacd_process.py")
"""The script that runs one CoACD decomposition in a child process."""


def _run_coacd(mesh: trimesh.Trimesh, threshold: float, max_convex_hull: int, seed: int,
               timeout: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """One CoACD run in a child process, stopped after ``timeout`` seconds (None: no limit); raises
    :class:`CoacdFailure` when it runs out of time, its process fails or it writes no result."""
    with tempfile.TemporaryDirectory(prefix="ifg_warp_coacd_") as d:
        inp, out = Path(d, "in.npz"), Path(d, "out.npz")
        np.savez(inp, vertices=np.asarray(mesh.vertices, dtype=np.float64), faces=np.asarray(mesh.faces, dtype=np.int64),
                 threshold=np.float64(threshold), max_convex_hull=np.int64(max_convex_hull), seed=np.int64(seed))
        try:
            r = subprocess.run([sys.executable, str(WORKER), str(inp), str(out)], capture_output=True, text=True,
                               timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            raise CoacdFailure(f"did not finish within {timeout:g} s") from None
        if r.returncode != 0 or not out.is_file():
            why = f"killed by signal {-r.returncode}" if r.returncode < 0 else f"exit status {r.returncode}"
            tail = (r.stderr or "").strip().splitlines()[-1:] or [""]
            raise CoacdFailure(f"stopped ({why}) {tail[0][:200]}".strip())
        with np.load(out, allow_pickle=False) as z:
            parts = _split_parts(z["vertices"], z["faces"], z["vertex_counts"], z["face_counts"])
    return [(np.asarray(p.vertices, np.float64), np.asarray(p.faces, np.int64)) for p in parts]


def _hull_parts(raw) -> list[trimesh.Trimesh]:
    """CoACD's parts re-hulled (so ``is_convex`` holds), those without volume dropped."""
    parts = []
    for v, f in raw:
        if len(v) < 4 or len(f) == 0:
            continue
        try:
            part = trimesh.Trimesh(v, f, process=False).convex_hull
        except Exception:  # flat part: Qhull refuses it
            continue
        if part.volume > 0:
            parts.append(trimesh.Trimesh(np.asarray(part.vertices, dtype=np.float64), np.asarray(part.faces, dtype=np.int64),
                                         process=False))
    return parts


def mesh_shell_thickness(obj_or_trimesh, shell_thickness: float | None = None) -> float:
    """Wall thickness [m] the decomposition gives a mesh: ``shell_thickness`` when given (0 = never a shell); else
    an ``ObjectMesh``'s own (0 unless ``sign_mode == "shell"``), or for a ``trimesh.Trimesh``
    :data:`~ifg_warp.objects.shells.DEFAULT_SHELL_THICKNESS` when :func:`~ifg_warp.objects.shells.shell_reason`
    calls it a shell, else 0."""
    if shell_thickness is not None:
        t = float(shell_thickness)
        if not (np.isfinite(t) and t >= 0):
            raise ValueError(f"shell_thickness must be a finite thickness >= 0 [m] (0: never a shell), got {shell_thickness!r}")
        return t
    mode = getattr(obj_or_trimesh, "sign_mode", None)
    if mode is not None:
        return float(obj_or_trimesh.shell_thickness) if mode == SignMode.SHELL else 0.0
    mesh = getattr(obj_or_trimesh, "trimesh", obj_or_trimesh)
    return DEFAULT_SHELL_THICKNESS if shell_reason(mesh) is not None else 0.0


def convex_decomposition(
    obj_or_trimesh,
    *,
    threshold: float = 0.05,
    max_convex_hull: int = 16,
    cache_dir: str | os.PathLike | None = None,
    seed: int = 0,
    convex_ratio: float = 0.99,
    timeout: float | None = DEFAULT_TIMEOUT,
    max_faces: int | None = DEFAULT_MAX_FACES,
    shell_thickness: float | None = None,
) -> list[trimesh.Trimesh]:
    """Convex parts of a mesh: CoACD's, bounded in time and cached on disk (see the module docstring).

    Args:
        obj_or_trimesh: an ``ObjectMesh`` (its ``.trimesh`` is used) or a ``trimesh.Trimesh`` (metres).
        threshold: CoACD concavity threshold (0.01..1; smaller = more, tighter parts).
        max_convex_hull: upper bound on the number of parts (-1 = no bound for CoACD; 64 for the other methods).
        cache_dir: where to keep results (see the module docstring for the default).
        seed: CoACD random seed (also seeds the fallback's clustering).
        convex_ratio: if volume(mesh) / volume(convex hull) >= this, the mesh counts as convex and the
            result is its convex hull alone (no CoACD run, not cached).
        timeout: wall-clock limit [s] of the CoACD run (None: no limit); past it, or when CoACD crashes or returns
            no part with volume, the pieces are :func:`~ifg_warp.objects.solid_cell_pieces` of the mesh and a
            :class:`DecompositionWarning` says so.
        max_faces: CoACD decomposes a quadric-decimated copy of meshes with more faces (None: never decimate).
        shell_thickness: wall thickness [m] of a shell (see :func:`mesh_shell_thickness`; None: the mesh's own):
            a shell's pieces are :func:`~ifg_warp.objects.shell_pieces` of its wall (not cached: they take
            well under a second).

    Returns:
        A list of convex ``trimesh.Trimesh`` parts with positive volume (each re-hulled, so ``is_convex`` holds),
        mesh frame.
    """
    mesh = _as_trimesh(obj_or_trimesh)
    if not (np.isfinite(threshold) and 0.0 < threshold <= 1.0):
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    if int(max_convex_hull) == 0 or int(max_convex_hull) < -1:
        raise ValueError(f"max_convex_hull must be -1 (unbounded) or >= 1, got {max_convex_hull}")
    if timeout is not None and not (np.isfinite(timeout) and timeout > 0):
        raise ValueError(f"timeout must be a positive number of seconds or None (no limit), got {timeout!r}")
    if max_faces is not None and int(max_faces) < 4:
        raise ValueError(f"max_faces must be >= 4 or None (never decimate), got {max_faces!r}")
    n_pieces = int(max_convex_hull) if int(max_convex_hull) > 0 else 64

    shell = mesh_shell_thickness(obj_or_trimesh, shell_thickness)
    if shell > 0:
        parts = shell_pieces(mesh, shell, max_pieces=n_pieces, seed=seed)
        if not parts:
            raise ValueError("convex_decomposition: the shell has no face with area (nothing to thicken)")
        return parts

    try:
        hull = mesh.convex_hull
    except Exception:  # flat or degenerate: no hull with volume
        hull = None
    if hull is not None and mesh.is_volume and hull.volume > 0 and mesh.volume / hull.volume >= convex_ratio:
        return [hull]

    params = {"threshold": float(threshold), "max_convex_hull": int(max_convex_hull), "seed": int(seed)}
    work = mesh
    if max_faces is not None and len(mesh.faces) > int(max_faces):
        params["max_faces"] = int(max_faces)  # only then: the keys of smaller meshes stay as they were
    cdir = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = cdir / f"{cache_key(mesh, params)}.npz"
    parts = _load(path) if path.is_file() else None
    if parts:
        return parts
    # the fallback's entry names its method: a change of the cell decomposition is a new entry, not a stale one
    fb_path = cdir / f"{cache_key(mesh, {**params, 'fallback': FALLBACK_METHOD, 'timeout': timeout})}.npz"
    entry = _load_entry(fb_path) if fb_path.is_file() else None
    if entry is not None and entry[0]:
        warnings.warn(f"{entry[1]} (cached in {fb_path}: delete it, or give another limit, to try CoACD again)",
                      DecompositionWarning, stacklevel=2)
        return entry[0]

    if "max_faces" in params:
        try:
            work = decimate(mesh, int(max_faces))
            log.info("convex decomposition: %d faces decimated to %d for CoACD", len(mesh.faces), len(work.faces))
        except Exception as e:  # the decimation's own failure: CoACD takes the mesh as it is, within its limit
            log.warning("convex decomposition: decimating %d faces failed (%s); CoACD takes them all", len(mesh.faces), e)
    limit = "no time limit" if timeout is None else f"at most {timeout:g} s"
    log.info("convex decomposition of %d faces with CoACD (%s; cached afterwards) ...", len(work.faces), limit)
    t0 = time.perf_counter()
    try:
        parts = _hull_parts(_run_coacd(work, threshold, max_convex_hull, seed, timeout=timeout))
        if not parts:
            raise CoacdFailure("returned no convex part with volume")
    except CoacdFailure as e:
        parts = solid_cell_pieces(mesh, max_pieces=n_pieces, seed=seed)
        if not parts:
            raise ValueError(f"convex decomposition: CoACD {e}, and the mesh holds no volume to cut into cells") from e
        note = (f"convex decomposition: CoACD {e} on {len(work.faces)} faces; the simulated object is {len(parts)} "
                f"convex grid cells instead (coarser: concavities narrower than a cell may be filled). "
                f"Raise the time limit (SimCfg.object.decompose_timeout, timeout=) or simplify the mesh "
                f"(load_object(simplify_to=))")
        warnings.warn(note, DecompositionWarning, stacklevel=2)
        _save(fb_path, parts, note)
        return parts
    log.info("convex decomposition: %d pieces in %.1f s", len(parts), time.perf_counter() - t0)
    _save(path, parts)
    return parts
