"""The mesh commands of ``ifg-warp`` on the user's meshes, each a config dataclass and a Python function:

* ``ifg-warp regions MESH --prompt handle``: :class:`RegionsCommand`, :func:`run_regions`;
* ``ifg-warp optimize MESH --prompt handle --n-grasps 1024 --device cuda:0``: :class:`OptimizeCommand`,
  :func:`run_optimize`;
* ``ifg-warp evaluate GRASPS MESH``: :class:`EvaluateCommand`, :func:`run_evaluate`;
* ``ifg-warp generate MESH --prompt handle``: :class:`GenerateCommand`, :func:`run_generate`;
* ``ifg-warp dataset CONFIG``: :class:`DatasetCommand`, :func:`run_dataset` (the engine: :mod:`ifg_warp.dataset`);
* ``ifg-warp scene-generate`` / ``ifg-warp scene-regions SCENE --prompt "the handle of the mug"``:
  :class:`SceneGenerateCommand` / :class:`SceneRegionsCommand`, :func:`run_scene_generate` /
  :func:`run_scene_regions` (tabletop scenes: :mod:`ifg_warp.scenes`);
* ``ifg-warp train DATASET`` / ``ifg-warp sample CHECKPOINT --mesh MESH``: :class:`TrainCommand` /
  :class:`SampleCommand`, :func:`run_train` / :func:`run_sample` (the learned sampler: :mod:`ifg_warp.sampler`).

:func:`parse_command` reads a command line (``--config FILE`` first, then the other options over it) and
:func:`run_command` runs a config (``--print-config`` prints it instead); :data:`COMMANDS` maps the names to the
config classes (``ifg_warp.cli`` adds them to its subcommands).
"""

from .base import MESH_SUFFIXES, UNITS, UP_AXES, CommandCfg, load_mesh, mesh_fingerprint, resolved
from .evaluate import EvaluateCommand, SimOptions, run_evaluate
from .generate import GenerateCommand, run_generate
from .optimize import OptimizeCommand, run_optimize
from .regions import RegionsCommand, read_region, run_regions
from .dataset import DatasetCommand, run_dataset
from .learn import SampleCommand, TrainCommand, run_sample, run_train
from .scenes import SceneGenerateCommand, SceneRegionsCommand, run_scene_generate, run_scene_regions
from .dispatch import COMMANDS, OWN_RUNNERS, parse_command, run_command

__all__ = [
    "MESH_SUFFIXES", "UNITS", "UP_AXES", "CommandCfg", "load_mesh", "mesh_fingerprint", "resolved",
    "EvaluateCommand", "SimOptions", "run_evaluate", "GenerateCommand", "run_generate", "OptimizeCommand",
    "run_optimize", "RegionsCommand", "read_region", "run_regions", "DatasetCommand", "run_dataset", "SampleCommand", "TrainCommand", "run_sample", "run_train",
    "SceneGenerateCommand", "SceneRegionsCommand", "run_scene_generate", "run_scene_regions", "COMMANDS",
    "OWN_RUNNERS", "parse_command", "run_command",
]
