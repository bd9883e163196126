"""PNG export of rendered views (RGB, depth, face ids, masks) with OpenCV."""

from __future__ import annotations

import numpy as np
import os

from .raycast import RenderResult


def write_png(path, img: np.ndarray) -> str:
    """Write ``img`` (uint8 (H, W, 3) RGB, or (H, W) uint8 / uint16 grey) to the PNG ``path`` atomically (a
    temporary file next to it, then ``os.replace``); returns the path."""
    import cv2

    path = os.fspath(path)
    img = np.asarray(img)
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3) or img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"write_png takes uint8 (H, W, 3) RGB or (H, W) uint8/uint16 images, got {img.dtype} "
                         f"{img.shape}")
    tmp = path + ".tmp.png"
    if img.ndim == 3:
        img = img[..., ::-1]  # RGB -> BGR for OpenCV
    try:
        if not cv2.imwrite(tmp, np.ascontiguousarray(img), [cv2.IMWRITE_PNG_COMPRESSION, 6]):
            raise OSError(f"could not write {path}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def face_id_colors(face_ids: np.ndarray) -> np.ndarray:
    """A stable pseudo-colour (uint8 RGB) per face id for viewing the face-id buffer; background black."""
    f = face_ids.astype(np.int64)
    h = (f + 1) * np.int64(2654435761) % np.int64(2**32)
    rgb = np.stack([(h >> 0) & 255, (h >> 8) & 255, (h >> 16) & 255], axis=-1).astype(np.uint8)
    rgb[f < 0] = 0
    return rgb


def save_pngs(result: RenderResult, out_dir: str, *, masks: np.ndarray | None = None, prefix: str = "view") -> list[str]:
    """Write per view ``{prefix}_{v:03d}_rgb.png``, ``_depth.png`` (uint16 millimetres, 0 = background),
    ``_faces.png`` (pseudo-colour face ids) and, with ``masks`` (V, H, W) bool, ``_mask.png`` (RGB with the
    mask tinted red). Writes are atomic. Returns the paths written."""
    os.makedirs(out_dir, exist_ok=True)
    paths: list[str] = []
    if masks is not None:
        masks = np.asarray(masks, dtype=bool)
        if masks.shape != result.face_ids.shape:
            raise ValueError(f"masks shape {masks.shape} != images {result.face_ids.shape}")
    fid_rgb = face_id_colors(result.face_ids)
    for v in range(result.n_views):
        base = os.path.join(out_dir, f"{prefix}_{v:03d}")
        write_png(base + "_rgb.png", result.rgb[v])
        d = np.clip(np.round(result.depth[v] * 1000.0), 0, 65535).astype(np.uint16)
        write_png(base + "_depth.png", d)
        write_png(base + "_faces.png", fid_rgb[v])
        paths += [base + "_rgb.png", base + "_depth.png", base + "_faces.png"]
        if masks is not None:
            tint = result.rgb[v].astype(np.float32)
            m = masks[v]
            tint[m] = 0.5 * tint[m] + 0.5 * np.array([255.0, 0.0, 0.0])
            write_png(base + "_mask.png", tint.astype(np.uint8))
            paths.append(base + "_mask.png")
    return paths
