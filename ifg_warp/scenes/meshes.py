"""The meshes of a scene: each object's :class:`~ifg_warp.objects.ObjectMesh` in its object frame, and the merged
scene mesh in the world frame with the object and the part of every face."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..objects import ObjectMesh, ObjectMeshError, builtin_object, load_object
from ..objects.real_set import RealSetError, real_object_mesh
from .scene import SceneError, SceneObject, TableScene

#: ``SceneMesh.object_index`` of the table's faces
TABLE_INDEX = -1


def object_frame_shift(vertices) -> np.ndarray:
    """The translation (3,) that puts a mesh in the object frame: its bounding box centred on the origin in x and
    y, its bottom on z = 0 [m]."""
    v = np.asarray(vertices, np.float64)
    lo, hi = v.min(0), v.max(0)
    return -np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]])


def load_scene_object(scene: TableScene, obj: SceneObject, device=None) -> ObjectMesh:
    """The mesh of ``obj`` in its object frame (scaled, validated and repaired by
    :func:`~ifg_warp.objects.load_object`), with its part labels: a built-in's or real-set object's own, or the
    ``parts`` of a file object. A :class:`SceneError` names the object when its mesh cannot be read."""
    where = f"scene object {obj.id!r}"
    try:
        if obj.source == "builtin":
            return load_object(builtin_object(obj.builtin, scale=obj.scale), name=obj.id, device=device)
        if obj.source == "real":
            tm = real_object_mesh(obj.real)
            tm.vertices = np.asarray(tm.vertices) * obj.scale  # about the object frame's origin: stays in the frame
            return load_object(tm, name=obj.id, device=device)
        path = scene.file_path(obj)
        if not path.is_file():
            raise SceneError(f"{where}: mesh file not found: {path}")
        raw = load_object(str(path), name=obj.id, scale=obj.scale, units=obj.units, up_axis=obj.up_axis)
    except (ObjectMeshError, RealSetError) as e:
        raise SceneError(f"{where}: {e}") from e
    tm = trimesh.Trimesh(np.asarray(raw.trimesh.vertices) + object_frame_shift(raw.trimesh.vertices),
                         np.asarray(raw.trimesh.faces), process=False)
    labels, names = raw.face_labels, raw.part_names
    if obj.parts:
        F = len(tm.faces)
        labels, names = np.full(F, -1, np.int64), list(obj.parts)
        for i, (name, faces) in enumerate(obj.part_faces().items()):
            if faces.size and faces.max() >= F:
                raise SceneError(f"{where}: parts.{name} holds face {int(faces.max())}, but the loaded mesh has {F} "
                                 "faces (indices count from 0 on the mesh as loaded)")
            labels[faces] = i
    if labels is not None:
        tm.metadata["face_labels"] = np.asarray(labels, np.int64)
        tm.metadata["part_names"] = list(names)
    try:
        return load_object(tm, name=obj.id, device=device)
    except ObjectMeshError as e:
        raise SceneError(f"{where}: {e}") from e


def table_mesh(scene: TableScene) -> trimesh.Trimesh:
    """The table as a box mesh in the world frame (its top at ``table.height``)."""
    t = scene.table
    box = trimesh.creation.box(extents=(t.size[0], t.size[1], t.thickness))
    box.apply_translation((t.center[0], t.center[1], t.height - 0.5 * t.thickness))
    return box


@dataclass
class SceneMesh:
    """All objects of a scene (and the table) as one mesh in the world frame.

    Faces are laid out object after object in scene order, then the table's (when included).

    Attributes:
        trimesh: the merged mesh, world frame [m]; ``metadata["face_labels"]`` / ``["part_names"]`` hold every
            object's parts as ``"<id>/<part>"``.
        object_index: (F,) int32: the index in ``ids`` of each face's object, :data:`TABLE_INDEX` (-1) on the table.
        face_offsets: (n + 1,) int64: object i's faces are ``face_offsets[i]:face_offsets[i + 1]``.
        ids: the object ids, in scene order.
        objects: each object's :class:`~ifg_warp.objects.ObjectMesh` in its object frame (its own faces).
        poses: (n, 4, 4) object frame -> world.
        has_table: whether the table's faces are included.
    """

    trimesh: trimesh.Trimesh
    object_index: np.ndarray
    face_offsets: np.ndarray
    ids: list[str]
    objects: list[ObjectMesh]
    poses: np.ndarray
    has_table: bool

    @property
    def n_faces(self) -> int:
        return int(len(self.trimesh.faces))

    def index(self, object_id: str) -> int:
        if object_id not in self.ids:
            raise SceneError(f"the scene has no object {object_id!r}; its objects: {self.ids}")
        return self.ids.index(object_id)

    def object_faces(self, object_id: str) -> np.ndarray:
        """int64 indices of the merged mesh's faces of the object ``object_id``."""
        i = self.index(object_id)
        return np.arange(self.face_offsets[i], self.face_offsets[i + 1], dtype=np.int64)

    def to_object_faces(self, faces, object_id: str) -> np.ndarray:
        """Merged-mesh face indices of the object ``object_id`` -> indices into its own mesh (``objects[i]``);
        a :class:`SceneError` when a face belongs to another object or the table."""
        f = np.asarray(faces, np.int64).reshape(-1)
        i = self.index(object_id)
        lo, hi = self.face_offsets[i], self.face_offsets[i + 1]
        if f.size and (f.min() < lo or f.max() >= hi):
            raise SceneError(f"faces outside object {object_id!r} (its merged faces are {lo}..{hi - 1})")
        return f - lo

    def to_scene_faces(self, faces, object_id: str) -> np.ndarray:
        """Indices into the object's own mesh -> merged-mesh face indices."""
        return np.asarray(faces, np.int64).reshape(-1) + self.face_offsets[self.index(object_id)]

    def objects_only(self) -> trimesh.Trimesh:
        """The merged mesh without the table (the objects' faces only)."""
        end = int(self.face_offsets[-1])
        return trimesh.Trimesh(self.trimesh.vertices, self.trimesh.faces[:end], process=False)

    def target_mesh(self, object_id: str) -> trimesh.Trimesh:
        """The merged mesh (same vertices and faces) labelled with the parts of ``object_id`` only: its faces carry
        its own part labels, every other face -1 (what a part-label segmenter restricted to the target reads)."""
        i = self.index(object_id)
        obj = self.objects[i]
        labels = np.full(self.n_faces, -1, np.int64)
        names = list(obj.part_names or [])
        if obj.face_labels is not None:
            labels[self.face_offsets[i]:self.face_offsets[i + 1]] = obj.face_labels
        out = trimesh.Trimesh(self.trimesh.vertices, self.trimesh.faces, process=False)
        out.metadata["face_labels"] = labels
        out.metadata["part_names"] = names
        out.metadata["name"] = object_id
        return out


