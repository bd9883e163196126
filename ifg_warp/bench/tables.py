"""Markdown tables of the benchmark JSON files: one function per kind of table, used by :mod:`.report`."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

# ---------------------------------------------------------------------------------------------------------------------
# formatting

CPU_NAME = "CPU (the project's 2-core VM)"


def card(d: dict) -> str:
    name = d.get("device_name") or d.get("warp_device") or d.get("device") or "?"
    return CPU_NAME if name.lower() == "cpu" else name


def pct(v) -> str:
    return "-" if v is None or v != v else f"{v:.0%}"


def num(v, fmt: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and v != v) else format(v, fmt)


def table(head: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def rerun(*cmds: str) -> str:
    """The commands that remeasure a table, as a shell block that the documented-commands test does not run (a
    measurement takes minutes and writes into ``docs/bench/``; GPU rows need a GPU)."""
    return ("Rerun:\n\n<!-- not run: a measurement (minutes; it rewrites docs/bench; GPU rows need a GPU) -->\n```bash\n"
            + "\n".join(cmds) + "\n```\n")


def date_note(d: dict) -> str:
    return f"; date {str(d['date'])[:10]}" if d.get("date") else ""


def rows_of(d: dict) -> list[dict]:
    """A file's rows: ``rows``, or ``runs`` in the simulation files that have no header."""
    return d.get("rows") or d.get("runs") or []


# ---------------------------------------------------------------------------------------------------------------------
# tables


def energy_table(d: dict) -> str:
    rows = rows_of(d) or [dict(r, batch=B, stage=s) for B, res in d["batches"].items() for s, r in res.items()]
    out = []
    for r in rows:
        if r["stage"] == "energy+grad":
            out.append([r["batch"], "**energy + gradient**", "", num(r["warp_s"] * 1e3), "", num(r["torch_s"] * 1e3, ".1f"),
                        "", f"**{r['ratio']:.1f}x**"])
        else:
            out.append([r["batch"], r["stage"], num(r["warp_fwd_s"] * 1e3), num(r["warp_fwd_bwd_s"] * 1e3),
                        num(r["torch_fwd_s"] * 1e3), num(r["torch_fwd_bwd_s"] * 1e3), num(r["ratio_fwd"], ".1f"),
                        num(r["ratio_fwd_bwd"], ".1f")])
    note = f"\n_{d['note'][0].upper() + d['note'][1:]}._\n" if d.get("note") else ""
    return (f"Object {d['object']} ({d['object_faces']} faces), torch reference {d['torch_dtype']} on "
            f"{d.get('torch_device')}{date_note(d)}.\n\n"
            + table(["batch", "stage", "Warp fwd [ms]", "Warp fwd+grad [ms]", "torch fwd [ms]", "torch fwd+grad [ms]",
                      "ratio fwd", "ratio fwd+grad"], out) + note)


def optimize_cfg_line(rows: list[dict]) -> str:
    r0 = rows[0]
    its = sorted({(r["region"], r.get("contact_scheme"), r.get("iters_run") or r["iters"]) for r in rows if r.get("contact_scheme")})
    steps = f"{r0['iters']} optimisation steps"
    if any(s != "default" for _, s, _ in its):
        steps += " (small-part scheme: " + ", ".join(sorted({f"{n} steps" for _, s, n in its if s != "default"})) + ")"
    ref = (f"dense refinement {r0['refine_iters']} steps on grasps invalid or deeper than "
           f"{r0['refine_min_penetration'] * 1e3:g} mm" if r0.get("refine_iters") else "no dense refinement")
    return f"`OptimizeCfg` defaults: {r0['method']}, {steps}, {ref}, {r0['init_candidates']} initial candidates per grasp; seed 0"


