"""ifg_warp: functional dexterous grasps (IFG) with hand-written Warp kernels and Newton evaluation.

Pipeline stages (each one public function):
    propose_regions(mesh, prompt)          useful region from multi-view part segmentation
    optimize(mesh, region_faces)           region-seeded grasp synthesis (energy minimisation on a Warp device)
    evaluate(grasps, mesh)                 Lift / Pick & Shake in Newton with smooth labels
    generate(mesh, prompt)                 regions -> optimise, in one call
"""

__version__ = "0.1.0"

from .builtin_objects import BUILTIN_PARTS, builtin_object, list_builtin_objects
from .decompose import convex_decomposition
from .energy import EnergyCfg, GraspEnergy
from .grasps import GraspSet
from .hand import HandModel, load_hand, matrix_to_rot6d, rot6d_to_matrix
from .objects import MeshReport, ObjectMesh, ObjectMeshError, SDFResult, SurfaceSample, load_object
from .optimize import GraspResult, InitCfg, OptimizeCfg, ValidityCfg, optimize, optimize_batch
from .pipeline import GenerateResult, generate
from .regions import RegionCfg, RegionError, RegionResult, propose_regions
from .render import Cameras, RenderCfg, RenderResult, dome_cameras, render, save_pngs, sphere_cameras
from .sim import EvalResult, Failure, SimCfg, evaluate, filter_grasps
from .dexgraspbench import from_dexgraspbench, to_dexgraspbench
from .segment import (LabelProposalCfg, LabelProposer, MaskCorruption, PartLabelSegmenter, Segmenter, SegmenterError,
                      TransformersSegmenter, labelled_mesh)

__all__ = [
    "BUILTIN_PARTS", "builtin_object", "list_builtin_objects", "convex_decomposition", "EnergyCfg", "GraspEnergy",
    "GraspSet", "HandModel", "load_hand", "matrix_to_rot6d", "rot6d_to_matrix", "MeshReport", "ObjectMesh",
    "ObjectMeshError", "SDFResult", "SurfaceSample", "load_object", "GraspResult", "InitCfg", "OptimizeCfg",
    "ValidityCfg", "optimize", "optimize_batch", "RegionCfg", "RegionError", "RegionResult", "propose_regions", "Cameras", "RenderCfg",
    "RenderResult", "dome_cameras", "render", "save_pngs", "sphere_cameras", "LabelProposalCfg", "LabelProposer",
    "MaskCorruption", "PartLabelSegmenter", "Segmenter", "SegmenterError", "TransformersSegmenter", "labelled_mesh",
    "GenerateResult", "generate", "EvalResult", "Failure", "SimCfg", "evaluate", "filter_grasps", "from_dexgraspbench",
    "to_dexgraspbench",
]
from . import viz  # noqa: E402,F401  (pictures: ifg.viz.render_grasps, render_hand_contacts)
