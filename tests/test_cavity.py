"""Enclosed cavities (ifg_warp.objects.cavity): a hollow container's inside, behind walls a finger could be pushed
through, is found, made solid by the loader and weighed as its walls by the simulator."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import hostile_meshes as H
from ifg_warp.objects import ObjectMeshError, builtin_object, load_object
from ifg_warp.objects.cavity import CAVITY_PROBE_RADIUS, cavity_lining
from ifg_warp.sim import SimCfg
from ifg_warp.sim.evaluation import weigh_walls

EXT, WALL = np.array([0.05, 0.09, 0.05]), 0.002


@pytest.fixture(scope="module")
def hollow():
    return H.vented_hollow_box(EXT, WALL, vent_radius=0.001)


def _on_inner_walls(m: trimesh.Trimesh) -> np.ndarray:
    """Faces whose centroid lies inside the inner box (within 0.1 mm): the cavity's walls (and the vent's bore)."""
    return np.all(np.abs(m.triangles_center) < EXT / 2 - WALL + 1e-4, axis=1)


def test_the_lining_of_a_vented_hollow_box_is_its_inner_walls(hollow):
    lining = cavity_lining(hollow)
    inner = _on_inner_walls(hollow)
    assert lining.any() and not (lining & ~inner).any()  # no outer face
    # every inner wall face lines the cavity, but for those around the vent's mouth
    assert hollow.area_faces[lining].sum() >= 0.97 * hollow.area_faces[inner].sum()


def test_space_a_finger_can_enter_is_no_cavity(hollow):
    """A vent wider than the probe (a cup's mouth), a solid box, the built-in mug's open cup: no cavity; a
    crevice narrower than the probe is not one either (no room for a finger)."""
    wide = H.vented_hollow_box(EXT, WALL, vent_radius=2.5 * CAVITY_PROBE_RADIUS)
    assert not cavity_lining(wide).any()
    assert not cavity_lining(trimesh.creation.box(EXT)).any()
    assert not cavity_lining(load_object(builtin_object("mug")).trimesh).any()
    # a closed hollow box too small to hold a finger (inner side below 2 probes): solid enough
    small = H.vented_hollow_box((0.012, 0.012, 0.012), 0.002, vent_radius=0.0005)
    assert not cavity_lining(small).any()


def test_load_object_makes_the_cavity_solid(hollow):
    labels = np.where(hollow.triangles_center[:, 2] > EXT[2] / 2 - 1e-6, 0, -1)  # the outer top face
    m = hollow.copy()
    m.metadata["face_labels"], m.metadata["part_names"] = labels, ["lid"]
    obj = load_object(m, name="hollow")
    rep = obj.report
    assert any("enclosed cavity" in s for s in rep.issues) and any("cavity's lining" in s for s in rep.repairs)
    assert obj.sign_mode.value == "winding" and not rep.watertight
    assert rep.wall_volume == pytest.approx(np.prod(EXT) - np.prod(EXT - 2 * WALL), rel=0.01)
    assert len(obj.trimesh.faces) < len(hollow.faces)
    # points of the cavity are inside, as deep as the outer wall is far (the vent's bore, kept, ends 23 mm above
    # the centre); outside stays outside
    p = np.array([[0.0, 0.03, 0.0], [0.0, 0.0, -0.012], [0.0, 0.0, 0.04], [0.0, 0.06, 0.0]], np.float32)
    np.testing.assert_allclose(obj.sdf(p).distance, [-0.015, -0.013, 0.015, 0.015], atol=2e-4)
    # the labelled outer face is kept whole
    assert obj.face_mask(["lid"]).sum() == (labels == 0).sum()
    with pytest.raises(ObjectMeshError, match="enclosed cavity.*repair=True"):
        load_object(hollow, repair=False)


def test_the_simulator_weighs_the_walls(hollow):
    obj = load_object(hollow)
    cfg = SimCfg()
    walls = cfg.object.density * obj.report.wall_volume
    assert weigh_walls(cfg, obj, 1.0).object.mass == pytest.approx(walls)
    assert weigh_walls(cfg, obj, 2.0).object.mass == pytest.approx(8 * walls)  # the volume scales with the cube
    assert weigh_walls(cfg.override({"object.mass": 0.3}), obj, 1.0).object.mass == 0.3  # a given mass stands
    assert weigh_walls(cfg, load_object(trimesh.creation.box(EXT)), 1.0).object.mass is None  # a solid: the pieces'


def test_the_real_set_table_names_the_repair(hollow):
    from ifg_warp.bench.tables import mesh_note

    rep = load_object(hollow).report
    note = mesh_note({"issues": rep.issues, "repairs": rep.repairs, "watertight": rep.watertight,
                      "sign_mode": rep.sign_mode.value})
    assert note == "cavity made solid, open, winding signs", note
