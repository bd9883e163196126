"""The installed benchmarks (``ifg-warp bench NAME``): the subcommands, each cheap benchmark at a tiny size with the
JSON header every run writes, the dotted-path overrides, and docs/benchmarks.md regenerated from docs/bench/."""

import dataclasses
import datetime
import enum
import json
from pathlib import Path

import pytest

import ifg_warp
from ifg_warp.bench import BENCHMARKS, BenchConfigError, apply_overrides
from ifg_warp.bench.common import lookup, resolve_path
from ifg_warp.bench.report import FILES, render
from ifg_warp.config_io import ConfigIO
from ifg_warp.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_bench_help_lists_every_benchmark(capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in BENCHMARKS:
        assert name in out, name
    assert len(BENCHMARKS) == 18


def _run(tmp_path, name: str, *args: str) -> dict:
    out = tmp_path / f"{name}.json"
    assert main(["bench", name, "--device", "cpu", *args, "--out", str(out)]) == 0
    assert not list(tmp_path.glob("*.tmp"))  # written atomically
    d = json.loads(out.read_text())
    assert d["benchmark"] == name.replace("-", "_")
    datetime.datetime.fromisoformat(d["date"])
    assert d["device"] == "cpu" and d["device_name"] == "CPU" and "card" not in d and d["host"]["cpu_count"] >= 1
    assert d["versions"]["ifg_warp"] == ifg_warp.__version__
    for lib in ("warp", "newton", "mujoco", "mujoco_warp", "numpy", "python"):
        assert d["versions"][lib], lib
    assert d["config"]["benchmark"]["out"] == str(out) and d["config"]["benchmark"]["device"] == "cpu"
    assert d["rows"]
    return d


def test_quality_and_throughput_record_their_overrides(tmp_path):
    d = _run(tmp_path, "quality", "--batch", "2", "--objects", "hammer", "--no-whole", "--no-warmup",
             "--set", "n_iters=2", "refine_iters=1", "energy.w_pen=150")
    (r,) = d["rows"]
    assert (r["object"], r["part"], r["region"], r["batch"], r["iters"], r["refine_iters"]) == \
        ("hammer", "handle", "region", 2, 2, 1)
    assert d["config"]["optimize"]["energy"]["w_pen"] == 150.0 and d["config"]["benchmark"]["set"] == \
        ["n_iters=2", "refine_iters=1", "energy.w_pen=150"]
    assert 0.0 <= r["valid_fraction"] <= 1.0 and r["grasps_per_s"] > 0
    d = _run(tmp_path, "optimize-throughput", "--batch", "2", "--objects", "screwdriver", "--no-warmup", "--set", "n_iters=2")
    assert [(r["object"], r["region"]) for r in d["rows"]] == [("screwdriver", "region")]


def test_regions_device_pipeline_matches_host_reference(tmp_path):
    d = _run(tmp_path, "regions", "--views", "4", "--res", "32", "--faces", "2000", "--repeats", "1")
    assert [(r["kind"], r["path"]) for r in d["rows"]] == [("cold", "device"), ("warm", "device"), ("warm", "host_reference")]
    assert d["matches_reference"] is True and d["rays"] == 4 * 32 * 32
    assert d["warm_mean"]["total_s"] > 0 and 0.0 < d["warm_mean"]["area_iou"] <= 1.0


def test_segment_finds_parts_with_labels_hidden(tmp_path):
    """Two built-in objects with their labels hidden: the geometric segmenter's regions overlap the true parts."""
    d = _run(tmp_path, "segment", "--objects", "mug", "knife", "--views", "24", "--res", "96")
    assert [(r["object"], r["part"]) for r in d["rows"]] == [("mug", "handle"), ("knife", "handle"), ("knife", "blade")]
    assert all(r["segmenter"] == "geometric" and r["area_iou"] >= 0.8 for r in d["rows"])
    assert d["median_area_iou"] == sorted(r["area_iou"] for r in d["rows"])[1]


def test_segment_real_measures_the_real_set_and_names_what_it_skips(tmp_path, monkeypatch):
    """``--real``: the real-set's labelled parts, the prompt being the label; objects whose package is missing are
    skipped and named (the myosuite mug here, its package treated as missing)."""
    from ifg_warp.objects import real_set

    installed = real_set.package_available
    monkeypatch.setattr(real_set, "package_available", lambda p: p != "myosuite" and installed(p))
    d = _run(tmp_path, "segment", "--real", "--objects", "mug_mujoco", "mug", "--views", "24", "--res", "96")
    assert d["real"] is True and d["skipped"] == ["mug"]
    (r,) = d["rows"]
    assert (r["object"], r["part"], r["matched"], r["segmenter"]) == ("mug_mujoco", "handle", ["handle"], "geometric")
    assert r["part_area_iou"] >= 0.85 and r["area_iou"] >= 0.7
    assert d["median_part_area_iou"] == r["part_area_iou"]
    from ifg_warp.bench import run
    from ifg_warp.bench.segment import SegmentBench

    for kw, what in (({"objects": ("stanford_bunny",)}, "unlabelled"), ({"soften": 2}, "--soften")):
        with pytest.raises(BenchConfigError, match=what):
            run(SegmentBench(real=True, out=tmp_path / "x.json", **kw))


def test_sim_throughput_box_cage_holds(tmp_path):
    d = _run(tmp_path, "sim-throughput", "--grasps", "1", "--perturbations", "0", "--no-warmup", "--set", "dt=0.004")
    (r,) = d["rows"]
    assert r["backend"] == "mujoco_c" and r["n_trials"] == 2 and r["dt"] == 0.004 and r["protocol"] == "sequential"
    assert r["success_rate"] == {"lift": 1.0, "pick_shake": 1.0}  # the known case holds
    assert lookup_cfg(d["config"]["sim"], "dt") == 0.004


def test_scene_build_and_sim_agreement(tmp_path):
    d = _run(tmp_path, "scene-build", "--worlds", "2", "--repeats", "1")
    (r,) = d["rows"]
    assert r["worlds"] == 2 and r["build_s"] > 0 and d["custom_values"]
    d = _run(tmp_path, "sim-agreement", "--grasps", "1", "--objects", "box_cage",
             "--settings", '{"ref": {}, "dt2ms": {"dt": 0.002}}')
    (r,) = d["rows"]
    assert r["ref"]["agree_lift"] == r["ref"]["agree_pick_shake"] == 1.0  # the reference agrees with itself
    assert lookup_cfg(d["config"]["sim[dt2ms]"], "dt") == 0.002 and lookup_cfg(d["config"]["sim[ref]"], "dt") == 0.004
    assert set(d["mean"]) == {"ref", "dt2ms"}


def test_throughput_times_whole_dataset_units(tmp_path):
    """``bench throughput`` on one tiny unit (every grasp simulated): the stages sum to the unit's wall time, the
    simulation's own split sums to its total, and the validated count is the shard's trial-0 Lift successes."""
    import numpy as np

    from ifg_warp.dataset import read_shard
    from ifg_warp.sim.evaluation import SCENE_BUILD_STAGES, TIMING_STAGES

    shards = tmp_path / "units"
    d = _run(tmp_path, "throughput", "--batch", "3", "--perturbations", "1", "--objects", "mug", "--shards", str(shards),
             "--set", "optimize.n_iters=8", "optimize.refine_iters=0", "n_views=4", "keep_invalid=True",
             "sim.object.decompose=never")
    (r,) = d["rows"]
    assert (r["object"], r["part"], r["grasps"], r["simulated"], r["trials"]) == ("mug", "handle", 3, 3, 3 * 2 * 2)
    assert d["grasps"] == 3 and d["perturbations"] == 1 and d["config"]["dataset"]["keep_invalid"] is True
    w = d["warmup"]
    assert set(w) == {"unit_s", "unit_object", "decompose_s", "stages_s", "simulation"} and w["unit_s"] > 0
    assert sum(w["stages_s"].values()) <= w["unit_s"] and w["simulation"]["total_s"] > 0
    stages = ("load_s", "region_s", "optimize_s", "scene_build_s", "simulate_s", "write_s")
    assert all(r[k] >= 0 for k in stages)
    assert abs(sum(r[k] for k in stages) - r["wall_s"]) <= 0.02 * r["wall_s"] + 0.05  # nothing left out
    sim = r["simulation"]
    assert sum(sim[k] for k in TIMING_STAGES) == pytest.approx(sim["total_s"], rel=1e-9)
    assert sim["scene_build_s"] == pytest.approx(sum(sim[k] for k in SCENE_BUILD_STAGES), rel=1e-9)
    assert sim["scene_build_s"] == pytest.approx(r["scene_build_s"], rel=1e-9) and sim["model_s"] > 0
    assert r["scene_build_s"] + r["simulate_s"] == pytest.approx(sim["total_s"], abs=0.05)
    shard = read_shard(shards / "shards" / f"{r['unit_id']}.h5", r["unit_id"])
    lift = shard.attrs["tasks"].index("lift")
    assert r["validated"] == int(np.count_nonzero(shard.arrays["eval/success"][:, lift, 0]))
    assert r["validated_per_s"] == pytest.approx(r["validated"] / r["wall_s"])
    m = d["mean"]
    assert m["units"] == m["objects"] == 1 and m["validated_per_s"] == pytest.approx(r["validated_per_s"])
    assert sum(m["share"].values()) == pytest.approx(r["stage_sum_s"] / r["wall_s"])


def test_clutter_runs_every_scene_chain_and_averages_its_rows(tmp_path, capsys):
    """``bench clutter`` on two tiny scenes, the second added by a resumed run (``--resume``: the first file's row
    kept as it was, none duplicated by a further resume, other options refused): one row per scene with its prompt,
    region and the three runs; every share in [0, 1]; the simulated grasps as asked; the means are the means of the
    rows, the pooled Lift the success over every simulated grasp."""
    import numpy as np

    from ifg_warp.bench.clutter import RUN_KEYS, RUNS, SIM_KEYS

    opts = ("--grasps", "2", "--simulate", "2", "--n-views", "4", "--size", "64", "--no-warmup", "--set", "n_iters=5",
            "refine_iters=0", "--sim-set", "object.decompose=never")
    first = _run(tmp_path, "clutter", "--scenes", "1", *opts)
    assert [r["seed"] for r in first["rows"]] == [0]
    d = _run(tmp_path, "clutter", "--scenes", "2", "--resume", *opts)
    assert [r["seed"] for r in d["rows"]] == [0, 1] and d["rows"][0] == first["rows"][0]
    assert d["config"]["benchmark"]["scenes"] == 2 and d["elapsed_s"] > first["elapsed_s"] and d["date"] == first["date"]
    assert _run(tmp_path, "clutter", "--scenes", "2", "--resume", *opts)["rows"] == d["rows"]  # nothing left to run
    capsys.readouterr()
    assert main(["bench", "clutter", "--device", "cpu", "--scenes", "3", "--resume", *opts[:-1], "object.mass=1.0",
                 "--out", str(tmp_path / "clutter.json")]) == 1
    err = capsys.readouterr().err
    assert "--resume" in err and "config.benchmark.sim_set" in err, err
    assert json.loads((tmp_path / "clutter.json").read_text())["rows"] == d["rows"]  # refused before any work
    assert d["runs"] == list(RUNS) and d["goal"]["lift_prompted"] == 0.4
    shares = ("valid_fraction", "contacts_on_target", "contacts_on_part", "valid_contacts_on_part",
              "grasps_mostly_on_part")
    for r in d["rows"]:
        assert r["prompt"] == f"the {r['part']} of the {r['target']}" and r["prompt_target"] == r["target"]
        assert r["target"] in r["objects"] and 3 <= len(r["objects"]) <= 4 and 0.0 <= r["region_iou"] <= 1.0
        assert set(r["drift_m"]) == set(r["objects"]) - {r["target"]} and r["region_s"] > 0 and r["control_s"] > 0
        assert 0 < r["control_timings"]["total_s"] <= r["control_s"]  # the control trial's evaluate, split
        assert set(r["runs"]) == set(RUNS)
        for q in r["runs"].values():
            assert q["grasps"] == 2 and q["optimize_s"] > 0 and q["scene_penetration_mm_max"] >= 0
            assert all(np.isnan(q[k]) or 0.0 <= q[k] <= 1.0 for k in shares)
            assert q["contacts_on_part"] <= q["contacts_on_target"]
            s = q["sim"]
            assert s["simulated"] == 2 and sum(s["reasons"].values()) == 2
            assert all(np.isnan(s[k]) or 0.0 <= s[k] <= 1.0 for k in SIM_KEYS if k != "simulate_s")
            assert s["lift"] == pytest.approx(s["reasons"].get("success", 0) / 2)
            assert s["disturbed_beyond_drift"] <= s["disturbed"] <= s["touched"]
            assert set(s["max_displacement_m"]) == set(r["drift_m"])
    m = d["mean"]
    assert m["scenes"] == 2 and m["region_iou"] == pytest.approx(np.mean([r["region_iou"] for r in d["rows"]]))
    calm = [r for r in d["rows"] if max(r["drift_m"].values()) <= 0.01]
    assert m["still_scenes"]["seeds"] == [r["seed"] for r in calm]
    for kind in RUNS:
        qs = [r["runs"][kind] for r in d["rows"]]
        if calm:
            assert m["still_scenes"][f"{kind}_disturbed"] == pytest.approx(
                np.mean([r["runs"][kind]["sim"]["disturbed"] for r in calm]))
        for k in RUN_KEYS:
            vals = [q[k] for q in qs if not np.isnan(q[k])]
            assert (np.isnan(m[kind][k]) and not vals) or m[kind][k] == pytest.approx(np.mean(vals)), (kind, k)
        for k in SIM_KEYS:
            vals = [q["sim"][k] for q in qs if not np.isnan(q["sim"][k])]
            assert (np.isnan(m[kind]["sim"][k]) and not vals) or m[kind]["sim"][k] == pytest.approx(np.mean(vals))
        assert m[kind]["sim"]["simulated"] == 4
        assert m[kind]["sim"]["lift_pooled"] == pytest.approx(np.mean([q["sim"]["lift"] for q in qs]))


def lookup_cfg(cfg: dict, leaf: str):
    """A leaf field of a recorded (possibly nested) config dict."""
    if leaf in cfg:
        return cfg[leaf]
    (v,) = [lookup_cfg(sub, leaf) for sub in cfg.values() if isinstance(sub, dict) and _has(sub, leaf)]
    return v


def _has(cfg: dict, leaf: str) -> bool:
    return leaf in cfg or any(isinstance(v, dict) and _has(v, leaf) for v in cfg.values())


def test_energy_and_optimizer_profile_at_tiny_sizes(tmp_path):
    d = _run(tmp_path, "energy", "--batch", "2", "--stages", "fk", "--repeats", "1", "--faces", "300")
    (r,) = d["rows"]
    assert (r["batch"], r["stage"]) == (2, "fk") and r["warp_fwd_s"] > 0 and r["torch_fwd_bwd_s"] > 0
    assert d["versions"]["torch"] and d["object_faces"] <= 400
    d = _run(tmp_path, "profile-optimize", "--batch", "2", "--iters", "2")
    (r,) = d["rows"]
    assert r["ms_per_step_graph_True"] > 0 and r["ms_per_step_graph_False"] > 0 and "kernels" not in r  # CUDA-only


def test_bad_options_fail_before_any_work(tmp_path, capsys):
    """A refused option ends ``ifg-warp bench`` with status 1 and one line naming it, before any work."""
    out = tmp_path / "q.json"
    for argv, what in ((["bench", "quality", "--set", "energy.w_nope=1"], "w_nope"),
                       (["bench", "quality", "--objects", "teapot"], "--objects"),
                       (["bench", "sim-throughput", "--grasps", "0"], "--grasps"),
                       (["bench", "sim-throughput", "--set", "dt=-1"], "dt"),
                       (["bench", "sim-agreement", "--settings", "{not json"], "--settings"),
                       (["bench", "throughput", "--batch", "0"], "--batch"),
                       (["bench", "throughput", "--set", "perturbations=-1"], "perturbations"),
                       (["bench", "clutter", "--scenes", "0"], "--scenes"),
                       (["bench", "clutter", "--objects", "teapot"], "--objects"),
                       (["bench", "clutter", "--set", "energy.w_nope=1"], "w_nope")):
        assert main([*argv, "--out", str(out)]) == 1, argv
        err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("Warp CUDA warning")]
        assert len(err) == 1 and err[0].startswith("ifg-warp: error: ") and what in err[0], (argv, err)
    assert not out.exists()


