"""Every named option of the package, as string enums in one place.

Each enum is a ``str``: a member compares equal to its value (``OptimizerMethod.ADAM == "adam"``), hashes, prints and
serialises as it, so the plain strings keep working wherever an option is taken; the Cfgs convert a string to its
member on construction and refuse an unknown one with the list of allowed values (:meth:`OptionEnum.parse`).
"""

from __future__ import annotations

from enum import StrEnum


class OptionEnum(StrEnum):
    """Base of the option enums: ``str`` members whose value is the option's name."""

    @classmethod
    def choices(cls) -> list[str]:
        """The allowed values, in declaration order."""
        return [m.value for m in cls]

    @classmethod
    def parse(cls, value, what: str | None = None, error: type[ValueError] = ValueError) -> "OptionEnum":
        """The member named by ``value`` (a member or its string); an unknown value raises ``error`` naming ``what``
        (default: the enum), the value and the allowed ones."""
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            try:
                return cls(value)
            except ValueError:
                pass
        raise error(f"{what or cls.__name__} must be one of {cls.choices()}, got {value!r}")


# ---------------------------------------------------------------------------------------------------------------------
# objects and hands


class SignMode(OptionEnum):
    """How a mesh's signed distance decides inside / outside."""

    NORMAL = "normal"  #: angle-weighted pseudo-normal of the closest feature (watertight meshes)
    WINDING = "winding"  #: generalised winding number (open or non-manifold meshes)
    SHELL = "shell"  #: a wall of ``ObjectMesh.shell_thickness`` around the surface (open or zero-volume shells)


class SampleMethod(OptionEnum):
    """How points are drawn on an object's surface."""

    FPS = "fps"  #: farthest-point subset of a dense area-uniform sample (even coverage)
    UNIFORM = "uniform"  #: area-uniform random points


class ContactSet(OptionEnum):
    """Contact candidate set of the hand."""

    POWER = "power"  #: inner surfaces of all phalanges and the palm (IFG)
    PRECISION = "precision"  #: finger pads


class RestPose(OptionEnum):
    """How a generated tabletop scene turns an object onto the table (``SceneGenCfg.rest``)."""

    NATURAL = "natural"  #: the object frame's upright pose (the built-in objects' tabletop pose), random yaw
    STABLE = "stable"  #: a resting pose of trimesh's stable-pose analysis, drawn by its probability, random yaw


# ---------------------------------------------------------------------------------------------------------------------
# stage 1: useful region


class SegmenterKind(OptionEnum):
    """Which segmenter finds the prompt's part in the views."""

    AUTO = "auto"  #: the part labels when the mesh has them, else the geometric decomposition
    LABELS = "labels"  #: the mesh's part labels (PartLabelSegmenter)
    GEOMETRIC = "geometric"  #: a geometric part decomposition named by shape rules (GeometricSegmenter)
    TRANSFORMERS = "transformers"  #: OWLv2 + SAM from local weights (TransformersSegmenter)


class CameraLayout(OptionEnum):
    """Where the region stage's cameras are placed around the object."""

    SPHERE = "sphere"  #: evenly over a sphere (single objects)
    DOME = "dome"  #: over a dome between two elevations (objects on a support, clutter)


class CameraAim(OptionEnum):
    """Where the dome cameras of a tabletop scene look (``SceneRegionCfg.aim``)."""

    SCENE = "scene"  #: at the centre of all objects, every object in view
    TARGET = "target"  #: from the same places at the target object, zoomed until it fills the view


class FaceScore(OptionEnum):
    """Ranking score of a face in the region vote (``RegionCfg.score``)."""

    PIXELS = "pixels"  #: tally of masked pixels (the paper)
    VIEWS = "views"  #: number of kept views that marked the face
    VISIBLE_FRACTION = "visible_fraction"  #: marked / visible pixels of the face over the kept views


class FaceSelection(OptionEnum):
    """Which voted faces form the region (``RegionCfg.selection``)."""

    TOP_FRACTION = "top_fraction"  #: the best ``fraction`` of the voted faces (the paper)
    THRESHOLD = "threshold"  #: voted faces whose score is >= ``fraction`` x the maximum score


# ---------------------------------------------------------------------------------------------------------------------
# stage 2: grasp synthesis


class OptimizerMethod(OptionEnum):
    """Grasp optimiser (``OptimizeCfg.method``)."""

    ADAM = "adam"  #: Adam with contact resampling under a Metropolis test
    ANNEAL = "anneal"  #: DexGraspNet's annealing schedule


