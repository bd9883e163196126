"""``--segmenter`` and its model folders, shared by ``ifg-warp demo`` and the mesh commands: checking the options and
making the segmenter they name. ``cfg`` is any config with ``segmenter``, ``detector_dir`` and ``sam_dir`` fields."""

from __future__ import annotations

from pathlib import Path


def check_segmenter_args(cfg) -> None:
    """``--segmenter`` and its folders: transformers needs both existing folders, the others take none."""
    from ..enums import SegmenterKind

    kind = SegmenterKind.parse(cfg.segmenter, "--segmenter")
    dirs = {"--detector-dir": cfg.detector_dir, "--sam-dir": cfg.sam_dir}
    if kind != SegmenterKind.TRANSFORMERS:
        given = [k for k, v in dirs.items() if v is not None]
        if given:
            raise ValueError(f"{' and '.join(given)} only go with --segmenter transformers (got --segmenter {kind})")
        return
    for flag, d in dirs.items():
        if d is None:
            raise ValueError(f"--segmenter transformers needs {flag}: a local folder of saved weights "
                             "(docs/pipeline.md says which to download)")
        if not Path(d).is_dir():
            raise ValueError(f"{flag} {str(d)!r} is not a folder")


def make_segmenter(cfg, obj, device):
    """The segmenter ``--segmenter`` names for the loaded object (None for auto: the pipeline's default)."""
    from ..enums import SegmenterKind
    from ..regions import GeometricSegmenter, PartLabelSegmenter, TransformersSegmenter

    kind = SegmenterKind.parse(cfg.segmenter, "--segmenter")
    if kind == SegmenterKind.LABELS:
        return PartLabelSegmenter(obj)
    if kind == SegmenterKind.GEOMETRIC:
        return GeometricSegmenter(obj, device=device)
    if kind == SegmenterKind.TRANSFORMERS:
        torch_device = "cuda" if str(device).startswith("cuda") else "cpu"
        return TransformersSegmenter(str(cfg.detector_dir), str(cfg.sam_dir), device=torch_device)
    return None