def quality_table(d: dict, region: str | None = None) -> str:
    rows = [r for r in rows_of(d) if region is None or r["region"] == region]
    by_group = any("valid_contacts_on_region_by_group" in r for r in rows)
    head = ["object", "part", "region", "batch", "contact scheme", "valid", "median max pen. [mm]",
            "median contact dist. [mm]", "valid contacts on region", "valid contacts on true part", "grasps/s",
            "valid grasps/s"] + (["on region per group (index / middle / ring / thumb / palm)"] if by_group else [])
    out = []
    for r in rows:
        obj = r["object"] + (f" x{r['scale']:g}" if r.get("scale", 1.0) != 1.0 else "")
        line = [obj, r["part"], r["region"], r["batch"], r.get("contact_scheme") or "-", pct(r["valid_fraction"]),
                num(r["median_max_penetration_mm"]), num(r["median_contact_distance_mm"]), pct(r["valid_contacts_on_region"]),
                pct(r["valid_contacts_on_true_part"]), num(r["grasps_per_s"], ".1f"), num(r["valid_grasps_per_s"], ".1f")]
        if by_group:
            g = r.get("valid_contacts_on_region_by_group", {})
            line.append(" / ".join(pct(g[k]) if k in g else "-" for k in ("index", "middle", "ring", "thumb", "palm")))
        out.append(line)
    ov = d.get("overrides") or []
    return (optimize_cfg_line(rows) + (f"; overrides `{' '.join(ov)}`" if ov else "") + date_note(d) + ".\n\n" + table(head, out))


def throughput_table(d: dict, base: dict | None) -> str:
    """Valid grasps/s per (object, batch), and the same without the refinement when ``base`` is given."""
    ref = {(r["object"], r["batch"]): r for r in rows_of(base)} if base else {}
    head = ["object", "part", "batch", "valid", "median max pen. [mm]", "grasps/s", "**valid grasps/s**"]
    if ref:
        head += ["valid grasps/s, refine_iters=0", "cost of the refinement"]
    out = []
    for r in rows_of(d):
        line = [r["object"], r["part"], r["batch"], pct(r["valid_fraction"]), num(r["median_max_penetration_mm"]),
                num(r["grasps_per_s"], ",.0f"), f"**{r['valid_grasps_per_s']:,.0f}**"]
        b = ref.get((r["object"], r["batch"]))
        if ref:
            line += [num(b["valid_grasps_per_s"], ",.0f"), f"{1 - r['valid_grasps_per_s'] / b['valid_grasps_per_s']:.0%}"] if b else ["-", "-"]
        out.append(line)
    return optimize_cfg_line(rows_of(d)) + date_note(d) + ".\n\n" + table(head, out)


def regions_table(files: list[dict]) -> str:
    out = []
    for d in files:
        c, w, h = d["cold"], d["warm_mean"], d.get("reference_warm_mean")
        out.append([card(d), f"{d['views']} x {d['width']}x{d['height']}", f"{d['faces']:,}", num(c["total_s"], ".3f"),
                    f"**{w['total_s']:.3f}**", num(w["render_s"], ".3f"), num(w["segment_s"], ".3f"), num(w["clean_s"], ".3f"),
                    num(w["deproject_vote_s"], ".3f"), num(w["area_iou"]), num(h["total_s"], ".3f") if h else "-",
                    {True: "yes", False: "**no**"}.get(d.get("matches_reference"), "-")])
    return table(["card", "views x resolution", "faces", "cold [s]", "warm [s]", "render", "segment", "clean",
                   "deproject + vote", "area IoU", "host reference, warm [s]", "same region"], out)


def segment_table(files: list[dict]) -> str:
    """Per object part: the region's and the matched part's area IoU in each file (objects as built, softened)."""
    keys = [(r["object"], r["part"]) for r in rows_of(files[0])]
    by = [{(r["object"], r["part"]): r for r in rows_of(d)} for d in files]
    head = ["object", "part"]
    for d in files:
        tag = f"softened, {d['width']} px" if d.get("soften") else f"as built, {d['width']} px"
        head += [f"region ({tag})", f"part ({tag})"]
    out = []
    for k in keys:
        line = [k[0].replace("_", " "), k[1]]
        for b in by:
            r = b.get(k)
            if r is None:
                line += ["-", "-"]
            else:
                line += [num(r["area_iou"]) + (" (not found)" if r.get("error") else ""), num(r.get("part_area_iou"))]
        out.append(line)
    last = ["**median**", ""]
    for d in files:
        last += [f"**{d['median_area_iou']:.2f}**", num(d.get("median_part_area_iou"))]
    out.append(last)
    return f"CPU{date_note(files[0])}.\n\n" + table(head, out)


