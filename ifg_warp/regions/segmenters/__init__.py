"""Segmenters of the useful-region stage: part segmentation of rendered views behind one protocol.

A *segmenter* is any callable with the :class:`Segmenter` signature::

    segmenter(rgb: (V, H, W, 3) uint8, label: str, *, depth=None, face_ids=None) -> (V, H, W) bool

Two optional attributes let :func:`~ifg_warp.regions.propose_regions` stay on the device:

* ``inputs``: the render outputs the segmenter reads, a subset of ``("rgb", "depth", "face_ids")``
  (absent: all of them); the others are not rendered and are passed as ``None``;
* ``device_masks(face_ids: wp.array3d(int32), label, *, threads=None) -> wp.array3d(uint8) | None``:
  the same masks (0/1, on the device of ``face_ids``) computed without leaving the device, or ``None``
  when this configuration cannot (then ``__call__`` is used).

Implementations here:

* :class:`PartLabelSegmenter` (offline default): for meshes with part labels
  (``mesh.metadata["face_labels"]`` / ``["part_names"]``, as the built-in objects carry) it matches the
  label to a part name (exact -> synonyms table -> optional MiniLM embedding matcher) and renders that
  part's mask from the face-id buffer; optional realistic corruption (:class:`MaskCorruption`) to
  exercise the view filter.
* :class:`GeometricSegmenter` (offline default for meshes *without* labels): a geometric part decomposition
  (concave creases, thickness jumps from the shape diameter function, narrow waists) whose parts are named by
  rules over their shape and placement (:mod:`~ifg_warp.regions.segmenters.part_rules`), then matched to the
  label like a labelled mesh's part names.
* :class:`TransformersSegmenter`: open-vocabulary detection (OWLv2) + SAM box-prompted masks through
  the ``transformers`` library, loaded from local directories only (never downloads).

"""

from .base import Segmenter, SegmenterError, check_masks, check_rgb
from .corruption import MaskCorruption, corrupt_masks
from .owl_sam import TransformersSegmenter
from .part_labels import (PART_SYNONYMS, STOP_WORDS, PartLabelSegmenter, PartNameMatcher, has_part_labels,
                          normalise_words, read_part_labels)
from .part_rules import PART_VOCABULARY, PartShape, name_parts
from .geometric import GeometricSegmenter

__all__ = ["Segmenter", "SegmenterError", "check_masks", "check_rgb", "MaskCorruption", "corrupt_masks",
           "TransformersSegmenter", "PART_SYNONYMS", "STOP_WORDS", "PartLabelSegmenter", "PartNameMatcher",
           "has_part_labels", "normalise_words", "read_part_labels", "PART_VOCABULARY", "PartShape", "name_parts",
           "GeometricSegmenter"]
