"""The dataset's storage: one HDF5 file (h5py) per unit of work, ``shards/<unit_id>.h5``, written to a temporary
file, flushed to disk and renamed into place (a reader never sees a partial shard).

A shard holds N kept grasps of one (object, prompt, scale, seed); :data:`FIELDS` describes each dataset and
:data:`ATTRS` each root attribute (docs/dataset.md shows both).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .faults import write_step

#: the ``format`` attribute of a shard
SHARD_FORMAT = "ifg_warp dataset shard 1"
#: suffix of a shard being written
TMP_SUFFIX = ".tmp"

#: dataset name -> (shape, dtype, meaning and unit); N kept grasps, J joints, n contacts, T tasks, D = 1 + d trials
FIELDS = {
    "wrist_pos": ("(N, 3)", "float64", "palm frame origin in the object frame [m]"),
    "wrist_rot": ("(N, 3, 3)", "float64", "palm frame rotation in the object frame (columns = palm axes)"),
    "grasp_q": ("(N, J)", "float64", "joint angles at the grasp [rad]"),
    "pregrasp_q": ("(N, J)", "float64", "opened joint angles the hand is placed at before closing [rad]"),
    "squeeze_q": ("(N, J)", "float64", "joint targets past the grasp that make the fingers press [rad]"),
    "joint_names": ("(J,)", "str", "joint names (LEAP URDF joints '0'..'15'), the order of the joint arrays"),
    "grasp_index": ("(N,)", "int64", "index of the grasp among the unit's n_grasps optimised grasps"),
    "energy": ("(N,)", "float64", "total energy of the optimiser (weighted sum of the terms) [-]"),
    "energy_terms/<term>": ("(N,)", "float64", "each unweighted energy term (fc, dis, pen, spen, joints, table, "
                                               "scene, region, align) [-]"),
    "valid": ("(N,)", "bool", "passed the optimiser's validity thresholds (penetration, contact distance)"),
    "max_penetration": ("(N,)", "float64", "deepest hand-object interpenetration (dense samples) [m]"),
    "contact_points": ("(N, n, 3)", "float64", "the hand's contact points in the object frame [m]"),
    "contact_on_region": ("(N, n)", "bool", "whether each contact's closest object face lies in region_faces"),
    "region_faces": ("(F,)", "int64", "faces of the loaded mesh in the prompt's region (object-prompt region)"),
    "eval/label": ("(N, T)", "float64", "smooth label per task: share of the 1 + d trials that succeeded [0-1]"),
    "eval/success": ("(N, T, D)", "bool", "success of each trial (trial 0 = the grasp itself)"),
    "eval/reason": ("(N, T, D)", "str", "outcome of each trial: success, start_collision, nan, dropped, "
                                        "slipped_pos, slipped_rot"),
    "eval/pos_change": ("(N, T, D)", "float64", "largest object displacement in the palm frame [m]"),
    "eval/rot_change": ("(N, T, D)", "float64", "largest object rotation relative to the palm [deg]"),
    "eval/palm_rise": ("(N, T, D)", "float64", "rise of the palm from placement to the end of the trial [m]"),
    "eval/start_penetration": ("(N,)", "float64", "deepest hand-object overlap at placement [m]"),
    "eval/trial_grasp_q": ("(N, D, J)", "float64", "grasp joint targets of each trial (perturbed) [rad]"),
    "eval/trial_squeeze_q": ("(N, D, J)", "float64", "squeeze joint targets of each trial (perturbed) [rad]"),
}
#: the datasets a scene unit's shard holds besides :data:`FIELDS` (M neighbours)
SCENE_FIELDS = {
    "scene_penetration": ("(N,)", "float64", "the hand's deepest depth in the neighbours and below the table (the "
                                             "optimiser's check) [m]"),
    "eval/neighbour_displacement": ("(N, T, D, M)", "float64", "the largest displacement of each of the M "
                                                               "neighbours during each trial [m]"),
}

#: root attribute -> meaning (JSON text for the ones marked so)
ATTRS = {
    "format": f"'{SHARD_FORMAT}'",
    "complete": "True once every dataset is written (set last)",
    "unit_id": "the unit's id (16 hex digits; see docs/dataset.md)",
    "settings_digest": "SHA-256 of the settings that decide what a unit computes",
    "object_id": "the object's name in the dataset (file stem or built-in name)",
    "source": "the mesh file's absolute path, or builtin:NAME",
    "file_sha256": "SHA-256 of the mesh file's bytes",
    "units, up_axis, object_scale": "how the file was read: coordinate unit, up axis, the source's scale factor",
    "scale": "the dataset scale factor of this unit [-]",
    "metres_per_unit": "metres per file unit as loaded (units x object_scale x scale)",
    "mass_kg": "the simulated object's mass [kg] (NaN when not simulated and not given)",
    "prompt, label, segmenter": "the prompt, the part label it resolved to, the segmenter that ran",
    "seed": "the optimiser seed",
    "hand": "the hand (leap_hand_right)",
    "frames": "the frames and units of the arrays, in words",
    "evaluated": "whether the grasps were simulated (eval/ holds the outcomes)",
    "tasks, perturbations": "the simulated tasks (JSON list, the T axis) and d",
    "n_optimised, n_valid, n_simulated, n_kept": "grasps optimised, valid, simulated, kept (= N)",
    "config": "the dataset config (YAML, without out)",
    "versions": "JSON: versions of Python, ifg-warp, warp-lang, newton, mujoco, numpy, h5py, ...",
    "device, device_name, platform": "the Warp device, its model, the OS",
    "sim_settings": "JSON: the SimCfg groups as run",
    "sim_overflow_runs": "simulated units: MuJoCo Warp trial runs that ran out of contact buffer, whose verdicts are "
                         "unreliable (0 on MuJoCo C; raise SimCfg.backend.nconmax / njmax)",
    "scene, scene_sha256, target": "scene units: the scene file, its SHA-256, the target's id",
    "target_pose": "scene units, JSON: the target's object frame -> world (4 x 4)",
    "neighbours": "scene units, JSON: the other objects' ids (the M axis), in scene order",
    "timings": "JSON: seconds per stage (load_s, region_s, optimize_s, scene_build_s, simulate_s, assemble_s: "
               "they sum to the unit's compute time; evaluate: the simulation's own split) (not part of the data: "
               "differs between runs)",
}
#: attributes stored as JSON text
JSON_ATTRS = ("versions", "timings", "tasks", "sim_settings", "target_pose", "neighbours")


class ShardError(ValueError):
    """A shard that cannot be read: missing, not HDF5, truncated, incomplete, or of another unit."""


@dataclass
class Shard:
    """A shard in memory: its root attributes and its datasets by path (``"eval/label"``)."""

    attrs: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(len(self.arrays["grasp_q"]))


def fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (a rename) to disk (no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_shard(path, shard: Shard) -> Path:
    """Write ``shard`` to ``path`` atomically: ``path.tmp`` written and fsynced, then renamed; a failure leaves
    no temporary file and no ``path``."""
    import h5py

    path = Path(path)
    tmp = path.with_name(path.name + TMP_SUFFIX)
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            for k, v in shard.attrs.items():
                f.attrs[k] = json.dumps(v, sort_keys=True) if k in JSON_ATTRS else v
            names = list(shard.arrays)
            for i, name in enumerate(names):
                a = shard.arrays[name]
                if a.dtype == object or a.dtype.kind == "U":
                    f.create_dataset(name, data=np.asarray(a, dtype=object).astype(str).astype(object),
                                     dtype=h5py.string_dtype("utf-8"))
                else:
                    f.create_dataset(name, data=a)
                if i == len(names) // 2:
                    f.flush()
                    write_step("shard-partial")
            f.attrs["complete"] = True
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        write_step("shard-closed")
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    write_step("shard-renamed")
    return path


def read_shard(path, unit_id: str | None = None) -> Shard:
    """Every attribute and dataset of a shard; a :class:`ShardError` when it is not a complete shard (of
    ``unit_id`` when given)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise ShardError(f"shard {path} does not exist")
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: (json.loads(v) if k in JSON_ATTRS else decode(v)) for k, v in f.attrs.items()}
            arrays = {}
            f.visititems(lambda name, obj: arrays.__setitem__(name, read_array(obj)) if isinstance(obj, h5py.Dataset)
                         else None)
    except (OSError, KeyError, ValueError) as e:
        raise ShardError(f"shard {path} cannot be read ({e})") from e
    if attrs.get("format") != SHARD_FORMAT or not attrs.get("complete"):
        raise ShardError(f"shard {path} is not a complete dataset shard")
    if unit_id is not None and attrs.get("unit_id") != unit_id:
        raise ShardError(f"shard {path} holds unit {attrs.get('unit_id')!r}, not {unit_id!r}")
    return Shard(attrs, arrays)


def decode(v):
    """An HDF5 attribute as a Python value (bytes to str, NumPy scalars to Python ones)."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_array(ds) -> np.ndarray:
    """A dataset's values (strings as a NumPy ``str`` array)."""
    import h5py

    if h5py.check_string_dtype(ds.dtype) is not None:
        return ds.asstr()[()].astype(str) if ds.shape else np.array(ds.asstr()[()])
    return ds[()]


def shard_path(folder, unit_id: str) -> Path:
    """Where the shard of ``unit_id`` lies in the dataset folder."""
    return Path(folder) / "shards" / f"{unit_id}.h5"