def segment_real_table(d: dict) -> str:
    """Per labelled part of the real-mesh set: the prompt, the part it matched, the region's and the part's area IoU
    and the parts found; the objects skipped for a missing package named below."""
    out = []
    for r in rows_of(d):
        iou = num(r["area_iou"]) + (" (not found)" if r.get("error") else "")
        out.append([r["object"].replace("_", " "), r["part"], ", ".join(r.get("matched") or []) or "-", iou,
                    num(r.get("part_area_iou")), ", ".join(r.get("parts_found") or []), f"{r['faces']:,}"])
    out.append(["**median**", "", "", f"**{d['median_area_iou']:.2f}**", f"**{num(d.get('median_part_area_iou'))}**",
                "", ""])
    skipped = d.get("skipped") or []
    note = f"\n\nSkipped (package not installed): {', '.join(skipped)}.\n" if skipped else "\n"
    return (f"CPU, {d['views']} views at {d['width']} px{date_note(d)}.\n\n"
            + table(["object", "prompt", "matched", "region", "part", "parts found", "faces"], out).rstrip("\n") + note)


def sim_rows_table(items: list[tuple[str, dict]]) -> str:
    """Simulation throughput rows: (label, file) pairs, every row of each file."""
    out = []
    for label, d in items:
        for r in rows_of(d):
            sr = r.get("success_rate", {})
            wpb = r.get("worlds_per_batch") or r.get("batch")
            out.append([label, r["grasps"], f"{r['n_trials']:,}", f"{r.get('batches', 1)} x {wpb:,}",
                        f"**{r['trials_per_s']:,.0f}**", num(r["trials_per_s_wall"], ",.0f"), num(r.get("step_ms")),
                        num(r.get("build_s"), ".1f"), pct(sr.get("lift")), pct(sr.get("pick_shake")),
                        r.get("capacity_overflow_runs", "-")])
    return table(["run", "grasps", "trials", "batches x worlds", "trials/s", "trials/s (wall)", "ms per step",
                   "one-off build [s]", "Lift", "P&S", "overflowed runs"], out)


def sim_setup(d: dict) -> str:
    r = rows_of(d)[0]
    st = r.get("settings") or d.get("settings") or {}
    backend = r.get("backend") or d.get("backend") or st.get("backend")
    steps = ", ".join(f"{t} {n}" for t, n in (r.get("steps_per_trial") or {}).items())
    jac = f", constraint Jacobian {st.get('gpu_jacobian')}, CUDA graph {r.get('graph_used')}" if backend == "mujoco_warp" else ""
    return f"{backend}, dt {r.get('dt')} s, protocol {r.get('protocol')} (steps per run: {steps}){jac}"


def scene_build_table(files: list[dict]) -> str:
    out = []
    for d in files:
        for r in rows_of(d):
            out.append([card(d), f"{r['worlds']:,}", num(r["build_s"]), num(r["build_s_per_copy_remap"]), f"{r['speedup']:.2f}x",
                        num(r.get("solver_s")), num(r.get("solver_s_put_data")),
                        f"{r['solver_speedup']:.2f}x" if "solver_speedup" in r else "-"])
    return table(["card", "worlds", "build [s]", "build, per-copy remapping [s]", "speed-up", "solver [s]",
                   "solver, put_data tiling [s]", "speed-up"], out)


def load_jsonl(p: Path) -> list[dict]:
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]


