"""The mesh commands on mesh files written here: ``ifg-warp regions / optimize / evaluate / generate`` (in-process,
tiny budgets), their settings files, the mesh options (--units, --scale, --up-axis, --mass) and the one-line errors."""

import json

import numpy as np
import pytest
import trimesh
import yaml

from ifg_warp.cli import main
from ifg_warp.commands import (EvaluateCommand, GenerateCommand, OptimizeCommand, RegionsCommand, load_mesh,
                               parse_command)
from ifg_warp.commands.evaluate import sim_cfg
from ifg_warp.hand import GraspSet
from ifg_warp.objects import UP_AXIS_ROTATIONS, builtin_object

#: a tiny optimisation: few views, grasps and steps, no refinement
TINY = ["--n-views", "8", "--n-grasps", "3", "--iters", "15", "--set", "optimize.refine_iters=0", "--no-progress"]
#: the simulated object as one convex hull: no convex decomposition (CoACD takes a minute on a fresh machine)
ONE_HULL = "sim.object.decompose=never"


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """The built-in mug (no part labels once exported) as OBJ (metres), STL (millimetres) and a y-up PLY."""
    d = tmp_path_factory.mktemp("meshes")
    mug = builtin_object("mug")
    plain = trimesh.Trimesh(mug.vertices, mug.faces, process=False)
    plain.export(d / "mug.obj")
    trimesh.Trimesh(mug.vertices * 1000.0, mug.faces, process=False).export(d / "mug_mm.stl")
    # file coordinates whose +y is the mug's up: object = R @ file, so file rows = object rows @ R
    trimesh.Trimesh(mug.vertices @ UP_AXIS_ROTATIONS["+y"], mug.faces, process=False).export(d / "mug_yup.ply")
    bottle = builtin_object("bottle")
    trimesh.Trimesh(bottle.vertices, bottle.faces, process=False).export(d / "bottle.obj")
    (d / "notes.xyz").write_text("not a mesh\n")
    return d


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ifg-warp: error: "), err
    return err[0]


def test_help_lists_the_mesh_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in ("demo", "regions", "optimize", "evaluate", "generate", "bench"):
        assert name in out
    with pytest.raises(SystemExit):
        main(["generate", "--help"])
    out = capsys.readouterr().out
    for flag in ("--units", "--up-axis", "--scale", "--mass", "--config", "--print-config", "[kg]"):
        assert flag in out


