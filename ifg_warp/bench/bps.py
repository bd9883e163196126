"""BPS features of depth clouds: the Warp kernel against SciPy's k-d tree (the usual CPU route), per batch size::

    ifg-warp bench bps --batch 1 16 --out docs/bench/bps_cpu.json
    ifg-warp bench bps --device cuda:0 --batch 1 64 1024

The clouds are single-view depth observations of the built-in objects at the observation defaults (noise on,
subsampled to 3,000 points), cycled to fill a batch; the basis is the default 4,096 points in a 0.3 m ball. Each
row: the batch, the seconds per batch of the kernel (best of ``repeats``, after a warm-up; host-to-device copies
and the copy back included), clouds per second, the same for the k-d tree (``scipy.spatial.cKDTree`` built per
cloud, one query of all basis points) and the largest difference between the two [m].
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .common import Recorder, check_positive


@dataclasses.dataclass
class BpsBench:
    """BPS encoding throughput: the Warp kernel against a k-d tree."""

    device: str = "cpu"
    """Warp device (cpu, cuda:0)"""
    batch: tuple[int, ...] = (1, 16)
    """clouds per encode call (one row each)"""
    n_points: int = 4096
    """basis points"""
    repeats: int = 3
    """timed repeats per row (the best is reported)"""
    kdtree: bool = True
    """also time scipy's cKDTree on the same clouds (CPU)"""
    out: Path = Path("outputs/bench/bps.json")
    """JSON output [path]"""


def _clouds(n: int, device) -> list:
    import numpy as np

    from ifg_warp.objects import builtin_object, list_builtin_objects
    from ifg_warp.sampler import centre_cloud, observe

    names = list_builtin_objects()
    base = [observe(builtin_object(nm), seed=i, device=device).points for i, nm in enumerate(names)]
    base = [centre_cloud(b)[0].astype(np.float32) for b in base]
    return [base[i % len(base)] for i in range(n)]


def run(cfg: BpsBench) -> dict:
    """Run the benchmark; writes ``cfg.out`` after every row and returns the JSON document."""
    import time

    import numpy as np

    from ifg_warp.runtime import resolve_device
    from ifg_warp.sampler import Bps, BpsCfg

    check_positive(batch=cfg.batch, n_points=cfg.n_points, repeats=cfg.repeats)
    dev = resolve_device(cfg.device)
    bps = Bps(BpsCfg(n_points=cfg.n_points))
    rec = Recorder("bps", cfg, dev)
    rec.config("bps", bps.cfg)
    clouds_all = _clouds(max(cfg.batch), dev)
    for b in cfg.batch:
        clouds = clouds_all[:b]
        bps.encode(clouds, device=dev)  # warm-up: JIT and the basis' device copy
        best = float("inf")
        for _ in range(cfg.repeats):
            t0 = time.perf_counter()
            res = bps.encode(clouds, device=dev)
            best = min(best, time.perf_counter() - t0)
        row = {"batch": b, "points_per_cloud": float(np.mean([len(c) for c in clouds])), "basis_points": bps.n_points,
               "seconds": best, "clouds_per_s": b / best}
        if cfg.kdtree:
            from scipy.spatial import cKDTree

            kb = float("inf")
            for _ in range(cfg.repeats):
                t0 = time.perf_counter()
                ref = np.stack([cKDTree(c).query(bps.basis.astype(np.float64))[0] for c in clouds])
                kb = min(kb, time.perf_counter() - t0)
            row.update(kdtree_seconds=kb, kdtree_clouds_per_s=b / kb, speedup_vs_kdtree=kb / best,
                       max_abs_diff_m=float(np.abs(ref - res.dist).max()))
        rec.add(row)
    return rec.write()


def bps_command(d: dict, name: str) -> str:
    """The ``bench bps`` command that reruns the file ``name``, from the options it recorded."""
    c = d["config"]["benchmark"]
    return ("ifg-warp bench bps" + ("" if c["device"] == "cpu" else f" --device {c['device']}")
            + " --batch " + " ".join(str(b) for b in c["batch"]) + f" --out docs/bench/{name}")
