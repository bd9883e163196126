"""What every benchmark shares: the JSON header of a run (benchmark, date, device, versions, config), the JSON
file rewritten atomically after every row, dotted-path overrides of nested config dataclasses, the task part of
each built-in object and the box-cage workload."""

from __future__ import annotations

import ast
import dataclasses
import datetime
import enum
import importlib.metadata
import json
import os
import platform
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

#: The functional part of each built-in object that the benchmarks grasp (the part a task needs).
TASK_PARTS: dict[str, str] = {"mug": "handle", "bottle": "neck", "hammer": "handle", "spoon": "handle", "pan": "handle",
                              "spray_bottle": "neck", "drill": "grip", "screwdriver": "handle", "knife": "handle"}


class BenchConfigError(ValueError):
    """A benchmark option or a ``--set`` override that does not fit the config it is applied to."""


# ---------------------------------------------------------------------------------------------------------------------
# header


def versions(torch: bool = False) -> dict:
    """Versions of ifg_warp and of the libraries that decide the figures (``torch`` when the benchmark used it)."""
    import ifg_warp

    out = {"ifg_warp": ifg_warp.__version__, "python": platform.python_version()}
    dists = {"warp": "warp-lang", "newton": "newton", "mujoco": "mujoco", "mujoco_warp": "mujoco-warp", "numpy": "numpy"}
    if torch or "torch" in sys.modules:
        dists["torch"] = "torch"
    for key, dist in dists.items():
        try:
            out[key] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[key] = None
    return out


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_info(dev) -> dict:
    """``device`` (Warp's alias, e.g. ``cuda:0``), ``device_name`` (Warp's name) and, on CUDA, ``card`` (the GPU's
    name, compute capability and memory [GiB]); ``host`` describes the machine (CPU model, core count)."""
    out = {"device": str(dev), "device_name": getattr(dev, "name", str(dev))}
    if getattr(dev, "is_cuda", False):
        out["card"] = {"name": dev.name, "arch": f"sm_{dev.arch}",
                       "memory_gib": round(getattr(dev, "total_memory", 0) / 2**30, 1)}
    out["host"] = {"cpu": _cpu_model(), "cpu_count": os.cpu_count(), "platform": platform.platform()}
    return out


def jsonable(obj):
    """``obj`` with dataclasses as dicts, enums as their values, paths as strings and tuples as lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value)
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return obj.item()
    return obj


def write_json(path, obj, indent: int = 1) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (tmp file + rename): a killed run never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(jsonable(obj), indent=indent, default=str) + "\n")
    os.replace(tmp, path)


class Recorder:
    """The JSON file of one benchmark run: the header (``benchmark``, ``date``, device fields, ``versions``,
    ``config``: the benchmark's options and the resolved library configs), ``rows`` and summary fields, rewritten
    after every row so that a run stopped early keeps what it measured."""

    def __init__(self, benchmark: str, cfg, dev, *, torch: bool = False, **fields):
        self.path = Path(cfg.out)
        self.torch = torch
        self.doc = {"benchmark": benchmark, "date": datetime.datetime.now().isoformat(timespec="seconds"),
                    **device_info(dev), "versions": None, "config": {"benchmark": jsonable(cfg)}, **fields}
        self.rows: list[dict] = []

    def config(self, name: str, value) -> None:
        """Record a resolved library config (``OptimizeCfg``, ``SimCfg``, ...) under ``config[name]``."""
        self.doc["config"][name] = jsonable(value)

    def add(self, row: dict, **fields) -> dict:
        """Append a row and rewrite the file (with ``fields`` added at the top level); returns the row."""
        self.rows.append(row)
        self.write(**fields)
        return row

    def resume(self, ignore: Iterable[str] = ("out", "resume")) -> dict:
        """Continue the file at the output path: when it holds a run of the same benchmark on the same device and
        card with the same configuration (the benchmark options named in ``ignore`` aside), its rows become this
        run's first rows. Returns the file's document ({} when there is no file); raises :class:`BenchConfigError`
        naming the first difference otherwise. Call it after the :meth:`config` calls."""
        if not self.path.exists():
            return {}
        try:
            old = json.loads(self.path.read_text())
        except (OSError, ValueError) as e:
            raise BenchConfigError(f"--resume: {self.path} is not a benchmark file ({e})") from e
        new = json.loads(json.dumps(self.doc, default=str))
        for key in ("benchmark", "device", "card"):
            if old.get(key) != new.get(key):
                raise BenchConfigError(f"--resume: {self.path} holds a run with {key} {old.get(key)!r}, this run's is "
                                       f"{new.get(key)!r}: give another --out or leave --resume off")
        skip = set(ignore)

        def strip(c):
            return {**c, "benchmark": {k: v for k, v in c.get("benchmark", {}).items() if k not in skip}}

        where = _first_difference(strip(old.get("config") or {}), strip(new["config"]))
        if where is not None:
            raise BenchConfigError(f"--resume: {self.path} holds a run whose config.{where} differs from this run's: "
                                   "give another --out or the same options")
        self.rows = list(old.get("rows") or [])
        return old

    def write(self, **fields) -> dict:
        """Rewrite the file with ``fields`` added at the top level; returns the document."""
        self.doc.update(fields)
        self.doc["versions"] = versions(self.torch)
        self.doc["rows"] = self.rows
        write_json(self.path, self.doc)
        return self.doc


def _first_difference(a, b, where: str = "") -> str | None:
    """The dotted path of the first difference between two JSON values, or None when they are equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}{k}"
            if (d := _first_difference(a[k], b[k], f"{where}{k}.")) is not None:
                return d
        return None
    return None if a == b else where.rstrip(".") or "(top)"


