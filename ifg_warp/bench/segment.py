"""Regions without part labels: the geometric segmenter's region against the true part.

Every built-in object's functional parts (:data:`GEOMETRIC_PARTS`) with the object's labels **hidden** (its
``face_labels`` / ``part_names`` stripped before loading): ``propose_regions(mesh, part)`` picks the geometric
segmenter (the default for an unlabelled mesh), which decomposes the mesh, names the parts and renders the
prompt's part through the usual view filter and vote; the row's ``area_iou`` compares the selected faces with
the true part's faces (area-weighted intersection over union). ``part_area_iou`` compares the faces of the part
the prompt matched (the decomposition and naming alone, before any view): the difference between the two is what
the views and the vote lose. Also per row: the names of the parts found and the seconds (decomposition, naming and
the region proposal together)::

    ifg-warp bench segment --out docs/bench/segment_cpu.json

``--soften N`` measures the same on softened copies (each subdivided to edges of at most ``soften_edge`` and
smoothed by N Taubin rounds, so that no crease stays sharp: closer to a scanned mesh than the CSG originals); their
50k-120k faces need finer views for the vote (``--res 512``)::

    ifg-warp bench segment --soften 10 --res 512 --out docs/bench/segment_soft10_cpu.json

``--real`` measures the same on the real-mesh set (:mod:`ifg_warp.objects.real_set`): every labelled functional
part of every object whose package is installed (the others are skipped and named under ``skipped``), the prompt
being the part's label (``handles`` for the scissors, ``barrel`` for the flashlight)::

    ifg-warp bench segment --real --out docs/bench/segment_real_cpu.json
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from .common import BenchConfigError, Recorder, check_positive

#: built-in object -> its functional parts measured (the screwdriver's shaft and the bodies are left out)
GEOMETRIC_PARTS: dict[str, tuple[str, ...]] = {
    "mug": ("handle",), "bottle": ("neck", "cap"), "hammer": ("handle", "head"), "spoon": ("handle", "bowl"),
    "pan": ("handle",), "spray_bottle": ("neck", "trigger"), "drill": ("grip", "trigger"),
    "screwdriver": ("handle",), "knife": ("handle", "blade"),
}


@dataclasses.dataclass
class SegmentBench:
    """Area IoU of the geometric segmenter's region with the true part, labels hidden, on every built-in object."""

    device: str = "cpu"
    """Warp device (cpu, cuda:0)"""
    views: int = 32
    """camera views per region"""
    res: int = 128
    """image width and height [px]"""
    objects: tuple[str, ...] = ()
    """objects (none given: every built-in object, or with --real every real-set object with labelled parts)"""
    real: bool = False
    """the real-mesh set's labelled parts instead of the built-in objects"""
    soften: int = 0
    """Taubin smoothing rounds applied to a subdivided copy of each object (0 = the objects as built)"""
    soften_edge: float = 0.004
    """longest edge of that subdivided copy [m]"""
    out: Path = Path("outputs/bench/segment.json")
    """JSON output [path]"""


def unlabelled(mesh):
    """A copy of the trimesh ``mesh`` without part labels (``face_labels`` / ``part_names`` dropped)."""
    out = mesh.copy()
    for key in ("face_labels", "part_names"):
        out.metadata.pop(key, None)
    return out


def softened(mesh, labels, rounds: int, max_edge: float):
    """(copy of ``mesh`` subdivided to edges <= ``max_edge`` [m] and Taubin-smoothed ``rounds`` times, its labels)."""
    import trimesh

    v, f, idx = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=max_edge, return_index=True)
    out = trimesh.Trimesh(v, f, process=False)
    trimesh.smoothing.filter_taubin(out, iterations=int(rounds))
    return out, labels[idx]


def area_iou(areas, selected, truth) -> float:
    """Area-weighted intersection over union of two (F,) bool face masks."""
    union = float(areas[selected | truth].sum())
    return float(areas[selected & truth].sum()) / union if union > 0 else 0.0


def builtin_cases(objects, cfg: SegmentBench) -> list:
    """(name, loader) per built-in object; the loader gives (mesh, {part: (F,) bool truth})."""
    import numpy as np

    from ifg_warp.objects import builtin_object

    names = tuple(objects) or tuple(GEOMETRIC_PARTS)
    bad = [o for o in names if o not in GEOMETRIC_PARTS]
    if bad:
        raise BenchConfigError(f"--objects: unknown {bad}; choose from {list(GEOMETRIC_PARTS)}")

    def loader(name):
        def load():
            tm = builtin_object(name)
            labels, part_names = np.asarray(tm.metadata["face_labels"]), list(tm.metadata["part_names"])
            if cfg.soften:
                tm, labels = softened(tm, labels, cfg.soften, cfg.soften_edge)
            return tm, {p: labels == part_names.index(p) for p in GEOMETRIC_PARTS[name]}
        return load

    return [(n, loader(n)) for n in names]


