"""``evaluate``: every grasp and its perturbed copies simulated for each task, batched, with verdicts and smooth
labels; ``filter_grasps`` keeps the ones that hold."""

from __future__ import annotations

import time
import numpy as np

from ..hand import GraspSet
from ..runtime import resolve_device
from ..hand import load_hand
from ..objects.mesh import as_trimesh
from ..runtime.args import check_cfg, check_float, check_int
from .batch import TrialBatch
from .scene import HAND_NAME, SIM_HAND_NAMES
from .collision import object_pieces_for
from .scene_cache import SCENES
from .start_check import box_lattice, boxes_in_object_frames, start_penetration
from .scene import Surroundings, object_mass
from .config import SimCfg
from ..enums import Backend, Failure
from .result import EvalResult
from .timeline import TASKS, task_runs
from .solver import capacity_overflow_mask
from .verdicts import perturbed_targets, trial_verdicts


#: the stages of ``EvalResult.settings["timings"]``, in the order they run; scene build = the first three
TIMING_STAGES = ("decompose_s", "template_s", "model_s", "start_check_s", "step_s", "capture_s", "results_s")
#: the stages of the scene build (the object's convex pieces, the per-trial template, the models and solvers)
SCENE_BUILD_STAGES = TIMING_STAGES[:3]


def eval_timings(**seconds) -> dict:
    """``EvalResult.settings["timings"]`` from the seconds of each stage but the last (:data:`TIMING_STAGES`
    without ``_s``) and of the whole call (``total``): the stages, ``results_s`` the rest of the call (so that the
    stages sum to ``total_s``), ``scene_build_s`` (the sum of :data:`SCENE_BUILD_STAGES`), ``simulate_s``
    (``total_s - scene_build_s``) and ``total_s``."""
    out = {f"{k}_s": float(seconds[k]) for k in (s[:-2] for s in TIMING_STAGES[:-1])}
    out["results_s"] = float(seconds["total"]) - sum(out.values())
    out["scene_build_s"] = float(sum(out[k] for k in SCENE_BUILD_STAGES))
    out["total_s"] = float(seconds["total"])
    out["simulate_s"] = out["total_s"] - out["scene_build_s"]
    return out


def weigh_walls(cfg: SimCfg, mesh, scale: float) -> SimCfg:
    """``cfg`` with ``object.mass`` set to the density times a hollow object's wall volume (scaled) when the
    loader made the mesh's enclosed cavity solid (``MeshReport.wall_volume``) and no mass is given: the collision
    pieces fill the cavity, the mass stays the walls'."""
    wall = float(getattr(getattr(mesh, "report", None), "wall_volume", 0.0) or 0.0)
    if wall <= 0.0 or cfg.object.mass is not None:
        return cfg
    return cfg.override({"object.mass": float(cfg.object.density) * wall * float(scale) ** 3})


def check_pieces(pieces) -> list:
    """``evaluate``'s ``pieces``: a non-empty list of ``trimesh.Trimesh`` with finite vertices and at least 4 faces
    each, or a ``ValueError`` naming the first bad one."""
    import trimesh

    if isinstance(pieces, trimesh.Trimesh) or not hasattr(pieces, "__len__") or len(pieces) == 0:
        raise ValueError("pieces must be a non-empty list of trimesh.Trimesh convex pieces (or None to decompose)")
    for k, p in enumerate(pieces):
        if not isinstance(p, trimesh.Trimesh):
            raise ValueError(f"pieces[{k}] must be a trimesh.Trimesh, got {type(p).__name__}")
        if len(p.faces) < 4 or not np.all(np.isfinite(p.vertices)):
            raise ValueError(f"pieces[{k}] has {len(p.faces)} faces or non-finite vertices: a convex piece needs "
                             "finite vertices and at least 4 faces")
    return list(pieces)


def _evaluate_chunk(args):
    """Worker of the multi-process CPU path (top level so that it pickles)."""
    grasps, mesh, tasks, perturbations, cfg, targets = args
    return evaluate(grasps, mesh, tasks=tasks, perturbations=perturbations, cfg=cfg, device="cpu", _targets=targets)