# ---------------------------------------------------------------------------------------------------------------------
# overrides (on small Cfgs of the same kind as the library's: nested ConfigIO dataclasses)


class Cone(enum.Enum):
    ELLIPTIC = "elliptic"
    PYRAMIDAL = "pyramidal"


@dataclasses.dataclass
class Contact(ConfigIO):
    gap: float = 0.005
    timeconst: float | None = 0.01


@dataclasses.dataclass
class Physics(ConfigIO):
    dt: float = 0.004
    cone: Cone = Cone.ELLIPTIC
    iterations: int = 50

    def __post_init__(self):
        if not self.dt > 0:
            raise ValueError(f"Physics.dt must be positive, got {self.dt}")


@dataclasses.dataclass
class Backend(ConfigIO):
    iterations: int | None = None
    solver: str = "newton"


@dataclasses.dataclass
class Nested(ConfigIO):
    physics: Physics = dataclasses.field(default_factory=Physics)
    contact: Contact = dataclasses.field(default_factory=Contact)
    backend: Backend = dataclasses.field(default_factory=Backend)
    axes: tuple = (1.0, 0.0)
    graph: bool = True


def test_overrides_follow_dotted_paths_into_nested_dataclasses():
    base = Nested()
    cfg = apply_overrides(base, ["contact.gap=0.002", "physics.dt=2e-3", "physics.cone=pyramidal", "backend.solver=cg",
                                 "axes=[0, 1]", "graph=False", "contact.timeconst=None"])
    assert cfg.contact.gap == 0.002 and cfg.physics.dt == 0.002 and cfg.physics.cone is Cone.PYRAMIDAL
    assert cfg.backend.solver == "cg" and cfg.axes == (0, 1) and cfg.graph is False and cfg.contact.timeconst is None
    assert base == Nested()  # a copy: the input stays as it was
    # a flattened path or a unique field name reaches the nested field as well
    assert apply_overrides(base, ["contact_gap=1"]).contact.gap == 1.0  # int -> float
    assert apply_overrides(base, {"timeconst": 0.02, "dt": 0.001}).physics.dt == 0.001
    assert resolve_path(base, "contact_gap") == "contact.gap" and lookup(base, "physics.iterations") == 50


