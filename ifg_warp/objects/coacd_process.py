"""One CoACD run in a process of its own, so that the caller can stop it after a time limit and survives a crash of
CoACD (:func:`ifg_warp.objects.convex_decomposition` starts it; a script, so that the child imports only numpy and
coacd, not this package).

Usage: ``python coacd_process.py IN.npz OUT.npz``. IN holds ``vertices`` (V, 3) float64 [m], ``faces`` (F, 3)
int64 and the CoACD settings ``threshold``, ``max_convex_hull``, ``seed``; OUT (written atomically) holds the parts
as ``vertices``, ``faces`` (concatenated, face indices local to each part), ``vertex_counts``, ``face_counts``.
"""

from __future__ import annotations

import os
import sys

import numpy as np


def run(vertices: np.ndarray, faces: np.ndarray, threshold: float, max_convex_hull: int, seed: int):
    """CoACD's convex parts of a mesh: a list of (vertices (n, 3) float64, faces (m, 3) int64)."""
    import coacd

    if hasattr(coacd, "set_log_level"):
        coacd.set_log_level("error")
    cm = coacd.Mesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
    out = coacd.run_coacd(cm, threshold=float(threshold), max_convex_hull=int(max_convex_hull), seed=int(seed))
    return [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)) for v, f in out]


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print("usage: coacd_process.py IN.npz OUT.npz", file=sys.stderr)
        return 2
    with np.load(argv[1], allow_pickle=False) as z:
        parts = run(z["vertices"], z["faces"], float(z["threshold"]), int(z["max_convex_hull"]), int(z["seed"]))
    verts = [v.reshape(-1, 3) for v, _ in parts]
    faces = [f.reshape(-1, 3) for _, f in parts]
    tmp = argv[2] + ".tmp"
    with open(tmp, "wb") as fh:
        np.savez(fh, vertices=np.concatenate(verts) if verts else np.zeros((0, 3)),
                 faces=np.concatenate(faces) if faces else np.zeros((0, 3), dtype=np.int64),
                 vertex_counts=np.array([len(v) for v in verts], dtype=np.int64),
                 face_counts=np.array([len(f) for f in faces], dtype=np.int64))
    os.replace(tmp, argv[2])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