def overrides_text(s) -> str:
    if isinstance(s, dict):
        s = [f"{k}={v}" for k, v in s.items()]
    return f"`{' '.join(s)}`" if s else "defaults"


def step_profile_tables(recs: list[dict]) -> str:
    """``profile-sim-step`` JSON lines: per run (its ``start`` record names object and overrides) the captured-step
    times, and the top kernels."""
    rows, kern, head = [], [], {}
    for r in recs:
        if r.get("event") == "start":
            head = r
        elif r.get("mode") == "graph" and "ms_per_step" in r:
            rows.append((head, r))
        elif r.get("mode") == "kernels" and "top" in r:
            kern.append((head, r))
    out = [f"Card: **{card(head)}**; the hand closed and squeezing on the object, dt {head.get('dt')} s."]
    if rows:
        out += ["", table(["object", "worlds", "SimCfg overrides", "iterations / line search", "ms per captured step",
                            "world-steps/s", "contacts per world", "constraint rows (mean)", "solver iterations (mean / max)"],
                           [[h.get("object"), f"{r['worlds']:,}", overrides_text(h.get("set")),
                             f"{r['iterations']} / {r['ls_iterations']}", f"**{r['ms_per_step']:.2f}**",
                             f"{r['world_steps_per_s']:,.0f}", num(r.get("contacts_per_world"), ".1f"),
                             num(r.get("nefc_mean"), ".1f"), f"{num(r.get('solver_niter_mean'), '.1f')} / {r.get('solver_niter_max', '-')}"]
                            for h, r in rows]).rstrip()]
    for h, r in kern:
        out += ["", f"Kernels of {r['steps']} eager steps, {h.get('object')}, {r['worlds']:,} worlds, {overrides_text(h.get('set'))}: "
                f"{r['kernel_ms_per_step']:.2f} ms of GPU kernel time per step.", "",
                table(["kernel", "ms per step", "launches per step", "share"],
                       [[f"`{k['kernel'].replace('forward kernel ', '').split('__locals__')[0]}`", f"{k['ms_per_step']:.3f}",
                         f"{k['launches_per_step']:.1f}", pct(k["share"])] for k in r["top"][:8]]).rstrip()]
    return "\n".join(out) + "\n"


def sim_success_table(items: list[tuple[dict, str | None]]) -> str:
    """Success rows of (file, region kind or None = all rows) pairs, then the mean per region kind."""
    out, means = [], {}
    for d, region in items:
        for r in rows_of(d):
            if region is None or r["region"] == region:
                out.append([r["object"], r["part"], r["region"], r["grasps"], pct(r["lift"]), pct(r["pick_shake"]),
                            pct(r["lift_valid_only"]), pct(r.get("valid_fraction")), num(r["trials_per_s"], ".1f")])
                means.setdefault(r["region"], []).append(r)
    for tag, rs in means.items():
        out.append(["**mean**", "", tag, "", f"**{statistics.mean(r['lift'] for r in rs):.0%}**",
                    f"**{statistics.mean(r['pick_shake'] for r in rs):.0%}**", "", "", ""])
    return table(["object", "part", "region", "grasps", "Lift", "Pick & Shake", "Lift (valid grasps only)", "valid",
                   "trials/s"], out)


def agreement_table(d: dict) -> str:
    names = list(d["settings"])
    out = []
    for r in rows_of(d) + [dict({"object": "**mean**"}, **d["mean"])]:
        for name in names:
            v = r[name]
            out.append([r["object"], f"`{name}`", pct(v["lift"]), pct(v["pick_shake"]), pct(v["agree_lift"]),
                        pct(v["agree_pick_shake"]), num(v["seconds"], ".1f"), num(v.get("step_s"), ".1f")])
    return (f"Reference: `{names[0]}`; raw optimiser grasps ({d['iters']} steps) on the task part, one trial each"
            f"{date_note(d)}.\n\n" + table(["object", "setting", "Lift", "P&S", "same Lift verdict", "same P&S verdict",
                                         "seconds", "step seconds"], out))


