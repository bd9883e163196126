"""The object layer: loading and validating meshes, signed distance, sampling, part labels, convex decomposition
and the built-in procedural objects."""

# loading and the mesh type
from .loading import MAX_DIAGONAL_M, MIN_DIAGONAL_M, load_object
from .mesh import CoarseSDF, MeshReport, ObjectMesh, ObjectMeshError, SDFResult, SurfaceSample, as_trimesh

# collision geometry for the simulator
from .decomposition import convex_decomposition

# parts without labels: thickness and a geometric decomposition
from .segmentation import MeshParts, PartSegmentationCfg, PartSegmentationError, segment_parts
from .shape_diameter import shape_diameter

# built-in objects and part labels
from .builtin import BUILTIN_PARTS, builtin_object, list_builtin_objects
from .labels import component_labelled_mesh, labelled_mesh

__all__ = [
    "MAX_DIAGONAL_M", "MIN_DIAGONAL_M", "load_object",
    "CoarseSDF", "MeshReport", "ObjectMesh", "ObjectMeshError", "SDFResult", "SurfaceSample", "as_trimesh",
    "convex_decomposition",
    "MeshParts", "PartSegmentationCfg", "PartSegmentationError", "segment_parts", "shape_diameter",
    "BUILTIN_PARTS", "builtin_object", "list_builtin_objects",
    "component_labelled_mesh", "labelled_mesh",
]
