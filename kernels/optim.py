"""Optimiser kernels: packed parameters, Adam, DexGraspNet-style annealing, contact resampling.

Parameters of grasp b are packed as x[b] = [wrist translation (3), wrist rotation 6-D (6), joints (J)].
Every kernel has fixed shapes and reads its step counter from device memory, so one optimisation
iteration can be captured in a CUDA graph and replayed.
"""

import warp as wp


@wp.kernel
def _unpack_kernel(
    x_in: wp.array2d(dtype=float),
    pos_out: wp.array(dtype=wp.vec3),
    rot6_out: wp.array2d(dtype=float),
    q_out: wp.array2d(dtype=float),
):
    b, p = wp.tid()
    v = x_in[b, p]
    if p < 3:
        if p == 0:
            pos_out[b] = wp.vec3(x_in[b, 0], x_in[b, 1], x_in[b, 2])
    elif p < 9:
        rot6_out[b, p - 3] = v
    else:
        q_out[b, p - 9] = v


@wp.kernel
def _pack_grad_kernel(
    pos_grad_in: wp.array(dtype=wp.vec3),
    rot6_grad_in: wp.array2d(dtype=float),
    q_grad_in: wp.array2d(dtype=float),
    energy_in: wp.array(dtype=float),
    grad_out: wp.array2d(dtype=float),
):
    """Gradients of the unpacked parameters back into the packed layout; non-finite entries -> 0."""
    b, p = wp.tid()
    g = float(0.0)
    if p < 3:
        g = pos_grad_in[b][p]
    elif p < 9:
        g = rot6_grad_in[b, p - 3]
    else:
        g = q_grad_in[b, p - 9]
    if not wp.isfinite(g) or not wp.isfinite(energy_in[b]):
        g = 0.0
    grad_out[b, p] = g


@wp.kernel
def _adam_kernel(
    grad_in: wp.array2d(dtype=float),
    lr_in: wp.array(dtype=float),
    step_in: wp.array(dtype=int),
    n_steps: int,
    lr_final: float,
    beta1: float,
    beta2: float,
    eps: float,
    x_out: wp.array2d(dtype=float),
    m_out: wp.array2d(dtype=float),
    v_out: wp.array2d(dtype=float),
):
    b, p = wp.tid()
    g = grad_in[b, p]
    if not wp.isfinite(g):
        g = 0.0
    m = beta1 * m_out[b, p] + (1.0 - beta1) * g
    v = beta2 * v_out[b, p] + (1.0 - beta2) * g * g
    m_out[b, p] = m
    v_out[b, p] = v
    t = float(step_in[0] + 1)
    mhat = m / (1.0 - wp.pow(beta1, t))
    vhat = v / (1.0 - wp.pow(beta2, t))
    # exponential decay from lr to lr * lr_final over n_steps: large moves first, millimetre precision last
    frac = wp.min(float(step_in[0]) / float(wp.max(n_steps, 1)), 1.0)
    lr = lr_in[p] * wp.pow(lr_final, frac)
    x_out[b, p] = x_out[b, p] - lr * mhat / (wp.sqrt(vhat) + eps)


@wp.kernel
def _increment_kernel(step_out: wp.array(dtype=int)):
    step_out[0] = step_out[0] + 1


@wp.kernel
def _clamp_joints_kernel(lower_in: wp.array(dtype=float), upper_in: wp.array(dtype=float), margin: float,
                         x_out: wp.array2d(dtype=float)):
    """Keep joints within [lower - margin, upper + margin] (the limit energy handles the margin)."""
    b, j = wp.tid()
    v = x_out[b, 9 + j]
    x_out[b, 9 + j] = wp.clamp(v, lower_in[j] - margin, upper_in[j] + margin)


@wp.kernel
def _resample_contacts_kernel(
    idx_in: wp.array2d(dtype=int),
    pool_start_in: wp.array(dtype=int),
    pool_count_in: wp.array(dtype=int),
    pool_in: wp.array(dtype=int),
    prob: float,
    seed: int,
    step_in: wp.array(dtype=int),
    idx_out: wp.array2d(dtype=int),
):
    b, s = wp.tid()
    n = idx_in.shape[1]
    state = wp.rand_init(seed, (step_in[0] * idx_in.shape[0] + b) * n + s)
    cur = idx_in[b, s]
    if wp.randf(state) < prob:
        cur = pool_in[pool_start_in[s] + wp.randi(state, 0, pool_count_in[s])]
    idx_out[b, s] = cur


