"""Scene files: a :class:`~ifg_warp.scenes.TableScene` as YAML or JSON (docs/scenes.md shows one field by field).

::

    format: ifg_warp scene 1
    name: breakfast
    table: {height: 0.0, size: [0.8, 0.6], center: [0.0, 0.0], thickness: 0.03}
    objects:
    - {id: mug, builtin: mug, position: [0.05, -0.02, 0.0], quaternion: [1.0, 0.0, 0.0, 0.0]}
    - {id: kettle, real: teapot, position: [-0.15, 0.1, 0.0], quaternion: [0.92, 0.0, 0.0, 0.38]}
    - {id: box, file: meshes/box.stl, units: mm, pose: [[1, 0, 0, 0.2], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}

An object's pose is ``position`` + ``quaternion`` (w, x, y, z) or ``pose``, a 4x4 transform (object frame ->
world); :func:`save_scene` writes position + quaternion. Every refusal is a :class:`~ifg_warp.scenes.SceneError`
that names the file and the field (``objects[1].scale``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from .scene import SceneError, SceneObject, Table, TableScene, pose_to_position_quaternion

#: format tag of scene files (the first key)
SCENE_FORMAT = "ifg_warp scene 1"
#: top-level keys of a scene file
SCENE_KEYS = ("format", "name", "table", "objects")
#: suffixes read as YAML (anything else must be .json)
YAML_SUFFIXES = (".yaml", ".yml")


def scene_to_dict(scene: TableScene) -> dict:
    """The scene as plain data, as :func:`save_scene` writes it."""
    return {"format": SCENE_FORMAT, "name": scene.name, "table": scene.table.to_dict(),
            "objects": [o.to_dict() for o in scene.objects]}


def scene_from_dict(data, *, where: str = "scene", base_dir: str | None = None) -> TableScene:
    """The scene of plain data (as :func:`scene_to_dict` gives); ``where`` names the source in error messages."""
    if not isinstance(data, dict):
        raise SceneError(f"{where}: a scene is a mapping with the keys {list(SCENE_KEYS)}, got {type(data).__name__}")
    unknown = [k for k in data if k not in SCENE_KEYS]
    if unknown:
        raise SceneError(f"{where}: unknown key(s) {unknown}; a scene file has {list(SCENE_KEYS)}")
    fmt = data.get("format", SCENE_FORMAT)
    if fmt != SCENE_FORMAT:
        raise SceneError(f"{where}: format must be {SCENE_FORMAT!r}, got {fmt!r}")
    name = data.get("name", "scene")
    if not isinstance(name, str) or not name:
        raise SceneError(f"{where}: name must be a non-empty string, got {name!r}")
    table = data.get("table") or {}
    if not isinstance(table, dict):
        raise SceneError(f"{where}: table must be a mapping of {list(Table.__dataclass_fields__)}, got {table!r}")
    bad = [k for k in table if k not in Table.__dataclass_fields__]
    if bad:
        raise SceneError(f"{where}: table has no field(s) {bad}; its fields are {list(Table.__dataclass_fields__)}")
    try:
        tab = Table(**{k: tuple(v) if isinstance(v, list) else v for k, v in table.items()})
    except SceneError as e:
        raise SceneError(f"{where}: table: {e}") from None
    objs = data.get("objects")
    if not isinstance(objs, list) or not objs:
        raise SceneError(f"{where}: objects must be a non-empty list of objects, got {objs!r}")
    out = []
    for i, o in enumerate(objs):
        at = f"{where}: objects[{i}]"
        if not isinstance(o, dict):
            raise SceneError(f"{at} must be a mapping (id, builtin / real / file, pose, ...), got {o!r}")
        o = dict(o)
        if "id" not in o:
            raise SceneError(f"{at} has no id")
        at = f"{at} ({o['id']!r})"
        if "pose" in o:
            if "position" in o or "quaternion" in o:
                raise SceneError(f"{at}: give pose (4x4) or position + quaternion, not both")
            p, q = pose_to_position_quaternion(o.pop("pose"), what=f"{at}.pose")
            o["position"], o["quaternion"] = p.tolist(), q.tolist()
        try:
            out.append(SceneObject.from_dict(o))
        except SceneError as e:
            raise SceneError(f"{at}: {e}") from None
    try:
        return TableScene(tab, out, name, base_dir)
    except SceneError as e:
        raise SceneError(f"{where}: {e}") from None


def save_scene(scene: TableScene, path) -> Path:
    """Write ``scene`` to ``path``: YAML for ``.yaml`` / ``.yml``, JSON for ``.json``; returns the path.

    File objects keep their paths as given (relative ones are read from the scene file's folder)."""
    p = Path(path)
    text = dump_scene(scene, json_format=_suffix_is_json(p))
    tmp = p.with_name(p.name + ".tmp")
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(text)
    os.replace(tmp, p)
    return p


def dump_scene(scene: TableScene, *, json_format: bool = False) -> str:
    """The text of a scene file (YAML, or JSON with ``json_format``)."""
    data = scene_to_dict(scene)
    if json_format:
        return json.dumps(data, indent=2) + "\n"
    import yaml

    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def load_scene(path) -> TableScene:
    """The scene of a YAML (``.yaml`` / ``.yml``) or JSON (``.json``) file; relative mesh paths of file objects are
    read from the file's folder. A :class:`SceneError` names the file and the field for a bad file."""
    p = Path(path)
    if not p.is_file():
        raise SceneError(f"scene file not found: {p}")
    is_json = _suffix_is_json(p)
    text = p.read_text()
    try:
        if is_json:
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except json.JSONDecodeError as e:
        raise SceneError(f"{p}: not valid JSON ({e})") from None
    except Exception as e:  # yaml.YAMLError and its kin
        raise SceneError(f"{p}: not valid YAML ({' '.join(str(e).split())})") from None
    return scene_from_dict(data, where=str(p), base_dir=str(p.resolve().parent))


def _suffix_is_json(p: Path) -> bool:
    s = p.suffix.lower()
    if s == ".json":
        return True
    if s in YAML_SUFFIXES:
        return False
    raise SceneError(f"scene file {str(p)!r}: the suffix must be .yaml, .yml or .json, got {s or '(none)'!r}")
