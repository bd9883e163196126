"""A torch ``Dataset`` over the finished shards of a dataset folder, read lazily: :class:`GraspDataset`.

Each process (the main one and every ``DataLoader`` worker) opens the HDF5 files itself, on first use, so the
dataset is safe with ``num_workers > 0`` (fork or spawn): no file handle is shared between processes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from .manifest import Manifest, ManifestError

#: per-grasp datasets a sample holds (``eval/label`` as ``label`` when the shards were simulated)
SAMPLE_FIELDS = ("wrist_pos", "wrist_rot", "grasp_q", "pregrasp_q", "squeeze_q", "energy", "valid")


class GraspDataset(torch.utils.data.Dataset):
    """The grasps of every finished unit of a dataset folder, in manifest order; item ``i`` is a dict of tensors
    (``wrist_pos`` (3,) [m], ``wrist_rot`` (3, 3), ``grasp_q`` / ``pregrasp_q`` / ``squeeze_q`` (J,) [rad],
    ``energy`` (), ``valid`` (), ``label`` (T,) smooth labels when simulated) with ``unit_id``, ``object_id``,
    ``prompt``, ``scale`` and ``index`` (the grasp's row in its shard).

    Args:
        folder: the dataset folder (``cfg.out``).
        fields: per-grasp datasets to load (default :data:`SAMPLE_FIELDS`; add e.g. ``"energy_terms/fc"``).
    """

    def __init__(self, folder, fields=SAMPLE_FIELDS):
        man = Manifest.load(folder)
        if man is None:
            raise ManifestError(f"{folder} holds no dataset manifest")
        self.folder = Path(folder)
        self.fields = tuple(fields)
        self.units = [(u, r) for u, r in man.units.items() if r["state"] == "done" and r.get("n_grasps", 0) > 0]
        counts = np.array([int(r["n_grasps"]) for _, r in self.units], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(counts)])
        self._files: dict[int, object] = {}
        self._pid = None

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def file(self, k: int):
        """The open h5py file of unit ``k`` in this process (reopened after a fork)."""
        import h5py

        if self._pid != os.getpid():
            self._files, self._pid = {}, os.getpid()
        if k not in self._files:
            self._files[k] = h5py.File(self.folder / self.units[k][1]["shard"], "r")
        return self._files[k]

    def __getitem__(self, i: int) -> dict:
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"grasp {i} of a dataset of {len(self)}")
        k = int(np.searchsorted(self.offsets, i, side="right") - 1)
        row = i - int(self.offsets[k])
        f = self.file(k)
        uid, rec = self.units[k]
        out = {name: torch.as_tensor(np.asarray(f[name][row])) for name in self.fields}
        if "eval/label" in f:
            out["label"] = torch.as_tensor(np.asarray(f["eval/label"][row]))
        unit = rec["unit"]
        out.update(unit_id=uid, object_id=unit["mesh"]["object_id"], prompt=unit["prompt"],
                   scale=float(unit["scale"]), index=row)
        return out

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_files"], state["_pid"] = {}, None  # open files stay in their process
        return state
