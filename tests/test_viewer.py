"""``ifg-warp view``: what the viewer reads from a dataset folder and a grasp file (mesh, region, contacts, labels
and failure reasons, the task filters), the hand it draws, the command's errors, the served page, and the page
rendered offline in headless Chromium (skips without viser or Chromium)."""

from __future__ import annotations

import importlib.util

import json
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from ifg_warp.cli import main
from ifg_warp.dataset import Manifest, build_dataset, read_shard, write_shard
from ifg_warp.hand import GraspSet, load_hand
from ifg_warp.sim import EvalResult
from ifg_warp.viewer import ViewerError, find_chromium, grasp_lines, hand_triangles, load_view_units, select_grasps
from ifg_warp.viz import hand_box_polys

from dataset_helpers import tiny_cfg


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A real dataset folder: the mug's handle and body, one seed, 4 grasps each, not simulated."""
    out = tmp_path_factory.mktemp("viewer") / "ds"
    build_dataset(tiny_cfg(out, prompts=["handle", "body"], scales=[1.0], seeds=[0]))
    return out


@pytest.fixture(scope="module")
def labelled(dataset, tmp_path_factory) -> Path:
    """A copy of the dataset whose first unit carries known simulation outcomes (Lift, Pick & Shake, 1 + 2 trials)."""
    out = tmp_path_factory.mktemp("viewer") / "labelled"
    shutil.copytree(dataset, out)
    man = Manifest.load(out)
    uid = man.done()[0]
    shard = read_shard(out / man.units[uid]["shard"], uid)
    n = len(shard)
    assert n == 4
    # grasp 0: passes both; 1: Lift only (dropped in Pick & Shake); 2: neither; 3: Lift 2/3 trials, P&S 1/3
    success = np.array([[[1, 1, 1], [1, 1, 1]], [[1, 1, 1], [0, 0, 0]], [[0, 0, 0], [0, 0, 0]],
                        [[1, 1, 0], [0, 1, 0]]], bool)
    reason = np.where(success, "success", "dropped").astype(object)
    reason[2, 0] = "start_collision"
    reason[3, 0, 2] = "slipped_pos"
    shard.arrays.update({"eval/label": success.mean(axis=2), "eval/success": success, "eval/reason": reason})
    shard.attrs.update(evaluated=True, tasks=["lift", "pick_shake"], perturbations=2)
    (out / man.units[uid]["shard"]).unlink()
    write_shard(out / man.units[uid]["shard"], shard)
    return out


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory) -> Path:
    """``ifg-warp optimize`` on the mug written as a GLB of named parts: grasps.npz, region.json, summary.json."""
    import trimesh

    import ifg_warp as ifg

    root = tmp_path_factory.mktemp("viewer")
    tm = ifg.builtin_object("mug")
    lab, names = tm.metadata["face_labels"], tm.metadata["part_names"]
    scene = trimesh.Scene()
    for i, name in enumerate(names):
        scene.add_geometry(tm.submesh([np.where(lab == i)[0]], append=True), geom_name=name)
    scene.export(root / "mug.glb")
    rc = main(["optimize", str(root / "mug.glb"), "--prompt", "handle", "--n-views", "4", "--n-grasps", "3",
               "--iters", "5", "--set", "optimize.refine_iters=0", "--out", str(root / "opt"), "--no-progress"])
    assert rc == 0
    return root / "opt"


# ---------------------------------------------------------------------------------------------------------------------
# reading


def test_dataset_units_hold_the_shards(dataset):
    units = load_view_units(dataset)
    man = Manifest.load(dataset)
    assert [u.info["unit"] for u in units] == man.done() and len(units) == 2
    assert [u.info["prompt"] for u in units] == ["handle", "body"]
    for u, uid in zip(units, man.done()):
        shard = read_shard(dataset / man.units[uid]["shard"], uid)
        assert np.array_equal(u.region_faces, shard.arrays["region_faces"])
        assert np.array_equal(u.contact_points, shard.arrays["contact_points"])
        assert np.array_equal(u.grasps.grasp_q, shard.arrays["grasp_q"]) and u.tasks == ()
        obj = u.object()
        assert obj is not None and u.region_faces.max() < len(obj.trimesh.faces)
        assert "not simulated" in grasp_lines(u, 0)
    assert units[0].object() is units[1].object()  # one mesh for the units of one object and scale


