"""Every settings dataclass: typed options, checks on construction (each refusal names ``Cfg.field``), YAML / JSON
round trips, dotted overrides."""

import dataclasses
import json
import math

import numpy as np
import pytest
import trimesh

from ifg_warp import (EnergyCfg, InitCfg, LabelProposalCfg, OptimizeCfg, RegionCfg, RegionError, RenderCfg, SimCfg,
                      ValidityCfg)
from ifg_warp.config_io import ConfigError, parse_overrides
from ifg_warp.dataset import RayCfg
from ifg_warp.enums import (Backend, ContactScheme, ContactSet, Failure, FaceScore, OptimizerMethod, OptionEnum,
                            Protocol, RollMode, SampleMethod)
from ifg_warp.regions.segmenters import MaskCorruption
from ifg_warp.rendering import ShadeCfg
from ifg_warp.sim import BackendCfg, ContactCfg, DriveCfg, ObjectCfg, PhysicsCfg, ProtocolCfg, SuccessCfg

ALL = [EnergyCfg, InitCfg, ValidityCfg, OptimizeCfg, RegionCfg, RenderCfg, SimCfg, PhysicsCfg, ContactCfg, ObjectCfg,
       DriveCfg, ProtocolCfg, SuccessCfg, BackendCfg, LabelProposalCfg, MaskCorruption, ShadeCfg, RayCfg]

# one Cfg per class with every kind of value changed from its default: enums, tuples, nested Cfgs, None, inf, dicts
NON_DEFAULT = [
    EnergyCfg(w_pen=150.0, contact_set="precision", contacts_per_group={"thumb": 2, "palm": 0}, n_extra_contacts=3,
              extra_contact_groups=("index", "thumb"), table=((0.0, 0.0, 1.0), 0.02), object_sample_method="uniform"),
    InitCfg(distance=(0.005, 0.03), roll=(-0.5, 0.5), n_candidates=2),
    InitCfg(roll="uniform", tilt_deg=10.0),
    ValidityCfg(max_penetration=0.002, max_fc=math.inf, check_object_samples=4096),
    OptimizeCfg(method="anneal", n_iters=50, temperature=(2.0, 0.9, 10), energy=EnergyCfg.dexgraspnet(),
                init=InitCfg(roll="uniform"), validity=ValidityCfg(max_spen=0.004), progress=True),
    RegionCfg.paper(width=64, height=48, elevation_deg=(10.0, 80.0), kmeans_merge_ratio=0.3,
                    render=RenderCfg(ambient=0.5, background=(0.0, 0.0, 0.0))),
    RenderCfg(max_depth=2.0, cpu_threads=2, use_colors=False),
    SimCfg(physics=PhysicsCfg(dt=0.002, solver="cg", tolerance=1e-6),
           contact=ContactCfg(cone="pyramidal", condim=None, gap=0.01),
           object=ObjectCfg(mass=0.1, decompose="never", table_height=-0.05, gravity_during_close=True),
           drives=DriveCfg(finger_ke=4.0, hand_gravcomp=False),
           protocol=ProtocolCfg(order="separate", shake_axes=((0.0, 0.0, 1.0),), seed=3),
           success=SuccessCfg(start_check_spacing=None, max_rot_change=15.0),
           backend=BackendCfg(name="mujoco_warp", nconmax=100, gpu_jacobian="dense", graph_steps=4)),
    LabelProposalCfg(url="http://localhost:9000/v1", model="local-vlm", max_images=2, temperature=0.7),
    MaskCorruption(erode_px=2, occluder_prob=0.3, occluder_frac=(0.2, 0.4), drop_prob=0.1, seed=5),
    ShadeCfg(ambient=0.2, samples=3, outline=0.0, background=(0.0, 0.1, 0.2), floor=False, cpu_threads=1),
    RayCfg(address="ray://head:10001", cpus_per_task=2.0, gpus_per_task=0.5, max_retries=0),
]


@pytest.mark.parametrize("cfg", [C() for C in ALL] + NON_DEFAULT, ids=lambda c: type(c).__name__)
def test_round_trip_yaml_and_json(cfg, tmp_path):
    C = type(cfg)
    assert C.from_yaml(cfg.to_yaml()) == cfg
    assert C.from_json(cfg.to_json()) == cfg
    assert C.from_dict(cfg.to_dict()) == cfg
    # files, by path (str or Path)
    cfg.to_yaml(tmp_path / "c.yaml")
    cfg.to_json(str(tmp_path / "c.json"))
    assert C.from_yaml(str(tmp_path / "c.yaml")) == cfg and C.from_json(tmp_path / "c.json") == cfg
    # the plain form is what JSON holds: no tuples, no enum members
    d = cfg.to_dict()
    assert json.loads(json.dumps(d)) == d


