"""Device side of the grasp-evaluation loop (``ifg_warp.sim``): per-step drive targets and pose tracking.

The whole trial schedule lives on the device and a 1-element step counter says which step runs, so one
simulation step is a fixed sequence of launches with no host data: :func:`launch_targets` (finger / wrist
PD targets and the object's weight compensation for step k) -> ``solver.step`` -> :func:`launch_track`
(object pose in the palm frame, on record steps) -> :func:`launch_advance` (k += 1), plus
:func:`launch_overflow` (MuJoCo Warp's overflow flags) where the solver reports them. That sequence is
what the evaluator captures into a CUDA graph; on the CPU (MuJoCo C) the same kernels run uncaptured.
One thread per trial; positions in metres, angles in degrees where named so, forces in newtons.

Arithmetic is float64 where the host reference is (the schedule blend, R^T d, the palm-frame pose and its
angle), so that the targets cast to float32 equal the float64 host formula's and the tracked quantities match the
NumPy reference (``ifg_warp.sim.verdicts.relative_pose`` / ``rotation_angle_deg``).
"""

import warp as wp

DBL_MAX = wp.constant(wp.float64(1.7976931348623157e308))
RAD2DEG = wp.constant(wp.float64(57.29577951308232))


@wp.kernel
def _targets_kernel(
    step_in: wp.array(dtype=wp.int32),
    n_steps: int,
    s_close_in: wp.array(dtype=wp.float64),
    s_squeeze_in: wp.array(dtype=wp.float64),
    disp_in: wp.array(dtype=wp.vec3d),
    vel_in: wp.array(dtype=wp.vec3d),
    gravity_in: wp.array(dtype=wp.int32),
    pre_in: wp.array2d(dtype=wp.float64),
    d_pre_grasp_in: wp.array2d(dtype=wp.float64),
    d_grasp_squeeze_in: wp.array2d(dtype=wp.float64),
    finger_coords_in: wp.array2d(dtype=wp.int32),
    wrist_rot_t_in: wp.array(dtype=wp.mat33d),
    wrist_coords_in: wp.array2d(dtype=wp.int32),
    wrist_dofs_in: wp.array2d(dtype=wp.int32),
    object_body_in: wp.array(dtype=wp.int32),
    object_weight_in: wp.array(dtype=wp.float32),
    target_q_out: wp.array(dtype=wp.float32),
    target_qd_out: wp.array(dtype=wp.float32),
    body_f_a_out: wp.array(dtype=wp.spatial_vector),
    body_f_b_out: wp.array(dtype=wp.spatial_vector),
):
    """One thread per trial: fingers = pre + s_close (grasp - pre) + s_squeeze (squeeze - grasp);
    wrist D6 linear coords = R^T disp, their velocity targets = R^T vel (palm frame); the object's weight is
    cancelled (+z force at the COM, written to both states' ``body_f``) while gravity is off."""
    i = wp.tid()
    k = step_in[0]
    if k >= n_steps:
        k = n_steps - 1
    sc = s_close_in[k]
    ss = s_squeeze_in[k]
    for j in range(finger_coords_in.shape[1]):
        v = pre_in[i, j] + sc * d_pre_grasp_in[i, j] + ss * d_grasp_squeeze_in[i, j]
        target_q_out[finger_coords_in[i, j]] = wp.float32(v)
    Rt = wrist_rot_t_in[i]
    d = Rt * disp_in[k]
    w = Rt * vel_in[k]
    for a in range(3):
        target_q_out[wrist_coords_in[i, a]] = wp.float32(d[a])
        target_qd_out[wrist_dofs_in[i, a]] = wp.float32(w[a])
    fz = wp.float32(0.0)
    if gravity_in[k] == 0:
        fz = object_weight_in[i]
    f = wp.spatial_vector(0.0, 0.0, fz, 0.0, 0.0, 0.0)
    b = object_body_in[i]
    body_f_a_out[b] = f
    body_f_b_out[b] = f


@wp.kernel
def _advance_kernel(step_io: wp.array(dtype=wp.int32)):
    step_io[0] = step_io[0] + 1


@wp.kernel
def _overflow_kernel(overflow_in: wp.array(dtype=wp.int32), acc_out: wp.array(dtype=wp.int32)):
    """OR one step's per-world MuJoCo Warp overflow bits (cleared by Newton before every step) into a run total."""
    w = wp.tid()
    acc_out[w] = acc_out[w] | overflow_in[w]