# ---------------------------------------------------------------------------------------------------------------------
# the real-mesh set

#: short names of load_object's findings on a real mesh (the first matching key names an issue)
_MESH_ISSUES = {"degenerate": "degenerate faces", "duplicate faces": "duplicate faces", "non-manifold": "non-manifold",
                "not watertight": "open", "wound": "re-oriented", "disagree": "self-intersecting"}


def mesh_note(m: dict) -> str:
    """What loading did to a real mesh, in a few words (``load_object``'s issues, closed or open, its sign mode)."""
    found = [short for key, short in _MESH_ISSUES.items() if key != "not watertight" and any(key in i for i in m.get("issues", []))]
    if any("filled holes" in r for r in m.get("repairs", [])):
        found.append("holes filled")
    if any("cavity's lining" in r for r in m.get("repairs", [])):
        found.append("cavity made solid")
    state = "closed" if m.get("watertight") else "open"
    return ", ".join((found or ["clean"]) + [state, f"{m.get('sign_mode')} signs"])


def real_set_table(d: dict) -> str:
    """Per object of a ``bench real`` run: where the mesh comes from, its faces, what loading repaired, its mass."""
    out, seen = [], set()
    for r in rows_of(d):
        if r["object"] in seen:
            continue
        seen.add(r["object"])
        m = r["mesh"]
        parts = ", ".join(x["part"] for x in rows_of(d) if x["object"] == r["object"] and x["part"]) or "-"
        size = " x ".join(f"{x * 1e3:.0f}" for x in m["size_m"])
        out.append([r["object"], r["kind"], parts, f"`{m['package']}`", f"{m['faces_shipped']:,}", size,
                    num(r.get("mass_kg"), ".3f"), mesh_note(m)])
    return table(["object", "kind", "labelled parts", "package", "faces", "size [mm]", "mass [kg]", "loading"], out)


def _sim(q: dict | None, key: str) -> str:
    s = (q or {}).get("sim") or {}
    return pct(s.get(key)) if key in s else "-"


def _set_lift_at_real_mass(rows: list[dict], run: str) -> float | None:
    """The set's Lift with each object at its published mass where it has one (the density elsewhere)."""
    sims = [(r.get(run) or {}).get("sim") or {} for r in rows]
    vals = [s.get("lift_real_mass", s["lift"]) for s in sims if "lift" in s]
    return sum(vals) / len(vals) if vals else None


def real_quality_table(d: dict) -> str:
    """Every row of a ``bench real`` run: the part run against the whole-object run, then the mean."""
    out, rows = [], rows_of(d)
    for r in rows:
        p, w = r.get("part_run") or {}, r.get("whole_run") or {}
        out.append([r["object"], r["part"] or "(none)", pct(p.get("valid_fraction")), num(p.get("median_max_penetration_mm")),
                    num(p.get("median_contact_distance_mm")), pct(p.get("valid_contacts_on_part")),
                    pct(p.get("valid_touch_on_part")), f"{_sim(p, 'lift')} / {_sim(p, 'lift_real_mass')}",
                    _sim(p, "pick_shake"), pct(w.get("valid_fraction")), pct(w.get("valid_contacts_on_part")),
                    pct(w.get("valid_touch_on_part")), f"{_sim(w, 'lift')} / {_sim(w, 'lift_real_mass')}",
                    _sim(w, "pick_shake"), num((p.get("seconds") or 0) + (w.get("seconds") or 0), ".0f")])
    m = d.get("mean") or {}
    mp, mw = m.get("part_run", {}), m.get("whole_run", {})
    out.append(["**mean**", "", pct(mp.get("valid_fraction")), num(mp.get("median_max_penetration_mm")), "",
                pct(mp.get("valid_contacts_on_part")), pct(mp.get("valid_touch_on_part")),
                f"{pct(mp.get('lift'))} / {pct(_set_lift_at_real_mass(rows, 'part_run'))}",
                pct(mp.get("pick_shake")), pct(mw.get("valid_fraction")), pct(mw.get("valid_contacts_on_part")),
                pct(mw.get("valid_touch_on_part")),
                f"{pct(mw.get('lift'))} / {pct(_set_lift_at_real_mass(rows, 'whole_run'))}",
                pct(mw.get("pick_shake")), ""])
    return table(["object", "part", "valid", "median max pen. [mm]", "median contact dist. [mm]",
                  "valid contacts on part", "hand touch on part", "Lift (density / real mass)", "P&S", "whole: valid",
                  "whole: contacts on part", "whole: touch on part", "whole: Lift", "whole: P&S", "optimise [s]"], out)