def test_filters_and_reasons_follow_the_labels(labelled):
    u = load_view_units(labelled)[0]
    assert u.tasks == ("lift", "pick_shake")
    assert select_grasps(u).tolist() == [0, 1, 2, 3]
    assert select_grasps(u, require=("lift",)).tolist() == [0, 1, 3]  # label >= 0.5
    assert select_grasps(u, require=("lift", "pick_shake")).tolist() == [0]
    assert select_grasps(u, require=("lift",), min_label=1.0).tolist() == [0, 1]
    assert select_grasps(u, require=("pick_shake",), min_label=0.3).tolist() == [0, 3]
    assert select_grasps(u, only_valid=True).tolist() == np.nonzero(u.valid)[0].tolist()
    with pytest.raises(ViewerError, match="was not simulated"):
        select_grasps(load_view_units(labelled)[1], require=("lift",))
    text = "\n".join(grasp_lines(u, 3))
    assert "Lift: label 0.67, the grasp itself passed; trials: slipped_pos, success x2" in text
    assert "Pick & Shake: label 0.33, the grasp itself failed; trials: dropped x2, success" in text
    assert "Lift: label 0.00, the grasp itself failed; trials: start_collision x3" in "\n".join(grasp_lines(u, 2))


def test_grasp_file_finds_its_mesh_region_and_evaluation(grasp_run, tmp_path):
    (u,) = load_view_units(grasp_run / "grasps.npz")
    doc = json.loads((grasp_run / "region.json").read_text())
    assert u.region_source == "region.json" and u.region_faces.tolist() == doc["faces"]
    assert u.tasks == () and u.contact_points is None and not u.notes
    # a demo-style evaluation: the best grasp only (summary.json names it), 1 + 1 trials
    g = u.grasps
    ev = EvalResult(("lift", "pick_shake"), np.array([[[True, False], [False, False]]]),
                    np.array([[["success", "slipped_rot"], ["dropped", "dropped"]]]), np.array([[0.5, 0.0]]),
                    np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), np.zeros(1), np.zeros((1, 2, 2)),
                    np.repeat(g.grasp_q[1:2, None], 2, 1), np.repeat(g.squeeze_q[1:2, None], 2, 1), g.joint_names)
    run = tmp_path / "run"
    shutil.copytree(grasp_run, run)
    ev.to_npz(run / "evaluation.npz")
    (run / "summary.json").write_text(json.dumps({"stages": {"simulate": {"grasp_indices": [1]}}}))
    (u,) = load_view_units(run / "grasps.npz")
    assert np.isnan(u.label[[0, 2]]).all() and u.label[1].tolist() == [0.5, 0.0]
    assert u.evaluated.tolist() == [False, True, False]
    assert select_grasps(u, require=("lift",)).tolist() == [1]
    assert "Lift: label 0.50, the grasp itself passed; trials: slipped_rot, success" in "\n".join(grasp_lines(u, 1))
    assert "not simulated" in grasp_lines(u, 0)[-1]
    # the same file given explicitly without its summary: 1 row for 3 grasps cannot be matched
    (run / "summary.json").unlink()
    with pytest.raises(ViewerError, match="no summary.json maps them"):
        load_view_units(run / "grasps.npz", evaluation=run / "evaluation.npz")


def test_grasp_file_without_its_mesh_needs_mesh(grasp_run, tmp_path):
    run = tmp_path / "moved"
    shutil.copytree(grasp_run, run)
    mesh = Path(GraspSet.from_npz(run / "grasps.npz").meta["mesh_file"])
    moved = tmp_path / "elsewhere.glb"
    shutil.move(mesh, moved)
    try:
        with pytest.raises(ViewerError, match="cannot be found; pass --mesh MESH"):
            load_view_units(run / "grasps.npz")
        (u,) = load_view_units(run / "grasps.npz", mesh=moved)
        assert u.region_source == "region.json"
        import ifg_warp as ifg

        ifg.builtin_object("bottle").export(tmp_path / "bottle.obj")
        with pytest.raises(ValueError, match="was made for mesh 'mug'"):
            load_view_units(run / "grasps.npz", mesh=tmp_path / "bottle.obj")
    finally:
        shutil.move(moved, mesh)


def test_hand_boxes_as_triangles():
    hand = load_hand("leap")
    rng = np.random.default_rng(0)
    q = rng.uniform(hand.lower, hand.upper)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.linalg.det(R)
    v, f = hand_triangles(hand, np.array([0.1, -0.2, 0.3]), R, q)
    pos, rot = hand.fk_numpy(np.array([[0.1, -0.2, 0.3]]), R[None], q[None])
    assert np.allclose(v, np.concatenate(hand_box_polys(hand, pos[0], rot[0])))
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    h = hand.box_half
    expected = 8 * np.sum(h[:, 0] * h[:, 1] + h[:, 1] * h[:, 2] + h[:, 2] * h[:, 0])  # the boxes' surface
    assert area == pytest.approx(expected, rel=1e-9)
    v2, _ = hand_triangles(hand, np.array([0.1, -0.2, 0.3]), R, hand.lower)
    assert np.abs(v2 - v).max() > 0.01  # other joints move the fingers


