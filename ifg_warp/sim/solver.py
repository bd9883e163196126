"""MuJoCo solver options of the simulation stage: the contact model, the MuJoCo Warp buffer sizes and the overflow
bits that mean dropped contacts."""

from __future__ import annotations


from .config import SimCfg


def iteration_limit_bits() -> int | None:
    """MuJoCo Warp's overflow bits for reaching the solver / line-search iteration limits (an accuracy knob, not
    dropped data), or None when this mujoco_warp has another layout."""
    try:
        import mujoco_warp

        ot = mujoco_warp.OverflowType
        return int(ot.ITERATIONS | ot.LS_ITERATIONS)
    except Exception:
        return None


def quiet_iteration_warnings(solver) -> None:
    """Clear MuJoCo Warp's printf warnings for reaching the solver / line-search iteration limits (the
    overflow bits are still recorded); capacity overflows (contacts, constraint rows) keep warning."""
    mjw_model = getattr(solver, "mjw_model", None)
    bits = iteration_limit_bits()
    if mjw_model is None or bits is None:  # another mujoco_warp layout: keep its warnings
        return
    try:
        mjw_model.opt.warn_overflow = int(mjw_model.opt.warn_overflow) & ~bits
    except Exception:  # no such option in this layout: keep its warnings
        pass



def capacity_overflow_mask() -> int:
    """MuJoCo Warp overflow bits that mean dropped contacts / constraint rows: every bit but the iteration limits
    (every bit when the layout is unknown)."""
    bits = iteration_limit_bits()
    return ~0 if bits is None else ~bits




#: constraint rows per world of the MuJoCo Warp mirror that Newton builds beside MuJoCo C (its default there)
CPU_MIRROR_ROWS = 64


def cpu_mirror_capacity(n_dofs: int) -> dict:
    """``njmax_nnz`` of the MuJoCo Warp mirror of a MuJoCo C solver with ``n_dofs`` degrees of freedom.

    On MuJoCo C Newton still builds a MuJoCo Warp model and Data of the scene (it writes model changes there and
    copies them to MuJoCo C), never stepped. Left to its default, the mirror's sparse-Jacobian capacity comes from a
    Python loop over every pair of geoms, which takes seconds at the 24-32 packed copies of a CPU batch (about a
    fifth of the build). The dense bound of :data:`CPU_MIRROR_ROWS` rows stands in (about a MB at 32 copies), and
    MuJoCo C's model and data, hence every outcome, stay the same."""
    return {"njmax_nnz": CPU_MIRROR_ROWS * max(1, int(n_dofs))}


def solver_options(cfg: SimCfg, n_pieces: int, *, use_cpu: bool, n_dofs: int | None = None,
                   n_neighbour_pieces: int = 0) -> dict:
    """Keyword arguments of ``newton.solvers.SolverMuJoCo`` besides the iteration counts, for one backend:
    contact model and integrator from ``cfg``; on MuJoCo Warp also the buffer sizes (:func:`gpu_capacity`) and
    the Jacobian layout (``backend.gpu_jacobian``); on MuJoCo C, given the model's ``n_dofs``, the capacity of
    Newton's MuJoCo Warp mirror (:func:`cpu_mirror_capacity`)."""
    ph = cfg.physics
    kw = dict(use_mujoco_cpu=use_cpu, separate_worlds=not use_cpu, solver=str(ph.solver),
              integrator=str(ph.integrator), cone=str(cfg.contact.cone), impratio=cfg.contact.impratio,
              use_mujoco_contacts=True)
    if ph.ccd_iterations is not None:
        kw["ccd_iterations"] = int(ph.ccd_iterations)
    if ph.tolerance is not None:
        kw["tolerance"] = float(ph.tolerance)
    if not use_cpu:
        kw.update(gpu_capacity(cfg, n_pieces, n_neighbour_pieces))
        kw["jacobian"] = str(cfg.backend.gpu_jacobian)
    elif n_dofs is not None:
        kw.update(cpu_mirror_capacity(n_dofs))
    return kw


#: constraint rows per world of a trial without neighbours (``SimCfg.backend.njmax`` None)
BASE_ROWS = 512
#: constraint rows per world added per convex piece of a neighbour: its 16 contacts of :func:`gpu_capacity`, 3 rows
#: each (elliptic cone)
ROWS_PER_NEIGHBOUR_PIECE = 48


def gpu_capacity(cfg: SimCfg, n_pieces: int, n_neighbour_pieces: int = 0) -> dict:
    """MuJoCo Warp buffer sizes per world: ``SimCfg.backend.nconmax`` / ``njmax`` where set, else sized by the trial's
    convex pieces ``n_pieces``, the object's and its neighbours' (every piece is a broadphase candidate against every
    finger box near it, and a neighbour's against the table and the other neighbours): 64 + 16 contacts per piece,
    :data:`BASE_ROWS` rows plus :data:`ROWS_PER_NEIGHBOUR_PIECE` per piece of the neighbours
    (``n_neighbour_pieces``, included in ``n_pieces``; a hand started inside a neighbour's pieces, or a stack of
    neighbours, overflowed 512 rows)."""
    b = cfg.backend
    ncon = int(b.nconmax) if b.nconmax is not None else 64 + 16 * int(n_pieces)
    nj = int(b.njmax) if b.njmax is not None else BASE_ROWS + ROWS_PER_NEIGHBOUR_PIECE * int(n_neighbour_pieces)
    return {"nconmax": ncon, "njmax": nj}

