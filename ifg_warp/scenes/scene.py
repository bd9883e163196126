"""Tabletop scenes: a table and the objects resting on it, each with an id, a mesh source, a scale and a pose.

World frame (SI units, metres): z up, gravity along -z, the table top is the plane ``z = Table.height``.

Object frame (the built-in objects' frame, :mod:`ifg_warp.objects.builtin`): the object's mesh after its scale,
units and up axis, shifted so that its axis-aligned bounding box is centred on the origin in x and y and its bottom
lies on z = 0. A :class:`SceneObject`'s pose maps the object frame to the world: ``position`` is where the bottom
centre of the bounding box goes, ``quaternion`` (w, x, y, z) how the object is turned. An object standing upright
on the table has ``position[2] == Table.height`` and a rotation about z only.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..config_io import Checks, ConfigError, ConfigIO
from ..hand.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix
from ..objects import UP_AXIS_ROTATIONS, list_builtin_objects
from ..objects.real_set import decode_faces, real_object_names

#: the ``units`` a file object may give (metres per unit)
FILE_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_FACES_TEXT = re.compile(r"^\s*(\d+(\s*-\s*\d+)?)(\s*,\s*\d+(\s*-\s*\d+)?)*\s*$")


class SceneError(ValueError):
    """A scene that cannot be built or read: a bad field (the message names it), an unknown object, an object that
    does not fit the table, a prompt that names no object of the scene."""


class SceneCfgError(ConfigError, SceneError):
    """A :class:`Table` or :class:`SceneObject` field that is unknown, of the wrong type or out of range."""


@dataclass
class Table:
    """The table the objects rest on: a box whose top is the plane ``z = height``.

    Attributes:
        height: z of the table top in the world frame [m].
        size: side lengths of the top along x and y [m].
        center: x, y of the top's centre [m].
        thickness: the box's thickness below the top [m] (pictures and the simulator).
    """

    height: float = 0.0
    size: tuple[float, float] = (0.8, 0.6)
    center: tuple[float, float] = (0.0, 0.0)
    thickness: float = 0.03

    error_type = SceneCfgError

    def __post_init__(self) -> None:
        c = Checks(self)
        c.number("height")
        c.vector("size", 2, lo=1e-3)
        c.vector("center", 2)
        c.positive("thickness")

    def to_dict(self) -> dict:
        return {"height": float(self.height), "size": list(self.size), "center": list(self.center),
                "thickness": float(self.thickness)}

    @property
    def bounds_xy(self) -> np.ndarray:
        """(2, 2) ``[[x_min, y_min], [x_max, y_max]]`` of the table top [m]."""
        c, h = np.asarray(self.center, float), 0.5 * np.asarray(self.size, float)
        return np.stack([c - h, c + h])


@dataclass
class SceneObject(ConfigIO):
    """One object of a scene.

    Exactly one mesh source is given: ``builtin`` (a name of :func:`~ifg_warp.objects.list_builtin_objects`),
    ``real`` (a name of the real-mesh set, :mod:`ifg_warp.objects.real_set`) or ``file`` (a mesh file; a relative
    path is read from the scene file's folder).

    Attributes:
        id: the object's name in the scene, unique there (letters, digits, ``_ . -``); prompts may name it.
        builtin, real, file: the mesh source (one of them).
        scale: uniform factor on the mesh (after ``units``) [-]; 1 is the real size of built-in and real objects.
        position: where the object frame's origin (the bottom centre of its bounding box) lies in the world [m].
        quaternion: the object's rotation, w, x, y, z (normalised on construction).
        category: what the object is ("mug", "kettle", ...), the word prompts name it by; default: the built-in or
            real name, or the file's stem.
        units: ``file`` only: unit of the file's coordinates ("m", "cm", "mm", "in").
        up_axis: ``file`` only: the file's axis that points up ("+z", "-y", ...).
        parts: ``file`` only: part labels, part name -> face indices of the loaded mesh as text ranges
            ("0-99,240"); built-in and real objects bring their own labels.
    """

    id: str = ""
    builtin: str | None = None
    real: str | None = None
    file: str | None = None
    scale: float = 1.0
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    category: str | None = None
    units: str = "m"
    up_axis: str = "+z"
    parts: dict[str, str] | None = None

    error_type = SceneCfgError

    def __post_init__(self) -> None:
        c = Checks(self)
        if not isinstance(self.id, str) or not _ID.match(self.id):
            c.fail("id", self.id, "a non-empty name of letters, digits, '_', '.' or '-' (starting with a letter "
                                  "or digit)")
        given = [k for k in ("builtin", "real", "file") if getattr(self, k) is not None]
        if len(given) != 1:
            raise self.error_type(f"SceneObject {self.id!r}: give exactly one mesh source of builtin, real or file, "
                                  f"got {given or 'none'}")
        src = given[0]
        c.text(src)
        if self.builtin is not None and self.builtin not in list_builtin_objects():
            c.fail("builtin", self.builtin, f"one of {list_builtin_objects()}")
        if self.real is not None and self.real not in real_object_names():
            c.fail("real", self.real, f"one of the real-set objects {real_object_names()}")
        c.positive("scale")
        c.vector("position", 3)
        c.vector("quaternion", 4, nonzero=True)
        q = np.asarray(self.quaternion, float)
        c.set("quaternion", tuple(float(x) for x in q / np.linalg.norm(q)))
        if self.category is not None:
            c.text("category")
        if self.units not in FILE_UNITS:
            c.fail("units", self.units, f"one of {list(FILE_UNITS)}")
        if self.up_axis not in UP_AXIS_ROTATIONS:
            c.fail("up_axis", self.up_axis, f"one of {list(UP_AXIS_ROTATIONS)}")
        if src != "file" and (self.units != "m" or self.up_axis != "+z" or self.parts is not None):
            raise self.error_type(f"SceneObject {self.id!r}: units, up_axis and parts apply to file objects only "
                                  f"(this one is {src} {getattr(self, src)!r}, which brings its own)")
        if self.parts is not None:
            if not isinstance(self.parts, dict) or not self.parts:
                c.fail("parts", self.parts, "a mapping of part names to face index text such as '0-99,240'")
            c.set("parts", dict(self.parts))
            for name, faces in list(self.parts.items()):
                if not isinstance(name, str) or not name.strip():
                    c.fail("parts", self.parts, "part names that are non-empty strings")
                if isinstance(faces, (list, tuple)):
                    faces = ",".join(str(int(x)) for x in faces)
                if not isinstance(faces, str) or not _FACES_TEXT.match(faces):
                    c.fail(f"parts.{name}", faces, "face indices as text ranges such as '0-99,240'")
                self.parts[name] = faces.replace(" ", "")

    # ------------------------------------------------------------------ identity
    @property
    def source(self) -> str:
        """"builtin", "real" or "file"."""
        return next(k for k in ("builtin", "real", "file") if getattr(self, k) is not None)

    @property
    def name(self) -> str:
        """The source's name: the built-in or real name, or the file's stem."""
        return Path(self.file).stem if self.source == "file" else str(getattr(self, self.source))

    @property
    def kind(self) -> str:
        """What the object is: ``category`` when given, else :attr:`name`."""
        return self.category or self.name

    def part_faces(self) -> dict[str, np.ndarray]:
        """``parts`` decoded: part name -> face indices (int64, ascending); empty without ``parts``."""
        return {k: decode_faces(v) for k, v in (self.parts or {}).items()}

    # ------------------------------------------------------------------ pose
    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation of the object frame in the world."""
        return quat_wxyz_to_matrix(np.asarray(self.quaternion, float))

    @property
    def pose(self) -> np.ndarray:
        """(4, 4) homogeneous transform object frame -> world [m]."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    def with_pose(self, pose=None, *, position=None, quaternion=None) -> SceneObject:
        """A copy placed at ``pose`` (a 4x4 rigid transform) or at ``position`` / ``quaternion`` (w, x, y, z)."""
        if pose is not None:
            position, quaternion = pose_to_position_quaternion(pose, what=f"SceneObject {self.id!r} pose")
        kw = {}
        if position is not None:
            kw["position"] = tuple(float(x) for x in np.asarray(position, float).reshape(3))
        if quaternion is not None:
            kw["quaternion"] = tuple(float(x) for x in np.asarray(quaternion, float).reshape(4))
        return replace(self, **kw)

    def to_dict(self) -> dict:
        """The fields as plain data, without the ones left at None and the file-only ones at their defaults."""
        d = super().to_dict()
        out = {k: v for k, v in d.items() if v is not None}
        if self.source != "file":
            out.pop("units", None)
            out.pop("up_axis", None)
        return out


def pose_to_position_quaternion(pose, what: str = "pose") -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), quaternion w, x, y, z (4,)) of a 4x4 rigid transform; a :class:`SceneError` naming ``what``
    for anything else (a wrong shape, a last row other than 0 0 0 1, a rotation that is not orthonormal, det -1)."""
    try:
        T = np.asarray(pose, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{what} must be a 4x4 matrix of numbers, got {pose!r}") from None
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise SceneError(f"{what} must be a 4x4 matrix of finite numbers, got shape {T.shape}")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise SceneError(f"{what}: the last row must be 0 0 0 1, got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise SceneError(f"{what}: the upper-left 3x3 block must be a rotation (orthonormal, det +1)")
    return T[:3, 3].copy(), matrix_to_quat_wxyz(R)


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion (w, x, y, z) of a rotation by ``yaw`` [rad] about world +z."""
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


@dataclass
class TableScene:
    """A table and the objects on it.

    Attributes:
        table: the :class:`Table`.
        objects: the :class:`SceneObject` list (ids unique).
        name: the scene's name (pictures, summaries).
        base_dir: folder relative ``file`` paths are read from (the scene file's folder; None: the working
            directory); not written to scene files.
    """

    table: Table = field(default_factory=Table)
    objects: list[SceneObject] = field(default_factory=list)
    name: str = "scene"
    base_dir: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.table, Table):
            raise SceneError(f"TableScene.table must be a Table, got {type(self.table).__name__}")
        self.objects = list(self.objects)
        if not self.objects:
            raise SceneError("a scene needs at least one object (TableScene.objects is empty)")
        for i, o in enumerate(self.objects):
            if not isinstance(o, SceneObject):
                raise SceneError(f"TableScene.objects[{i}] must be a SceneObject, got {type(o).__name__}")
        ids = [o.id for o in self.objects]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise SceneError(f"object ids must be unique in a scene; repeated: {dup}")

    @property
    def ids(self) -> list[str]:
        """The object ids, in order."""
        return [o.id for o in self.objects]

    def index(self, object_id: str) -> int:
        """The position of the object ``object_id`` in :attr:`objects`; a :class:`SceneError` naming the ids."""
        try:
            return self.ids.index(object_id)
        except ValueError:
            raise SceneError(f"the scene has no object {object_id!r}; its objects: {self.ids}") from None

    def object(self, object_id: str) -> SceneObject:
        """The object ``object_id``."""
        return self.objects[self.index(object_id)]

    def file_path(self, obj: SceneObject) -> Path:
        """The mesh file of a file object (a relative path read from :attr:`base_dir`)."""
        p = Path(obj.file).expanduser()
        return p if p.is_absolute() or self.base_dir is None else Path(self.base_dir) / p

    def with_objects(self, objects) -> TableScene:
        """A copy with other objects (same table, name and base folder)."""
        return TableScene(self.table, list(objects), self.name, self.base_dir)
