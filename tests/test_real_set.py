"""The real-mesh set: every entry loads from its installed package, its labels regenerate from their rule, sizes and
masses are those of the real objects; a missing package is named with its install command; the benchmark runs."""

import importlib.util
import json

import numpy as np
import pytest
import trimesh

from ifg_warp.bench import BenchConfigError
from ifg_warp.cli import main
from ifg_warp.objects import load_object
from ifg_warp.objects import real_set as rs
from ifg_warp.objects.real_set import (RealSetError, decode_faces, encode_faces, load_real_object, package_available,
                                       raw_mesh, read_msh, real_object, real_object_mesh, real_set, rule_faces)

SET = real_set()
SIZE_TOL = 0.01  # the mesh's measured size against the recorded size_m (scale, up axis and file unchanged)
PUBLISHED_TOL = 0.05  # the recorded size against the real object's published size
installed = pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.skipif(not package_available(o.package),
                                                      reason=f"needs {o.package}: {o.install}"))
             for n, o in SET.items()])


# ---------------------------------------------------------------------------------------------------------------------
# the set as a whole


def test_the_set_covers_handles_grips_necks_caps_lids_and_plain_objects():
    kinds = [o.kind for o in SET.values()]
    assert len(SET) >= 15
    for k in ("handle", "grip", "neck", "cap", "none"):
        assert k in kinds, k
    assert any("lid" in o.parts for o in SET.values())
    assert 2 <= kinds.count("none") <= 5
    for o in SET.values():
        assert (o.kind == "none") == (not o.parts), o.name
        assert o.licence and o.source and o.package in rs.INSTALL, o.name
        assert o.mass_kg is None or (0.01 < o.mass_kg < 5.0 and o.mass_source), o.name


def test_faces_text_round_trips():
    assert encode_faces([7, 0, 1, 2, 9, 10, 2]) == "0-2,7,9-10"
    assert decode_faces("0-2,7,9-10").tolist() == [0, 1, 2, 7, 9, 10]
    assert encode_faces([]) == "" and decode_faces("").tolist() == []
    f = np.random.default_rng(0).choice(5000, 700, replace=False)
    assert np.array_equal(decode_faces(encode_faces(f)), np.sort(f))


def test_rules_select_the_faces_their_conditions_describe():
    m = trimesh.creation.box(extents=(0.2, 0.1, 0.1))
    m = trimesh.Trimesh(m.vertices, m.faces).subdivide().subdivide()  # 192 faces
    c = m.triangles_center
    assert np.array_equal(rule_faces(m, [{"x>": 0.05}]), np.flatnonzero(c[:, 0] > 0.05))
    assert np.array_equal(rule_faces(m, [{"z<": 0.0}, {"y>": 0.0}]), np.flatnonzero((c[:, 2] < 0) & (c[:, 1] > 0)))
    r = np.hypot(c[:, 0] - 0.1, c[:, 1])
    assert np.array_equal(rule_faces(m, [{"r<": [0.1, 0.0, 0.04]}]), np.flatnonzero(r < 0.04))
    lo, hi = np.array([-0.2, -0.2, 0.02]), np.array([0.0, 0.2, 0.2])
    inside = np.all((c > lo) & (c < hi), axis=1)
    assert np.array_equal(rule_faces(m, [{"box": [lo.tolist(), hi.tolist()]}]), np.flatnonzero(inside))
    # two separate boxes: the largest component by area is the bigger box's faces only
    big, small = trimesh.creation.box(extents=(0.1,) * 3), trimesh.creation.box(extents=(0.05,) * 3)
    small.apply_translation([0.3, 0, 0])
    two = trimesh.util.concatenate([big, small])
    two = trimesh.Trimesh(two.vertices, two.faces, process=False)
    assert rule_faces(two, [{"largest_component": True}]).tolist() == list(range(12))
    assert rule_faces(two, [{"x>": 0.2}, {"largest_component": True}]).tolist() == list(range(12, 24))
    with pytest.raises(RealSetError, match="unknown rule condition 'w>'"):
        rule_faces(m, [{"w>": 0}])


