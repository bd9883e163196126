"""The settings of a dataset (:class:`DatasetCfg`): which objects, prompts, scales and seeds make the units of work,
and the settings of every stage (region proposal, grasp synthesis, Newton simulation, the filter).

A dataset's config is a YAML file (``ifg-warp dataset CONFIG``)::

    out: outputs/my_dataset          # the dataset folder (relative paths: from the current folder)
    objects:                         # mesh files, folders of mesh files, built-in objects
      - meshes/                      #   every mesh file of the folder (OBJ, STL, PLY, GLB, glTF, OFF), sorted
      - builtin:mug                  #   a built-in object
      - {source: scans/pan.stl, units: mm, up_axis: +y, mass: 0.8}   # one source with its own mesh options
    prompts: [handle]
    scales: [1.0, 0.8]
    seeds: [0, 1]
    n_grasps: 64
    optimize: {n_iters: 300}         # any OptimizeCfg field
    sim: {object: {decompose: never}}   # any SimCfg field
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..config_io import Checks, ConfigError, ConfigIO
from ..regions import RegionCfg
from ..sim import SimCfg
from ..synthesis import OptimizeCfg

#: mesh file suffixes a folder entry of ``objects`` collects (through trimesh)
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
#: ``units`` choices: the unit of a mesh file's coordinates -> metres per unit
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
#: ``up_axis`` choices: the mesh file's axis that points up (it becomes +z, against gravity)
UP_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: the simulated tasks, in the order they run
TASKS = ("lift", "pick_shake")
#: segmenters a dataset runs (the model-based ``transformers`` one is not offered here yet)
SEGMENTERS = ("auto", "labels", "geometric")
#: ``region`` choices: the prompt's region (stage 1), or the whole object (no region proposal: the unguided baseline)
REGIONS = ("prompt", "whole")
#: keys of a mapping entry of ``objects``
SOURCE_KEYS = ("source", "units", "up_axis", "scale", "simplify_to", "mass")
#: fields that choose the units of work rather than what a unit computes (left out of :func:`settings_digest`)
GRID_FIELDS = ("out", "objects", "scenes", "prompts", "scales", "seeds", "device")
#: settings added after the shard format, with the default that computes what the settings did before them: at
#: that value they stay out of :func:`settings_digest`, so the folders made before them still resume
ADDED_FIELDS = {"region": "prompt", "optimize.init.obstacle_clearance": 0.01, "optimize.init.obstacle_reach": 0.04,
                "sim.protocol.rest_time": 0.0, "sim.protocol.squeeze_load_mass": None,
                "sim.protocol.squeeze_load_max": 1.5}
#: keys of a mapping entry of ``scenes``
SCENE_KEYS = ("source", "prompts")


class DatasetCfgError(ConfigError):
    """A :class:`DatasetCfg` field that is unknown, of the wrong type or out of range."""


class DatasetError(ValueError):
    """A dataset run that cannot start: an unwritable folder, a folder of other settings, a second run on it."""


@dataclass
class DatasetCfg(ConfigIO):
    """What a dataset is made of and how each unit of work is computed.

    Attributes:
        out: the dataset folder (``manifest.json``, ``config.yaml``, ``shards/``).
        objects: mesh sources: a mesh file, a folder (its mesh files, sorted by name; not recursive), ``builtin:NAME``
            (see ``ifg_warp.list_builtin_objects()``), or a mapping ``{source: ..., units, up_axis, scale,
            simplify_to, mass}`` whose keys override the defaults below for that source.
        scenes: tabletop scene files (docs/scenes.md): a path, or a mapping ``{source: PATH, prompts: [...]}``; each
            (scene, prompt, seed) is one unit whose prompt names the object and its part ("the handle of the mug",
            ``prompts`` when a plain path is given); its grasps are optimised with the table and the neighbours as
            obstacles and simulated with every object present. ``scales`` do not apply (a scene sets the sizes).
        prompts: the parts to hold (part names or labels: handle, body, ...).
        scales: factors applied to every object after its ``units`` and ``scale`` (dataset augmentation) [-].
        seeds: optimiser seeds; each (object, prompt, scale, seed) is one unit of work.
        units, up_axis, scale, simplify_to, mass: how a mesh file is read (as ``ifg-warp generate`` reads it):
            the unit of its coordinates (m, cm, mm, in), the axis that points up, a factor, a face budget for
            decimation, and the simulated mass [kg] (None: volume x ``sim.object.density``).
        segmenter: who finds the part: auto (part labels when the mesh has them, else geometric), labels, geometric.
        region: where the grasps are seeded: ``prompt`` (the prompt's region, stage 1) or ``whole`` (the whole object,
            ``region_faces=None``, no region proposal: unguided grasps; the prompts then only name the units).
        n_views: rendered views of the region proposal.
        n_grasps: grasps optimised per unit.
        evaluate: simulate the grasps (Lift, Pick & Shake); False writes the optimised grasps without labels.
        tasks: the simulated tasks (lift, pick_shake).
        perturbations: d, noisy copies of each grasp simulated besides the grasp itself (smooth label = mean over
            1 + d trials).
        keep_invalid: keep (and simulate) the grasps the optimiser's validity check refuses.
        min_label: keep a simulated grasp when its smooth label reaches this in every task [0-1] (0 keeps all).
        device: Warp device (None: $IFG_WARP_DEVICE, else cpu).
        optimize, regions, sim: the stages' settings (OptimizeCfg, RegionCfg, SimCfg).
    """

    out: str = "outputs/dataset"
    objects: tuple = ()
    scenes: tuple = ()
    prompts: tuple[str, ...] = ("handle",)
    scales: tuple[float, ...] = (1.0,)
    seeds: tuple[int, ...] = (0,)
    units: str = "m"
    up_axis: str = "+z"
    scale: float = 1.0
    simplify_to: int | None = None
    mass: float | None = None
    segmenter: str = "auto"
    region: str = "prompt"
    n_views: int = 32
    n_grasps: int = 64
    evaluate: bool = True
    tasks: tuple[str, ...] = TASKS
    perturbations: int = 5
    keep_invalid: bool = False
    min_label: float = 0.0
    device: str | None = None
    optimize: OptimizeCfg = field(default_factory=OptimizeCfg)
    regions: RegionCfg = field(default_factory=RegionCfg)
    sim: SimCfg = field(default_factory=SimCfg)

    error_type = DatasetCfgError

    def __post_init__(self) -> None:
        from ..runtime.args import MAX_SEED
        from ..sim.evaluation import MAX_PERTURBATIONS
        from ..synthesis.run import MAX_GRASPS

        c = Checks(self)
        c.text("out")
        c.nested("optimize", OptimizeCfg)
        c.nested("regions", RegionCfg)
        c.nested("sim", SimCfg)
        self.objects = tuple(check_source(s, i) for i, s in enumerate(as_tuple(self.objects, "objects")))
        self.scenes = tuple(check_scene_entry(s, i) for i, s in enumerate(as_tuple(self.scenes, "scenes")))
        self.prompts = as_tuple(self.prompts, "prompts")
        if not self.prompts or not all(isinstance(p, str) and p.strip() for p in self.prompts) \
                or len(set(self.prompts)) != len(self.prompts):
            c.fail("prompts", self.prompts, "distinct non-empty part names")
        self.scales = as_tuple(self.scales, "scales")
        if not self.scales or not all(is_positive(s) for s in self.scales) or len(set(self.scales)) != len(self.scales):
            c.fail("scales", self.scales, "distinct finite numbers > 0")
        self.scales = tuple(float(s) for s in self.scales)
        self.seeds = as_tuple(self.seeds, "seeds")
        if not self.seeds or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= MAX_SEED
                                     for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            c.fail("seeds", self.seeds, f"distinct integers in [0, {MAX_SEED}]")
        check_mesh_options({k: getattr(self, k) for k in SOURCE_KEYS[1:]}, f"{type(self).__name__}")
        if self.segmenter not in SEGMENTERS:
            c.fail("segmenter", self.segmenter, f"one of {SEGMENTERS}")
        if self.region not in REGIONS:
            c.fail("region", self.region, f"one of {REGIONS}")
        c.integer("n_views", lo=1)
        c.integer("n_grasps", lo=1, hi=MAX_GRASPS)
        c.integer("perturbations", lo=0, hi=MAX_PERTURBATIONS)
        c.flag("evaluate", "keep_invalid")
        self.tasks = as_tuple(self.tasks, "tasks")
        if not self.tasks or any(t not in TASKS for t in self.tasks) or len(set(self.tasks)) != len(self.tasks):
            c.fail("tasks", self.tasks, f"distinct tasks of {TASKS}")
        c.fraction("min_label")
        if self.device is not None and not (isinstance(self.device, str) and self.device):
            c.fail("device", self.device, "None or a Warp device name (cpu, cuda:0)")


def as_tuple(value, name: str) -> tuple:
    """A list or tuple field as a tuple (a single string or number becomes a one-element tuple)."""
    if isinstance(value, (list, tuple)):
        return tuple(value)
    if isinstance(value, (str, int, float, Mapping)):
        return (value,)
    raise DatasetCfgError(f"DatasetCfg.{name} must be a list, got {value!r}")


def is_positive(x) -> bool:
    """A finite real number > 0 (not a bool)."""
    import math

    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def check_mesh_options(opts: Mapping, where: str) -> None:
    """The mesh-reading options of a source or of the defaults (``units``, ``up_axis``, ``scale``, ``simplify_to``,
    ``mass``); a :class:`DatasetCfgError` naming ``where``."""
    if "units" in opts and opts["units"] not in UNITS:
        raise DatasetCfgError(f"{where}.units must be one of {list(UNITS)}, got {opts['units']!r}")
    if "up_axis" in opts and opts["up_axis"] not in UP_AXES:
        raise DatasetCfgError(f"{where}.up_axis must be one of {list(UP_AXES)}, got {opts['up_axis']!r}")
    if "scale" in opts and not is_positive(opts["scale"]):
        raise DatasetCfgError(f"{where}.scale must be a finite number > 0, got {opts['scale']!r}")
    s = opts.get("simplify_to")
    if s is not None and not (isinstance(s, int) and not isinstance(s, bool) and s >= 4):
        raise DatasetCfgError(f"{where}.simplify_to must be None or an integer >= 4, got {s!r}")
    m = opts.get("mass")
    if m is not None and not is_positive(m):
        raise DatasetCfgError(f"{where}.mass must be None or the object's mass in kg (> 0), got {m!r}")


def check_source(entry, i: int):
    """One ``objects`` entry: a non-empty string, or a mapping with ``source`` and known mesh options."""
    where = f"DatasetCfg.objects[{i}]"
    if isinstance(entry, str):
        if not entry.strip():
            raise DatasetCfgError(f"{where} must be a mesh file, a folder or builtin:NAME, got {entry!r}")
        return entry
    if isinstance(entry, Mapping):
        unknown = sorted(set(entry) - set(SOURCE_KEYS))
        if unknown:
            raise DatasetCfgError(f"{where} has unknown keys {unknown}; its keys are {list(SOURCE_KEYS)}")
        if not isinstance(entry.get("source"), str) or not entry["source"].strip():
            raise DatasetCfgError(f"{where} needs 'source': a mesh file, a folder or builtin:NAME")
        check_mesh_options(entry, where)
        return dict(entry)
    raise DatasetCfgError(f"{where} must be a string or a mapping with 'source', got {entry!r}")


def check_scene_entry(entry, i: int):
    """One ``scenes`` entry: a non-empty path, or a mapping with ``source`` and optional ``prompts``."""
    where = f"DatasetCfg.scenes[{i}]"
    if isinstance(entry, str):
        if not entry.strip():
            raise DatasetCfgError(f"{where} must be a scene file (.yaml, .yml, .json), got {entry!r}")
        return entry
    if isinstance(entry, Mapping):
        unknown = sorted(set(entry) - set(SCENE_KEYS))
        if unknown:
            raise DatasetCfgError(f"{where} has unknown keys {unknown}; its keys are {list(SCENE_KEYS)}")
        if not isinstance(entry.get("source"), str) or not entry["source"].strip():
            raise DatasetCfgError(f"{where} needs 'source': a scene file")
        out = dict(entry)
        if "prompts" in out:
            ps = as_tuple(out["prompts"], f"scenes[{i}].prompts")
            if not ps or not all(isinstance(p, str) and p.strip() for p in ps) or len(set(ps)) != len(ps):
                raise DatasetCfgError(f"{where}.prompts must be distinct prompts naming an object and its part "
                                      f"('the handle of the mug'), got {out['prompts']!r}")
            out["prompts"] = list(ps)
        return out
    raise DatasetCfgError(f"{where} must be a scene file or a mapping with 'source', got {entry!r}")


def settings_digest(cfg: DatasetCfg) -> str:
    """SHA-256 (hex) of the settings that decide what a unit computes (every field but the grid of units, the
    folder and the device): a dataset folder holds the shards of one digest."""
    d = {k: v for k, v in cfg.to_dict().items() if k not in GRID_FIELDS}
    d["optimize"] = {k: v for k, v in d["optimize"].items() if k != "progress"}
    for path, default in ADDED_FIELDS.items():  # at their defaults, fields added later leave the digest as it was
        *parents, leaf = path.split(".")
        node = d
        for p in parents:
            node = node.get(p, {})
        if leaf in node and node[leaf] == default:
            del node[leaf]
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()