def test_round_trip_restores_tuples_enums_and_nested_cfgs():
    opt = OptimizeCfg.from_yaml(NON_DEFAULT[4].to_yaml())
    assert opt.method is OptimizerMethod.ANNEAL and type(opt.temperature) is tuple
    assert isinstance(opt.energy, EnergyCfg) and opt.energy.contacts_per_group is None
    sim = SimCfg.from_json(NON_DEFAULT[7].to_json())
    assert sim.protocol.shake_axes == ((0.0, 0.0, 1.0),) and type(sim.protocol.shake_axes[0]) is tuple
    assert sim.backend.name is Backend.MUJOCO_WARP and sim.contact.condim is None
    e = EnergyCfg.from_json(NON_DEFAULT[0].to_json())
    assert e.table == ((0.0, 0.0, 1.0), 0.02) and e.extra_contact_groups == ("index", "thumb")
    assert e.contacts_per_group == {"thumb": 2, "palm": 0} and e.contact_set is ContactSet.PRECISION
    assert InitCfg.from_yaml(NON_DEFAULT[1].to_yaml()).roll == (-0.5, 0.5)
    assert ValidityCfg.from_json(NON_DEFAULT[3].to_json()).max_fc == math.inf


def test_missing_keys_take_the_defaults():
    assert SimCfg.from_yaml("contact:\n  gap: 0.01\n") == SimCfg(contact=ContactCfg(gap=0.01))
    assert OptimizeCfg.from_json('{"energy": {"w_pen": 120}}').energy == EnergyCfg(w_pen=120)
    assert RegionCfg.from_yaml("") == RegionCfg() and SimCfg.from_dict({}) == SimCfg()


def test_unknown_keys_are_refused_with_the_key_and_the_cfg():
    with pytest.raises(ConfigError, match=r"OptimizeCfg has no field 'lr'"):
        OptimizeCfg.from_dict({"lr": 0.1})
    with pytest.raises(ConfigError, match=r"ContactCfg has no field 'contact_gap'"):
        SimCfg.from_yaml("contact:\n  contact_gap: 0.01\n")
    with pytest.raises(ConfigError, match=r"SimCfg has no field 'dt'"):  # the flat name: fields live in groups
        SimCfg.from_json('{"dt": 0.002}')
    with pytest.raises(ConfigError, match=r"RenderCfg has no field 'fov'"):
        RegionCfg.from_dict({"render": {"fov": 30}})