def _evaluate_parallel(grasps, mesh, tasks, perturbations, cfg, gq, sq) -> EvalResult:
    """Split the grasps over ``cfg.backend.cpu_workers`` processes (spawned: no fork of Warp/MuJoCo state), merge."""
    import concurrent.futures as cf
    import multiprocessing as mp

    t0 = time.perf_counter()
    B = len(grasps)
    n = min(int(cfg.backend.cpu_workers), B)
    cuts = np.linspace(0, B, n + 1).round().astype(int)
    sub_cfg = cfg.override({"backend.cpu_workers": 1})
    mesh_arg = getattr(mesh, "trimesh", mesh)
    jobs = [(grasps.subset(np.arange(a, b)), mesh_arg, tasks, perturbations, sub_cfg, (gq[a:b], sq[a:b]))
            for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
    try:
        with cf.ProcessPoolExecutor(len(jobs), mp_context=mp.get_context("spawn")) as ex:
            parts = list(ex.map(_evaluate_chunk, jobs))
    except cf.process.BrokenProcessPool as e:
        raise RuntimeError(
            "SimCfg.backend.cpu_workers > 1: a worker process died. Spawned workers re-import the calling script, so a "
            "script must guard its entry point with `if __name__ == \"__main__\":` (see the multiprocessing "
            "docs); otherwise use cpu_workers=1") from e
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    wall = time.perf_counter() - t0
    settings = dict(parts[0].settings, n_trials=int(sum(p.settings["n_trials"] for p in parts)),
                    sim_s=float(sum(p.settings["sim_s"] for p in parts)), wall_s=wall)
    settings["trials_per_s"] = settings["n_trials"] / max(wall, 1e-9)
    # the workers run side by side: each stage their mean, the rest of the wall time (process start, merge) results
    settings["timings"] = eval_timings(**{k[:-2]: float(np.mean([p.settings["timings"][k] for p in parts]))
                                          for k in TIMING_STAGES[:-1]}, total=wall)
    settings["backend"] = dict(settings["backend"], cpu_workers=len(jobs))
    return EvalResult(parts[0].tasks, cat("success"), cat("reason"), cat("label"), cat("pos_change"), cat("rot_change"),
                      cat("start_penetration"), cat("palm_rise"), cat("trial_grasp_q"), cat("trial_squeeze_q"),
                      list(parts[0].joint_names), settings)


#: most noisy copies per grasp and task that ``evaluate`` accepts
MAX_PERTURBATIONS = 1000


def check_evaluate_args(grasps, mesh, tasks, perturbations, cfg) -> tuple[SimCfg, tuple, int]:
    """The checks :func:`evaluate` runs before any scene work; returns ``(cfg, tasks, perturbations)`` normalised.

    Refuses (``ValueError`` naming the argument): ``grasps`` that is not a :class:`GraspSet`, holds no grasp,
    fails :meth:`GraspSet.validate` (arrays edited after construction), names a hand other than the simulated
    LEAP hand or joints that are not a permutation of its joints; a ``mesh`` that is not a mesh; ``tasks`` that
    are not distinct names from ``TASKS``; ``perturbations`` that is not an integer in [0, MAX_PERTURBATIONS];
    ``cfg`` that is not a :class:`SimCfg`.
    """
    if not isinstance(grasps, GraspSet):
        raise ValueError(f"grasps must be a GraspSet, got {type(grasps).__name__}")
    grasps.validate()
    if len(grasps) == 0:
        raise ValueError("grasps is empty (0 grasps): nothing to simulate")
    if grasps.hand not in SIM_HAND_NAMES:
        raise ValueError(f"grasps.hand is {grasps.hand!r}, but the simulator has the hand {HAND_NAME!r} only "
                         f"(accepted names: {list(SIM_HAND_NAMES)})")
    hand_joints = load_hand(HAND_NAME).joint_names
    if sorted(grasps.joint_names) != sorted(hand_joints):
        raise ValueError(f"grasps.joint_names {grasps.joint_names} are not a permutation of the {HAND_NAME} "
                         f"joints {hand_joints}")
    as_trimesh(mesh)
    if isinstance(tasks, str):
        raise ValueError(f"tasks must be a sequence of task names such as ({tasks!r},), got the string {tasks!r}")
    try:
        tasks = tuple(tasks)
    except TypeError:
        raise ValueError(f"tasks must be a sequence of names from {TASKS}, got {tasks!r}") from None
    if not tasks or any(t not in TASKS for t in tasks) or len(set(tasks)) != len(tasks):
        raise ValueError(f"tasks must be distinct names from {TASKS}, got {tasks}")
    perturbations = check_int(perturbations, "perturbations", minimum=0, maximum=MAX_PERTURBATIONS)
    return check_cfg(cfg, SimCfg), tasks, perturbations


def evaluate(grasps: GraspSet, mesh, *, tasks=TASKS, perturbations: int = 5, cfg: SimCfg | None = None,
             device=None, progress: bool = False, surroundings: Surroundings | None = None,
             pieces: list | None = None, _targets=None) -> EvalResult:
    """Simulate every grasp (and ``perturbations`` noisy copies) on ``mesh`` for each task.

    Args:
        grasps: a :class:`GraspSet` for the LEAP hand; wrist poses are the palm frame (``palm_lower``) in the
            object mesh frame after scaling by ``grasps.object_scale``; joint arrays follow
            ``grasps.joint_names`` (any permutation of the URDF's joints "0".."15").
        mesh: ``trimesh.Trimesh`` or ``ObjectMesh`` (mesh frame, metres, z up = against gravity).
        tasks: subset of ``("lift", "pick_shake")``.
        perturbations: d noisy trials per grasp and task, an integer in [0, ``MAX_PERTURBATIONS``] (smooth
            label = mean over 1 + d trials).
        cfg: :class:`SimCfg` (None: the defaults).
        device: Warp device; CPU runs MuJoCo C (copies packed into one world), CUDA runs MuJoCo Warp.
        progress: show a progress bar (tqdm) over the simulated trials, with build / step seconds.
        surroundings: neighbours (free bodies) and a table around the object (:class:`Surroundings`, the trial's
            object frame; set ``cfg.object.table_height`` to its top): the result then also holds, per trial, how far
            each neighbour was moved (``neighbour_displacement``) and, per grasp, how deep the hand's boxes start in
            each neighbour and below the table (``scene_start_penetration``); a start deeper than
            ``success.start_penetration_tol`` fails as ``scene_collision``. Runs in one process.
        pieces: the object's convex collision pieces (``trimesh.Trimesh`` hulls in the mesh frame, metres, at
            ``grasps.object_scale``), e.g. :func:`~ifg_warp.sim.object_pieces_for` of the mesh in another frame,
            moved; None: decomposed here (disk-cached by the mesh's geometry). A mesh moved to a new frame is new
            geometry to the cache, so a caller that moves one object between calls passes its pieces moved with it.
    Returns:
        :class:`EvalResult`.

    Every argument is checked before any scene is built (:func:`check_evaluate_args`); a refusal is a
    ``ValueError`` naming the argument.
    """
    cfg, tasks, perturbations = check_evaluate_args(grasps, mesh, tasks, perturbations, cfg)
    cfg.validate()  # fields set in place since construction
    cfg = weigh_walls(cfg, mesh, grasps.object_scale)
    if surroundings is not None and not isinstance(surroundings, Surroundings):
        raise ValueError(f"surroundings must be a Surroundings or None, got {type(surroundings).__name__}")
    if pieces is not None:
        pieces = check_pieces(pieces)
    if surroundings is not None and cfg.object.table_height is None and surroundings.table_center is not None:
        raise ValueError("surroundings has a table: set SimCfg.object.table_height to its top")
    B, J = grasps.grasp_q.shape
    dev = resolve_device(device)
    backend = cfg.backend.name
    if backend == Backend.MUJOCO_C and dev.is_cuda:
        raise ValueError("SimCfg.backend.name='mujoco_c' runs on the CPU; pass device='cpu'")
    use_cpu = (not dev.is_cuda) if backend == Backend.AUTO else backend == Backend.MUJOCO_C
    if (use_cpu and int(cfg.backend.cpu_workers) > 1 and B > 1 and _targets is None and surroundings is None
            and pieces is None):
        # split before any scene work: each worker decomposes and builds its own scene anyway
        hand = load_hand(grasps.hand)
        order = [hand.joint_names.index(n) for n in grasps.joint_names]
        scale = 1.0 if cfg.protocol.squeeze_load_mass is None else cfg.protocol.squeeze_scale(
            object_mass(object_pieces_for(mesh, cfg.object, scale=grasps.object_scale), cfg.object))  # disk-cached
        gq, sq = perturbed_targets(grasps, perturbations, cfg.protocol.joint_noise_std, hand.lower[order],
                                   hand.upper[order], cfg.protocol.seed, scale)
        return _evaluate_parallel(grasps, mesh, tasks, perturbations, cfg, gq, sq)
    t0 = time.perf_counter()
    # kept from the last call, or built
    scene = SCENES.scene_for(mesh, grasps.object_scale, cfg, grasps.joint_names, surroundings, pieces)
    pieces, planes, check_points, template = scene.pieces, scene.planes, scene.check_points, scene.template
    squeeze_scale = cfg.protocol.squeeze_scale(template.object_mass)
    if _targets is None:
        gq, sq = perturbed_targets(grasps, perturbations, cfg.protocol.joint_noise_std, template.lower, template.upper,
                                   cfg.protocol.seed, squeeze_scale)
    else:  # a worker of the multi-process path: the parent drew the perturbations for all grasps
        gq, sq = _targets
    D = perturbations + 1
    T = len(tasks)
    success = np.zeros((B, T, D), bool)
    reason = np.full((B, T, D), Failure.SUCCESS.value, dtype=object)
    pos_change = np.zeros((B, T, D))
    rot_change = np.zeros((B, T, D))
    start_pen = np.zeros(B)
    palm_rise = np.zeros((B, T, D))
    M = 0 if surroundings is None else len(surroundings.neighbours)
    nb_dp = np.zeros((B, T, D, M))
    scene_start = np.zeros((B, M + 1))  # the hand's start depth in each neighbour, then below the table [m]
    t_build = time.perf_counter() - t0
    batch = cfg.backend.cpu_batch_size if use_cpu else cfg.backend.gpu_batch_size
    # flat trial list: (grasp b, trial k); every trial runs the schedules of ``runs`` (one per trial when
    # sequential), each giving the verdicts of one or two tasks
    bb, kk = np.meshgrid(np.arange(B), np.arange(D), indexing="ij")
    bb, kk = bb.reshape(-1), kk.reshape(-1)
    runs = task_runs(tasks, cfg)
    N = len(bb)
    # One model + solver (and its captured graphs) for all batches, so the batches have one size: ceil(N / batch)
    # equal batches, the last padded with copies of its last trial (results discarded): one build, however many
    # batches (docs/simulation.md, *Building many worlds*).
    n_batches = int(np.ceil(N / batch))
    size = int(np.ceil(N / n_batches))
    steps_world = 0  # simulated world-steps (trials x steps, padding included)
    t_step = t_capture = t_batch_build = t_pen = 0.0
    batch_steps = 0  # sum over batches of steps (one step advances every trial of a batch)
    padded = 0
    n_captures = 0
    graph_used, graph_errors, solver_iters = [], [], None
    overflow_bits, capacity_overflows = 0, 0  # MuJoCo Warp's overflow flags over all real trials and runs
    capacity_mask = capacity_overflow_mask()
    pen_done = np.zeros(B, bool)
    run = None
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=N * len(runs), desc=f"simulating {N} trials ({'+'.join(r for r, _ in runs)}, {cfg.protocol.order})",
                   unit="trial")
    t_loop = time.perf_counter()  # sim_s: builds, start checks, steps and result copies of every batch
    for s in range(0, N, size):
        idx = np.arange(s, min(s + size, N))
        n_real = len(idx)
        if n_real < size:
            idx = np.concatenate([idx, np.full(size - n_real, idx[-1])])
            padded += size - n_real
        b_idx, k_idx = bb[idx], kk[idx]
        trials = (grasps.wrist_pos[b_idx], grasps.wrist_rot[b_idx], grasps.pregrasp_q[b_idx], gq[b_idx, k_idx],
                  sq[b_idx, k_idx])
        ts = time.perf_counter()
        if run is None:
            run = TrialBatch(template, *trials, cfg, dev, use_cpu)
        else:
            run.load(*trials)
        run.set_task(runs[0][0])
        t_batch_build += time.perf_counter() - ts
        tp = time.perf_counter()
        # start collision (pregrasp placement is the same for all trials of a grasp): first copy per grasp
        todo = [i for i in range(n_real) if not pen_done[b_idx[i]] and (i == 0 or b_idx[i - 1] != b_idx[i])]
        if todo:
            m = run.model
            pen = start_penetration(run.body_q0, m.shape_body.numpy(), m.shape_transform.numpy(),
                                    m.shape_scale.numpy(), run.layout, pieces, planes, copies=todo,
                                    device=m.device, object_points=check_points)  # Warp kernels, model's device
            for i, p in zip(todo, pen):
                start_pen[b_idx[i]] = p
                pen_done[b_idx[i]] = True
            if surroundings is not None:
                scene_start[b_idx[todo]] = surroundings_start_penetration(run, m, scene, cfg, todo)
        t_pen += time.perf_counter() - tp
        for ri, (rtask, verdicts) in enumerate(runs):
            ts = time.perf_counter()
            if ri > 0:
                run.set_task(rtask)
                t_batch_build += time.perf_counter() - ts
            out = run.run()
            steps_world += run.sched["n_steps"] * run.layout.n
            batch_steps += run.sched["n_steps"]
            t_step += run.step_s
            t_capture += run.capture_s
            n_captures += int(run.capture_s > 0)
            graph_used.append(run.graph_used)
            if run.graph_error:
                graph_errors.append(run.graph_error)
            solver_iters = (run.iterations, run.ls_iterations)
            if run.overflow is not None:
                ob = run.overflow[:n_real]
                overflow_bits |= int(np.bitwise_or.reduce(ob))
                capacity_overflows += int(np.count_nonzero(ob & capacity_mask))
            b, k = b_idx[:n_real], k_idx[:n_real]
            for ti, which in verdicts:
                r_ = {key: np.asarray(v)[:n_real] for key, v in out[which].items()}
                pos_change[b, ti, k], rot_change[b, ti, k] = r_["max_dp"], r_["max_dr"]
                palm_rise[b, ti, k] = r_["palm_rise"]
                if M:
                    nb_dp[b, ti, k] = r_["neighbour_dp"]
                r = trial_verdicts(start_pen[b], r_, cfg,
                                   None if surroundings is None else scene_start[b].max(axis=1))
                reason[b, ti, k] = r
                success[b, ti, k] = r == Failure.SUCCESS.value
            if bar is not None:
                bar.update(n_real)
                bar.set_postfix(run=rtask, build_s=f"{t_batch_build:.1f}", steps_s=f"{t_step:.1f}")
    t_sim = time.perf_counter() - t_loop
    if bar is not None:
        bar.close()
    label = success.mean(-1)
    n_trials = B * T * D
    capacity = {}
    if run is not None and not use_cpu:
        d = run.solver.mjw_data
        capacity = dict(naconmax=int(getattr(d, "naconmax", -1)), njmax=int(getattr(d, "njmax", -1)))
    if capacity_overflows:
        import warnings

        warnings.warn(f"ifg_warp.evaluate: MuJoCo Warp ran out of buffer space in {capacity_overflows} trial runs "
                      f"(overflow bits {overflow_bits:#x}, buffers {capacity}); contacts or constraint rows were "
                      "dropped and those verdicts are unreliable: raise SimCfg.backend.nconmax / njmax",
                      RuntimeWarning, stacklevel=2)
    # the settings as run (the backend that ran in place of "auto"), then the run's facts
    settings = cfg.to_dict()
    settings["backend"]["name"] = (Backend.MUJOCO_C if use_cpu else Backend.MUJOCO_WARP).value
    settings.update(device=str(dev),
                    n_trials=n_trials, object_pieces=len(pieces), object_mass=float(template.object_mass),
                    squeeze_scale=squeeze_scale,
                    setup_s=t_build, sim_s=t_sim, trials_per_s=n_trials / max(t_sim, 1e-9),
                    build_s=t_batch_build, start_check_s=t_pen, step_s=t_step, capture_s=t_capture,
                    batch_steps=batch_steps, protocol_runs=[r for r, _ in runs], batches=n_batches,
                    worlds_per_batch=int(size), padded_trials=padded,
                    sim_world_steps=int(steps_world),
                    step_ms=1e3 * t_step / max(batch_steps, 1), graph_used=bool(graph_used) and all(graph_used),
                    graph_captures=n_captures,
                    graph_errors=graph_errors, solver_iterations=solver_iters[0] if solver_iters else None,
                    solver_ls_iterations=solver_iters[1] if solver_iters else None,
                    overflow_bits=overflow_bits, capacity_overflow_runs=capacity_overflows, **capacity,
                    scene_reused=scene.reused)
    settings["timings"] = eval_timings(decompose=scene.decompose_s, template=t_build - scene.decompose_s,
                                       model=t_batch_build,
                                       start_check=t_pen, step=t_step, capture=t_capture,
                                       total=time.perf_counter() - t0)
    return EvalResult(tasks, success, reason.astype(str), label, pos_change, rot_change, start_pen, palm_rise, gq, sq,
                      list(grasps.joint_names), settings,
                      neighbour_displacement=None if surroundings is None else nb_dp,
                      scene_start_penetration=None if surroundings is None else scene_start)