@wp.func
def _quat_to_mat_d(x: wp.float64, y: wp.float64, z: wp.float64, w: wp.float64) -> wp.mat33d:
    """Rotation matrix of the unit quaternion (x, y, z, w), as ``ifg_warp.hand.rotations.quat_xyzw_to_matrix``."""
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    return wp.mat33d(
        one - two * (y * y + z * z), two * (x * y - z * w), two * (x * z + y * w),
        two * (x * y + z * w), one - two * (x * x + z * z), two * (y * z - x * w),
        two * (x * z - y * w), two * (y * z + x * w), one - two * (x * x + y * y),
    )


@wp.func
def _nan_to_num_d(v: wp.float64) -> wp.float64:
    """numpy.nan_to_num for one float64: NaN -> 0, +-inf -> +-DBL_MAX."""
    if wp.isnan(v):
        return wp.float64(0.0)
    if wp.isinf(v):
        if v > wp.float64(0.0):
            return DBL_MAX
        return -DBL_MAX
    return v


@wp.func
def _body_pose_d(body_q: wp.array(dtype=wp.transform), b: int):
    t = body_q[b]
    p = wp.vec3d(wp.float64(t[0]), wp.float64(t[1]), wp.float64(t[2]))
    R = _quat_to_mat_d(wp.float64(t[3]), wp.float64(t[4]), wp.float64(t[5]), wp.float64(t[6]))
    return p, R


@wp.func
def rel_pose_d(body_q: wp.array(dtype=wp.transform), palm: int, obj: int, com: wp.vec3d):
    """Object COM position and rotation in the palm frame (float64), as ``ifg_warp.sim.verdicts.relative_pose``."""
    pp, Rp = _body_pose_d(body_q, palm)
    po, Ro = _body_pose_d(body_q, obj)
    c = po + Ro * com
    Rpt = wp.transpose(Rp)
    return Rpt * (c - pp), Rpt * Ro


@wp.func
def rot_angle_deg_d(Ra: wp.mat33d, Rb: wp.mat33d) -> wp.float64:
    """Angle of Ra^T Rb [deg] from the trace (``ifg_warp.sim.verdicts.rotation_angle_deg``)."""
    tr = wp.float64(0.0)
    for r in range(3):
        for c in range(3):
            tr += Ra[r, c] * Rb[r, c]
    x = wp.clamp((tr - wp.float64(1.0)) / wp.float64(2.0), wp.float64(-1.0), wp.float64(1.0))
    return wp.acos(x) * RAD2DEG


@wp.kernel
def _track_kernel(
    step_in: wp.array(dtype=wp.int32),
    n_steps: int,
    ref_step: int,
    snap_step: int,
    record_every: int,
    body_q_in: wp.array(dtype=wp.transform),
    bodies_per_copy: int,
    palm_body_in: wp.array(dtype=wp.int32),
    object_body_in: wp.array(dtype=wp.int32),
    com_in: wp.array(dtype=wp.vec3d),
    p_ref_io: wp.array(dtype=wp.vec3d),
    R_ref_io: wp.array(dtype=wp.mat33d),
    max_dp_io: wp.array(dtype=wp.float64),
    max_dr_io: wp.array(dtype=wp.float64),
    last_dp_io: wp.array(dtype=wp.float64),
    nan_io: wp.array(dtype=wp.int32),
    snap_out: wp.array2d(dtype=wp.float64),
):
    """After step k (the counter, not yet advanced): on record steps (k >= ref_step and (k - ref_step) %
    record_every == 0, the last step, or ``snap_step``) update max / last COM displacement and max rotation
    vs the pose at ``ref_step`` (stored then), and flag non-finite poses of any body of the trial's copy.
    At ``snap_step`` (-1: none) the running values are also copied to ``snap_out[i]`` = (max_dp, max_dr,
    last_dp, nan, palm z): the verdict of an earlier task inside the same run (sequential Lift)."""
    i = wp.tid()
    k = step_in[0]
    if k < ref_step or k >= n_steps:
        return
    if (k - ref_step) % record_every != 0 and k != n_steps - 1 and k != snap_step:
        return
    finite = int(1)
    for j in range(bodies_per_copy):
        t = body_q_in[i * bodies_per_copy + j]
        for e in range(7):
            if not wp.isfinite(t[e]):
                finite = 0
    p, R = rel_pose_d(body_q_in, palm_body_in[i], object_body_in[i], com_in[i])
    for a in range(3):
        if not wp.isfinite(p[a]):
            finite = 0
        p[a] = _nan_to_num_d(p[a])
    for r in range(3):
        for c in range(3):
            R[r, c] = _nan_to_num_d(R[r, c])
    if finite == 0:
        nan_io[i] = 1
    if k == ref_step:
        p_ref_io[i] = p
        R_ref_io[i] = R
    dp = wp.length(p - p_ref_io[i])
    last_dp_io[i] = dp
    max_dp_io[i] = wp.max(max_dp_io[i], dp)
    max_dr_io[i] = wp.max(max_dr_io[i], rot_angle_deg_d(R_ref_io[i], R))
    if k == snap_step:
        snap_out[i, 0] = max_dp_io[i]
        snap_out[i, 1] = max_dr_io[i]
        snap_out[i, 2] = dp
        snap_out[i, 3] = wp.float64(nan_io[i])
        snap_out[i, 4] = _nan_to_num_d(wp.float64(body_q_in[palm_body_in[i]][2]))


