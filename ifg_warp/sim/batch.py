"""One batch of simulated trials: model, solver, device-resident control and pose tracking, CUDA-graph replay."""

from __future__ import annotations

import time

import numpy as np

from .put_data import lean_put_data
from .timeline import schedule
from .solver import quiet_iteration_warnings, solver_options


#: [s] the neighbours' displacement is measured from their poses this long after the start, or from the end of
#: ``SimCfg.protocol.rest_time`` when that is later: MuJoCo's soft contacts move a body resting on the table by a
#: fraction of a millimetre in its first steps, as it sinks to its contact depth
NEIGHBOUR_REST_S = 0.05


class TrialBatch:
    """One batch of trials: model, solver, per-step control, pose tracking; reusable for further tasks and,
    with :meth:`load`, for further batches of trials of the same size (MuJoCo Warp and MuJoCo C).

    Everything per step runs on the model's device (``ifg_warp.kernels.sim_schedule``): the schedule is uploaded once,
    a 1-element step counter selects the step, ``launch_targets`` writes the PD targets and the weight
    compensation, ``launch_track`` updates per-trial pose-change maxima (and the sequential Lift snapshot),
    ``launch_advance`` increments the counter. With MuJoCo Warp on CUDA (``SimCfg.backend.cuda_graph``), ``graph_steps``
    such steps are captured into a CUDA graph and replayed; the graphs are kept (every buffer they touch is
    reused in place), so later tasks and batches replay them without a new capture. The step results come
    back to the host once, at the end of :meth:`run`. With neighbours in the template (``Surroundings``) the largest
    displacement of each one's bounding-box corners is tracked too (``launch_track_points``, from their poses
    :data:`NEIGHBOUR_REST_S` or ``protocol.rest_time`` after the start, whichever is later).
    """

    #: capture Warp graphs on the CPU too (Warp's CPU graph replay, MuJoCo Warp only): a test hook of the capture
    #: code path on machines without a GPU
    cpu_graph_capture = False

    def __init__(self, template, wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q, cfg, device, use_cpu):
        import newton
        import warp as wp

        self.cfg = cfg
        self.use_cpu = use_cpu
        self.template = template
        self.model, self.layout = template.build(wrist_pos, wrist_rot, pre_q, separate_worlds=not use_cpu,
                                                 device=device)
        m, L = self.model, self.layout
        if use_cpu:
            iters, ls_iters = cfg.physics.iterations, cfg.physics.ls_iterations
        else:
            iters = cfg.physics.iterations if cfg.backend.gpu_iterations is None else cfg.backend.gpu_iterations
            ls_iters = (cfg.physics.ls_iterations if cfg.backend.gpu_ls_iterations is None
                        else cfg.backend.gpu_ls_iterations)
        self.iterations, self.ls_iterations = int(iters), int(ls_iters)
        kw = solver_options(cfg, template.n_collision_pieces, use_cpu=use_cpu, n_dofs=m.joint_dof_count,
                            n_neighbour_pieces=template.n_neighbour_pieces)
        with lean_put_data():
            try:
                self.solver = newton.solvers.SolverMuJoCo(m, iterations=self.iterations,
                                                          ls_iterations=self.ls_iterations, **kw)
            except ValueError as e:  # the CPU mirror's capacity below the start state's Jacobian: its default
                if "njmax_nnz" not in kw or "njmax_nnz" not in str(e):
                    raise
                kw.pop("njmax_nnz")
                self.solver = newton.solvers.SolverMuJoCo(m, iterations=self.iterations,
                                                          ls_iterations=self.ls_iterations, **kw)
        if not use_cpu and not cfg.backend.gpu_iteration_warnings:
            quiet_iteration_warnings(self.solver)
        self.ctl = m.control()
        self.s0, self.s1 = m.state(), m.state()
        self._s_start = self.s0  # every run starts on this buffer: one captured graph per task for any step parity
        n = L.n
        dev = m.device
        # wrist dofs == wrist coords (D6: one coord per dof); finger dof index == coord index - copy shift
        self.wrist_dofs = (np.arange(n)[:, None] * L.dofs_per_copy + (L.wrist_coords[0] - 0)[None]).reshape(-1)
        body_mass = m.body_mass.numpy()
        self.com = m.body_com.numpy()[L.object_body].astype(np.float64)
        i32 = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.int32), dtype=wp.int32, device=dev)  # noqa: E731
        self.d_finger_coords = i32(L.finger_coords)
        self.d_wrist_coords = i32(L.wrist_coords[:, :3])
        self.d_wrist_dofs = i32(self.wrist_dofs.reshape(n, 6)[:, :3])
        self.d_object_body = i32(L.object_body)
        self.d_palm_body = i32(L.palm_body)
        self.d_weight = wp.array((body_mass[L.object_body] * 9.81).astype(np.float32), dtype=wp.float32, device=dev)
        self.d_com = wp.array(self.com, dtype=wp.vec3d, device=dev)
        # per-trial drive data (assigned in place by later loads)
        J = L.finger_coords.shape[1]
        self.d_pre, self.d_dpg, self.d_dgs = (wp.zeros((n, J), dtype=wp.float64, device=dev) for _ in range(3))
        self.d_rot_t = wp.zeros(n, dtype=wp.mat33d, device=dev)
        # tracking state (zeroed per run)
        self.d_step = wp.zeros(1, dtype=wp.int32, device=dev)
        self.d_p_ref = wp.zeros(n, dtype=wp.vec3d, device=dev)
        self.d_R_ref = wp.zeros(n, dtype=wp.mat33d, device=dev)
        self.d_max_dp, self.d_max_dr, self.d_last_dp = (wp.zeros(n, dtype=wp.float64, device=dev) for _ in range(3))
        self.d_nan = wp.zeros(n, dtype=wp.int32, device=dev)
        self.d_snap = wp.zeros((n, 5), dtype=wp.float64, device=dev)
        # MuJoCo Warp's per-world overflow bits (mujoco_warp.OverflowType): Newton clears them before every step,
        # so ``launch_overflow`` ORs each step's into a per-run total (None on MuJoCo C)
        ovf = None if use_cpu else getattr(getattr(self.solver, "mjw_data", None), "overflow", None)
        ok = ovf is not None and ovf.ndim == 1 and ovf.shape[0] == n and ovf.dtype == wp.int32
        self.d_overflow_step = ovf if ok else None  # another layout: no check rather than a failing launch
        self.d_overflow = None if self.d_overflow_step is None else wp.zeros(n, dtype=wp.int32, device=dev)
        self.overflow = None
        # neighbours (Surroundings): the largest displacement of each one's bounding-box corners per trial
        nbb = L.neighbour_body
        self.n_neighbours = 0 if nbb is None else int(nbb.shape[1])
        if self.n_neighbours:
            self.nb_corners = template.surroundings.corners()  # (M, 8, 3) body frame
            self.d_nb_body = i32(nbb)
            self.d_nb_points = wp.array(self.nb_corners, dtype=wp.vec3d, device=dev)
            self.d_nb_start = wp.zeros((n, self.n_neighbours, 8), dtype=wp.vec3d, device=dev)
            self.d_nb_max, self.d_nb_snap = (wp.zeros((n, self.n_neighbours), dtype=wp.float64, device=dev)
                                             for _ in range(2))
        self._scheds = {}  # task -> (schedule dict, device arrays)
        self._graphs = {}  # (task, id(s0)) -> captured graph
        self.stepped = False
        self.capture_s = 0.0
        self._set_trials(wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q)

    def _set_trials(self, wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q):
        m, L = self.model, self.layout
        self.R = np.asarray(wrist_rot)
        # constant parts of the targets: initial coords, wrist D6 offsets 0 (angles stay 0), velocities 0
        self._tgt_q0 = m.joint_q.numpy().astype(np.float32).copy()
        self._tgt_q0[L.wrist_coords.reshape(-1)] = 0.0
        pre64 = np.asarray(pre_q, np.float64)
        self.d_pre.assign(pre64)
        self.d_dpg.assign(np.asarray(grasp_q, np.float64) - pre64)
        self.d_dgs.assign(np.asarray(squeeze_q, np.float64) - np.asarray(grasp_q, np.float64))
        self.d_rot_t.assign(np.ascontiguousarray(self.R.transpose(0, 2, 1), np.float64))

    def load(self, wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q):
        """Replace the batch's trials (same count) without rebuilding the model or the solver: new wrist
        frames and start coordinates in the model, the solver notified; the next :meth:`set_task` resets."""
        import newton

        self.template.place(self.model, self.layout, wrist_pos, wrist_rot, pre_q)
        self.solver.notify_model_changed(newton.ModelFlags.JOINT_PROPERTIES)
        if self.use_cpu:
            # MuJoCo C: Newton 1.8 writes the new joint frames into its MuJoCo Warp mirror only; the native model
            # (one world of packed copies) takes them from there (the body and joint frames, nothing else moves)
            mj, mjw = self.solver.mj_model, self.solver.mjw_model
            for name in ("body_pos", "body_quat", "jnt_pos", "jnt_axis"):
                getattr(mj, name)[:] = getattr(mjw, name).numpy()[0]
        self._set_trials(wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q)

    def set_task(self, task: str):
        """Prepare a run of ``task``'s schedule: states at the start pose, MuJoCo's solver buffers cleared
        (``SolverMuJoCo.reset``: warm-start, applied forces), schedule on the device, tracking zeroed."""
        import newton
        import warp as wp

        m, cfg = self.model, self.cfg
        dev = m.device
        self.task = task
        if self.s0 is not self._s_start:  # an odd number of steps swapped the buffers: start on the same one again
            self.s0, self.s1 = self.s1, self.s0
        if self.stepped:  # clear what the solver kept from the previous run (warm-start, applied forces)
            self.solver.reset(self.s0)
        newton.eval_fk(m, m.joint_q, m.joint_qd, self.s0)
        for s in (self.s0, self.s1):
            if s.body_f is not None:
                s.body_f.zero_()
        self.ctl.joint_target_q.assign(self._tgt_q0)
        self.ctl.joint_target_qd.zero_()
        self.body_q0 = self.s0.body_q.numpy().copy()
        if self.n_neighbours:
            self.d_nb_max.zero_()
            self.d_nb_snap.zero_()
        if task not in self._scheds:  # uploaded once per task and kept: captured graphs read these buffers
            sc = schedule(task, cfg)
            f64 = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.float64), dtype=wp.float64, device=dev)  # noqa: E731
            arrays = dict(
                s_close=f64(sc["s_close"]), s_squeeze=f64(sc["s_squeeze"]),
                disp=wp.array(np.asarray(sc["disp"], np.float64), dtype=wp.vec3d, device=dev),
                vel=wp.array(np.asarray(sc["vel"], np.float64), dtype=wp.vec3d, device=dev),
                gravity=wp.array(np.asarray(sc["gravity"], bool).astype(np.int32), dtype=wp.int32, device=dev))
            self._scheds[task] = (sc, arrays)
        self.sched, self.d_sched = self._scheds[task]
        for a in (self.d_step, self.d_p_ref, self.d_R_ref, self.d_max_dp, self.d_max_dr, self.d_last_dp, self.d_nan,
                  self.d_snap):
            a.zero_()
        self.graph_used = False
        self.graph_error = None
        self.capture_s = 0.0
        self.step_s = 0.0
        if self.d_overflow is not None:
            self.d_overflow.zero_()

    # -- one simulation step, no host data: targets(k) -> solver -> track(k) -> k += 1 ----------------------
    def _step(self):
        from ..kernels import sim_schedule as K

        cfg, sc, L, dev, a = self.cfg, self.sched, self.layout, self.model.device, self.d_sched
        nst = int(sc["n_steps"])
        fa = self.s0.body_f if self.s0.body_f is not None else self.s1.body_f
        fb = self.s1.body_f if self.s1.body_f is not None else fa
        K.launch_targets(self.d_step, nst, a["s_close"], a["s_squeeze"], a["disp"], a["vel"], a["gravity"],
                         self.d_pre, self.d_dpg, self.d_dgs, self.d_finger_coords, self.d_rot_t, self.d_wrist_coords,
                         self.d_wrist_dofs, self.d_object_body, self.d_weight,
                         self.ctl.joint_target_q, self.ctl.joint_target_qd, fa, fb, device=dev)
        self.solver.step(self.s0, self.s1, self.ctl, None, cfg.physics.dt)
        self.s0, self.s1 = self.s1, self.s0
        K.launch_track(self.d_step, nst, int(sc["ref_step"]), int(sc["lift_end_step"]), int(cfg.backend.record_every),
                       self.s0.body_q, int(L.bodies_per_copy), self.d_palm_body, self.d_object_body, self.d_com,
                       self.d_p_ref, self.d_R_ref, self.d_max_dp, self.d_max_dr, self.d_last_dp, self.d_nan,
                       self.d_snap, device=dev)
        if self.n_neighbours:
            start = int(round(max(NEIGHBOUR_REST_S, cfg.protocol.rest_time) / cfg.physics.dt))
            K.launch_track_points(self.d_step, nst, start, int(sc["lift_end_step"]), self.s0.body_q, self.d_nb_body,
                                  self.d_nb_points, self.d_nb_start, self.d_nb_max, self.d_nb_snap, device=dev)
        if self.d_overflow is not None:
            K.launch_overflow(self.d_overflow_step, self.d_overflow, device=dev)
        K.launch_advance(self.d_step, device=dev)
        self.stepped = True

    def _capture(self, n_steps: int):
        """Record ``n_steps`` (even: the s0/s1 swap returns to the same buffers) steps into a Warp graph.
        Returns the graph, or None (with ``graph_error`` set) when capture fails; nothing runs during capture."""
        import warp as wp

        s0, s1 = self.s0, self.s1
        t0 = time.perf_counter()
        try:
            with wp.ScopedCapture(device=self.model.device) as cap:
                for _ in range(n_steps):
                    self._step()
            graph = cap.graph
        except Exception as e:  # capture unsupported here: fall back to uncaptured steps
            self.s0, self.s1 = s0, s1
            self.graph_error = f"{type(e).__name__}: {e}"
            import warnings

            warnings.warn(f"ifg_warp.evaluate: graph capture failed, stepping without it ({self.graph_error})",
                          RuntimeWarning, stacklevel=3)
            return None
        assert self.s0 is s0 and self.s1 is s1
        self.capture_s = time.perf_counter() - t0
        return graph

    def _use_graph(self) -> bool:
        dev = self.model.device
        if self.use_cpu or not self.cfg.backend.cuda_graph:
            return False
        return bool(dev.is_cuda or self.cpu_graph_capture)

    def run(self) -> dict:
        """Run the schedule prepared by :meth:`set_task`; per-trial results as numpy arrays: ``final``
        (max_dp, max_dr, last_dp, nan, palm_rise at the end) and ``lift_end`` (the same at the schedule's
        ``lift_end_step``, when it has one)."""
        import warp as wp

        sc, L = self.sched, self.layout
        nst = int(sc["n_steps"])
        chunk = int(self.cfg.backend.graph_steps)
        t0 = time.perf_counter()
        k = 0
        if self._use_graph() and nst > chunk:
            # the first step runs eagerly (kernel loading, solver lazy set-up, state sync after a reset), then
            # whole captured chunks; the graph of (task, current state buffer) is captured once and replayed
            self._step()
            k = 1
            n_chunks = (nst - k) // chunk
            key = (self.task, id(self.s0))
            graph = self._graphs.get(key)
            if graph is None and n_chunks > 0:
                graph = self._capture(chunk)
                if graph is not None:
                    self._graphs[key] = graph
            if graph is not None:
                self.graph_used = True
                for _ in range(n_chunks):
                    wp.capture_launch(graph)
                k += n_chunks * chunk
        for _ in range(k, nst):
            self._step()
        wp.synchronize_device(self.model.device)
        self.step_s = time.perf_counter() - t0 - self.capture_s
        bq = self.s0.body_q.numpy()
        z0 = self.body_q0[L.palm_body, 2]
        self.overflow = None if self.d_overflow is None else self.d_overflow.numpy().astype(np.int64)
        out = {"final": dict(max_dp=self.d_max_dp.numpy().copy(), max_dr=self.d_max_dr.numpy().copy(),
                             last_dp=self.d_last_dp.numpy().copy(), nan=self.d_nan.numpy() != 0,
                             palm_rise=np.nan_to_num(bq[L.palm_body, 2] - z0))}
        if sc["lift_end_step"] >= 0:
            sn = self.d_snap.numpy()
            out["lift_end"] = dict(max_dp=sn[:, 0].copy(), max_dr=sn[:, 1].copy(), last_dp=sn[:, 2].copy(),
                                   nan=sn[:, 3] != 0, palm_rise=np.nan_to_num(sn[:, 4] - z0))
        if self.n_neighbours:  # (n, M) largest displacement of each neighbour [m]
            out["final"]["neighbour_dp"] = self.d_nb_max.numpy().copy()
            if "lift_end" in out:
                out["lift_end"]["neighbour_dp"] = self.d_nb_snap.numpy().copy()
        return out


