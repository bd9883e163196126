"""The dataset engine: objects x prompts x scales x seeds -> regions -> grasps -> simulation -> filter -> one HDF5
shard per unit of work, with a manifest of the units and their state (docs/dataset.md).

* :class:`DatasetCfg`: the settings (a YAML file for ``ifg-warp dataset CONFIG``);
* :func:`plan_units` / :class:`Unit`: the units of work and their stable ids;
* :func:`compute_unit`: one unit, (config, unit) -> :class:`Shard`, a pure function;
* :func:`build_dataset` / :func:`dataset_status`: the driver (resumable, crash-safe) and its progress report;
  :class:`RayCfg`: where the ``ray`` backend runs the units (a local Ray instance or a cluster);
* :func:`read_shard` / :data:`FIELDS`: the shard format; :class:`Manifest`: the manifest;
* ``ifg_warp.dataset.torch_dataset.GraspDataset``: a lazy torch ``Dataset`` over the shards (imports torch).
"""

from .config import DatasetCfg, DatasetCfgError, DatasetError, settings_digest
from .manifest import DONE, FAILED, PENDING, Manifest, ManifestError
from .ray_backend import RayBackendError, RayCfg
from .run import build_dataset, dataset_status
from .shards import ATTRS, FIELDS, SHARD_FORMAT, Shard, ShardError, read_shard, shard_path, write_shard
from .units import MeshSource, Unit, plan_units
from .work import UnitError, compute_unit

__all__ = [
    "DatasetCfg", "DatasetCfgError", "DatasetError", "settings_digest", "DONE", "FAILED", "PENDING", "Manifest",
    "ManifestError", "RayBackendError", "RayCfg", "build_dataset", "dataset_status", "ATTRS", "FIELDS",
    "SHARD_FORMAT", "Shard", "ShardError", "read_shard", "shard_path", "write_shard", "MeshSource", "Unit",
    "plan_units", "UnitError", "compute_unit",
]