class RollMode(OptionEnum):
    """Roll of the initial hand about its approach axis (``InitCfg.roll``; a (min, max) range [rad] also works)."""

    AUTO = "auto"  #: fingers wrapped around an elongated region's long axis, otherwise uniform
    UNIFORM = "uniform"  #: uniform in [0, 2 pi)


class ContactScheme(OptionEnum):
    """Contact scheme a grasp was optimised with (``GraspSet.meta["contact_scheme"]``)."""

    DEFAULT = "default"  #: the cfg's own quotas and free contacts
    SMALL_PART = "small_part"  #: ``EnergyCfg.small_part_scheme`` without the palm
    SMALL_PART_PALM = "small_part_palm"  #: ``EnergyCfg.small_part_scheme`` with the palm's candidates


# ---------------------------------------------------------------------------------------------------------------------
# stage 3: simulation check


class Task(OptionEnum):
    """Simulated task."""

    LIFT = "lift"  #: lift and hold
    PICK_SHAKE = "pick_shake"  #: lift, shake along each axis, hold


class Protocol(OptionEnum):
    """Order of the simulated tasks (``SimCfg.protocol.order``)."""

    SEQUENTIAL = "sequential"  #: one run per trial: Lift judged at the end of its hold, then the shakes
    SEPARATE = "separate"  #: one run per task


class Backend(OptionEnum):
    """Simulator that runs the trials (``SimCfg.backend.name``)."""

    AUTO = "auto"  #: MuJoCo C on a CPU device, MuJoCo Warp on CUDA
    MUJOCO_C = "mujoco_c"  #: MuJoCo C, trials packed into one world
    MUJOCO_WARP = "mujoco_warp"  #: MuJoCo Warp, one world per trial


class Decompose(OptionEnum):
    """Convex decomposition of the simulated object (``SimCfg.object.decompose``)."""

    AUTO = "auto"  #: decompose when the mesh is not convex
    ALWAYS = "always"
    NEVER = "never"  #: one convex hull


class FrictionCone(OptionEnum):
    """MuJoCo friction cone."""

    ELLIPTIC = "elliptic"
    PYRAMIDAL = "pyramidal"


class ConstraintSolver(OptionEnum):
    """MuJoCo constraint solver."""

    NEWTON = "newton"
    CG = "cg"


class Integrator(OptionEnum):
    """MuJoCo integrator."""

    EULER = "euler"
    RK4 = "rk4"
    IMPLICIT = "implicit"
    IMPLICITFAST = "implicitfast"
    DISCRETE = "discrete"


class JacobianLayout(OptionEnum):
    """MuJoCo Warp constraint-Jacobian layout."""

    AUTO = "auto"  #: MuJoCo's rule: sparse above 32 DoFs
    DENSE = "dense"
    SPARSE = "sparse"


class Failure(OptionEnum):
    """Per-trial outcome (the values are stored in ``EvalResult.reason``)."""

    SUCCESS = "success"
    START_COLLISION = "start_collision"
    SCENE_COLLISION = "scene_collision"  #: the hand starts in a neighbour or below the table (scenes)
    NAN = "nan"
    DROPPED = "dropped"
    SLIPPED_POS = "slipped_pos"
    SLIPPED_ROT = "slipped_rot"


# ---------------------------------------------------------------------------------------------------------------------
# datasets


class DatasetBackend(OptionEnum):
    """Where the units of a dataset run (``ifg-warp dataset --backend``)."""

    LOCAL = "local"  #: in the running process, one unit after the other
    RAY = "ray"  #: each unit a Ray task, on a local Ray instance or a cluster


# ---------------------------------------------------------------------------------------------------------------------
# learned sampler


class SamplerKind(OptionEnum):
    """Few-step diffusion samplers: DDIM (deterministic, eta 0) or DPM-Solver++ (second-order multistep)."""

    DDIM = "ddim"
    DPM = "dpm"


__all__ = [
    "OptionEnum", "SignMode", "SampleMethod", "ContactSet", "SegmenterKind", "CameraLayout", "FaceScore", "FaceSelection",
    "OptimizerMethod", "RollMode", "ContactScheme", "Task", "Protocol", "Backend", "Decompose", "FrictionCone",
    "ConstraintSolver", "Integrator", "JacobianLayout", "Failure", "DatasetBackend", "SamplerKind",
]