@wp.kernel
def _metropolis_kernel(
    e_cur_in: wp.array(dtype=float),
    e_new_in: wp.array(dtype=float),
    temperature_in: wp.array(dtype=float),
    seed: int,
    step_in: wp.array(dtype=int),
    accept_out: wp.array(dtype=int),
):
    """accept if u < exp((E - E') / T); non-finite proposals are always rejected."""
    b = wp.tid()
    state = wp.rand_init(seed + 7919, step_in[0] * e_cur_in.shape[0] + b)
    e0 = e_cur_in[b]
    e1 = e_new_in[b]
    a = int(0)
    if wp.isfinite(e1):
        if e1 <= e0:
            a = 1
        else:
            t = wp.max(temperature_in[0], 1.0e-12)
            if wp.randf(state) < wp.exp((e0 - e1) / t):
                a = 1
    accept_out[b] = a


@wp.kernel
def _select_rows_float_kernel(accept_in: wp.array(dtype=int), new_in: wp.array2d(dtype=float), cur_out: wp.array2d(dtype=float)):
    b, p = wp.tid()
    if accept_in[b] == 1:
        cur_out[b, p] = new_in[b, p]


@wp.kernel
def _select_rows_int_kernel(accept_in: wp.array(dtype=int), new_in: wp.array2d(dtype=int), cur_out: wp.array2d(dtype=int)):
    b, p = wp.tid()
    if accept_in[b] == 1:
        cur_out[b, p] = new_in[b, p]


@wp.kernel
def _select_float_kernel(accept_in: wp.array(dtype=int), new_in: wp.array(dtype=float), cur_out: wp.array(dtype=float)):
    b = wp.tid()
    if accept_in[b] == 1:
        cur_out[b] = new_in[b]


@wp.kernel
def _grad_sq_mean_kernel(grad_in: wp.array2d(dtype=float), inv_b: float, out: wp.array(dtype=float)):
    b, p = wp.tid()
    g = grad_in[b, p]
    if wp.isfinite(g):
        wp.atomic_add(out, p, g * g * inv_b)


@wp.kernel
def _anneal_propose_kernel(
    x_in: wp.array2d(dtype=float),
    grad_in: wp.array2d(dtype=float),
    ema_in: wp.array(dtype=float),
    step_size_in: wp.array(dtype=float),
    x_out: wp.array2d(dtype=float),
):
    """DexGraspNet proposal: x' = x - s_k * g / (sqrt(v) + 1e-6) with v the batch-mean EMA of g^2."""
    b, p = wp.tid()
    g = grad_in[b, p]
    if not wp.isfinite(g):
        g = 0.0
    x_out[b, p] = x_in[b, p] - step_size_in[0] * g / (wp.sqrt(ema_in[p]) + 1.0e-6)


@wp.kernel
def _ema_update_kernel(sq_in: wp.array(dtype=float), mu: float, ema_out: wp.array(dtype=float)):
    p = wp.tid()
    ema_out[p] = mu * ema_out[p] + (1.0 - mu) * sq_in[p]


@wp.kernel
def _anneal_schedule_kernel(
    step_in: wp.array(dtype=int),
    step0: float,
    step_decay: float,
    step_period: int,
    t0: float,
    t_decay: float,
    t_period: int,
    step_size_out: wp.array(dtype=float),
    temperature_out: wp.array(dtype=float),
):
    k = step_in[0]
    step_size_out[0] = step0 * wp.pow(step_decay, float(k / step_period))
    temperature_out[0] = t0 * wp.pow(t_decay, float(k / t_period))


@wp.kernel
def _track_best_kernel(
    e_in: wp.array(dtype=float),
    x_in: wp.array2d(dtype=float),
    idx_in: wp.array2d(dtype=int),
    best_e_out: wp.array(dtype=float),
    best_x_out: wp.array2d(dtype=float),
    best_idx_out: wp.array2d(dtype=int),
):
    b = wp.tid()
    e = e_in[b]
    if wp.isfinite(e) and e < best_e_out[b]:
        best_e_out[b] = e
        for p in range(x_in.shape[1]):
            best_x_out[b, p] = x_in[b, p]
        for s in range(idx_in.shape[1]):
            best_idx_out[b, s] = idx_in[b, s]


@wp.kernel
def _temperature_kernel(step_in: wp.array(dtype=int), t0: float, decay: float, period: int,
                        temperature_out: wp.array(dtype=float)):
    """T_k = T0 * decay^(k // period), from the device-side step counter (graph-capturable)."""
    temperature_out[0] = t0 * wp.pow(decay, float(step_in[0] / period))
