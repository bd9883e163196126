"""Command line: ``ifg-warp demo`` (the main job on a built-in object), the commands on the user's meshes
(``ifg-warp regions | optimize | evaluate | generate``, :mod:`ifg_warp.commands`, docs/cli.md), the dataset engine
(``ifg-warp dataset CONFIG``, :mod:`ifg_warp.dataset`, docs/dataset.md), the viewer (``ifg-warp view PATH``,
:mod:`ifg_warp.viewer`, docs/viewer.md), the learned sampler (``ifg-warp train DATASET``, ``ifg-warp sample
CHECKPOINT``, :mod:`ifg_warp.sampler`, docs/sampler.md) and ``ifg-warp bench NAME`` (the benchmarks of
:mod:`ifg_warp.bench`; ``ifg-warp bench --help`` lists them).

The demo runs every pipeline stage on a built-in object (CPU by default) and writes ``grasps.npz``
(GraspSet, no pickle), ``grasps.png`` (a shaded picture of the best four grasps with their energies and
simulation verdicts), ``evaluation.npz`` (the simulation's EvalResult of the
best grasps) and ``summary.json``, and prints the summary.

A mistake in the input (an unknown object or device, a number out of range, an unwritable ``--out``, a file that
cannot be read) ends the command with exit status 1 and one line on stderr, ``ifg-warp: error: ...``; argument
syntax errors exit with status 2 (tyro). ``--debug`` (demo and the mesh commands) or ``IFG_WARP_DEBUG=1`` shows the
traceback instead.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from .commands.base import check_out
from .commands.segmenter_args import check_segmenter_args, make_segmenter


@dataclass
class Demo:
    """Generate functional grasps on a built-in object and write grasps + a picture + a summary."""

    object: str = "hammer"
    """built-in object name (see ``ifg_warp.list_builtin_objects()``)"""
    prompt: str = "handle"
    """task prompt / part label for the useful region"""
    segmenter: Literal["auto", "labels", "geometric", "transformers"] = "auto"
    """who finds the part: auto (the part labels when the mesh has them, else geometric), labels (the mesh's part
    labels), geometric (a part decomposition named by shape rules, ignores labels), transformers (OWLv2 + SAM from
    --detector-dir and --sam-dir)"""
    detector_dir: Path | None = None
    """--segmenter transformers: local folder of the OWLv2 detector (see docs/pipeline.md)"""
    sam_dir: Path | None = None
    """--segmenter transformers: local folder of SAM (see docs/pipeline.md)"""
    n_grasps: int = 16
    """grasps to optimise"""
    iters: int = 300
    """optimisation steps"""
    device: str = "cpu"
    """Warp device: cpu or cuda:0"""
    out: Path = Path("outputs/demo")
    """output folder"""
    seed: int = 0
    sim: bool = True
    """evaluate the grasps in Newton (Lift, then Pick & Shake in the same run)"""
    sim_trials: int = 8
    """grasps evaluated in simulation (the best: valid first, then by energy)"""
    debug: bool = False
    """on an error, show the full traceback instead of one line"""


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def check_demo(cfg: Demo) -> None:
    """Every demo option checked before any work (``ValueError`` naming the option); creates ``--out``."""
    from .objects import list_builtin_objects
    from .regions.propose import check_prompt
    from .runtime import resolve_device
    from .runtime.args import check_int, check_seed

    if cfg.object not in list_builtin_objects():
        raise ValueError(f"--object {cfg.object!r} is not a built-in object; choose one of {list_builtin_objects()}")
    try:
        check_prompt(cfg.prompt)
    except ValueError as e:
        raise ValueError(f"--prompt: {e}") from e
    check_segmenter_args(cfg)
    check_int(cfg.n_grasps, "--n-grasps", minimum=1)
    check_int(cfg.iters, "--iters", minimum=0)
    check_int(cfg.sim_trials, "--sim-trials", minimum=1)
    check_seed(cfg.seed, "--seed")
    try:
        resolve_device(cfg.device)
    except ValueError as e:
        raise ValueError(f"--device: {e}") from e
    check_out(cfg)


def run_demo(cfg: Demo) -> dict:
    from .objects import builtin_object, load_object
    from .pipeline import generate
    from .runtime import resolve_device
    from .synthesis import OptimizeCfg

    check_demo(cfg)
    out = Path(cfg.out)
    dev = resolve_device(cfg.device)
    t0 = time.perf_counter()
    obj = load_object(builtin_object(cfg.object), name=cfg.object)
    print(f"[1-2/3] useful region for '{cfg.prompt}' on {cfg.object} ({len(obj.trimesh.faces)} faces), then "
          f"{cfg.n_grasps} grasps x {cfg.iters} steps on {dev} ...", flush=True)
    gen = generate(obj, cfg.prompt, n_grasps=cfg.n_grasps, optimize_cfg=OptimizeCfg(n_iters=cfg.iters, progress=True),
                   segmenter=make_segmenter(cfg, obj, dev), device=dev, seed=cfg.seed)
    res = gen.result
    truth = obj.face_mask(gen.label) if obj.part_names and gen.label in obj.part_names else None
    stages = {"region": {"label": gen.label, "segmenter": gen.regions.segmenter, "parts": gen.regions.parts[gen.label],
                         "faces": int(len(gen.region_faces)),
                         "kept_views": int(len(gen.regions.kept_views[gen.label])), "views": int(len(gen.regions.mask_sizes[gen.label])),
                         "seconds": float(sum(gen.regions.timings.values())) if isinstance(gen.regions.timings, dict) else None}}
    if truth is not None:
        sel = np.zeros(len(truth), bool)
        sel[gen.region_faces] = True
        a = obj.trimesh.area_faces
        stages["region"]["area_iou_vs_true_part"] = float(a[sel & truth].sum() / a[sel | truth].sum())
    stages["optimize"] = res.summary()
    res.grasps.to_npz(out / "grasps.npz")
    ev, order = None, np.lexsort((res.energy, ~res.valid))
    if cfg.sim:
        from .sim import evaluate

        k = min(cfg.sim_trials, len(res.grasps))
        print(f"[3/3] Newton simulation check (Lift, Pick & Shake) of the best {k} grasps ...", flush=True)
        ev = evaluate(res.grasps.subset(order[:k]), obj, tasks=("lift", "pick_shake"), perturbations=0, device=dev)
        ev.to_npz(out / "evaluation.npz")
        stages["simulate"] = {"n_evaluated": int(k), "grasp_indices": order[:k].tolist(),
                              "protocol": ev.settings["protocol"]["order"], "backend": ev.settings["backend"]["name"],
                              "trials_per_s": float(ev.settings.get("trials_per_s", 0.0))}
        for ti, task in enumerate(ev.tasks):
            r, c = np.unique(np.asarray(ev.reason[:, ti]).astype(str), return_counts=True)
            stages["simulate"][task] = {"success_rate": float(np.mean(ev.labels(task))),
                                        "outcomes": dict(zip(r.tolist(), map(int, c)))}
    else:
        stages["simulate"] = {"status": "skipped (--no-sim)"}
    gen.save_picture(out / "grasps.png", evaluation=ev, evaluated=None if ev is None else order[: len(ev.label)],
                     device=dev)
    summary = {"object": cfg.object, "prompt": cfg.prompt, "segmenter": gen.regions.segmenter, "device": str(dev), "stages": stages,
               "outputs": {"grasps": str(out / "grasps.npz"), "picture": str(out / "grasps.png"),
                           "summary": str(out / "summary.json"),
                           **({"evaluation": str(out / "evaluation.npz")} if cfg.sim else {})},
               "seconds_total": time.perf_counter() - t0}
    _atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    print(json.dumps(summary, indent=2, default=float))
    return summary


def main(argv=None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``) and run the command; the exit status (see the module docstring)."""
    import tyro

    from . import bench
    from .commands import COMMANDS, parse_command
    from .viewer.command import ViewCommand

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("IFG_WARP_DEBUG", "0") not in ("", "0")
    try:
        if argv and argv[0] in COMMANDS:  # a mesh command: its --config is read before the other options
            cmd = parse_command(argv)
        else:
            cmd = tyro.extras.subcommand_cli_from_dict({"demo": Demo, **COMMANDS, "view": ViewCommand,
                                                        "bench": bench.command_type()},
                                                       args=argv, prog="ifg-warp")
        debug = debug or getattr(cmd, "debug", False)
        return run_command(cmd)
    except KeyboardInterrupt:
        if debug:
            raise
        print("ifg-warp: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError) as e:  # the library's refusals (ValueError family) and unreadable/unwritable files
        if debug:
            raise
        print(f"ifg-warp: error: {error_line(e)}", file=sys.stderr)
        return 1


def error_line(e: BaseException) -> str:
    """An exception as one line (its message with whitespace runs collapsed; its type when it has none)."""
    msg = " ".join(str(e).split())
    return msg or type(e).__name__


def run_command(cmd) -> int:
    """Run a parsed command (the demo, a mesh command of :mod:`ifg_warp.commands`, the viewer or a benchmark); exit
    status 0."""
    from . import commands
    from .viewer.command import ViewCommand, run_view

    if isinstance(cmd, Demo):
        run_demo(cmd)
    elif isinstance(cmd, ViewCommand):
        run_view(cmd)
    elif isinstance(cmd, (commands.CommandCfg, *commands.OWN_RUNNERS)):
        commands.run_command(cmd)
    else:  # one of the benchmark configs of ``ifg-warp bench NAME``
        from . import bench

        bench.run(cmd)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