def test_overrides_name_what_is_wrong():
    with pytest.raises(BenchConfigError, match="no field 'contact.nope'"):
        apply_overrides(Nested(), ["contact.nope=1"])
    with pytest.raises(BenchConfigError, match="ambiguous"):
        apply_overrides(Nested(), ["iterations=10"])
    with pytest.raises(BenchConfigError, match="KEY=VALUE"):
        apply_overrides(Nested(), ["dt"])
    with pytest.raises(BenchConfigError, match="expected a number"):
        apply_overrides(Nested(), ["contact.gap=abc"])
    with pytest.raises(BenchConfigError, match="expected an integer"):
        apply_overrides(Nested(), ["physics.iterations=2.5"])
    assert apply_overrides(Nested(), ["physics.iterations=1e2"]).physics.iterations == 100
    with pytest.raises(BenchConfigError, match=r"Nested.contact has \['contact.gap', 'contact.timeconst'\]"):
        apply_overrides(Nested(), ["contact.gapp=1"])
    with pytest.raises(BenchConfigError, match="expected one of"):
        apply_overrides(Nested(), ["physics.cone=square"])
    with pytest.raises(BenchConfigError, match="Physics.dt must be positive"):  # the dataclass's own validation
        apply_overrides(Nested(), ["physics.dt=-1"])


