"""The mesh commands by name: reading a command line into a config (``--config`` first) and running a config."""

from __future__ import annotations

from pathlib import Path

from .base import CommandCfg, resolved
from .dataset import DatasetCommand, run_dataset
from .evaluate import EvaluateCommand, run_evaluate
from .generate import GenerateCommand, run_generate
from .learn import SampleCommand, TrainCommand, run_sample, run_train
from .optimize import OptimizeCommand, run_optimize
from .regions import RegionsCommand, run_regions
from .scene_grasps import SceneGraspsCommand, run_scene_grasps
from .scenes import SceneGenerateCommand, SceneRegionsCommand, run_scene_generate, run_scene_regions

#: ``ifg-warp NAME`` -> config class of the mesh command
COMMANDS = {"regions": RegionsCommand, "optimize": OptimizeCommand, "evaluate": EvaluateCommand,
            "generate": GenerateCommand, "dataset": DatasetCommand, "train": TrainCommand, "sample": SampleCommand,
            "scene-generate": SceneGenerateCommand, "scene-regions": SceneRegionsCommand,
            "scene-grasps": SceneGraspsCommand}
RUNNERS = {RegionsCommand: run_regions, OptimizeCommand: run_optimize, EvaluateCommand: run_evaluate,
           GenerateCommand: run_generate, DatasetCommand: run_dataset}
#: commands with their own settings file and runner (not mesh commands: ``--config`` is read by the runner)
OWN_RUNNERS = {DatasetCommand: run_dataset, TrainCommand: run_train, SampleCommand: run_sample,
               SceneGenerateCommand: run_scene_generate, SceneRegionsCommand: run_scene_regions,
               SceneGraspsCommand: run_scene_grasps}


def config_file(args: list[str]) -> str | None:
    """The value of ``--config`` in ``args`` (``--config FILE`` or ``--config=FILE``), None without one."""
    for i, a in enumerate(args):
        if a == "--config" and i + 1 < len(args):
            return args[i + 1]
        if a.startswith("--config="):
            return a.split("=", 1)[1]
    return None


def parse_command(argv: list[str]) -> CommandCfg:
    """The config of the command line ``argv`` (``[NAME, options...]``, NAME a key of :data:`COMMANDS`): the
    settings of ``--config FILE`` when given, the other options over them."""
    import tyro

    name, args = argv[0], list(argv[1:])
    cls = COMMANDS[name]
    path = config_file(args)
    if path is not None and not Path(path).is_file():
        raise ValueError(f"--config {path!r}: no such file")
    kw = {} if path is None or cls in OWN_RUNNERS else {"default": cls.from_yaml(Path(path))}
    return tyro.cli(cls, args=args, prog=f"ifg-warp {name}", **kw)


def run_command(cfg):
    """Run the command of ``cfg`` and return its summary; with ``print_config`` print its settings (YAML) instead and
    return that text."""
    if type(cfg) in OWN_RUNNERS:
        return OWN_RUNNERS[type(cfg)](cfg)
    if cfg.print_config:
        text = resolved(cfg).to_yaml()
        print(text, end="")
        return text
    for cls in type(cfg).__mro__:
        if cls in RUNNERS:
            return RUNNERS[cls](cfg)
    raise ValueError(f"not a mesh command config: {type(cfg).__name__}")
