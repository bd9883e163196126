"""What the mesh commands share: their common options (mesh units and orientation, device, output folder, settings
files and overrides), loading the user's mesh, and writing the output folder atomically.

A command's config is a dataclass (a :class:`~ifg_warp.config_io.ConfigIO`): ``to_yaml`` / ``from_yaml`` round trip
every field, the nested settings (``optimize``, ``regions``, ``sim``) included; ``--config FILE`` starts from such a
file, ``--print-config`` prints the settings a run would use, ``--set key.path=value`` changes any nested setting.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from ..config_io import ConfigIO, parse_overrides

#: mesh file suffixes the commands read (through trimesh)
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
#: ``--units`` choices: the unit of the mesh file's coordinates -> metres per unit
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
#: ``--up-axis`` choices: the mesh file's axis that points up (it becomes +z, against gravity)
UP_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: fields that steer the command line only; never written to a settings file
CLI_ONLY = ("config", "print_config", "debug")


#: a positional mesh file argument (``MESH`` in the usage line)
MeshArg = Annotated[str, tyro.conf.arg(metavar="MESH"), tyro.conf.Positional]
#: a positional grasp file argument (``GRASPS`` in the usage line)
GraspsArg = Annotated[str, tyro.conf.arg(metavar="GRASPS"), tyro.conf.Positional]


@dataclass
class CommandCfg(ConfigIO):
    """Options every mesh command takes."""

    scale: Annotated[float, tyro.conf.arg(metavar="FACTOR")] = 1.0
    """factor applied to the mesh coordinates, after --units [-]"""
    units: Annotated[str, tyro.conf.arg(metavar="{m,cm,mm,in}")] = "m"
    """unit of the mesh file's coordinates: m, cm, mm or in (inch)"""
    up_axis: Annotated[str, tyro.conf.arg(metavar="{+x,-x,+y,-y,+z,-z}")] = "+z"
    """the mesh file's axis that points up: +x, -x, +y, -y, +z or -z (many meshes are y-up); the mesh is rotated so
    it becomes +z, the simulator's up (gravity and the table follow)"""
    simplify_to: Annotated[int | None, tyro.conf.arg(metavar="FACES")] = None
    """decimate a mesh of more faces to about this many (quadric error metrics); meshes over 200000 faces need it"""
    device: Annotated[str | None, tyro.conf.arg(metavar="DEVICE")] = None
    """Warp device: cpu or cuda:0 (default: $IFG_WARP_DEVICE, else cpu)"""
    out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """output folder (default: outputs/<command>/<mesh name>)"""
    progress: bool = True
    """progress bars and one line per stage (on stderr)"""
    set: Annotated[tuple[str, ...], tyro.conf.arg(metavar="KEY=VALUE")] = ()
    """changes of the nested settings, key.path=value (e.g. optimize.refine_iters=0 sim.physics.dt=0.002)"""
    config: Annotated[str | None, tyro.conf.arg(metavar="YAML")] = None
    """start from this settings file (as --print-config or the output folder's config.yaml writes it); the options
    given with it override it"""
    print_config: tyro.conf.FlagCreatePairsOff[bool] = False
    """print the settings this run would use (YAML) and exit"""
    debug: tyro.conf.FlagCreatePairsOff[bool] = False
    """on an error, show the full traceback instead of one line"""

    #: the command's name (``ifg-warp NAME``), set by each command
    command = "command"

    def to_dict(self) -> dict:
        """The settings as plain data, without the command-line-only fields (``config``, ``print_config``,
        ``debug``)."""
        return {k: v for k, v in super().to_dict().items() if k not in CLI_ONLY}


def resolved(cfg: CommandCfg) -> CommandCfg:
    """``cfg`` with its ``--set`` overrides applied (and emptied), the mesh paths absolute and ``out`` filled in:
    the settings that reproduce the run."""
    out = cfg.override(parse_overrides(cfg.set)) if cfg.set else cfg
    paths = {f: str(Path(getattr(out, f)).expanduser().resolve()) for f in ("mesh", "grasps", "region")
             if isinstance(getattr(out, f, None), str) and getattr(out, f)}
    folder = out.out or str(Path("outputs") / out.command / (Path(out.mesh).stem or "mesh"))
    return dataclasses.replace(out, set=(), out=str(Path(folder).expanduser().resolve()), **paths)


# ---------------------------------------------------------------------------------------------------------------------
# checks