def test_overrides_on_the_library_configs():
    from ifg_warp.sim import SimCfg
    from ifg_warp.synthesis import OptimizeCfg

    o = apply_overrides(OptimizeCfg(), ["energy.w_pen=150", "init.n_candidates=1", "n_iters=10"])
    assert (o.energy.w_pen, o.init.n_candidates, o.n_iters) == (150.0, 1, 10)
    s = apply_overrides(SimCfg(), {"dt": 0.002, "cone": "pyramidal", "contact_gap": 0.1})
    cone = lookup(s, "cone")
    assert (lookup(s, "dt"), getattr(cone, "value", cone), lookup(s, "contact_gap")) == (0.002, "pyramidal", 0.1)
    with pytest.raises(BenchConfigError, match="protocol"):
        apply_overrides(SimCfg(), ["protocol=sideways"])


# ---------------------------------------------------------------------------------------------------------------------
# the report and the documents


def test_report_regenerates_the_committed_page():
    on_disk = {p.name for p in (ROOT / "docs" / "bench").iterdir()}
    named = {f for files in FILES.values() for f in files}
    assert on_disk == named, f"files without a table: {sorted(on_disk - named)}; tables without a file: {sorted(named - on_disk)}"
    assert render(ROOT / "docs" / "bench") == (ROOT / "docs" / "benchmarks.md").read_text(), \
        "docs/benchmarks.md is stale: run `ifg-warp bench report`"