def real_cases(objects) -> tuple[list, list[str]]:
    """((name, loader) per real-set object with labelled parts whose package is installed, names skipped for a
    missing package); the loader gives (the mesh as shipped, {part: (F,) bool truth after load_object})."""
    from ifg_warp.objects import load_object
    from ifg_warp.objects.real_set import package_available, real_object_mesh, real_set

    rs = real_set()
    labelled = [n for n, o in rs.items() if o.parts]
    names = tuple(objects) or tuple(labelled)
    bad = [o for o in names if o not in labelled]
    if bad:
        raise BenchConfigError(f"--objects: unknown or unlabelled {bad}; choose from {labelled}")

    def loader(name):
        def load():
            tm = real_object_mesh(name, labels=True)
            obj = load_object(tm.copy(), name=name)
            return tm, {p: obj.face_mask(p) for p in rs[name].parts}
        return load

    return [(n, loader(n)) for n in names if package_available(rs[n].package)], \
        [n for n in names if not package_available(rs[n].package)]


def measure(obj, name: str, part: str, truth, areas, cfg: SegmentBench, rcfg, dev) -> dict:
    """One row: the geometric segmenter's part and region for the prompt ``part`` against the true faces."""
    import numpy as np

    from ifg_warp.regions import RegionError, SegmenterError, propose_regions
    from ifg_warp.regions.propose import default_segmenter, segmenter_kind

    t0 = time.perf_counter()
    seg = default_segmenter(obj, dev)  # what propose_regions picks for an unlabelled mesh
    try:
        part_faces = seg.face_mask(part)
    except SegmenterError:
        part_faces = np.zeros_like(truth)
    try:
        res = propose_regions(obj, part, segmenter=seg, n_views=cfg.views, cfg=rcfg, device=dev)
        sel = res.face_mask(part)
        found, used, error = res.parts[part], res.segmenter, None
    except RegionError as e:
        sel, found, used, error = np.zeros_like(truth), [], segmenter_kind(seg), str(e)
    row = {"object": name, "part": part, "area_iou": area_iou(areas, sel, truth),
           "part_area_iou": area_iou(areas, part_faces, truth), "matched": found, "segmenter": used,
           "parts_found": list(seg.part_names), "faces": int(len(areas)), "seconds": time.perf_counter() - t0}
    if error:
        row["error"] = error
    return row


def run(cfg: SegmentBench) -> dict:
    """Run the benchmark; writes ``cfg.out`` after every row and returns the JSON document."""
    import numpy as np

    from ifg_warp.objects import load_object
    from ifg_warp.regions import RegionCfg
    from ifg_warp.runtime import resolve_device

    check_positive(views=cfg.views, res=cfg.res)
    if cfg.soften < 0 or not cfg.soften_edge > 0:
        raise BenchConfigError("--soften must be >= 0 and --soften-edge > 0")
    if cfg.real and cfg.soften:
        raise BenchConfigError("--soften goes with the built-in objects, not --real")
    cases, skipped = real_cases(cfg.objects) if cfg.real else (builtin_cases(cfg.objects, cfg), [])
    dev = resolve_device(cfg.device)
    rcfg = RegionCfg(width=cfg.res, height=cfg.res)
    rec = Recorder("segment", cfg, dev, views=cfg.views, width=cfg.res, height=cfg.res, soften=cfg.soften,
                   real=cfg.real, skipped=skipped)
    rec.config("regions", rcfg)
    for name, load in cases:
        tm, truths = load()
        obj = load_object(unlabelled(tm), name=name)
        areas = np.asarray(obj.trimesh.area_faces)
        for part, truth in truths.items():
            if len(truth) != len(areas):
                raise BenchConfigError(f"{name}: the unlabelled load has {len(areas)} faces, its labels {len(truth)}")
            rec.add(measure(obj, name, part, truth, areas, cfg, rcfg, dev))
            print(rec.rows[-1], flush=True)
    ious = [r["area_iou"] for r in rec.rows]
    if not ious:
        raise BenchConfigError(f"no object to measure (skipped for a missing package: {skipped})")
    out = rec.write(median_area_iou=float(np.median(ious)), mean_area_iou=float(np.mean(ious)),
                    median_part_area_iou=float(np.median([r["part_area_iou"] for r in rec.rows])),
                    parts_at_least_0_9=int(sum(i >= 0.9 for i in ious)), n_parts=len(ious))
    print({"median_area_iou": out["median_area_iou"], "mean_area_iou": out["mean_area_iou"],
           "parts_at_least_0_9": f"{out['parts_at_least_0_9']}/{out['n_parts']}"})
    return out