def check_mesh_options(cfg: CommandCfg) -> None:
    """The mesh file and how to read it (``ValueError`` naming the option): an existing file of a supported
    format, known --units and --up-axis, a finite --scale > 0."""
    if not cfg.mesh:
        raise ValueError("give the MESH file (OBJ, STL, PLY, GLB or OFF)")
    p = Path(cfg.mesh)
    if not p.exists():
        raise ValueError(f"MESH {str(p)!r}: no such file")
    if not p.is_file():
        raise ValueError(f"MESH {str(p)!r} is not a file")
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"MESH {str(p)!r}: unsupported format {p.suffix or '(no suffix)'!r}; "
                         f"ifg-warp reads {', '.join(s[1:].upper() for s in MESH_SUFFIXES)}")
    if cfg.units not in UNITS:
        raise ValueError(f"--units {cfg.units!r}: choose one of {', '.join(UNITS)}")
    if cfg.up_axis not in UP_AXES:
        raise ValueError(f"--up-axis {cfg.up_axis!r}: choose one of {', '.join(UP_AXES)}")
    if not (isinstance(cfg.scale, (int, float)) and np.isfinite(cfg.scale) and cfg.scale > 0):
        raise ValueError(f"--scale must be a finite number > 0, got {cfg.scale!r}")
    if cfg.simplify_to is not None:
        from ..runtime.args import check_int

        check_int(cfg.simplify_to, "--simplify-to", minimum=4)


def check_device(device):
    """The Warp device of ``--device`` (a ``ValueError`` naming the option when unknown)."""
    from ..runtime import resolve_device

    try:
        return resolve_device(device)
    except ValueError as e:
        raise ValueError(f"--device: {e}") from e


def check_out(cfg: CommandCfg) -> Path:
    """The output folder, created; a ``ValueError`` when it cannot be written."""
    out = Path(cfg.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as e:
        raise ValueError(f"--out {str(out)!r} is not a writable folder: {e.strerror or e}") from e
    return out


# ---------------------------------------------------------------------------------------------------------------------
# the mesh


def load_mesh(cfg: CommandCfg, device=None):
    """The ObjectMesh of ``cfg.mesh`` in the object frame: metres (``--units`` x ``--scale``), ``--up-axis``
    turned to +z. Check the options first (:func:`check_mesh_options`)."""
    from ..objects import ObjectMeshError, load_object

    try:
        return load_object(cfg.mesh, scale=float(cfg.scale), units=cfg.units, up_axis=cfg.up_axis,
                           simplify_to=cfg.simplify_to, device=device)
    except ObjectMeshError as e:  # the library's hints in the command line's words
        msg = str(e).replace("pass scale=0.001 (or units='mm')", "pass --units mm")
        msg = msg.replace("pass scale= to convert the coordinates to metres", "pass --units or --scale to convert the "
                          "coordinates to metres").replace(", or raise max_faces", "").replace("simplify_to=", "--simplify-to ")
        raise ObjectMeshError(msg) from e


def mesh_fingerprint(obj) -> dict:
    """What identifies the loaded mesh: name, face and vertex counts, extents [m] and a SHA-1 of its vertices
    (rounded to 0.1 um) and faces. Grasp files made by the commands carry it (``meta["mesh"]``)."""
    tm = obj.trimesh
    h = hashlib.sha1(np.round(np.asarray(tm.vertices, np.float64), 7).tobytes())
    h.update(np.asarray(tm.faces, np.int64).tobytes())
    return {"name": obj.name, "faces": int(len(tm.faces)), "vertices": int(len(tm.vertices)),
            "extents_m": [round(float(x), 6) for x in tm.extents], "sha1": h.hexdigest()}


def mesh_record(cfg: CommandCfg, obj) -> dict:
    """The mesh part of a summary: the file, how it was read (units, scale, up axis and the rotation applied) and
    its fingerprint."""
    from ..objects import UP_AXIS_ROTATIONS

    return {"file": str(cfg.mesh), "units": cfg.units, "scale": float(cfg.scale), "up_axis": cfg.up_axis,
            "rotation": UP_AXIS_ROTATIONS[cfg.up_axis].tolist(), "metres_per_unit": UNITS[cfg.units] * float(cfg.scale),
            "bounds_m": np.asarray(obj.bounds).round(6).tolist(), "sign_mode": str(obj.sign_mode),
            "repairs": list(obj.report.repairs), **mesh_fingerprint(obj)}


# ---------------------------------------------------------------------------------------------------------------------
# output


def stage(cfg: CommandCfg, text: str) -> None:
    """One progress line on stderr (unless ``--no-progress``)."""
    if cfg.progress:
        print(f"ifg-warp {cfg.command}: {text}", file=sys.stderr, flush=True)


def write_text(path: Path, text: str) -> Path:
    """``text`` to ``path`` atomically (a temporary file beside it, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_json(path: Path, data) -> Path:
    """``data`` as indented JSON, atomically."""
    return write_text(path, json.dumps(data, indent=2, default=json_default) + "\n")


def json_default(x):
    """NumPy scalars and arrays as JSON numbers and lists; anything else as its string."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def finish(cfg: CommandCfg, out: Path, summary: dict) -> dict:
    """Write ``config.yaml`` (the settings that reproduce the run) and ``summary.json`` to ``out``, print the
    summary (stdout) and return it."""
    summary["outputs"] = {**summary.get("outputs", {}), "config": str(out / "config.yaml"),
                          "summary": str(out / "summary.json")}
    write_text(out / "config.yaml", cfg.to_yaml())
    write_json(out / "summary.json", summary)
    print(json.dumps(summary, indent=2, default=json_default))
    return summary
