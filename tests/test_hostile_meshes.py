"""Every stage on hostile meshes (open, zero-volume, soups, thin or self-intersecting walls, a 82k-face scan,
millimetres, disconnected pieces): each loads with its repairs reported, then grasp synthesis and the simulation
run to finite results within the decomposition's time limit, or the mesh is refused with a named error."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
import trimesh

import hostile_meshes as H
import ifg_warp as ifg
from ifg_warp.enums import Failure
from ifg_warp.objects import DecompositionWarning, ObjectMeshError

MESHES = {  # name: (builder, load_object options, expected sign mode)
    "open_bowl": (H.open_hemisphere, {}, "shell"),
    "sheet": (H.sheet, {}, "shell"),
    "disc": (H.disc, {}, "shell"),
    "open_tube": (H.open_tube, {}, "shell"),
    "stl_soup": (H.triangle_soup, {}, "normal"),
    "noisy_soup": (H.noisy_soup, {}, "normal"),
    "thin_cup": (H.thin_cup, {}, "normal"),
    "self_intersecting": (H.self_intersecting, {}, "winding"),
    "scan_82k": (H.noisy_scan, {}, "normal"),
    "cup_in_mm": (lambda: H.in_millimetres(H.thin_cup()), {"units": "mm"}, "normal"),
    "three_pieces": (H.disconnected_pieces, {}, "normal"),
}
LIMIT = 3.0  # [s] SimCfg.object.decompose_timeout of these runs


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MESHES))
def test_every_stage_gives_finite_results(name, tmp_path, monkeypatch):
    monkeypatch.setenv("IFG_WARP_CACHE", str(tmp_path))  # decompose afresh, into a scratch cache
    make, kw, mode = MESHES[name]
    obj = ifg.load_object(make(), name=name, **kw)
    assert obj.sign_mode == mode
    assert obj.report.issues == [] or obj.report.repairs  # every problem found came with its repair
    res = ifg.optimize(obj, None, n_grasps=2, cfg=ifg.OptimizeCfg(n_iters=8), device="cpu")
    g = res.grasps
    for a in (res.energy, g.wrist_pos, g.wrist_rot, g.grasp_q, g.pregrasp_q, g.squeeze_q, res.contact_points):
        assert np.isfinite(np.asarray(a, np.float64)).all()
    cfg = ifg.SimCfg(object={"decompose_timeout": LIMIT})
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always", DecompositionWarning)
        ev = ifg.evaluate(g.subset([0]), obj, tasks=("lift",), perturbations=0, cfg=cfg, device="cpu")
    assert time.perf_counter() - t0 < LIMIT + 60.0  # the limit, a fallback's seconds and one simulated trial
    for a in (ev.label, ev.pos_change, ev.rot_change, ev.start_penetration):
        assert np.isfinite(np.asarray(a, np.float64)).all()
    reasons = set(np.asarray(ev.reason).ravel())
    assert reasons <= {f.value for f in Failure} and Failure.NAN.value not in reasons
    assert ev.settings["object_pieces"] >= 1 and ev.settings["object_mass"] > 0
    for w in rec:  # a fallback says what happened and what to change
        if issubclass(w.category, DecompositionWarning):
            assert "decompose_timeout" in str(w.message) and "simplify_to" in str(w.message)


@pytest.mark.parametrize("mesh,match", [
    (trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0]], [[0, 1, 2]], process=False), "degenerate|empty"),
    (trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0, np.nan, 0]], [[0, 1, 2]], process=False), "NaN"),
    (H.in_millimetres(H.open_hemisphere()), "millimetres"),
])
def test_unusable_meshes_are_refused_with_a_named_error(mesh, match):
    with pytest.raises(ObjectMeshError, match=match):
        ifg.load_object(mesh)
