"""The dataset's manifest, ``manifest.json``: every unit of work and its state, rewritten atomically (temporary
file, fsync, rename) by the driver alone, each time after the shard it describes is in place.

::

    {"format": "ifg_warp dataset manifest 1", "settings_digest": "...",
     "units": {"<unit_id>": {"state": "done" | "failed" | "pending", "shard": "shards/<unit_id>.h5",
                             "n_grasps": N, "n_optimised": ..., "n_valid": ..., "n_simulated": ...,
                             "error": "<stage>: <type>: <message>" (failed), "attempts": k,
                             "unit": {...the Unit: object_id, source, file_sha256, mesh options, prompt, scale, seed}}}}
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from .faults import write_step
from .shards import fsync_dir

#: the ``format`` entry of a manifest
MANIFEST_FORMAT = "ifg_warp dataset manifest 1"
#: unit states
DONE, FAILED, PENDING = "done", "failed", "pending"


class ManifestError(ValueError):
    """A manifest that cannot be read, or one of another dataset's settings."""


class Manifest:
    """The manifest of a dataset folder (``folder/manifest.json``) in memory; :meth:`save` writes it atomically.

    Attributes:
        folder: the dataset folder.
        settings_digest: :func:`~ifg_warp.dataset.config.settings_digest` of the config that made the shards.
        units: unit id -> record (see the module docstring), in plan order.
    """

    def __init__(self, folder, settings_digest: str, units: dict | None = None):
        self.folder = Path(folder)
        self.settings_digest = settings_digest
        self.units = dict(units or {})

    @property
    def path(self) -> Path:
        return self.folder / "manifest.json"

    @classmethod
    def load(cls, folder) -> "Manifest | None":
        """The manifest of ``folder``; None when there is none yet."""
        path = Path(folder) / "manifest.json"
        if not path.exists():
            return None
        try:
            doc = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ManifestError(f"manifest {path} cannot be read ({e})") from e
        if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT or not isinstance(doc.get("units"), dict):
            raise ManifestError(f"{path} is not a dataset manifest ({MANIFEST_FORMAT!r})")
        return cls(folder, doc.get("settings_digest", ""), doc["units"])

    def save(self) -> None:
        """Write ``manifest.json`` atomically (``manifest.json.tmp``, fsync, rename, fsync of the folder)."""
        tmp = self.path.with_name("manifest.json.tmp")
        doc = {"format": MANIFEST_FORMAT, "settings_digest": self.settings_digest, "units": self.units}
        try:
            with open(tmp, "w") as f:
                json.dump(doc, f, indent=1)
                f.write("\n")
                f.flush()
                os.fsync(f.fileno())
            write_step("manifest-written")
            os.replace(tmp, self.path)
        except BaseException:
            if tmp.exists():
                tmp.unlink()
            raise
        fsync_dir(self.folder)
        write_step("manifest-renamed")

    def states(self, unit_ids=None) -> dict[str, int]:
        """Units per state (of ``unit_ids`` when given)."""
        ids = self.units if unit_ids is None else unit_ids
        out = {DONE: 0, FAILED: 0, PENDING: 0}
        for u in ids:
            out[self.units[u]["state"]] += 1
        return out

    def done(self) -> list[str]:
        """Ids of the finished units, in manifest order."""
        return [u for u, r in self.units.items() if r["state"] == DONE]
