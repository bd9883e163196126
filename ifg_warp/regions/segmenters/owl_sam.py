"""Open-vocabulary detection (OWLv2) + SAM box-prompted masks through ``transformers``, from local model folders
only (never downloads)."""

from __future__ import annotations

import numpy as np
import os

from .base import SegmenterError, check_rgb


def import_transformers():
    """Import ``transformers`` safely next to this repository's top-level ``kernels/`` folder.

    ``transformers`` imports the Hugging Face package ``kernels`` at import time when it is installed;
    run from the repository root (``python -m pytest`` puts the cwd on ``sys.path``) that name would
    resolve to *our* ``kernels/`` (installed as ``ifg_warp.kernels``). So the real ``kernels`` package
    (when installed) is imported first with such path entries hidden, and stays in ``sys.modules``
    for transformers' lazy imports.
    """
    import importlib
    import sys

    mod = sys.modules.get("kernels")
    if "transformers" in sys.modules and (mod is None or "ifg_warp" not in (getattr(mod, "__doc__", "") or "")):
        return sys.modules["transformers"]
    saved = list(sys.path)
    try:
        keep = []
        for p in sys.path:
            init = os.path.join(p or os.getcwd(), "kernels", "__init__.py")
            try:
                with open(init, encoding="utf-8") as f:
                    ours = "ifg_warp" in f.read(200)
            except OSError:
                ours = False
            if not ours:
                keep.append(p)
        sys.path[:] = keep
        mod = sys.modules.get("kernels")
        if mod is not None and "ifg_warp" in (getattr(mod, "__doc__", "") or ""):
            del sys.modules["kernels"]
        try:
            importlib.import_module("kernels")  # the Hugging Face package, if installed
        except ImportError:
            pass
        return importlib.import_module("transformers")
    finally:
        sys.path[:] = saved


