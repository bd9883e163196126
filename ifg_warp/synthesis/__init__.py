"""Grasp synthesis: region-seeded initialisation + energy minimisation on a Warp device.

``optimize(mesh, region_faces)`` is the IFG grasp-synthesis stage: hands are placed on the inflated
convex hull of the useful region (farthest-point sampling + noise), then the energy of
:mod:`ifg_warp.synthesis.energy` is minimised. Two optimisers share the same kernels and buffers:

* ``"adam"`` (default): Adam on the packed parameters with contact resampling under a Metropolis test
  every ``resample_every`` steps; best-so-far state is kept per grasp.
* ``"anneal"``: the DexGraspNet schedule (RMSProp-scaled gradient proposals, every contact resampled
  with probability 0.5, Metropolis acceptance, s_k = 0.005*0.95^(k/50), T_k = 18*0.95^(k/30)) as the
  like-for-like baseline.
"""

# the stage
from .config import EnergyCfg, InitCfg, OptimizeCfg, ValidityCfg
from .result import GraspResult
from .object_set import check_region_faces
from .run import optimize, optimize_batch
from .obstacles import Obstacles

# its parts
from .contacts import ContactPools, contact_pools
from .energy import TERM_NAMES, GraspEnergy
from .optimizer import GraspOptimizer
from .schemes import contact_scheme, region_extent
from .seeding import initial_grasps, obstacle_clearance

__all__ = [
    "EnergyCfg", "InitCfg", "OptimizeCfg", "ValidityCfg", "GraspResult", "check_region_faces", "optimize",
    "optimize_batch", "Obstacles",
    "ContactPools", "contact_pools", "TERM_NAMES", "GraspEnergy", "GraspOptimizer", "contact_scheme", "region_extent",
    "initial_grasps", "obstacle_clearance",
]