def surroundings_start_penetration(run: TrialBatch, model, scene, cfg: SimCfg, copies) -> np.ndarray:
    """(len(copies), M + 1) deepest start overlap [m] of each copy's hand collision boxes with each neighbour of the
    template's :class:`Surroundings` (the start check of the object, on the neighbour's pieces) and, last, below the
    table top (``cfg.object.table_height``; box lattice points under it; 0 without a table)."""
    import dataclasses

    L = run.layout
    copies = np.asarray(copies, int)
    args = (run.body_q0, model.shape_body.numpy(), model.shape_transform.numpy(), model.shape_scale.numpy())
    cols = []
    for j, (planes, points) in enumerate(scene.neighbour_geometry or []):
        lj = dataclasses.replace(L, object_body=L.neighbour_body[:, j])
        cols.append(start_penetration(*args, lj, scene.template.surroundings.neighbours[j], planes, copies=copies,
                                      device=model.device, object_points=points))
    table = np.zeros(len(copies))
    if cfg.object.table_height is not None and len(copies):
        R, c, h = boxes_in_object_frames(*args, L, copies)  # (m, S, 3, 3), (m, S, 3), (m, S, 3)
        u = box_lattice(5)[None, None] * h[:, :, None, :]  # box-local lattice points (m, S, P, 3)
        z = (c[:, :, None, :] + np.einsum("msij,mspj->mspi", R, u))[..., 2]
        table = np.maximum(0.0, float(cfg.object.table_height) - z.reshape(len(copies), -1).min(axis=1))
    return np.column_stack(cols + [table])


