"""The offline segmenter for meshes without part labels: a geometric part decomposition, named by shape rules.

:func:`ifg_warp.objects.segment_parts` cuts the mesh into parts at concave creases, thickness jumps and narrow
waists; :func:`~ifg_warp.regions.segmenters.part_rules.name_parts` names each part (handle, neck, cap, lid,
trigger, head, blade, bowl, shaft, body) from its shape and placement; the prompt is then matched to those
names like a labelled mesh's part names (exact, the synonyms table, optionally the MiniLM embedding), so
"grip" finds the handle and "lid" the cap. The matched part's masks are rendered from the face-id buffer,
on the device when possible, exactly as :class:`PartLabelSegmenter` renders a labelled part.
"""

from __future__ import annotations

import numpy as np

from ...objects.segmentation import PartSegmentationCfg, PartSegmentationError, segment_parts
from .base import SegmenterError
from .corruption import MaskCorruption
from .part_labels import PartLabelSegmenter, PartNameMatcher, normalise_words
from .part_rules import name_parts


class GeometricSegmenter(PartLabelSegmenter):
    """Offline segmenter that needs no labels, no network and no weights (see the module docstring).

    Args:
        mesh: ``trimesh.Trimesh`` or ``ObjectMesh``, closed and outward-wound, in its resting pose with ``up`` up.
        cfg: :class:`~ifg_warp.objects.PartSegmentationCfg` of the decomposition.
        up: the object's up direction (the object frame of :func:`~ifg_warp.objects.load_object`: +z).
        synonyms, embedding, min_similarity, corruption: as for :class:`PartLabelSegmenter`.
        device: Warp device of the thickness ray casts.

    Attributes:
        parts: the :class:`~ifg_warp.objects.MeshParts` decomposition; part_of: the name of each of its parts;
        shapes: the descriptors the naming rules read; part_names / face_labels: the distinct names (largest first)
        and each face's index into them, as a labelled mesh carries.
    """

    kind = "geometric"

    def __init__(self, mesh, *, cfg: PartSegmentationCfg | None = None, up=(0.0, 0.0, 1.0),
                 synonyms: dict | None = None, embedding: bool = False, min_similarity: float = 0.5,
                 corruption: MaskCorruption | None = None, device=None):
        tm = getattr(mesh, "trimesh", mesh)
        u = np.asarray(up, dtype=np.float64).reshape(-1)
        if u.shape != (3,) or not np.isfinite(u).all() or np.linalg.norm(u) == 0:
            raise SegmenterError(f"up must be a finite non-zero 3-vector, got {up!r}")
        try:
            self.parts = segment_parts(tm, cfg, device=device)
        except PartSegmentationError as e:
            raise SegmenterError(f"geometric segmenter: {e}") from e
        self.part_of, self.shapes = name_parts(tm, self.parts, u)
        area = {}
        for name, a in zip(self.part_of, self.parts.areas):
            area[name] = area.get(name, 0.0) + float(a)
        self.part_names = sorted(area, key=lambda n: -area[n])
        lut = np.array([self.part_names.index(n) for n in self.part_of], dtype=np.int64)
        self.face_labels = lut[self.parts.face_parts]
        self.n_faces = int(self.face_labels.shape[0])
        self.corruption = corruption
        self._matcher = PartNameMatcher(self.part_names, synonyms, embedding, min_similarity)

    def match(self, label: str) -> tuple[list[int], str]:
        """``(indices into part_names, how)``; a prompt that names none of the parts found raises
        :class:`SegmenterError` naming the prompt and the parts."""
        try:
            return self._matcher.match(label)
        except SegmenterError as e:
            if not isinstance(label, str) or not normalise_words(label):
                raise
            raise SegmenterError(
                f"prompt {label!r} names no part the geometric segmenter found on this mesh; it found: "
                f"{', '.join(self.part_names)} (name one of them or a synonym, pass synonyms={{...}}, or label the "
                "mesh's parts)") from e