def test_regions_then_optimize_from_the_region_file(meshes, tmp_path, capsys):
    out = tmp_path / "regions"
    assert main(["regions", str(meshes / "mug.obj"), "--prompt", "handle", "--n-views", "8", "--out", str(out),
                 "--no-progress"]) == 0
    for name in ("region.json", "region.png", "summary.json", "config.yaml"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    doc = json.loads((out / "region.json").read_text())
    assert doc["label"] == "handle" and doc["segmenter"] == "geometric" and doc["n_faces"] == len(doc["faces"]) > 0
    assert 0.0 < doc["area_fraction"] < 0.5 and doc["mesh"]["faces"] == len(builtin_object("mug").faces)
    # the written settings reproduce the run
    cfg = RegionsCommand.from_yaml(out / "config.yaml")
    assert cfg.mesh == str(meshes / "mug.obj") and cfg.n_views == 8 and cfg.out == str(out)
    capsys.readouterr()

    opt = tmp_path / "optimize"
    assert main(["optimize", str(meshes / "mug.obj"), "--region", str(out / "region.json"), *TINY,
                 "--out", str(opt)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["region"]["segmenter"] == "file" and summary["region"]["n_faces"] == doc["n_faces"]
    g = GraspSet.from_npz(opt / "grasps.npz")
    assert len(g) == 3 and g.meta["mesh"]["sha1"] == doc["mesh"]["sha1"] and g.meta["up_axis"] == "+z"
    assert (opt / "grasps.png").stat().st_size > 0
    assert OptimizeCommand.from_yaml(opt / "config.yaml").optimize.refine_iters == 0
    assert not list(out.glob("*.tmp*")) and not list(opt.glob("*.tmp*"))
    # a region file of another mesh (the same faces, other coordinates) is refused
    assert main(["optimize", str(meshes / "mug.obj"), "--scale", "1.5", "--region", str(out / "region.json"),
                 *TINY, "--out", str(tmp_path / "x")]) == 1
    assert "was made for mesh" in one_error_line(capsys)


def test_print_config_and_config_file_round_trip(meshes, tmp_path, capsys):
    mesh = str(meshes / "mug.obj")
    assert main(["generate", mesh, "--n-grasps", "5", "--mass", "0.25", "--up-axis", "+y",
                 "--set", "optimize.refine_iters=0", "sim.physics.dt=0.002", "--print-config"]) == 0
    text = capsys.readouterr().out
    data = yaml.safe_load(text)
    assert "print_config" not in data and "config" not in data and data["set"] == []
    cfg = GenerateCommand.from_yaml(text)
    assert (cfg.n_grasps, cfg.mass, cfg.up_axis, cfg.mesh) == (5, 0.25, "+y", mesh)
    assert cfg.optimize.refine_iters == 0 and cfg.sim.physics.dt == 0.002
    assert not (tmp_path / "outputs").exists()  # printing runs nothing
    f = tmp_path / "run.yaml"
    f.write_text(text)
    again = parse_command(["generate", "--config", str(f), "--n-grasps", "7"])  # options over the file
    assert again.n_grasps == 7 and again.mass == 0.25 and again.sim.physics.dt == 0.002 and again.mesh == mesh
    assert GenerateCommand.from_yaml(again.to_yaml()) == GenerateCommand.from_yaml(again.to_yaml())
    assert parse_command(["generate", f"--config={f}"]).to_dict() == cfg.to_dict()


def test_up_axis_turns_that_axis_to_z(meshes):
    for axis, R in UP_AXIS_ROTATIONS.items():
        assert np.allclose(R @ np.eye(3)["xyz".index(axis[1])] * (1 if axis[0] == "+" else -1), [0, 0, 1]), axis
        assert np.isclose(np.linalg.det(R), 1.0) and np.allclose(R.T @ R, np.eye(3))
    mug = builtin_object("mug")
    yup = load_mesh(RegionsCommand(mesh=str(meshes / "mug_yup.ply"), up_axis="+y"))
    as_is = load_mesh(RegionsCommand(mesh=str(meshes / "mug_yup.ply")))
    assert np.allclose(yup.bounds, mug.bounds, atol=1e-6)  # back upright, resting on z = 0
    assert np.allclose(as_is.extents, mug.extents[[0, 2, 1]], atol=1e-6)  # without it the mug lies on its side
    assert not np.allclose(as_is.extents, yup.extents, atol=1e-3)
    assert any("rotated" in r for r in yup.report.repairs)


def test_units_and_scale_multiply(meshes):
    mug = builtin_object("mug")
    stl = str(meshes / "mug_mm.stl")
    mm = load_mesh(RegionsCommand(mesh=stl, units="mm"))
    assert np.allclose(mm.extents, mug.extents, atol=1e-6)
    cm = load_mesh(RegionsCommand(mesh=stl, units="cm", scale=0.1))  # 1 mm = 0.1 cm
    assert np.allclose(cm.extents, mug.extents, atol=1e-6)
    inch = load_mesh(RegionsCommand(mesh=str(meshes / "mug.obj"), units="in", scale=20.0))
    assert np.allclose(inch.extents, mug.extents * 0.0254 * 20.0, atol=1e-7)


def test_mass_and_table_reach_the_sim_settings(meshes):
    obj = load_mesh(RegionsCommand(mesh=str(meshes / "mug_yup.ply"), up_axis="+y"))
    sim = sim_cfg(EvaluateCommand(mass=0.25, table=True), obj)
    assert sim.object.mass == 0.25 and sim.object.table_height == pytest.approx(float(obj.bounds[0][2]))
    assert sim_cfg(EvaluateCommand(), obj).object.mass is None  # the density's mass by default


def test_optimize_then_evaluate_in_simulation(meshes, tmp_path, capsys):
    opt = tmp_path / "opt"
    mesh = str(meshes / "mug.obj")
    assert main(["optimize", mesh, *TINY, "--out", str(opt)]) == 0
    capsys.readouterr()
    ev = tmp_path / "ev"
    assert main(["evaluate", str(opt / "grasps.npz"), mesh, "--mass", "0.3", "--out", str(ev), "--no-progress",
                 "--set", ONE_HULL]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["match_checked_by"] == "mesh fingerprint"
    assert s["simulate"]["object_mass_kg"] == pytest.approx(0.3) and s["simulate"]["n_grasps"] == 3
    for task in ("lift", "pick_shake"):
        assert sum(s["simulate"][task]["outcomes"].values()) == 3
    with np.load(ev / "evaluation.npz") as z:
        assert z["success"].shape == (3, 2, 1)
    saved = EvaluateCommand.from_yaml(ev / "config.yaml")
    assert saved.mass == 0.3 and saved.sim.object.decompose.value == "never" and saved.set == ()
    # the grasps of the mug on another object, or on the mug read at another scale: refused before simulating
    assert main(["evaluate", str(opt / "grasps.npz"), str(meshes / "bottle.obj"), "--out", str(ev),
                 "--no-progress"]) == 1
    assert "was made for mesh 'mug', not for 'bottle'" in one_error_line(capsys)
    assert main(["evaluate", str(opt / "grasps.npz"), mesh, "--scale", "2", "--out", str(ev), "--no-progress"]) == 1
    assert "other --units, --scale or --up-axis" in one_error_line(capsys)


def test_generate_keeps_the_grasps_that_held(meshes, tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", str(meshes / "mug.obj"), "--prompt", "handle", *TINY, "--sim-grasps", "2",
                 "--out", str(out), "--set", "optimize.refine_iters=0", ONE_HULL]) == 0
    s = json.loads(capsys.readouterr().out)
    for name in ("grasps.npz", "grasps_all.npz", "evaluation.npz", "region.json", "grasps.png", "summary.json",
                 "config.yaml"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    kept = GraspSet.from_npz(out / "grasps.npz")
    assert len(GraspSet.from_npz(out / "grasps_all.npz")) == 3 and len(kept) == s["simulate"]["n_passed"] <= 2
    with np.load(out / "evaluation.npz") as z:
        held = np.all(z["label"] >= 0.5, axis=1)
    assert int(held.sum()) == len(kept)
    assert GenerateCommand.from_yaml(out / "config.yaml").optimize.refine_iters == 0
    assert kept.meta["indices_in_grasps_all"] == [s["simulate"]["grasp_indices"][i] for i in np.nonzero(held)[0]]


BAD = [
    (["regions", "{d}/missing.obj"], "no such file"),
    (["regions", "{d}/notes.xyz"], "unsupported format '.xyz'"),
    (["regions", "{d}/mug.obj", "--units", "ft"], "--units 'ft': choose one of m, cm, mm, in"),
    (["regions", "{d}/mug.obj", "--up-axis", "y"], "--up-axis 'y': choose one of +x"),
    (["regions", "{d}/mug.obj", "--scale=-2"], "--scale must be a finite number > 0"),
    (["regions", "{d}/mug.obj", "--units", "mm"], "too small (wrong units?); pass --units or --scale"),
    (["regions", "{d}/mug.obj", "--prompt", "wheel", "--n-views", "8"], "prompt 'wheel' names no part"),
    (["regions"], "give the MESH file"),
    (["evaluate", "{d}/grasps.npz", "{d}/mug.obj", "--mass=-1"], "--mass must be the object's mass in kg"),
    (["evaluate", "{d}/missing.npz", "{d}/mug.obj"], "does not exist"),
    (["generate", "{d}/mug.obj", "--min-success", "2"], "--min-success must be <= 1.0"),
    (["optimize", "{d}/mug.obj", "--config", "{d}/missing.yaml"], "--config"),
    (["optimize", "{d}/mug.obj", "--set", "optimize.nope=1"], "has no field 'nope'"),
]


@pytest.mark.parametrize("argv,message", BAD, ids=[" ".join(a[:1] + a[2:]) or a[0] for a, _ in BAD])
def test_bad_input_is_one_line_and_exit_1(meshes, tmp_path, capsys, argv, message):
    argv = [a.format(d=meshes) for a in argv] + ["--out", str(tmp_path / "out"), "--no-progress"]
    assert main(argv) == 1
    assert message in one_error_line(capsys)