def real_failure(r: dict) -> str:
    """What held a ``bench real`` row back: the validity thresholds most grasps missed, contacts off the part,
    penetration, the simulation."""
    q = r.get("part_run") or r.get("whole_run") or {}
    if not q:
        return "; ".join(f"{k}: {v}" for k, v in (r.get("errors") or {}).items()) or "no run"
    why = [f"{name.replace('_', ' ')} {share:.0%}" for name, share in
           sorted((q.get("invalid") or {}).items(), key=lambda kv: -kv[1]) if share >= 0.25]
    out = [f"invalid: {', '.join(why)}"] if why else []
    touch = q.get("valid_touch_on_part")
    if r.get("part") and touch == touch and touch is not None and touch < 0.5:
        out.append(f"hand touch on part {touch:.0%}")
    if (q.get("median_max_penetration_mm") or 0) > 3.0:
        out.append(f"median penetration {q['median_max_penetration_mm']:.1f} mm")
    s = q.get("sim") or {}
    if s and s.get("lift") == 0:
        reasons = s.get("lift_reasons") or {}
        out.append("no Lift (" + ", ".join(f"{k} {v}" for k, v in reasons.items()) + ")")
    return "; ".join(out) or "-"


def real_worst_table(d: dict, n: int = 5) -> str:
    """The ``n`` rows with the fewest useful grasps (valid share x hand touch on the part; whole objects: the valid
    share) and what held them back."""
    def useful(r):
        q = r.get("part_run") or (r.get("whole_run") if not r.get("part") else None) or {}
        v, t = q.get("valid_fraction") or 0.0, q.get("valid_touch_on_part")
        return v * (t if r.get("part") and t == t and t is not None else 1.0)

    worst = sorted(rows_of(d), key=useful)[:n]
    return table(["object", "part", "useful share", "what held it back"],
                 [[r["object"], r["part"] or "(none)", pct(useful(r)), real_failure(r)] for r in worst])


#: the stages of a ``throughput`` row and their column names
UNIT_STAGES = {"load_s": "load", "region_s": "region", "optimize_s": "optimise", "scene_build_s": "scene build",
               "simulate_s": "simulate", "write_s": "write"}


def unit_throughput_table(d: dict) -> str:
    """Per object of a ``throughput`` file: the unit's counts, wall time, validated grasps/s and seconds per stage;
    then the mean over the objects with each stage's share of the mean wall time."""
    seeds = any(r.get("seed", 0) for r in rows_of(d))  # several units per object: a seed column
    out = []
    for r in rows_of(d):
        out.append([r["object"], r["part"], *([r["seed"]] if seeds else []), r["grasps"], r["valid"], r["trials"],
                    r["validated"], num(r["wall_s"], ".1f"), f"**{r['validated_per_s']:.2f}**",
                    *(num(r[k], ".2f") for k in UNIT_STAGES)])
    means = [("**mean**", d.get("mean") or {})]
    if seeds:
        means += [(f"mean, seed {k}", m) for k, m in enumerate(d.get("mean_by_unit") or [])]
    for label, m in means:
        if m:
            out.append([label, "", *([""] if seeds else []), "", "", "", num(m["validated"], ".1f"),
                        num(m["wall_s"], ".1f"), f"**{m['validated_per_s']:.2f}**",
                        *(f"{m['stages_s'][k]:.2f} ({m['share'][k]:.0%})" for k in UNIT_STAGES)])
    head = ["object", "part", *(["seed"] if seeds else []), "grasps", "valid", "trials", "validated", "wall [s]",
            "**validated/s**", *(f"{v} [s]" for v in UNIT_STAGES.values())]
    return table(head, out)