def test_up_axes_are_rotated_onto_z():
    for up, R in rs.UP_ROTATIONS.items():
        axis = np.zeros(3)
        axis["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
        assert np.allclose(R @ axis, [0, 0, 1]) and np.isclose(np.linalg.det(R), 1.0), up
    v = rs.object_frame([[0, 0, 0], [1, 2, 3]], 0.01, "+y")  # y up: height 0.02, centred in x and y
    assert np.allclose(v.min(0), [-0.005, -0.015, 0]) and np.allclose(v.max(0), [0.005, 0.015, 0.02])


def test_msh_reader(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    nv, nf = len(box.vertices), len(box.faces)
    p = tmp_path / "box.msh"
    p.write_bytes(np.array([nv, nv, 0, nf], np.int32).tobytes() + box.vertices.astype(np.float32).tobytes()
                  + box.vertex_normals.astype(np.float32).tobytes() + box.faces.astype(np.int32).tobytes())
    m = read_msh(p)
    assert np.allclose(m.vertices, box.vertices, atol=1e-7) and np.array_equal(m.faces, box.faces)
    p.write_bytes(p.read_bytes()[:-4])
    with pytest.raises(RealSetError, match="not a MuJoCo .msh file"):
        read_msh(p)


def test_a_missing_package_is_named_with_its_install_command(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n in ("myosuite", "pybullet_data") else real(n, *a))
    with pytest.raises(RealSetError, match=r'pip install "ifg-warp\[real\]"'):
        real_object_mesh("mug_pybullet")
    with pytest.raises(RealSetError, match=r"--no-deps myosuite==2\.12\.2"):
        load_real_object("mug")
    from ifg_warp.bench.real import check_objects

    with pytest.raises(BenchConfigError, match=r"ifg-warp\[real\].*--objects"):
        check_objects(["mug_mujoco", "mug_pybullet"], package_available)
    assert check_objects(["mug_mujoco"], package_available) == ["mug_mujoco"]
    with pytest.raises(RealSetError, match="unknown real object 'jug'"):
        real_object("jug")


# ---------------------------------------------------------------------------------------------------------------------
# every entry


@installed
def test_entry_labels_regenerate_from_their_rules(name):
    o = SET[name]
    m = raw_mesh(o)
    assert len(m.faces) == o.n_faces
    for part, p in o.parts.items():
        assert len(p.faces) and p.faces.min() >= 0 and p.faces.max() < o.n_faces, part
        assert np.array_equal(rule_faces(m, p.rule), p.faces), f"{name}/{part}: the rule no longer gives the stored faces"
    if len(o.parts) > 1:  # parts do not overlap
        allf = np.concatenate([p.faces for p in o.parts.values()])
        assert len(np.unique(allf)) == len(allf)


@installed
def test_entry_loads_with_its_parts_at_real_size(name):
    o = SET[name]
    obj = load_real_object(name)
    assert np.allclose(obj.extents, o.size_m, rtol=SIZE_TOL), (obj.extents, o.size_m)
    assert abs(obj.bounds[0, 2]) < 1e-9 and np.allclose(obj.bounds[0, :2], -obj.bounds[1, :2])  # resting on z = 0
    if o.published_size_m:
        assert np.allclose(np.sort(obj.extents), np.sort(o.published_size_m), rtol=PUBLISHED_TOL)
    if o.mass_kg:  # the published mass over the mesh's volume: a plausible density (a wrong scale is 1000x off)
        assert 50.0 < o.mass_kg / abs(obj.trimesh.volume) < 3000.0
    assert (obj.part_names or []) == list(o.parts)
    cavity = any("cavity's lining" in r for r in obj.report.repairs)  # the teapot: the lining goes, labels with it
    for part, p in o.parts.items():
        n = int(obj.face_mask(part).sum())  # repairs drop / add a few faces and carry the labels
        if cavity:  # a part keeps its outer surface, not the lining behind it
            assert 0.5 * len(p.faces) <= n <= len(p.faces) + 3, (part, n, len(p.faces))
        else:
            assert abs(n - len(p.faces)) <= max(3, 0.01 * len(p.faces)), (part, n, len(p.faces))


# ---------------------------------------------------------------------------------------------------------------------
# the benchmark


def test_bench_real_runs_on_one_object(tmp_path):
    out = tmp_path / "real.json"
    assert main(["bench", "real", "--objects", "mug_mujoco", "--batch", "4", "--simulate", "1", "--set", "n_iters=2",
                 "refine_iters=0", "--sim-set", "object.decompose=never", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["benchmark"] == "real_quality" and d["objects"] == ["mug_mujoco"] and d["device"] == "cpu"
    (r,) = d["rows"]
    assert (r["object"], r["part"], r["batch"], r["regions"]) == ("mug_mujoco", "handle", 4, "labels")
    assert r["mesh"]["faces_shipped"] == SET["mug_mujoco"].n_faces and r["part_faces"] > 0
    for run in (r["part_run"], r["whole_run"]):
        assert 0.0 <= run["valid_fraction"] <= 1.0 and run["seconds"] > 0
        assert set(run["invalid"]) == {"penetration", "contact_distance", "force_closure", "self_penetration",
                                       "joint_limits"}
        assert run["sim"]["grasps"] == 1 and run["sim"]["lift"] in (0.0, 1.0)
    assert set(d["mean"]) == {"part_run", "whole_run"}


def test_bench_real_proposed_regions_come_from_the_unlabelled_mesh(tmp_path):
    """``--regions proposed`` asks propose_regions on the mesh without its labels: the geometric segmenter (the
    default for an unlabelled mesh) gives a region measured against the labelled part, or, when it finds no part the
    prompt names, the row records its refusal and nothing is optimised."""
    out = tmp_path / "real.json"
    assert main(["bench", "real", "--objects", "mug_mujoco", "--batch", "2", "--regions", "proposed", "--no-whole",
                 "--simulate", "0", "--set", "n_iters=2", "refine_iters=0", "--out", str(out)]) == 0
    (r,) = json.loads(out.read_text())["rows"]
    assert r["regions"] == "proposed" and not r.get("whole_run")
    if "propose_regions" in r.get("errors", {}):
        assert "geometric segmenter found" in r["errors"]["propose_regions"] and r.get("part_run") is None
    else:
        assert 0.0 <= r["region_iou"] <= 1.0 and r["region_faces"] > 0


def test_bench_real_refuses_bad_options(tmp_path, capsys):
    out = tmp_path / "x.json"
    for argv, what in ((["--objects", "jug"], "unknown ['jug']"), (["--objects", "mug_mujoco", "--sim-skip", "mug"], "--sim-skip"),
                       (["--simulate", "-1"], "--simulate"), (["--touch-distance", "0"], "--touch-distance")):
        assert main(["bench", "real", *argv, "--out", str(out)]) == 1, argv
        err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("Warp CUDA warning")]
        assert len(err) == 1 and err[0].startswith("ifg-warp: error: ") and what in err[0], (argv, err)
    assert not out.exists()


def test_touching_share_counts_hand_samples_on_the_part():
    """A known case: the hand's samples all lie on one face's side of a box whose faces are all 'part': share 1;
    with no part face: share 0."""
    from ifg_warp.bench.real import touching_on_part
    from ifg_warp.sim import box_cage_grasp

    box, g = box_cage_grasp()
    obj = load_object(box)

    class Res:  # the two fields touching_on_part reads
        grasps, valid = g, np.array([True])

    every = np.arange(len(obj.trimesh.faces))
    t = touching_on_part(Res, obj, every, touch_distance=0.004, spacing=0.004)
    assert t["per_grasp"] > 0 and t["share"] == 1.0
    assert touching_on_part(Res, obj, every[:0], touch_distance=0.004, spacing=0.004)["share"] == 0.0


def test_render_parts_colours_the_labelled_part(tmp_path):
    import matplotlib.image

    from ifg_warp.viz import PART_COLOURS, render_parts

    obj = load_real_object("mug_mujoco")
    img = matplotlib.image.imread(render_parts(obj, tmp_path / "mug.png", size=96))[..., :3]
    orange = np.array([int(PART_COLOURS["orange"][i:i + 2], 16) / 255 for i in (1, 3, 5)])
    # shaded handle pixels: the orange hue (red well above blue), absent from the grey body and white background
    handle = (img[..., 0] - img[..., 2] > 0.3) & (np.abs(img[..., 1] / np.maximum(img[..., 0], 1e-3) - orange[1] / orange[0]) < 0.15)
    assert handle.sum() > 50
    plain = load_real_object("mug_mujoco", labels=False)
    img = matplotlib.image.imread(render_parts(plain, tmp_path / "plain.png", size=96))[..., :3]
    assert ((img[..., 0] - img[..., 2]) > 0.3).sum() == 0


# ---------------------------------------------------------------------------------------------------------------------
# the geometric segmenter on a real mesh


def test_geometric_segmenter_finds_the_smooth_mujoco_mug_handle():
    """MuJoCo's mug (24k faces, smooth): no crease sharper than ``crease_deg`` closes around the handle, the weaker
    edges chained to its sharpest ones do (hysteresis), and the handle is found with the labels hidden."""
    from ifg_warp.objects import PartSegmentationCfg
    from ifg_warp.regions import GeometricSegmenter

    truth = load_real_object("mug_mujoco").face_mask("handle")
    plain = load_real_object("mug_mujoco", labels=False)
    a = plain.trimesh.area_faces
    assert len(a) == len(truth)
    seg = GeometricSegmenter(plain)
    sel = seg.face_mask("handles")
    assert a[sel & truth].sum() / a[sel | truth].sum() >= 0.85
    assert "handle" not in GeometricSegmenter(plain, cfg=PartSegmentationCfg(crease_low_deg=25.0)).part_names


def test_the_real_table_mean_lifts_the_set_at_the_published_masses():
    """The mean row's Lift pair: the set's mean at the density, then with each object at its published mass where it
    has one and at the density elsewhere (one object of two has a mass: (0.5 + 0.0) / 2, not 0.5 alone)."""
    from ifg_warp.bench.tables import real_quality_table

    rows = [{"object": "a", "part": "p", "part_run": {"sim": {"lift": 1.0, "lift_real_mass": 0.5}}, "whole_run": {}},
            {"object": "b", "part": "q", "part_run": {"sim": {"lift": 0.0}}, "whole_run": {}}]
    text = real_quality_table({"rows": rows, "mean": {"part_run": {"lift": 0.5}, "whole_run": {}}})
    mean = next(line for line in text.splitlines() if line.startswith("| **mean**"))
    assert "| 50% / 25% |" in mean and "| - / - |" in mean  # whole runs: not simulated