class TransformersSegmenter:
    """Open-vocabulary detection (OWLv2) + SAM masks with the ``transformers`` library, local weights only.

    Per view: OWLv2 scores boxes for the text query ``"a photo of a {label}"`` (``query_template``);
    the best box above ``box_threshold`` (or the ``max_boxes`` best) prompts SAM; the SAM masks (best
    IoU-prediction of the 3 multimask outputs) are OR-ed into the view's mask. A view with no box above
    the threshold gets an empty mask (the 2-means filter then drops it).

    Args:
        detector_dir: local directory with an ``Owlv2ForObjectDetection`` + ``Owlv2Processor`` (``save_pretrained``).
        sam_dir: local directory with a ``SamModel`` + ``SamProcessor``.
        device: torch device string ("cpu", "cuda", "cuda:0").
        box_threshold: minimum OWLv2 box score.
        max_boxes: boxes per view passed to SAM.
        query_template: text query built from the label.
        mask_threshold: SAM logit threshold (0 = the model's decision boundary).
    """

    #: render outputs read: the views and (to clip masks to the object) the face-id buffer
    inputs = ("rgb", "face_ids")
    #: the name of this segmenter in :attr:`RegionResult.segmenter` and the command line
    kind = "transformers"

    def __init__(self, detector_dir: str, sam_dir: str, *, device: str = "cpu", box_threshold: float = 0.1,
                 max_boxes: int = 1, query_template: str = "a photo of a {label}", mask_threshold: float = 0.0):
        for name, d in (("detector_dir", detector_dir), ("sam_dir", sam_dir)):
            if not d or not os.path.isdir(d):
                raise SegmenterError(f"{name} must be an existing local directory with saved weights, got {d!r}")
        try:
            import torch

            tr = import_transformers()
            Owlv2ForObjectDetection, Owlv2Processor = tr.Owlv2ForObjectDetection, tr.Owlv2Processor
            SamModel, SamProcessor = tr.SamModel, tr.SamProcessor
        except ImportError as e:  # pragma: no cover
            raise SegmenterError("TransformersSegmenter needs torch and transformers installed") from e
        self._torch = torch
        self.device = device
        kw = dict(local_files_only=True)
        try:
            self.det_processor = Owlv2Processor.from_pretrained(detector_dir, **kw)
            self.detector = Owlv2ForObjectDetection.from_pretrained(detector_dir, **kw).to(device).eval()
            self.sam_processor = SamProcessor.from_pretrained(sam_dir, **kw)
            self.sam = SamModel.from_pretrained(sam_dir, **kw).to(device).eval()
        except (OSError, ValueError) as e:
            raise SegmenterError(f"could not load local weights ({detector_dir!r}, {sam_dir!r}): {e}") from e
        if not 0.0 <= box_threshold <= 1.0:
            raise SegmenterError(f"box_threshold must lie in [0, 1], got {box_threshold}")
        if max_boxes < 1:
            raise SegmenterError(f"max_boxes must be >= 1, got {max_boxes}")
        self.box_threshold = float(box_threshold)
        self.max_boxes = int(max_boxes)
        self.query_template = query_template
        self.mask_threshold = float(mask_threshold)

    def detect(self, image: np.ndarray, label: str) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (N, 4) as (x0, y0, x1, y1) pixels and scores (N,) for one (H, W, 3) uint8 image, best first."""
        torch = self._torch
        H, W = image.shape[:2]
        text = [[self.query_template.format(label=label)]]
        inputs = self.det_processor(text=text, images=[image], return_tensors="pt").to(self.device)
        with torch.no_grad():
            out = self.detector(**inputs)
        # OWLv2 pads images to a square: boxes are relative to the padded square of side max(H, W)
        side = max(H, W)
        res = self.det_processor.image_processor.post_process_object_detection(
            outputs=out, threshold=0.0, target_sizes=[(side, side)]
        )[0]
        scores = res["scores"].detach().float().cpu().numpy()
        boxes = res["boxes"].detach().float().cpu().numpy().reshape(-1, 4)
        order = np.argsort(-scores)
        boxes, scores = boxes[order], scores[order]
        boxes[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0, W - 1)
        boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0, H - 1)
        return boxes, scores

    def segment_boxes(self, image: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """(H, W) bool: union of SAM masks prompted by ``boxes`` (N, 4) on one image."""
        torch = self._torch
        H, W = image.shape[:2]
        if len(boxes) == 0:
            return np.zeros((H, W), dtype=bool)
        inputs = self.sam_processor(images=[image], input_boxes=[[list(map(float, b)) for b in boxes]],
                                    return_tensors="pt").to(self.device)
        with torch.no_grad():
            out = self.sam(**inputs, multimask_output=True)
        masks = self.sam_processor.image_processor.post_process_masks(
            out.pred_masks.cpu(), inputs["original_sizes"].cpu(), inputs["reshaped_input_sizes"].cpu(),
            mask_threshold=self.mask_threshold, binarize=True,
        )[0]  # (N, 3, H, W) bool
        iou = out.iou_scores[0].detach().float().cpu().numpy()  # (N, 3)
        best = np.argmax(iou, axis=1)
        m = masks.numpy()[np.arange(len(boxes)), best]
        return np.asarray(m, dtype=bool).any(axis=0).reshape(H, W)

    def __call__(self, rgb, label, *, depth=None, face_ids=None) -> np.ndarray:
        a = check_rgb(rgb)
        if not isinstance(label, str) or not label.strip():
            raise SegmenterError(f"label must be a non-empty string, got {label!r}")
        V, H, W = a.shape[:3]
        out = np.zeros((V, H, W), dtype=bool)
        for v in range(V):
            boxes, scores = self.detect(a[v], label)
            keep = scores >= self.box_threshold
            boxes = boxes[keep][: self.max_boxes]
            out[v] = self.segment_boxes(a[v], boxes)
        if face_ids is not None:  # nothing outside the object can belong to one of its parts
            out &= np.asarray(face_ids) >= 0
        return out