# ------------------------------------------------------------------------------------------- launchers
def launch_targets(step_in, n_steps: int, s_close_in, s_squeeze_in, disp_in, vel_in, gravity_in, pre_in, d_pre_grasp_in,
                   d_grasp_squeeze_in, finger_coords_in, wrist_rot_t_in, wrist_coords_in, wrist_dofs_in, object_body_in,
                   object_weight_in, target_q_out, target_qd_out, body_f_a_out, body_f_b_out, device=None):
    """PD targets and weight compensation of step k = step_in[0] (clamped to ``n_steps - 1``) for N trials.

    Args:
        step_in: (1,) int32 step counter; n_steps: schedule length.
        s_close_in, s_squeeze_in: (n_steps,) float64 closing / squeezing blend; disp_in, vel_in: (n_steps,)
            ``wp.vec3d`` wrist displacement [m] and velocity [m/s] (world frame); gravity_in: (n_steps,) int32
            1 where gravity acts.
        pre_in, d_pre_grasp_in, d_grasp_squeeze_in: (N, J) float64 pre-grasp joints and the grasp - pre,
            squeeze - grasp differences [rad]; finger_coords_in: (N, J) int32 their joint coordinates.
        wrist_rot_t_in: (N,) ``wp.mat33d`` R^T of the wrist; wrist_coords_in, wrist_dofs_in: (N, 3) int32 the wrist's
            linear joint coordinates and DoFs.
        object_body_in: (N,) int32 object body; object_weight_in: (N,) float32 its weight [N].
        target_q_out, target_qd_out: float32 joint position / velocity targets (the model's coordinates / DoFs).
        body_f_a_out, body_f_b_out: ``wp.spatial_vector`` body forces of both states (the object's is set).
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_targets_kernel, dim=object_body_in.shape[0], device=device,
              inputs=[step_in, int(n_steps), s_close_in, s_squeeze_in, disp_in, vel_in, gravity_in, pre_in, d_pre_grasp_in,
                      d_grasp_squeeze_in, finger_coords_in, wrist_rot_t_in, wrist_coords_in, wrist_dofs_in,
                      object_body_in, object_weight_in],
              outputs=[target_q_out, target_qd_out, body_f_a_out, body_f_b_out])


def launch_track(step_in, n_steps: int, ref_step: int, snap_step: int, record_every: int, body_q_in, bodies_per_copy: int,
                 palm_body_in, object_body_in, com_in, p_ref_io, R_ref_io, max_dp_io, max_dr_io, last_dp_io, nan_io,
                 snap_out, device=None):
    """Object pose tracking after step k = step_in[0] for N trials (record steps only; see the kernel).

    Args:
        step_in: (1,) int32 step counter (not yet advanced); n_steps: schedule length; ref_step: the step whose
            pose is the reference; snap_step: the step whose running values go to ``snap_out`` (-1: none);
            record_every: record-step spacing.
        body_q_in: (N * bodies_per_copy,) ``wp.transform`` body poses; palm_body_in, object_body_in: (N,) int32
            bodies; com_in: (N,) ``wp.vec3d`` object COM [m], body frame.
        p_ref_io: (N,) ``wp.vec3d`` [m], R_ref_io: (N,) ``wp.mat33d`` reference pose in the palm frame;
            max_dp_io, last_dp_io: (N,) float64 COM displacement [m]; max_dr_io: (N,) float64 rotation [deg];
            nan_io: (N,) int32 non-finite flags (all read and updated).
        snap_out: (N, 5) float64 (max_dp, max_dr, last_dp, nan, palm z) at ``snap_step``.
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_track_kernel, dim=palm_body_in.shape[0], device=device,
              inputs=[step_in, int(n_steps), int(ref_step), int(snap_step), int(record_every), body_q_in,
                      int(bodies_per_copy), palm_body_in, object_body_in, com_in],
              outputs=[p_ref_io, R_ref_io, max_dp_io, max_dr_io, last_dp_io, nan_io, snap_out])