def unit_throughput_notes(d: dict) -> str:
    """The run's settings, its warm-up and the mean split of the simulation stage, in words."""
    m, w = d.get("mean") or {}, d.get("warmup") or {}
    ds = d["config"].get("dataset", {})
    units = d["config"]["benchmark"].get("units_per_object", 1)
    text = ("One unit per object" if units == 1 else
            f"{units} units per object (seeds 0-{units - 1}: the later ones reuse the object's mesh, region and "
            "simulator scene)")
    text += (f", {d['grasps']} grasps per unit, d = {d['perturbations']} perturbations, tasks {' + '.join(d['tasks'])}, "
            f"{ds.get('n_views', '?')} views, the dataset defaults otherwise"
            + (f"; overrides `{' '.join(d['overrides'])}`" if d.get("overrides") else "") + date_note(d) + ".")
    if w:
        dec = w.get("decompose_s") or {}
        text += (f" Warm-up, not in the figures: one unit of the {w['unit_object']} {w['unit_s']:.1f} s (kernel "
                 f"JIT and module loads), the convex decompositions {sum(dec.values()):.1f} s over {len(dec)} "
                 "objects (disk cache: near 0 once filled).")
    sim = m.get("simulation_s") or {}
    if sim:
        text += (f" Mean scene build: convex pieces {sim.get('decompose_s', 0):.2f} s, template "
                 f"{sim.get('template_s', 0):.2f} s, models and solvers {sim.get('model_s', 0):.2f} s; mean simulate: "
                 f"steps {sim.get('step_s', 0):.2f} s, graph captures {sim.get('capture_s', 0):.2f} s, start check "
                 f"{sim.get('start_check_s', 0):.2f} s, verdicts and the rest {sim.get('results_s', 0):.2f} s.")
    return text + "\n"


# ---------------------------------------------------------------------------------------------------------------------
# the learned sampler


def bps_table(files: list[dict]) -> str:
    """``bench bps`` rows: the Warp kernel's seconds per batch of clouds against scipy's k-d tree."""
    out = [[card(d), r["batch"], f"{r['points_per_cloud']:,.0f}", f"{r['basis_points']:,}", num(1e3 * r["seconds"], ".1f"),
            f"{r['clouds_per_s']:,.0f}", num(1e3 * r["kdtree_seconds"], ".1f") if "kdtree_seconds" in r else "-",
            f"{r['speedup_vs_kdtree']:.2f}x" if "speedup_vs_kdtree" in r else "-",
            f"{r['max_abs_diff_m']:.1e}" if "max_abs_diff_m" in r else "-"]
           for d in files for r in rows_of(d)]
    return table(["card", "clouds", "points per cloud", "basis points", "kernel [ms]", "clouds/s", "k-d tree [ms]",
                  "kernel vs k-d tree", "max difference [m]"], out)


def sampler_table(files: list[dict]) -> str:
    """``bench sampler`` rows: a sample_grasps call's seconds and, where recorded, its phases (BPS features, the
    sampler's steps, decoding); a training step's samples per second."""
    out = []
    for d in files:
        for r in rows_of(d):
            if r["kind"] == "sample":
                split = (" / ".join(num(1e3 * r[k], ".1f") for k in ("observation_s", "denoise_s", "decode_s"))
                         if "denoise_s" in r else "-")
                what = "sample (CUDA graph)" if r.get("cuda_graph") else "sample"
                out.append([card(d), what, f"{r['grasps']:,} grasps", num(1e3 * r["seconds"], ".1f"), split,
                            f"{r['grasps_per_s']:,.0f} grasps/s", f"{r['parameters'] / 1e6:.1f} M"])
            else:
                out.append([card(d), "train step", f"{r['batch']:,} samples", num(1e3 * r["seconds_per_step"], ".1f"),
                            "-", f"{r['samples_per_s']:,.0f} samples/s", f"{r['parameters'] / 1e6:.1f} M"])
    return table(["card", "what", "size", "ms", "BPS / steps / decoding [ms]", "rate", "parameters"], out)