def filter_grasps(grasps: GraspSet, result: EvalResult, task: str = "lift", threshold: float = 0.5) -> GraspSet:
    """Grasps whose smooth label for ``task`` is >= ``threshold`` (metadata gains the kept labels).

    ``result`` must be the :class:`EvalResult` of ``grasps`` (same number of grasps, same joints), ``task`` one
    of its tasks and ``threshold`` a number in [0, 1]; otherwise ``ValueError`` naming the argument.
    """
    if not isinstance(grasps, GraspSet):
        raise ValueError(f"grasps must be a GraspSet, got {type(grasps).__name__}")
    if not isinstance(result, EvalResult):
        raise ValueError(f"result must be an EvalResult, got {type(result).__name__}")
    if len(grasps) != result.label.shape[0]:
        raise ValueError(f"result has {result.label.shape[0]} grasps but the GraspSet has {len(grasps)}")
    if sorted(result.joint_names) != sorted(grasps.joint_names):
        raise ValueError(f"result was simulated with joints {result.joint_names}, not the GraspSet's "
                         f"{grasps.joint_names}")
    threshold = check_float(threshold, "threshold", minimum=0.0, maximum=1.0)
    if not isinstance(task, str):
        raise ValueError(f"task must be a task name from {result.tasks}, got {task!r}")
    lab = result.labels(task)
    keep = np.nonzero(lab >= threshold - 1e-12)[0]
    out = grasps.subset(keep)
    out.meta = dict(out.meta)
    out.meta[f"sim_label_{task}"] = lab[keep].tolist()
    return out

