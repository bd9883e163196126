"""The device-resident optimiser of the grasp-synthesis stage: Adam with Metropolis contact resampling, or the
DexGraspNet annealing schedule, over one fixed batch (CUDA-graph replay on GPUs)."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..enums import OptimizerMethod
from ..hand.rotations import matrix_to_rot6d
from ..kernels import optimizer_steps as ko
from .config import OptimizeCfg
from .energy import TERM_NAMES, GraspEnergy


class GraspOptimizer:
    """Device-resident optimiser for one fixed batch (reused across calls of the same shape)."""

    def __init__(self, energy: GraspEnergy, cfg: OptimizeCfg, seed: int = 0):
        self.E, self.cfg, self.seed = energy, cfg, int(seed)
        dev, B, J = energy.device, energy.B, energy.hand.n_joints
        self.P = P = 9 + J
        self.device = dev
        z2 = lambda shape, dt=float, g=False: wp.zeros(shape, dtype=dt, device=dev, requires_grad=g)  # noqa: E731
        self.x = z2((B, P))
        self.x_new = z2((B, P))
        self.pos = wp.zeros(B, dtype=wp.vec3, device=dev)
        self.rot6 = z2((B, 6))
        self.q = z2((B, J))
        self.m, self.v = z2((B, P)), z2((B, P))
        self.grad = z2((B, P))
        self.idx = wp.zeros((B, energy.pools.n), dtype=int, device=dev)
        self.idx_new = wp.zeros_like(self.idx)
        self.e_cur, self.e_new = z2(B), z2(B)
        self.accept = wp.zeros(B, dtype=int, device=dev)
        self.step = wp.zeros(1, dtype=int, device=dev)
        self.best_e = z2(B)
        self.best_x = z2((B, P))
        self.best_idx = wp.zeros_like(self.idx)
        self.temperature = z2(1)
        self.step_size = z2(1)
        self.ema = z2(P)
        self.sq = z2(P)
        lr = np.concatenate([np.full(3, cfg.lr_pos), np.full(6, cfg.lr_rot), np.full(J, cfg.lr_joint)]).astype(np.float32)
        self.lr = wp.array(lr, dtype=float, device=dev)
        p = energy.pools
        self.pool = (wp.array(p.start, dtype=int, device=dev), wp.array(p.count, dtype=int, device=dev),
                     wp.array(p.pool, dtype=int, device=dev))

    def set_state(self, wrist_pos, wrist_rot, q, contact_idx):
        x = np.concatenate([wrist_pos, matrix_to_rot6d(wrist_rot), q], axis=1).astype(np.float32)
        self.x.assign(x)
        self.idx.assign(np.asarray(contact_idx, np.int32))
        for a in (self.m, self.v, self.ema, self.step):
            a.zero_()
        self.best_e.fill_(np.inf)

    def evaluate(self, x: wp.array, idx: wp.array, grad: bool, e_out: wp.array):
        E, dev = self.E, self.device
        ko.launch_unpack(x, self.pos, self.rot6, self.q, device=dev)
        if grad:
            E.value_and_grad(self.pos, self.rot6, self.q, idx)
            ko.launch_pack_grad(E.grad_pos, E.grad_rot6, E.grad_q, E.energy, self.grad, device=dev)
        else:
            E.forward(self.pos, self.rot6, self.q, idx)
        wp.copy(e_out, E.energy)

    def _adam_iteration(self, k: int):
        cfg, dev = self.cfg, self.device
        self.evaluate(self.x, self.idx, True, self.e_cur)
        ko.launch_track_best(self.e_cur, self.x, self.idx, self.best_e, self.best_x, self.best_idx, device=dev)
        if (k + 1) % cfg.resample_every == 0:
            # contact proposal at the same x: only the contact terms are re-evaluated; the step below uses
            # the gradient of the old contacts (one step stale when accepted)
            t0, decay, period = cfg.temperature
            ko.launch_temperature(self.step, float(t0), float(decay), int(period), self.temperature, device=dev)
            ko.launch_resample_contacts(self.idx, *self.pool, cfg.resample_prob, self.seed, self.step, self.idx_new, device=dev)
            self.E.forward_contacts(self.idx_new)  # same x: only the contact terms change
            wp.copy(self.e_new, self.E.energy)
            ko.launch_metropolis(self.e_cur, self.e_new, self.temperature, self.seed, self.step, self.accept, device=dev)
            ko.launch_select(self.accept, self.idx_new, self.idx, device=dev)
        ko.launch_adam(self.grad, self.lr, self.step, int(cfg.n_iters), float(cfg.lr_final), cfg.beta1, cfg.beta2, 1e-8,
                       self.x, self.m, self.v, device=dev)
        ko.launch_clamp_joints(self.E.lower, self.E.upper, float(cfg.joint_margin), self.x, device=dev)
        ko.launch_increment(self.step, device=dev)

    def _anneal_iteration(self, k: int):
        cfg, dev, B = self.cfg, self.device, self.E.B
        s0, sd, sp = cfg.anneal_step
        t0, td, tp = cfg.anneal_temperature
        ko.launch_anneal_schedule(self.step, s0, sd, int(sp), t0, td, int(tp), self.step_size, self.temperature, device=dev)
        self.sq.zero_()
        ko.launch_grad_sq_mean(self._cur_grad, 1.0 / B, self.sq, device=dev)
        ko.launch_ema_update(self.sq, 0.98, self.ema, device=dev)
        ko.launch_anneal_propose(self.x, self._cur_grad, self.ema, self.step_size, self.x_new, device=dev)
        ko.launch_resample_contacts(self.idx, *self.pool, 0.5, self.seed, self.step, self.idx_new, device=dev)
        self.evaluate(self.x_new, self.idx_new, True, self.e_new)
        ko.launch_metropolis(self.e_cur, self.e_new, self.temperature, self.seed, self.step, self.accept, device=dev)
        ko.launch_select(self.accept, self.x_new, self.x, device=dev)
        ko.launch_select(self.accept, self.grad, self._cur_grad, device=dev)
        ko.launch_select(self.accept, self.idx_new, self.idx, device=dev)
        ko.launch_select(self.accept, self.e_new, self.e_cur, device=dev)
        ko.launch_track_best(self.e_cur, self.x, self.idx, self.best_e, self.best_x, self.best_idx, device=dev)
        ko.launch_increment(self.step, device=dev)

    def run(self, n_iters: int, progress: bool = False) -> np.ndarray:
        """Run ``n_iters`` steps. On CUDA (``cfg.cuda_graph``) one block of ``resample_every`` steps is
        captured as a CUDA graph and replayed; elsewhere (or if capture fails) steps launch eagerly."""
        n_iters = int(n_iters)
        adam = self.cfg.method == OptimizerMethod.ADAM
        step = self._adam_iteration if adam else self._anneal_iteration
        if not adam:
            self.evaluate(self.x, self.idx, True, self.e_cur)
            self._cur_grad = wp.clone(self.grad)
        block = self.cfg.resample_every if adam else 1
        history = []
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=n_iters, desc=f"optimising {self.E.B} grasps ({self.cfg.method})", unit="it")
        graph = None
        if self.device.is_cuda and self.cfg.cuda_graph and n_iters >= block:
            try:
                with wp.ScopedCapture(device=self.device) as cap:
                    for k in range(block):
                        step(k)
                graph = cap.graph
                done = block  # the capture itself does not execute: replay it now
                wp.capture_launch(graph)
            except Exception as e:  # pragma: no cover - depends on the driver
                import warnings

                warnings.warn(f"CUDA graph capture failed ({e}); running eagerly")
                graph, done = None, 0
        else:
            done = 0
        k = done
        while k < n_iters:
            if graph is not None and k + block <= n_iters:
                wp.capture_launch(graph)
                k += block
            else:
                step(k)
                k += 1
            if bar is not None:
                bar.update(k - bar.n)
                if len(history) < k // 10 + 1:
                    e = self.e_cur.numpy()
                    history.append(float(np.mean(e[np.isfinite(e)])) if np.isfinite(e).any() else float("nan"))
        if bar is not None:
            bar.close()
        # the final state counts too
        self.evaluate(self.x, self.idx, False, self.e_cur)
        ko.launch_track_best(self.e_cur, self.x, self.idx, self.best_e, self.best_x, self.best_idx, device=self.device)
        return np.array(history)


def least_colliding(opt: GraspOptimizer, wpos: np.ndarray, R: np.ndarray, q: np.ndarray, idx: np.ndarray):
    """Per grasp, the candidate k of (K, B, ...) poses with the least weighted E_pen + E_table + E_scene at the
    start (the optimiser's own energy and buffers, no gradient); ties go to the lowest k."""
    E = opt.E
    w = E.cfg.weights()
    cols = [TERM_NAMES.index(t) for t in ("pen", "table", "scene")]
    cost = np.empty((len(wpos), E.B))
    for k in range(len(wpos)):
        opt.set_state(wpos[k], R[k], q[k], idx)
        opt.evaluate(opt.x, opt.idx, False, opt.e_cur)
        t = E.terms.numpy()
        cost[k] = t[:, cols] @ w[cols]
    best = np.argmin(cost, axis=0)  # first minimum: candidate 0 unless another collides less
    b = np.arange(E.B)
    return wpos[best, b], R[best, b], q[best, b]



def nearest_contacts(opt: GraspOptimizer, wpos: np.ndarray, R: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(B, n) contact selection for given poses: slot by slot, the candidate of the slot's pool nearest the object
    surface (least ``|signed distance|``) that no earlier slot of the grasp took. Used for starting grasps that come
    without one (``optimize(init=...)``); every candidate's distance is read from the optimiser's own energy,
    ``n`` candidates per evaluation."""
    E, p = opt.E, opt.E.pools
    n_cand = int(p.pool.max()) + 1
    dist = np.full((E.B, n_cand), np.inf)
    opt.set_state(wpos, R, q, np.zeros((E.B, p.n), np.int32))
    for lo in range(0, n_cand, p.n):
        chunk = np.minimum(np.arange(lo, lo + p.n), n_cand - 1).astype(np.int32)
        opt.idx.assign(np.broadcast_to(chunk, (E.B, p.n)).copy())
        opt.evaluate(opt.x, opt.idx, False, opt.e_cur)
        d = np.abs(E.contact_dist.numpy())
        dist[:, chunk] = np.where(np.isfinite(d), d, np.inf)
    idx = np.empty((E.B, p.n), np.int32)
    b = np.arange(E.B)
    taken = np.zeros((E.B, n_cand), bool)
    for s in range(p.n):
        cand = p.pool[p.start[s]:p.start[s] + p.count[s]]
        ds = np.where(taken[:, cand], np.inf, dist[:, cand])
        pick = cand[np.argmin(ds, axis=1)]
        idx[:, s] = pick
        taken[b, pick] = True
    return idx