def test_wrong_types_and_bad_text_are_refused():
    with pytest.raises(ConfigError, match=r"PhysicsCfg\.dt must be a finite number > 0, got 'fast'"):
        SimCfg.from_json('{"physics": {"dt": "fast"}}')
    with pytest.raises(ConfigError, match=r"SimCfg\.physics must be a PhysicsCfg"):
        SimCfg(physics="fast")
    with pytest.raises(ConfigError, match=r"EnergyCfg\.from_dict expects a mapping"):
        EnergyCfg.from_yaml("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        InitCfg.from_yaml("distance: [0, 1\n")
    with pytest.raises(ConfigError, match="not valid JSON"):
        InitCfg.from_json('{"distance": ')
    with pytest.raises(ConfigError, match="no such settings file"):
        SimCfg.from_yaml("missing_settings.yaml")
    with pytest.raises(ConfigError, match=r"OptimizeCfg\.n_iters must be an integer >= 0, got '300'"):
        OptimizeCfg.from_yaml("n_iters: '300'\n")


def test_options_are_string_enums():
    cfg = OptimizeCfg(method="anneal")
    assert cfg.method is OptimizerMethod.ANNEAL and cfg.method == "anneal"
    assert str(cfg.method) == "anneal" and f"{cfg.method}" == "anneal" and json.dumps(cfg.method) == '"anneal"'
    assert {"anneal": 1}[cfg.method] == 1  # hashes as its string
    assert isinstance(Protocol.SEQUENTIAL, str) and SimCfg().protocol.order == "sequential"
    assert RegionCfg().score is FaceScore.VISIBLE_FRACTION and EnergyCfg().object_sample_method is SampleMethod.FPS
    assert InitCfg().roll is RollMode.AUTO and ContactScheme.SMALL_PART_PALM == "small_part_palm"
    with pytest.raises(ValueError, match=r"mode must be one of \['auto', 'uniform'\], got 'spin'"):
        RollMode.parse("spin", "mode")
    assert issubclass(Failure, OptionEnum) and Failure.SUCCESS == "success"
    import ifg_warp.sim

    assert ifg_warp.sim.Failure is Failure and ifg_warp.Failure is Failure


def test_overrides_take_dotted_paths_and_partial_groups():
    base = SimCfg()
    cfg = base.override({"contact.gap": 0.01, "physics.dt": 0.002, "protocol": {"order": "separate"}})
    assert cfg.contact.gap == 0.01 and cfg.physics.dt == 0.002 and cfg.protocol.order is Protocol.SEPARATE
    assert cfg.protocol.lift_height == base.protocol.lift_height  # a group mapping updates only what it names
    assert base == SimCfg()  # the original is untouched
    opt = OptimizeCfg().override(parse_overrides(["energy.w_pen=150", "method=anneal", "init.distance=(0, 0.01)",
                                                  "energy.contacts_per_group={'thumb': 1}", "init.roll=uniform"]))
    assert opt.energy.w_pen == 150 and opt.method is OptimizerMethod.ANNEAL and opt.init.distance == (0.0, 0.01)
    assert opt.energy.contacts_per_group == {"thumb": 1} and opt.init.roll is RollMode.UNIFORM
    with pytest.raises(ConfigError, match=r"ContactCfg has no field 'gapp'"):
        base.override({"contact.gapp": 0.01})
    with pytest.raises(ConfigError, match=r"ContactCfg\.gap must be"):
        base.override({"contact.gap": -1.0})
    with pytest.raises(ConfigError, match="is not a nested Cfg"):
        base.override({"contact.gap.x": 1.0})
    with pytest.raises(ConfigError, match="path.to.field=value"):
        parse_overrides(["energy.w_pen"])


def test_dataclasses_replace_checks_too():
    cfg = SimCfg()
    finer = dataclasses.replace(cfg, physics=dataclasses.replace(cfg.physics, dt=0.002))
    assert finer.physics.dt == 0.002 and cfg.physics.dt == 0.004
    with pytest.raises(ConfigError, match=r"PhysicsCfg\.dt"):
        dataclasses.replace(cfg.physics, dt=-0.002)
    with pytest.raises(ConfigError, match=r"OptimizeCfg\.lr_rot"):
        dataclasses.replace(OptimizeCfg(), lr_rot=float("nan"))


NAN, INF = float("nan"), float("inf")
BAD = [
    # (Cfg, field, value): one refusal per kind of bad value (NaN, inf, negative, zero where > 0, wrong type,
    # unknown option, inverted range, bad shape)
    (OptimizeCfg, "lr_pos", NAN), (OptimizeCfg, "lr_rot", -0.03), (OptimizeCfg, "lr_joint", 0.0),
    (OptimizeCfg, "lr_final", INF), (OptimizeCfg, "beta1", 1.0), (OptimizeCfg, "beta2", -0.1),
    (OptimizeCfg, "temperature", (1.0, 0.8, 0)), (OptimizeCfg, "temperature", (0.0, 0.8, 25)),
    (OptimizeCfg, "anneal_step", (0.005, 1.5, 50)), (OptimizeCfg, "anneal_temperature", "hot"),
    (OptimizeCfg, "anneal_temperature", (18.0, 0.95)), (OptimizeCfg, "pregrasp_open", -0.1),
    (OptimizeCfg, "squeeze", NAN), (OptimizeCfg, "refine_iters", -1), (OptimizeCfg, "refine_lr_scale", 0.0),
    (OptimizeCfg, "refine_hand_spacing", INF), (OptimizeCfg, "refine_object_samples", 0),
    (OptimizeCfg, "refine_min_penetration", -1.0), (OptimizeCfg, "n_iters", 2.5), (OptimizeCfg, "n_iters", "300"),
    (OptimizeCfg, "method", "sgd"), (OptimizeCfg, "resample_every", 0), (OptimizeCfg, "resample_prob", 1.5),
    (OptimizeCfg, "small_part_iters_scale", 0.0), (OptimizeCfg, "progress", "yes"), (OptimizeCfg, "energy", 3),
    (EnergyCfg, "w_fc", -1.0), (EnergyCfg, "w_pen", NAN), (EnergyCfg, "w_table", INF), (EnergyCfg, "fc_iters", 0),
    (EnergyCfg, "n_object_samples", 0), (EnergyCfg, "contacts_per_group", {"thumb": -1}),
    (EnergyCfg, "contacts_per_group", {"thumb": 1.5}), (EnergyCfg, "contacts_per_group", ["thumb"]),
    (EnergyCfg, "n_extra_contacts", -1), (EnergyCfg, "table", ((0.0, 0.0, 0.0), 0.0)),
    (EnergyCfg, "table", ((0.0, 0.0, 1.0),)), (EnergyCfg, "table", ((0.0, 0.0, 1.0), NAN)),
    (EnergyCfg, "hand_sample_spacing", 0.0), (EnergyCfg, "contact_set", "pads"),
    (EnergyCfg, "object_sample_method", "random"), (EnergyCfg, "fc_min_force", 1.5),
    (EnergyCfg, "region_sample_fraction", -0.1), (EnergyCfg, "max_contact_query", 0.0),
    (EnergyCfg, "extra_contact_groups", "thumb"), (EnergyCfg, "small_part_extent", -1.0),
    (InitCfg, "inflate", -0.01), (InitCfg, "distance", (0.02, 0.0)), (InitCfg, "distance", (0.0, NAN)),
    (InitCfg, "tilt_deg", 200.0), (InitCfg, "roll", "spin"), (InitCfg, "roll", (1.0, -1.0)),
    (InitCfg, "elongation", 0.0), (InitCfg, "joint_noise", NAN), (InitCfg, "n_hull_samples", 0),
    (InitCfg, "n_candidates", True), (InitCfg, "approach_clearance", -0.02),
    (ValidityCfg, "max_penetration", -1.0), (ValidityCfg, "max_fc", NAN), (ValidityCfg, "check_hand_spacing", 0.0),
    (ValidityCfg, "check_object_samples", 0),
    (RegionCfg, "width", 0), (RegionCfg, "height", 12.5), (RegionCfg, "fov_deg", 180.0), (RegionCfg, "fov_deg", NAN),
    (RegionCfg, "elevation_deg", (70.0, 20.0)), (RegionCfg, "elevation_deg", (20.0, 100.0)),
    (RegionCfg, "fraction", 0.0), (RegionCfg, "min_component_frac", 2.0), (RegionCfg, "score", "area"),
    (RegionCfg, "selection", "best"), (RegionCfg, "kmeans", "yes"), (RegionCfg, "smooth_weight", -0.1),
    (RegionCfg, "smooth_iters", -1), (RegionCfg, "min_votes", 0), (RegionCfg, "render", "bright"),
    (RenderCfg, "ambient", 1.5), (RenderCfg, "background", (1.0, 1.0)), (RenderCfg, "background", (0.0, 0.0, 2.0)),
    (RenderCfg, "max_depth", 0.0), (RenderCfg, "cpu_threads", 0),
    (ShadeCfg, "key", 1.5), (ShadeCfg, "samples", 0), (ShadeCfg, "samples", 2.5), (ShadeCfg, "floor", "yes"),
    (ShadeCfg, "floor_color", (1.0, 1.0)), (ShadeCfg, "outline", -0.1),
    (PhysicsCfg, "dt", NAN), (PhysicsCfg, "iterations", 0), (PhysicsCfg, "solver", "pgs"),
    (PhysicsCfg, "integrator", "verlet"), (PhysicsCfg, "tolerance", 0.0),
    (ContactCfg, "condim", 5), (ContactCfg, "gap", -1.0), (ContactCfg, "impratio", INF),
    (ContactCfg, "hand_friction", -0.1), (ContactCfg, "timeconst", 0.0), (ContactCfg, "cone", "square"),
    (ObjectCfg, "density", 0.0), (ObjectCfg, "mass", -1.0), (ObjectCfg, "decompose", "maybe"),
    (ObjectCfg, "hull_max_vertices", 3), (ObjectCfg, "table_height", NAN), (ObjectCfg, "decompose_max_hulls", 0),
    (DriveCfg, "finger_effort", 0.0), (DriveCfg, "wrist_ke_lin", -1.0), (DriveCfg, "hand_gravcomp", 1),
    (ProtocolCfg, "order", "together"), (ProtocolCfg, "close_time", 0.0), (ProtocolCfg, "shake_axes", ((0, 0, 0),)),
    (ProtocolCfg, "shake_axes", ((1.0, 0.0),)), (ProtocolCfg, "shake_cycles", -1), (ProtocolCfg, "hold_time", -0.1),
    (SuccessCfg, "max_rot_change", INF), (SuccessCfg, "start_penetration_tol", -1.0),
    (SuccessCfg, "start_check_spacing", 0.0),
    (BackendCfg, "name", "physx"), (BackendCfg, "cpu_workers", 0), (BackendCfg, "graph_steps", 5),
    (BackendCfg, "copy_spacing", NAN), (BackendCfg, "gpu_jacobian", "csr"), (BackendCfg, "nconmax", 2.5),
    (BackendCfg, "cuda_graph", None),
    (SimCfg, "physics", "fast"),
    (LabelProposalCfg, "url", ""), (LabelProposalCfg, "timeout_s", 0.0), (LabelProposalCfg, "max_labels", 0),
    (LabelProposalCfg, "temperature", -1.0),
    (MaskCorruption, "erode_px", -1), (MaskCorruption, "drop_prob", 2.0), (MaskCorruption, "occluder_frac", (0.4, 0.2)),
    (MaskCorruption, "blob_frac", (0.0, 1.5)),
]


@pytest.mark.parametrize("C,field,value", BAD, ids=[f"{c.__name__}.{f}={v!r}" for c, f, v in BAD])
def test_bad_values_are_refused_naming_the_field(C, field, value):
    with pytest.raises(ValueError, match=rf"^{C.__name__}\.{field} must be .*, got ") as e:
        C(**{field: value})
    assert isinstance(e.value, ConfigError)
    if C is RegionCfg:
        assert isinstance(e.value, RegionError)  # also the error type of propose_regions


def test_the_message_names_the_value_and_what_is_expected():
    with pytest.raises(ConfigError) as e:
        OptimizeCfg(lr_pos=float("nan"))
    assert str(e.value) == "OptimizeCfg.lr_pos must be a finite number > 0, got nan"
    with pytest.raises(ConfigError) as e:
        InitCfg(distance=(0.02, 0.0))
    assert str(e.value) == "InitCfg.distance must be (min, max) finite numbers with min <= max, got (0.02, 0.0)"
    with pytest.raises(ConfigError) as e:
        SimCfg(backend={"name": "physx"})
    assert str(e.value) == "BackendCfg.name must be one of ['auto', 'mujoco_c', 'mujoco_warp'], got 'physx'"


def test_accepted_values_are_normalised():
    cfg = OptimizeCfg(n_iters=300.0, init={"distance": [0, 0.02]}, energy=EnergyCfg(table=(np.array([0, 0, 2]), 0)))
    assert cfg.n_iters == 300 and type(cfg.n_iters) is int and cfg.init.distance == (0.0, 0.02)
    assert cfg.energy.table == ((0.0, 0.0, 2.0), 0.0)
    assert BackendCfg(nconmax=np.int64(64)).nconmax == 64 and ValidityCfg(max_fc=math.inf).max_fc == math.inf


def test_optimize_refuses_a_nan_learning_rate_before_any_step():
    """A NaN or negative step size would return the unoptimised start as if optimised: construction refuses it,
    and a field set in place afterwards is refused by ``optimize`` (``OptimizeCfg.validate``)."""
    from ifg_warp import load_object, optimize

    box = load_object(trimesh.creation.box(extents=(0.05, 0.05, 0.1)), name="box")
    with pytest.raises(ConfigError, match=r"OptimizeCfg\.lr_pos"):
        optimize(box, None, n_grasps=2, cfg=OptimizeCfg(lr_pos=float("nan")), device="cpu")
    cfg = OptimizeCfg(n_iters=2)
    cfg.lr_pos = float("nan")
    with pytest.raises(ConfigError, match=r"OptimizeCfg\.lr_pos"):
        optimize(box, None, n_grasps=2, cfg=cfg, device="cpu")
    cfg = OptimizeCfg(n_iters=2)
    cfg.init.roll = (1.0, -1.0)  # a nested Cfg edited in place is checked again too
    with pytest.raises(ConfigError, match=r"InitCfg\.roll"):
        optimize(box, None, n_grasps=2, cfg=cfg, device="cpu")


def test_evaluate_and_propose_regions_check_fields_set_in_place():
    from ifg_warp import evaluate, propose_regions
    from ifg_warp.sim import box_cage_grasp

    box, grasp = box_cage_grasp()
    cfg = SimCfg()
    cfg.physics.dt = -0.004
    with pytest.raises(ConfigError, match=r"PhysicsCfg\.dt"):
        evaluate(grasp, box, tasks=("lift",), perturbations=0, cfg=cfg, device="cpu")
    rcfg = RegionCfg()
    rcfg.render.ambient = 2.0
    with pytest.raises(ConfigError, match=r"RenderCfg\.ambient"):
        propose_regions(box, "box", cfg=rcfg)
