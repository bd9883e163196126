"""The object layer: loading and validating meshes, signed distance, sampling, part labels, convex decomposition
and the built-in procedural objects."""

# loading and the mesh type
from .loading import MAX_DIAGONAL_M, MIN_DIAGONAL_M, UP_AXIS_ROTATIONS, load_object
from .mesh import CoarseSDF, MeshReport, ObjectMesh, ObjectMeshError, SDFResult, SurfaceSample, as_trimesh

# shells (open or zero-volume surfaces) and collision geometry for the simulator
from .shells import DEFAULT_SHELL_THICKNESS, SHELL_HOLE_FRACTION, hole_area, shell_reason
from .decomposition import DecompositionWarning, convex_decomposition, mesh_shell_thickness
from .cells import hull_piece, shell_pieces, solid_cell_pieces

# hollow containers: enclosed cavities made solid
from .cavity import CAVITY_PROBE_RADIUS, cavity_lining

# parts without labels: thickness and a geometric decomposition
from .segmentation import MeshParts, PartSegmentationCfg, PartSegmentationError, segment_parts
from .shape_diameter import shape_diameter

# built-in objects and part labels
from .builtin import BUILTIN_PARTS, builtin_object, list_builtin_objects
from .labels import component_labelled_mesh, labelled_mesh

__all__ = [
    "MAX_DIAGONAL_M", "MIN_DIAGONAL_M", "UP_AXIS_ROTATIONS", "load_object",
    "CoarseSDF", "MeshReport", "ObjectMesh", "ObjectMeshError", "SDFResult", "SurfaceSample", "as_trimesh",
    "DEFAULT_SHELL_THICKNESS", "SHELL_HOLE_FRACTION", "hole_area", "shell_reason",
    "DecompositionWarning", "convex_decomposition", "mesh_shell_thickness",
    "hull_piece", "shell_pieces", "solid_cell_pieces",
    "CAVITY_PROBE_RADIUS", "cavity_lining",
    "MeshParts", "PartSegmentationCfg", "PartSegmentationError", "segment_parts", "shape_diameter",
    "BUILTIN_PARTS", "builtin_object", "list_builtin_objects",
    "component_labelled_mesh", "labelled_mesh",
]
