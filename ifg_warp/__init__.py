"""ifg_warp: functional dexterous grasps (IFG) with hand-written Warp kernels and a Newton simulation check.

The pipeline, one public function per stage::

    propose_regions(mesh, prompt)     useful region: multi-view part segmentation voted onto the mesh's faces
    optimize(mesh, region_faces)      grasp synthesis: region-seeded force-closure energy minimisation
    evaluate(grasps, mesh)            simulation check: Lift and Pick & Shake in Newton, smooth labels
    generate(mesh, prompt)            regions -> grasps in one call

Each stage is a subpackage (``ifg_warp.regions``, ``ifg_warp.synthesis``, ``ifg_warp.sim``) with its Cfg, Result
and functions, over the hand and object layers (``ifg_warp.hand``, ``ifg_warp.objects``, ``ifg_warp.rendering``)
and the Warp kernels (``ifg_warp.kernels``). SI units throughout (m, rad, kg, s).
"""

__version__ = "0.1.0"

# ---------------------------------------------------------------------------------------------------------------------
# settings: every Cfg checks its fields on construction (ConfigError) and round-trips to YAML / JSON; options are the
# string enums of ``ifg_warp.enums``
from . import enums
from .config_io import ConfigError

# ---------------------------------------------------------------------------------------------------------------------
# objects and hands
from .hand import GraspFileError, GraspSet, GraspSetError, HandConfigError, HandModel, load_hand
from .objects import (BUILTIN_PARTS, DecompositionWarning, MeshReport, ObjectMesh, ObjectMeshError, builtin_object,
                      convex_decomposition, list_builtin_objects, load_object)

# ---------------------------------------------------------------------------------------------------------------------
# stage 1: useful region
from .regions import (GeometricSegmenter, LabelProposalCfg, LabelProposer, PartLabelSegmenter, RegionCfg, RegionError,
                      RegionResult, Segmenter, SegmenterError, TransformersSegmenter, propose_regions)
from .rendering import Cameras, RenderCfg, RenderResult, dome_cameras, render, sphere_cameras

# ---------------------------------------------------------------------------------------------------------------------
# stage 2: grasp synthesis
from .synthesis import EnergyCfg, GraspEnergy, GraspResult, InitCfg, OptimizeCfg, ValidityCfg, optimize, optimize_batch

# ---------------------------------------------------------------------------------------------------------------------
# stage 3: simulation check
from .sim import EvalResult, Failure, SimCfg, evaluate, filter_grasps

# ---------------------------------------------------------------------------------------------------------------------
# the whole pipeline, pictures and other tools' formats
from .pipeline import GenerateResult, generate
from .formats import from_dexgraspbench, from_get_a_grip, to_dexgraspbench, to_get_a_grip
from . import viz  # noqa: E402  (pictures: ifg_warp.viz.render_grasps, render_hand_contacts)

__all__ = [
    # settings
    "enums", "ConfigError",
    # objects and hands
    "GraspFileError", "GraspSet", "GraspSetError", "HandConfigError", "HandModel", "load_hand",
    "BUILTIN_PARTS", "DecompositionWarning", "MeshReport", "ObjectMesh", "ObjectMeshError", "builtin_object",
    "convex_decomposition", "list_builtin_objects", "load_object",
    # useful region
    "GeometricSegmenter", "LabelProposalCfg", "LabelProposer", "PartLabelSegmenter", "RegionCfg", "RegionError", "RegionResult", "Segmenter",
    "SegmenterError", "TransformersSegmenter", "propose_regions",
    "Cameras", "RenderCfg", "RenderResult", "dome_cameras", "render", "sphere_cameras",
    # grasp synthesis
    "EnergyCfg", "GraspEnergy", "GraspResult", "InitCfg", "OptimizeCfg", "ValidityCfg", "optimize", "optimize_batch",
    # simulation check
    "EvalResult", "Failure", "SimCfg", "evaluate", "filter_grasps",
    # pipeline, pictures, formats
    "GenerateResult", "generate", "from_dexgraspbench", "to_dexgraspbench", "from_get_a_grip", "to_get_a_grip", "viz",
]