# ---------------------------------------------------------------------------------------------------------------------
# the command and the server


@pytest.mark.parametrize("args, message", [
    (["view"], "give the PATH"),
    (["view", "no/such/path"], "PATH 'no/such/path': no such file or folder"),
    (["view", "README.md"], "neither a dataset folder (with manifest.json) nor a grasp file (.npz)"),
    (["view", "docs"], "a folder without manifest.json"),
])
def test_view_command_refuses_bad_paths(args, message, capsys, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ifg-warp: error: ") and message in err[0], err


def test_view_command_serves_the_page_until_interrupted(dataset):
    pytest.importorskip("viser")
    port = free_port()
    cmd = [sys.executable, "-m", "ifg_warp.cli", "view", str(dataset), "--no-open", "--port", str(port)]
    with subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True) as p:
        try:
            line, end = "", time.monotonic() + 120
            while "Ctrl-C stops" not in line and time.monotonic() < end and p.poll() is None:
                line = p.stderr.readline()
            assert f"(2 units) at http://127.0.0.1:{port}" in line, line
            page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30).read().decode()
            assert '<div id="root">' in page
            p.send_signal(signal.SIGINT)
            assert p.wait(timeout=60) == 0
        finally:
            if p.poll() is None:
                p.kill()


def test_viewer_panel_filters_and_selection(labelled):
    pytest.importorskip("viser")
    from ifg_warp.viewer import view

    v = view(labelled, port=free_port())
    try:
        assert v.unit == 0 and v.shown.tolist() == [0, 1, 2, 3] and v.grasp == 0 and v.pose == "grasp"
        v.show(require=("lift", "pick_shake"))
        assert v.shown.tolist() == [0] and v.grasp == 0
        v.show(require=("lift",), min_label=0.6, pose="squeeze")
        assert v.shown.tolist() == [0, 1, 3] and v.pose == "squeeze"
        v.show(grasp=3)
        assert v.grasp == 3
        with pytest.raises(ViewerError, match="does not pass the filters"):
            v.show(grasp=2)
        v.show(unit=1, require=())
        assert v.unit == 1 and v.shown.tolist() == [0, 1, 2, 3]
    finally:
        v.stop()


# ---------------------------------------------------------------------------------------------------------------------
# the page in a browser

#: the screenshot size, and the part of it that shows the scene (left of the panel, below the notifications)
SHOT_SIZE = (960, 600)
SCENE_BOX = (slice(170, 600), slice(0, 600))


def region_pixels(png: Path) -> int:
    """Pixels of the region's orange (any shade) in the scene part of a screenshot."""
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB")).astype(int)[SCENE_BOX]
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    return int(np.sum((r > 120) & (r - g > 40) & (g - b > 30)))


def object_pixels(png: Path) -> int:
    """Pixels of the object's blue-grey (any shade) in the scene part of a screenshot."""
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB")).astype(int)[SCENE_BOX]
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    return int(np.sum((b - r > 15) & (b - g > 5) & (r > 60) & (b < 250)))


@pytest.mark.slow
@pytest.mark.extras
def test_browser_renders_the_grasp_file_offline(grasp_run, tmp_path):
    from conftest import need

    need("viser", importlib.util.find_spec("viser") is not None, "pip install -e '.[view]' (in 'dev')")
    need("Chromium", find_chromium() is not None, "apt-get install chromium (the README's test command does)")
    import viser
    from ifg_warp.viewer import screenshot, view

    empty = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        blank = screenshot(f"http://127.0.0.1:{empty.get_port()}", tmp_path / "empty.png", size=SHOT_SIZE)
    finally:
        empty.stop()
    v = view(grasp_run / "grasps.npz", port=free_port())
    try:
        shot = screenshot(v.url, tmp_path / "view.png", size=SHOT_SIZE)
    finally:
        v.stop()
    # the page asks only its own server (no CDN script, font or image), and renders with every other host unresolvable
    host = f"127.0.0.1:{v.server.get_port()}"
    assert shot.page_requests and all(host in u for u in shot.page_requests), shot.page_requests
    region, body = region_pixels(shot.path), object_pixels(shot.path)
    assert region_pixels(blank.path) < 50 and object_pixels(blank.path) < 200
    assert region > 1000, f"{region} orange pixels"  # the handle
    assert body > 10000, f"{body} blue-grey pixels"  # the mug's body
