"""Benchmarks of every stage, installed with the package: ``ifg-warp bench NAME [options]``.

Each benchmark is a function of one dataclass config (``ifg-warp bench NAME --help`` lists its options) and writes
a JSON file (``--out``) that starts with the benchmark's name, the date, the device (Warp's name and, on CUDA, the
card), the library versions and the config, followed by its rows; the file is rewritten after every row, so a run
stopped early keeps what it measured. ``ifg-warp bench report`` renders ``docs/benchmarks.md`` from the JSON files in
``docs/bench/``. Overrides (``--set``) reach any field of the library configs by dotted path (``energy.w_pen=150``).

==========================  =====================================================================================
``energy``                  energy + gradient: the Warp kernels against the plain-torch reference
``quality``                 grasp quality on every built-in part (penetration, contacts on the region, valid share)
``optimize-throughput``     valid grasps per second at large batches
``regions``                 region proposal (render, segment, vote) per stage, cold and warm
``segment``                 regions without part labels: geometric segmenter vs the true parts (labels hidden)
``sim-throughput``          simulation trials per second (box cage or a built-in object)
``sim-success``             Lift / Pick & Shake success of raw optimiser grasps
``sim-agreement``           simulation settings compared on the same grasps
``scene-build``             one-off scene build and solver construction at many worlds
``profile-optimize``        optimiser wall-clock split and top GPU kernels
``profile-sim-step``        MuJoCo Warp step: eager vs captured per solver effort, top kernels
``real``                    the real-mesh set: labelled part vs whole object, quality and simulated success
``throughput``              dataset units end to end: sim-validated grasps per second, per object and stage
``bps``                     BPS features of depth clouds: the Warp kernel against a k-d tree
``sampler``                 the learned sampler: grasps per sample call, training samples per second
``sampler-eval``            the learned sampler's grasps from held-out views, simulated, against the optimiser's
``clutter``                 random tabletop scenes: Lift of the prompted object, grasps on the part, neighbours moved
``report``                  docs/benchmarks.md from the JSON files
==========================  =====================================================================================
"""

from __future__ import annotations

import importlib
from typing import Annotated, Union

from .common import BenchConfigError, apply_overrides

#: subcommand name -> (module of :mod:`ifg_warp.bench`, its config dataclass); each module's ``run(cfg)`` runs it
BENCHMARKS: dict[str, tuple[str, str]] = {
    "energy": ("energy", "EnergyBench"),
    "quality": ("optimize", "QualityBench"),
    "optimize-throughput": ("optimize", "ThroughputBench"),
    "regions": ("regions", "RegionsBench"),
    "segment": ("segment", "SegmentBench"),
    "sim-throughput": ("sim", "SimThroughputBench"),
    "sim-success": ("sim_success", "SimSuccessBench"),
    "sim-agreement": ("sim_agreement", "SimAgreementBench"),
    "scene-build": ("scene_build", "SceneBuildBench"),
    "profile-optimize": ("profile_optimize", "ProfileOptimizeBench"),
    "profile-sim-step": ("profile_sim_step", "ProfileSimStepBench"),
    "real": ("real", "RealBench"),
    "throughput": ("throughput", "ThroughputBench"),
    "bps": ("bps", "BpsBench"),
    "sampler": ("sampler", "SamplerBench"),
    "sampler-eval": ("sampler_eval", "SamplerEvalBench"),
    "clutter": ("clutter", "ClutterBench"),
    "report": ("report", "ReportCfg"),
}


def config_class(name: str) -> type:
    """The config dataclass of the benchmark ``name`` (a key of :data:`BENCHMARKS`)."""
    if name not in BENCHMARKS:
        raise BenchConfigError(f"unknown benchmark {name!r}; choose one of {list(BENCHMARKS)}")
    module, cls = BENCHMARKS[name]
    return getattr(importlib.import_module(f"{__name__}.{module}"), cls)


def command_type():
    """The ``ifg-warp bench`` subcommands as one tyro type: a union of the configs, each under its name."""
    import tyro

    return Union[tuple(Annotated[config_class(name), tyro.conf.subcommand(name)] for name in BENCHMARKS)]


def run(cfg):
    """Run the benchmark whose config ``cfg`` is; returns what it wrote (the JSON document, or the page's text)."""
    for name, (module, _) in BENCHMARKS.items():
        if type(cfg) is config_class(name):
            return importlib.import_module(f"{__name__}.{module}").run(cfg)
    raise BenchConfigError(f"not a benchmark config: {type(cfg).__name__}; expected one of "
                           f"{[BENCHMARKS[n][1] for n in BENCHMARKS]}")


def main(argv=None):
    """``python -m ifg_warp.bench NAME [options]``: the same subcommands as ``ifg-warp bench``."""
    import tyro

    return run(tyro.cli(command_type(), args=argv))


__all__ = ["BENCHMARKS", "BenchConfigError", "apply_overrides", "command_type", "config_class", "main", "run"]
