"""Files that hold one pickled Python dict of arrays (``np.save`` of a dict), the layout DexGraspBench and Get a
Grip both use: an atomic writer and a reader whose every failure is a :class:`~ifg_warp.hand.GraspFileError`."""

from __future__ import annotations

import os

import numpy as np

from ..hand import GraspFileError


def save_npy_dict(path, data: dict) -> None:
    """Write ``data`` as ``np.save`` of a dict (a *pickled* .npy) to ``path``, atomically (temporary file +
    rename)."""
    path = os.fspath(path)
    tmp = f"{path}.tmp.npy"
    np.save(tmp, dict(data), allow_pickle=True)
    os.replace(tmp, path)


def load_npy_dict(path, fmt: str, expected: str = "") -> dict:
    """The dict in the .npy file ``path`` of the format named ``fmt`` (for messages). It is a pickle: load only
    files you trust.

    A file that cannot be read (missing, truncated, not a .npy, not a dict) raises
    :class:`~ifg_warp.hand.GraspFileError` naming the file; ``expected`` lists what such a dict holds."""
    if not isinstance(path, (str, os.PathLike)):
        raise GraspFileError(f"{fmt} path must be a str or os.PathLike, got {type(path).__name__}")
    if not os.path.isfile(path):
        raise GraspFileError(f"{fmt} file {path} does not exist" if not os.path.exists(path)
                             else f"{fmt} file {path} is not a regular file")
    try:
        obj = np.load(path, allow_pickle=True)
    except Exception as e:  # unpickling a damaged file raises many types
        raise GraspFileError(f"{fmt} file {path} cannot be read (damaged, truncated or not a .npy): "
                             f"{type(e).__name__}: {e}") from e
    if not isinstance(obj, np.ndarray) or obj.dtype != object or obj.shape != ():
        if isinstance(obj, np.lib.npyio.NpzFile):
            obj.close()
        what = f" with {expected}" if expected else ""
        raise GraspFileError(f"{fmt} file {path} is not a {fmt} dict (.npy of a Python dict{what})")
    d = obj.item()
    if not isinstance(d, dict):
        raise GraspFileError(f"{fmt} file {path} does not hold a dict, got {type(d).__name__}")
    return d