@wp.kernel
def _track_points_kernel(
    step_in: wp.array(dtype=wp.int32),
    n_steps: int,
    start_step: int,
    snap_step: int,
    body_q_in: wp.array(dtype=wp.transform),
    body_in: wp.array2d(dtype=wp.int32),
    points_in: wp.array2d(dtype=wp.vec3d),
    start_io: wp.array3d(dtype=wp.vec3d),
    max_dp_io: wp.array2d(dtype=wp.float64),
    snap_out: wp.array2d(dtype=wp.float64),
):
    """After step k (the counter, not yet advanced): for trial i and tracked body j, the largest displacement of
    its points ``points_in[j]`` (body frame) from their positions after ``start_step`` (stored then in
    ``start_io[i, j]``) so far, into ``max_dp_io[i, j]`` (non-finite poses leave it unchanged); at ``snap_step``
    copied to ``snap_out``."""
    i, j = wp.tid()
    k = step_in[0]
    if k < start_step or k >= n_steps:
        return
    t = body_q_in[body_in[i, j]]
    p = wp.vec3d(wp.float64(t[0]), wp.float64(t[1]), wp.float64(t[2]))
    qd = wp.quatd(wp.float64(t[3]), wp.float64(t[4]), wp.float64(t[5]), wp.float64(t[6]))
    dmax = max_dp_io[i, j]
    for e in range(points_in.shape[1]):
        x = p + wp.quat_rotate(qd, points_in[j, e])
        if k == start_step:
            start_io[i, j, e] = x
        d = wp.length(x - start_io[i, j, e])
        if wp.isfinite(d):
            dmax = wp.max(dmax, d)
    max_dp_io[i, j] = dmax
    if k == snap_step:
        snap_out[i, j] = dmax


def launch_track_points(step_in, n_steps: int, start_step: int, snap_step: int, body_q_in, body_in, points_in,
                        start_io, max_dp_io, snap_out, device=None):
    """Largest displacement of tracked bodies' points from their start for N trials (every step).

    Args:
        step_in: (1,) int32 step counter (not yet advanced); n_steps: schedule length; start_step: the step after
            which the start positions are taken (the bodies' rest on their contacts); snap_step: the step whose
            running values go to ``snap_out`` (-1: none).
        body_q_in: ``wp.transform`` body poses (world); body_in: (N, M) int32 the M tracked bodies of each trial.
        points_in: (M, P) ``wp.vec3d`` points of each tracked body, its body frame [m] (e.g. its bounding-box
            corners: a turn shows as a displacement too); start_io: (N, M, P) ``wp.vec3d`` their start positions
            (written at ``start_step``).
        max_dp_io: (N, M) float64 largest displacement so far [m] (read and updated; zero it per run).
        snap_out: (N, M) float64, ``max_dp_io`` at ``snap_step``.
        device: Warp device (None: Warp's default device, as ``wp.launch``).
    """
    wp.launch(_track_points_kernel, dim=body_in.shape, device=device,
              inputs=[step_in, int(n_steps), int(start_step), int(snap_step), body_q_in, body_in, points_in],
              outputs=[start_io, max_dp_io, snap_out])


def launch_overflow(overflow_in, acc_out, device=None):
    """acc_out |= overflow_in, (N_worlds,) int32: one step's MuJoCo Warp overflow bits into a run total."""
    wp.launch(_overflow_kernel, dim=overflow_in.shape[0], device=device, inputs=[overflow_in], outputs=[acc_out])


def launch_advance(step_io, device=None):
    """step_io[0] += 1 (the device-side step counter)."""
    wp.launch(_advance_kernel, dim=1, device=device, inputs=[step_io])
