"""Useful regions in a scene: the part a prompt names ("the handle of the mug") on the object it names, found by
the region stage (:func:`~ifg_warp.regions.propose_regions`) on the whole scene seen from dome cameras above the
table, so that the neighbours hide what they hide.

1. the prompt is split into the object (matched to an object's id, category or name, with synonyms: "kettle"
   finds the real set's teapot) and the part ("handle");
2. the scene (every object and the table, one merged mesh) is rendered from ``n_views`` dome cameras above the
   table, aimed at the target (or at the objects' centre: ``SceneRegionCfg.aim``);
3. the segmenter gives the target's part in every view: by default a part-label segmenter on the target's labels
   only (a pixel counts when the face it shows is the target's and in the part); any other segmenter's masks are
   intersected with the target's pixels (:class:`TargetSegmenter`);
4. the masks are cleaned, the views filtered by 2-means on the mask sizes, and the masked pixels voted onto the
   faces they show, as for one object. A neighbour in front of the part takes its pixels, so an occluded view
   votes less or not at all; votes land only on the target's faces.

The region comes back as face indices of the target object's own mesh and of the merged scene mesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config_io import Checks, ConfigIO
from ..enums import CameraAim
from ..regions import RegionCfg, RegionError, RegionResult, propose_regions
from ..regions.segmenters import STOP_WORDS, PartLabelSegmenter, check_masks, normalise_words
from ..regions.segmenters.part_labels import singular
from ..rendering import Cameras, dome_cameras
from .meshes import SceneMesh, build_scene_mesh
from .scene import SceneCfgError, SceneError, TableScene

#: object words that mean the same object (all lower case); a prompt's word finds an object named by any of them
OBJECT_SYNONYMS: dict[str, tuple[str, ...]] = {
    "kettle": ("teapot", "tea pot", "tea kettle"),
    "pan": ("frying pan", "frying_pan", "skillet", "saucepan"),
    "mug": ("cup", "coffee mug", "coffee cup"),
    "drill": ("power drill", "power_drill"),
    "spray_bottle": ("spray bottle", "sprayer"),
    "bottle": ("water bottle", "water_bottle", "flask"),
    "hammer": ("mallet",),
    "knife": ("blade knife",),
    "glass": ("wine glass", "wine_glass"),
}


@dataclass
class SceneRegionCfg(ConfigIO):
    """Options of :func:`scene_region`.

    Attributes:
        n_views: dome cameras above the table.
        aim: "target" (default: the dome's cameras look at the target, zoomed until it fills the view) or "scene"
            (they look at the centre of all objects; the target then covers few pixels and few of its faces are
            seen: at 128 px a mug's handle among three objects is recovered with an IoU near 0.06 instead of 0.9).
        regions: the region stage's options (render size, field of view, ``elevation_deg`` of the dome, mask
            cleaning, 2-means filter, scores, selection).
        table: render the table too (it hides the objects' undersides as a real one does, and the RGB views
            show it).
    """

    n_views: int = 24
    aim: CameraAim = CameraAim.TARGET
    regions: RegionCfg = field(default_factory=lambda: RegionCfg(elevation_deg=(25.0, 75.0)))
    table: bool = True

    error_type = SceneCfgError

    def __post_init__(self) -> None:
        c = Checks(self)
        c.integer("n_views", lo=1, hi=1024)
        c.option("aim", CameraAim)
        c.nested("regions", RegionCfg)
        c.flag("table")


@dataclass
class SceneRegionResult:
    """The useful region of one object of a scene.

    Attributes:
        target: the object's id; target_index: its position in the scene.
        label: the part label the segmenter was given; parts: the part names it resolved to (part-label segmenter).
        faces: int64 face indices of the region in the target's own mesh (``scene_mesh.objects[target_index]``).
        scene_faces: the same faces in the merged scene mesh.
        votes: (F_target,) the masked-pixel tally of each of the target's faces.
        votes_elsewhere: masked pixels voted onto faces of other objects or the table (0 by construction).
        target_pixels: (V,) pixels of each view that show the target (any part): occlusion by the neighbours
            lowers them.
        regions: the region stage's result on the merged mesh (masks, mask sizes, kept views, render).
        scene_mesh: the merged mesh the faces index.
        prompt: the prompt as given.
    """

    target: str
    target_index: int
    label: str
    parts: list[str]
    faces: np.ndarray
    scene_faces: np.ndarray
    votes: np.ndarray
    votes_elsewhere: int
    target_pixels: np.ndarray
    regions: RegionResult
    scene_mesh: SceneMesh
    prompt: str


class TargetSegmenter:
    """A segmenter restricted to one object of a scene: the inner segmenter's masks of a part, intersected with
    the pixels that show the target (from the face-id buffer of the scene render).

    Args:
        inner: any :class:`~ifg_warp.regions.Segmenter` (OWLv2 + SAM, ...), run on the scene's views.
        object_index: (F,) object index of every face of the merged mesh (``SceneMesh.object_index``).
        target_index: the target's index.
    """

    def __init__(self, inner, object_index, target_index: int):
        if not callable(inner):
            raise SceneError(f"segmenter must be callable (Segmenter protocol), got {type(inner).__name__}")
        self.inner = inner
        self.inputs = tuple(sorted(set(getattr(inner, "inputs", None) or ("rgb", "depth", "face_ids")) | {"face_ids"}))
        self.kind = f"target({getattr(inner, 'kind', None) or type(inner).__name__})"
        self.part_names = getattr(inner, "part_names", None)
        self._lut = np.concatenate([[False], np.asarray(object_index) == int(target_index)])

    def target_pixels(self, face_ids) -> np.ndarray:
        """(V, H, W) bool: the pixels that show the target."""
        return self._lut[np.asarray(face_ids).astype(np.int64) + 1]

    def __call__(self, rgb, label, *, depth=None, face_ids=None) -> np.ndarray:
        if face_ids is None:
            raise SceneError("TargetSegmenter needs the face-id buffer of the scene views (face_ids=...)")
        fid = np.asarray(face_ids)
        m = check_masks(self.inner(rgb, label, depth=depth, face_ids=face_ids), fid.shape,
                        who=type(self.inner).__name__)
        return m & self.target_pixels(fid)


# ---------------------------------------------------------------------------------------------------------------------
# prompts


def _words(s: str) -> list[str]:
    return normalise_words(s).split()


def _object_phrases(obj) -> set[tuple[str, ...]]:
    """Word tuples that name ``obj``: its id, category and source name, with their synonyms and singulars."""
    base = {normalise_words(obj.id), normalise_words(obj.kind), normalise_words(obj.name)}
    groups = [{normalise_words(k), *(normalise_words(v) for v in vs)} for k, vs in OBJECT_SYNONYMS.items()]
    out = set(base)
    for g in groups:
        if g & base:
            out |= g
    return {tuple(p.split()) for p in out if p}


def _find(words: list[str], phrase: tuple[str, ...]) -> int:
    n = len(phrase)
    for i in range(len(words) - n + 1):
        if tuple(words[i:i + n]) == phrase:
            return i
    return -1


def parse_scene_prompt(scene: TableScene, prompt: str) -> tuple[str, str]:
    """``"the handle of the mug"`` -> ``("mug", "handle")``: the id of the object the prompt names (by id, category
    or name, :data:`OBJECT_SYNONYMS`, plurals too) and the part label that is left.

    The longest matching phrase wins ("mug 2" names the object ``mug_2`` over ``mug``). A :class:`SceneError`
    when the prompt names no object of the scene, names several equally well, or names no part."""
    if not isinstance(prompt, str) or not _words(prompt):
        raise SceneError(f"prompt must name a part of an object of the scene (e.g. 'the handle of the mug'), got "
                         f"{prompt!r}")
    raw = _words(prompt)
    words = [singular(w) for w in raw]
    best, hits = 0, []
    for obj in scene.objects:
        span = None
        for ph in _object_phrases(obj):
            for cand in (raw, words):
                i = _find(cand, ph)
                if i >= 0 and (span is None or len(ph) > span[1]):
                    span = (i, len(ph))
        if span is None:
            continue
        if span[1] > best:
            best, hits = span[1], [(obj, span)]
        elif span[1] == best:
            hits.append((obj, span))
    objects = ", ".join(f"{o.id} ({o.kind})" for o in scene.objects)
    if not hits:
        raise SceneError(f"prompt {prompt!r} names no object of the scene; its objects: {objects}")
    if len(hits) > 1:
        raise SceneError(f"prompt {prompt!r} fits several objects {[o.id for o, _ in hits]}; name one by its id "
                         f"(objects: {objects})")
    obj, (i, n) = hits[0]
    rest = [w for k, w in enumerate(raw) if not (i <= k < i + n) and w not in STOP_WORDS and w != "s"]
    if not rest:
        raise SceneError(f"prompt {prompt!r} names the object {obj.id!r} but no part of it (e.g. 'the handle of "
                         f"the {obj.kind}')")
    return obj.id, " ".join(rest)


# ---------------------------------------------------------------------------------------------------------------------
# the stage


def scene_cameras(scene_mesh: SceneMesh, n_views: int, cfg: RegionCfg | None = None, *, aim: CameraAim | str = "scene",
                  target: str | None = None, margin: float = 1.1) -> Cameras:
    """``n_views`` dome cameras above the table (elevations, image size and field of view from ``cfg``), placed
    as :func:`~ifg_warp.rendering.dome_cameras` places them around the objects' bounding sphere.

    ``aim="scene"``: they look at the sphere's centre, every object in view. ``aim="target"``: the same camera
    positions look at the centre of ``target``'s bounding sphere, zoomed (a smaller field of view, shared by all
    views) until that sphere, times ``margin``, fills the nearest camera's view: more pixels on the target, the
    same neighbours in front of it."""
    from ..rendering import look_at
    from ..rendering.cameras import bounding_sphere

    cfg = cfg or RegionCfg()
    aim = CameraAim.parse(aim, "aim", error=SceneError)
    cams = dome_cameras(scene_mesh.objects_only(), n_views, elevation_deg=cfg.elevation_deg, width=cfg.width,
                        height=cfg.height, fov_deg=cfg.fov_deg)
    if aim == CameraAim.SCENE:
        return cams
    if target is None:
        raise SceneError("aim='target' needs the target's id")
    obj = scene_mesh.objects[scene_mesh.index(target)]
    pose = scene_mesh.poses[scene_mesh.index(target)]
    c_obj, r = bounding_sphere(obj.trimesh)
    c = pose[:3, :3] @ c_obj + pose[:3, 3]
    d = float(np.linalg.norm(cams.positions - c, axis=1).min())
    half = min(np.arcsin(min(margin * r / d, 0.999)), np.deg2rad(cfg.fov_deg) / 2)
    f = 0.5 * min(cfg.width, cfg.height) / np.tan(half)
    return Cameras(cams.positions, look_at(cams.positions, c), f, f, cams.cx, cams.cy, cams.width, cams.height)


def scene_region(scene: TableScene, prompt: str, *, target: str | None = None, segmenter=None,
                 cfg: SceneRegionCfg | None = None, cameras: Cameras | None = None, device=None,
                 scene_mesh: SceneMesh | None = None) -> SceneRegionResult:
    """The useful region of the part ``prompt`` names on the object it names (module docstring).

    Args:
        scene: the :class:`TableScene`.
        prompt: "the handle of the mug", "mug handle", "the kettle's handle"; with ``target`` only the part.
        target: the object's id (then the prompt need not name it).
        segmenter: None: the target's part labels (a part-label segmenter on the target only; the object needs
            labels); else any :class:`~ifg_warp.regions.Segmenter`, restricted to the target
            (:class:`TargetSegmenter`).
        cfg: :class:`SceneRegionCfg`.
        cameras: explicit cameras instead of the dome (``cfg.n_views`` and ``cfg.aim`` are then unused).
        device: Warp device of the renderer.
        scene_mesh: the scene's merged mesh when already built (:func:`build_scene_mesh`, with the table as
            ``cfg.table`` says).
    """
    from ..runtime.args import check_cfg

    cfg = check_cfg(cfg, SceneRegionCfg, error=SceneError)
    if not isinstance(scene, TableScene):
        raise SceneError(f"scene must be a TableScene, got {type(scene).__name__}")
    if target is None:
        target, label = parse_scene_prompt(scene, prompt)
    else:
        scene.index(target)
        label = prompt
        try:
            _, label = parse_scene_prompt(scene.with_objects([scene.object(target)]), prompt)
        except SceneError:
            pass  # the prompt names no object: it is the part label itself
    sm = scene_mesh if scene_mesh is not None else build_scene_mesh(scene, table=cfg.table, device=device)
    if sm.ids != scene.ids:
        raise SceneError(f"scene_mesh holds objects {sm.ids}, the scene {scene.ids}")
    ti = sm.index(target)
    if segmenter is None:
        if sm.objects[ti].face_labels is None:
            raise SceneError(f"object {target!r} has no part labels: pass a segmenter (or give the file object "
                             "'parts')")
        seg = PartLabelSegmenter(sm.target_mesh(target))
        try:
            seg.resolve(label)
        except ValueError as e:
            raise SceneError(f"object {target!r}: {e}") from None
    else:
        seg = TargetSegmenter(segmenter, sm.object_index, ti)
    cams = cameras if cameras is not None else scene_cameras(sm, cfg.n_views, cfg.regions, aim=cfg.aim, target=target)
    mesh = sm.target_mesh(target)
    try:
        res = propose_regions(mesh, label, segmenter=seg, cameras=cams, cfg=cfg.regions, device=device)
    except RegionError as e:
        raise SceneError(f"object {target!r}, part {label!r}: {e}") from e
    lab = res.labels[0]
    own = sm.object_faces(target)
    votes = np.asarray(res.votes[lab])
    scene_faces = np.asarray(res.region_faces[lab], np.int64)
    mask = np.zeros(sm.n_faces, bool)
    mask[own] = True
    lut = np.concatenate([[False], sm.object_index == ti])
    target_px = lut[np.asarray(res.render.face_ids).astype(np.int64) + 1].reshape(cams.n_views, -1).sum(1)
    return SceneRegionResult(target=target, target_index=ti, label=lab, parts=list(res.parts.get(lab, [])),
                             faces=sm.to_object_faces(scene_faces[mask[scene_faces]], target),
                             scene_faces=scene_faces, votes=votes[own], votes_elsewhere=int(votes[~mask].sum()),
                             target_pixels=target_px.astype(np.int64), regions=res, scene_mesh=sm, prompt=prompt)
