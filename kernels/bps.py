"""Basis point set (BPS) encoding of point clouds (Prokudin et al. 2019): for every basis point, the distance to
its nearest cloud point, and optionally the offset to it.

A batch of B clouds is stored flat: ``points_in`` (sum of the clouds' sizes,) ``wp.vec3`` with cloud b's points at
``points_in[start_in[b] : start_in[b] + count_in[b]]``. One thread per (cloud, basis point): ``dim = (B, N)``; each
scans its cloud (brute force: exact, and the fastest for the few thousand points of one cropped depth cloud). A
cloud with no point writes ``empty_value`` and a zero offset. Units: metres.
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def _bps_encode_kernel(
    points_in: wp.array(dtype=wp.vec3),
    start_in: wp.array(dtype=wp.int32),
    count_in: wp.array(dtype=wp.int32),
    basis_in: wp.array(dtype=wp.vec3),
    empty_value_in: float,
    write_offset_in: int,
    dist_out: wp.array2d(dtype=float),
    offset_out: wp.array2d(dtype=wp.vec3),
):
    b, n = wp.tid()
    p0 = basis_in[n]
    start = start_in[b]
    count = count_in[b]
    best = float(1.0e30)
    best_i = int(-1)
    for k in range(count):
        d = points_in[start + k] - p0
        dd = wp.dot(d, d)
        if dd < best:
            best = dd
            best_i = start + k
    if best_i < 0:
        dist_out[b, n] = empty_value_in
        if write_offset_in != 0:
            offset_out[b, n] = wp.vec3(0.0, 0.0, 0.0)
    else:
        dist_out[b, n] = wp.sqrt(best)
        if write_offset_in != 0:
            offset_out[b, n] = points_in[best_i] - p0


def launch_bps_encode(points_in, start_in, count_in, basis_in, empty_value_in: float, dist_out, offset_out=None,
                      device=None):
    """Nearest-point distance (and offset) from each of N basis points to each of B clouds.

    Args:
        points_in: (P,) ``wp.vec3`` the clouds' points, cloud after cloud [m].
        start_in: (B,) int32 index of each cloud's first point in ``points_in``.
        count_in: (B,) int32 points of each cloud (0: an empty cloud).
        basis_in: (N,) ``wp.vec3`` basis points, in the clouds' frame [m].
        empty_value_in: the distance written for an empty cloud [m].
        dist_out: (B, N) float32 distance to the nearest point of the cloud [m].
        offset_out: (B, N) ``wp.vec3`` nearest point minus basis point [m], or None (not computed).
        device: Warp device (None: Warp's default, as ``wp.launch``).
    """
    B, N = count_in.shape[0], basis_in.shape[0]
    write = offset_out is not None
    if offset_out is None:
        offset_out = wp.empty((1, 1), dtype=wp.vec3, device=dist_out.device)
    wp.launch(_bps_encode_kernel, dim=(B, N), device=device,
              inputs=[points_in, start_in, count_in, basis_in, float(empty_value_in), int(write)],
              outputs=[dist_out, offset_out])