def build_scene_mesh(scene: TableScene, *, table: bool = True, objects: list[ObjectMesh] | None = None,
                     device=None) -> SceneMesh:
    """The :class:`SceneMesh` of ``scene``: every object's mesh (:func:`load_scene_object`, or ``objects`` already
    loaded, one per scene object) moved to its pose, then the table's box when ``table``."""
    if objects is None:
        objects = [load_scene_object(scene, o, device=device) for o in scene.objects]
    if len(objects) != len(scene.objects):
        raise SceneError(f"{len(objects)} object meshes for a scene of {len(scene.objects)} objects")
    verts, faces, index, labels, names = [], [], [], [], []
    off_v = 0
    offsets = [0]
    poses = np.stack([o.pose for o in scene.objects])
    for i, (so, om) in enumerate(zip(scene.objects, objects)):
        v = np.asarray(om.trimesh.vertices, np.float64) @ poses[i, :3, :3].T + poses[i, :3, 3]
        f = np.asarray(om.trimesh.faces, np.int64)
        verts.append(v)
        faces.append(f + off_v)
        index.append(np.full(len(f), i, np.int32))
        lab = np.full(len(f), -1, np.int64)
        if om.face_labels is not None:
            base = len(names)
            names += [f"{so.id}/{p}" for p in (om.part_names or [])]
            lab = np.where(om.face_labels >= 0, om.face_labels + base, -1)
        labels.append(lab)
        off_v += len(v)
        offsets.append(offsets[-1] + len(f))
    if table:
        box = table_mesh(scene)
        verts.append(np.asarray(box.vertices, np.float64))
        faces.append(np.asarray(box.faces, np.int64) + off_v)
        index.append(np.full(len(box.faces), TABLE_INDEX, np.int32))
        labels.append(np.full(len(box.faces), -1, np.int64))
    tm = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    tm.metadata["face_labels"] = np.concatenate(labels)
    tm.metadata["part_names"] = names
    tm.metadata["name"] = scene.name
    return SceneMesh(trimesh=tm, object_index=np.concatenate(index), face_offsets=np.asarray(offsets, np.int64),
                     ids=scene.ids, objects=list(objects), poses=poses, has_table=bool(table))