def test_report_check_mode(tmp_path, capsys):
    out = tmp_path / "benchmarks.md"
    bench_dir = str(ROOT / "docs" / "bench")
    with pytest.raises(SystemExit, match="ifg-warp bench report"):
        main(["bench", "report", "--bench-dir", bench_dir, "--out", str(out), "--check"])
    assert main(["bench", "report", "--bench-dir", bench_dir, "--out", str(out)]) == 0
    assert main(["bench", "report", "--bench-dir", bench_dir, "--out", str(out), "--check"]) == 0
    assert "up to date" in capsys.readouterr().out
    assert main(["bench", "report", "--bench-dir", str(tmp_path / "missing"), "--out", str(out)]) == 1
    assert "--bench-dir" in capsys.readouterr().err


def test_bps_and_sampler_benchmarks_at_tiny_sizes(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("diffusers")
    from ifg_warp.bench.bps import BpsBench
    from ifg_warp.bench.bps import run as run_bps
    from ifg_warp.bench.sampler import SamplerBench
    from ifg_warp.bench.sampler import run as run_sampler

    d = run_bps(BpsBench(batch=(2,), n_points=64, repeats=1, out=tmp_path / "bps.json"))
    (row,) = d["rows"]
    assert row["batch"] == 2 and row["basis_points"] == 64 and row["max_abs_diff_m"] < 1e-5  # kernel == k-d tree
    d = run_sampler(SamplerBench(n=(4,), sample_steps=2, train_batch=8, repeats=1, out=tmp_path / "s.json"))
    sample, train = d["rows"]
    assert sample["kind"] == "sample" and sample["returned"] == 4 and sample["seconds"] > 0
    assert train["kind"] == "train" and train["batch"] == 8 and train["samples_per_s"] > 0
    assert d["config"]["diffusion"]["sample_steps"] == 2 and (tmp_path / "s.json").is_file()


def test_sampler_eval_at_a_tiny_size(tmp_path):
    """``bench sampler-eval`` end to end on one object (a unit per dataset, a tiny model, a few grasps): the rows of
    every stage and model, fractions in [0, 1], the Lift ratio = sampled / training-data Lift, the whole-object
    dataset's shards optimised without a region, and held-out views that training never rendered."""
    pytest.importorskip("torch")
    pytest.importorskip("diffusers")
    import math

    import numpy as np

    from ifg_warp.dataset import Manifest, read_shard
    from ifg_warp.sampler.data import view_seed

    work = tmp_path / "work"
    d = _run(tmp_path, "sampler-eval", "--objects", "mug", "--unseen", "--seeds", "1", "--grasps", "4", "--n", "3",
             "--views", "1", "--work", str(work), "--steps", "10", "--refine-steps", "2",
             "--set", "perturbations=1", "optimize.n_iters=8", "optimize.refine_iters=0", "keep_invalid=True",
             "sim.object.decompose=never", "n_views=4",
             "--train-set", "batch_size=8", "warmup_steps=2", "views_per_unit=2", "observation.width=64",
             "observation.height=48", "bps.n_points=64", "model.d_model=16", "model.heads=2", "model.layers=1",
             "min_label={'lift': 0.0}")
    rows = d["rows"]
    assert [(r["kind"], r["model"]) for r in rows] == [
        ("dataset", "part"), ("data", "part"), ("train", "part"), ("dataset", "whole"), ("data", "whole"),
        ("train", "whole"), ("sample", "part"), ("sample", "part+refined"), ("sample", "whole"),
        ("sample", "whole+refined")]
    assert d["scale"] == "CPU, tiny" and d["config"]["train"]["steps"] == 10 and d["config"]["dataset"]["perturbations"] == 1
    for r in rows:
        assert r["object"] == "mug" if r["kind"] in ("data", "sample") else True
        for q in ([r] if r["kind"] == "sample" else [r["simulated"], r["training"]] if r["kind"] == "data" else []):
            for k in ("lift", "lift_label", "pick_shake", "hit_rate", "touching", "functional", "within_max_penetration"):
                if k in q and not math.isnan(q[k]):
                    assert 0.0 <= q[k] <= 1.0, (r["kind"], k, q[k])
            assert q["median_penetration_mm"] >= 0
    for r in (r for r in rows if r["kind"] == "sample"):
        assert r["grasps"] == 3 and r["sample_s"] > 0 and r["grasps_per_s"] == pytest.approx(3 / r["sample_s"])
        assert r["functional"] <= min(r["lift"], r["hit_rate"]) and sum(r["lift_reasons"].values()) == 3
    for model in ("part", "whole"):
        m, (data,) = d["mean"][model], [r for r in rows if r["kind"] == "data" and r["model"] == model]
        (smp,) = [r for r in rows if r["kind"] == "sample" and r["model"] == model]
        assert m["train"]["lift"] == smp["lift"] and m["data_training"]["lift"] == data["training"]["lift"]
        if data["training"]["lift"]:
            assert m["lift_ratio"] == pytest.approx(smp["lift"] / data["training"]["lift"])
            assert m["goal_met"] == (m["lift_ratio"] >= 0.9)
        assert m["speedup"] == pytest.approx(m["sampler_grasps_per_s"] / data["optimiser_grasps_per_s"])
        assert "unseen" not in m
        # the refined samples: their own rows, scored against the same model's data
        r = d["mean"][f"{model}+refined"]
        assert r["data_training"] == m["data_training"] and 0.0 <= r["train"]["lift"] <= 1.0
    # the unguided dataset: optimised on the whole object, no region proposal
    man = Manifest.load(work / "data_whole")
    ((uid, rec),) = man.units.items()
    shard = read_shard(work / "data_whole" / rec["shard"], uid)
    assert (shard.attrs["label"], shard.attrs["segmenter"], shard.attrs["prompt"]) == ("whole", "none", "whole")
    assert shard.arrays["contact_on_region"].all()
    assert len(shard.arrays["region_faces"]) == len(np.unique(shard.arrays["region_faces"])) > 1000
    # held-out views: numbered after the training views of the object's seed-0 part unit
    (part_uid,) = Manifest.load(work / "data_part").units
    (smp,) = [r for r in rows if r["kind"] == "sample" and r["model"] == "part"]
    assert smp["views"] == [view_seed(part_uid, 2)]


def test_sampler_eval_refuses_what_sample_grasps_does_not_take(tmp_path):
    from ifg_warp.bench import run
    from ifg_warp.bench.sampler_eval import SamplerEvalBench

    for kw, what in (({"sample_set": ("no_such_option=3",)}, "no_such_option"), ({"unseen": ("mug",)}, "--unseen"),
                     ({"objects": ("teapot",)}, "--objects"), ({"set": ("region=whole",)}, "region")):
        with pytest.raises(BenchConfigError, match=what):
            run(SamplerEvalBench(out=tmp_path / "x.json", work=tmp_path / "w", **kw))
    assert not (tmp_path / "x.json").exists()