def squeeze_label(d: dict) -> str:
    """What a ``bench real`` run of the squeeze comparison changed: its squeeze override(s), or the defaults."""
    over = [o for o in (d.get("overrides") or []) + (d.get("sim_overrides") or []) if "squeeze" in o]
    return " ".join(f"`{o}`" for o in over) or "defaults"


def squeeze_table(files: list[dict]) -> str:
    """``bench real`` runs that differ in the squeeze only (the optimiser's ``squeeze`` [rad], the simulator's
    ``protocol.squeeze_load_mass``): per object and run, simulated Lift / Pick & Shake at the simulator's density and
    at the published mass, one column pair per run; then the mean of the part runs."""
    def cell(q, tag=""):
        s = (q or {}).get("sim") or {}
        return f"{pct(s.get('lift' + tag))} / {pct(s.get('pick_shake' + tag))}"

    keys = [(r["object"], r["part"], run) for r in rows_of(files[0]) for run in ("part_run", "whole_run") if r.get(run)]
    by = [{(r["object"], r["part"], run): r.get(run) for r in rows_of(d) for run in ("part_run", "whole_run")}
          for d in files]
    out = [[o, p or "(none)", run.split("_")[0], *(c for b in by for c in (cell(b.get((o, p, run))),
                                                                           cell(b.get((o, p, run)), "_real_mass")))]
           for o, p, run in keys]
    mean = ["**mean, part runs**", "", ""]
    for b in by:
        runs = [(b.get(k) or {}).get("sim") or {} for k in keys if k[2] == "part_run"]
        for tag in ("", "_real_mass"):
            vals = [[s.get(f"{t}{tag}") for s in runs if s.get(f"{t}{tag}") is not None] for t in ("lift", "pick_shake")]
            mean.append(" / ".join(pct(sum(v) / len(v)) if v else "-" for v in vals))
    head = ["object", "part", "run", *(h for d in files for h in (f"{squeeze_label(d)}: density",
                                                                  f"{squeeze_label(d)}: real mass"))]
    return table(head, out + [mean])


SQUEEZE = ("The squeeze (the grasp closed by `squeeze` rad, default 0.2, which makes the fingers press) on the two "
           "parts with a published mass, the runs otherwise the same: Lift / P&S of the raw grasps of lowest energy "
           "(one trial each). `protocol.squeeze_load_mass=0.4` (off by default) squeezes an object above 0.4 kg "
           "harder, up to 1.5 times (0.3 rad): these two at their published masses, not at the density. See "
           "[pipeline.md](pipeline.md#refinement-validity-pregrasp-and-squeeze).")


def squeeze_sections(pairs: list[tuple[str, dict]], command) -> str:
    """The squeeze comparison (:func:`squeeze_table`) per card, each with the commands (``command(d, name)``) that
    rerun it."""
    out = ""
    for c in dict.fromkeys(card(d) for _, d in pairs):
        grp = [(n, d) for n, d in pairs if card(d) == c]
        b = rows_of(grp[0][1])[0]
        out += (f"### {c}: the squeeze at real masses, B = {b['batch']}\n\n{SQUEEZE}\n\n"
                + squeeze_table([d for _, d in grp]) + "\n" + rerun(*(command(d, n) for n, d in grp)))
    return out


def note_sentence(d: dict) -> str:
    """A benchmark file's ``note`` (what to know about the run) as a sentence: capitalised, with a full stop."""
    n = d["note"]
    return f"{n[0].upper()}{n[1:]}."