# ---------------------------------------------------------------------------------------------------------------------
# dotted-path overrides of (nested) config dataclasses


def _leaf_paths(cfg, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        p = prefix + f.name
        out += _leaf_paths(v, p + ".") if dataclasses.is_dataclass(v) and not isinstance(v, type) else [p]
    return out


def resolve_path(cfg, key: str) -> str:
    """The dotted field path that ``key`` names in the config dataclass ``cfg``: ``key`` itself when it is a path
    (``energy.w_pen``), else the one field whose flattened path (``contact_gap`` for ``contact.gap``) or whose own
    name equals ``key``. Raises :class:`BenchConfigError` naming the candidates when none or several fit."""
    obj, where = cfg, []
    for part in key.split("."):
        if not (dataclasses.is_dataclass(obj) and part in {f.name for f in dataclasses.fields(obj)}):
            break
        obj, where = getattr(obj, part), where + [part]
    else:
        return key
    paths = _leaf_paths(cfg)
    flat = [p for p in paths if p.replace(".", "_") == key.replace(".", "_")]
    hits = flat or [p for p in paths if p.rsplit(".", 1)[-1] == key.rsplit(".", 1)[-1]]
    if len(hits) == 1:
        return hits[0]
    name = type(cfg).__name__
    if hits:
        raise BenchConfigError(f"override {key!r} is ambiguous in {name}: it could be any of {hits}")
    if dataclasses.is_dataclass(obj) and where:  # the path reached a nested config: list its fields only
        prefix = ".".join(where) + "."
        raise BenchConfigError(f"{name} has no field {key!r}; {name}.{prefix[:-1]} has "
                               f"{[prefix + f.name for f in dataclasses.fields(obj)]}")
    raise BenchConfigError(f"{name} has no field {key!r}; its fields are {paths}")


def lookup(cfg, key: str):
    """The value of the field ``key`` names in ``cfg`` (a dotted path, or a unique field name: :func:`resolve_path`)."""
    obj = cfg
    for part in resolve_path(cfg, key).split("."):
        obj = getattr(obj, part)
    return obj


def _parse(text: str):
    """A ``--set`` value: a Python literal (200, 0.5, None, True, "x", (1, 2), {"thumb": 1}) or, failing that, the
    plain text (``protocol=separate``)."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _coerce(path: str, cur, val, raw: str | None):
    """``val`` in the type of the current value ``cur`` where that is unambiguous; else ``val`` as given."""
    if cur is None or val is None:
        return val
    if isinstance(cur, enum.Enum):
        if isinstance(val, type(cur)):
            return val
        for m in type(cur):
            if val == m.value or val == m.name:
                return m
        raise BenchConfigError(f"override {path}={val!r}: expected one of {[m.value for m in type(cur)]}")
    if isinstance(cur, bool):
        if isinstance(val, bool):
            return val
        if isinstance(val, str) and val.lower() in ("true", "false"):
            return val.lower() == "true"
        raise BenchConfigError(f"override {path}={val!r}: expected True or False")
    if isinstance(cur, str):
        return val if isinstance(val, str) else (raw if raw is not None else str(val))
    if isinstance(cur, float) and isinstance(val, int) and not isinstance(val, bool):
        return float(val)
    if isinstance(cur, int) and isinstance(val, float):
        if not val.is_integer():
            raise BenchConfigError(f"override {path}={val!r}: expected an integer like {cur!r}")
        return int(val)
    if isinstance(cur, tuple) and isinstance(val, list):
        return tuple(val)
    if isinstance(cur, (int, float)) and not isinstance(val, (int, float)):
        raise BenchConfigError(f"override {path}={val!r}: expected a number like {cur!r}")
    return val


def apply_overrides(cfg, overrides: Iterable[str] | Mapping[str, object] | None):
    """A copy of the config dataclass ``cfg`` with overrides applied, in order.

    ``overrides``: ``"path=value"`` strings (``--set energy.w_pen=150 contact.gap=0.005 lr_pos=0.002``; the value a
    Python literal, else plain text) or a mapping ``{path: value}`` (JSON settings). A path is dotted into nested
    dataclasses; a path that does not exist may still name one field uniquely (:func:`resolve_path`). Values are
    cast to the current value's type where that is unambiguous (int -> float, list -> tuple, text -> enum), then set
    with the Cfg's own :meth:`~ifg_warp.config_io.ConfigIO.override`, which rebuilds and validates every changed Cfg.
    Raises :class:`BenchConfigError` naming the override for an unknown path or a value of the wrong kind.
    """
    if not overrides:
        return cfg
    items = overrides.items() if isinstance(overrides, Mapping) else [_split(kv) for kv in overrides]
    for key, raw in items:
        path = resolve_path(cfg, key)
        text = raw if isinstance(raw, str) and not isinstance(overrides, Mapping) else None
        val = _parse(raw) if text is not None else raw
        val = _coerce(path, lookup(cfg, path), val, text)
        try:
            cfg = cfg.override({path: val})
        except (TypeError, ValueError) as e:
            raise BenchConfigError(f"override {path}={val!r}: {e}") from e
    return cfg


def _split(kv: str) -> tuple[str, str]:
    if "=" not in kv or not kv.split("=", 1)[0].strip():
        raise BenchConfigError(f"override {kv!r}: expected KEY=VALUE, e.g. energy.w_pen=150")
    k, v = kv.split("=", 1)
    return k.strip(), v.strip()


# ---------------------------------------------------------------------------------------------------------------------
# workloads


def check_positive(**values) -> None:
    """Raise :class:`BenchConfigError` naming each option whose value (an int or a tuple of ints) is below 1."""
    for name, v in values.items():
        vs = v if isinstance(v, (tuple, list)) else (v,)
        if not vs or any(int(x) != x or x < 1 for x in vs):
            raise BenchConfigError(f"--{name.replace('_', '-')} must be one or more integers >= 1, got {v!r}")


def check_objects(objects: Iterable[str], extra: Iterable[str] = ()) -> None:
    """Raise :class:`BenchConfigError` for a name that is neither a built-in object with a task part nor in
    ``extra``."""
    allowed = list(TASK_PARTS) + list(extra)
    bad = [o for o in objects if o not in allowed]
    if bad:
        raise BenchConfigError(f"--objects: unknown {bad}; choose from {allowed}")


def box_cage_grasps(n: int, seed: int = 0, noise: float = 0.003):
    """The box-cage known case (:func:`ifg_warp.sim.box_cage_grasp`) as ``n`` grasps with +-``noise`` [m] uniform
    wrist-position noise. Returns (box mesh, GraspSet)."""
    import numpy as np

    from ifg_warp.hand import GraspSet
    from ifg_warp.sim import box_cage_grasp

    box, g = box_cage_grasp()
    rng = np.random.default_rng(seed)
    return box, GraspSet(g.hand, g.joint_names, g.wrist_pos + rng.uniform(-noise, noise, (n, 3)),
                         np.repeat(g.wrist_rot, n, 0), np.repeat(g.grasp_q, n, 0), np.repeat(g.pregrasp_q, n, 0),
                         np.repeat(g.squeeze_q, n, 0))


def task_region(obj, name: str):
    """Face indices of the task part (:data:`TASK_PARTS`) of the loaded built-in object ``obj`` named ``name``."""
    import numpy as np

    return np.where(obj.face_mask(TASK_PARTS[name]))[0]


def hand_touch(grasps, obj, part_faces, *, touch_distance: float, spacing: float, device=None) -> dict:
    """Where the hand of each grasp touches ``obj``: hand surface samples (collision boxes, ``spacing`` [m]) at the
    grasp pose within ``touch_distance`` [m] of the object or inside it. Per grasp (B,): ``touching`` (touching
    samples), ``on_part`` (those whose closest object face is in ``part_faces``) and ``penetration`` (the deepest
    sample inside the object [m], 0 when none is)."""
    import numpy as np

    from ifg_warp.hand import load_hand

    hand = load_hand(grasps.hand)
    g = grasps.reorder_joints(hand.joint_names)
    if len(g) == 0:
        z = np.zeros(0)
        return {"touching": z.astype(np.int64), "on_part": z.astype(np.int64), "penetration": z}
    ps = hand.surface_samples(spacing)
    pos, rot = hand.fk_numpy(g.wrist_pos, g.wrist_rot, g.grasp_q)
    pts, _ = hand.points_numpy(pos, rot, ps)  # (B, P, 3) object frame
    q = obj.sdf(pts.reshape(-1, 3), device=device)
    dist = np.asarray(q.distance).reshape(len(g), -1)
    touch = dist < touch_distance
    on = np.isin(q.face, part_faces).reshape(len(g), -1) & touch
    return {"touching": touch.sum(1), "on_part": on.sum(1), "penetration": np.maximum(0.0, -dist.min(1))}


def load_builtin(name: str, scale: float = 1.0):
    """The built-in object ``name`` loaded (validated, SDF-ready) at ``scale``."""
    from ifg_warp.objects import builtin_object, load_object

    return load_object(builtin_object(name, scale=scale), name=name)
