"""Settings of the simulation stage (SI units): :class:`SimCfg`, grouped into physics, contact, object, drives,
protocol, success and backend settings."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..config_io import Checks, ConfigIO
from ..enums import Backend, ConstraintSolver, Decompose, FrictionCone, Integrator, JacobianLayout, Protocol


@dataclass
class PhysicsCfg(ConfigIO):
    """Integration and the MuJoCo constraint solver. Calibration: docs/simulation.md, *Calibration*."""

    #: time step [s]; 4 ms = 250 Hz, DexGraspBench's rate (Get a Grip: 120 Hz effective): 98 % of the Lift and 96 %
    #: of the Pick & Shake verdicts of 2 ms at half the steps
    dt: float = 0.004
    solver: ConstraintSolver = ConstraintSolver.NEWTON  #: MuJoCo constraint solver
    integrator: Integrator = Integrator.IMPLICITFAST  #: implicit in the PD damping -> stable stiff servos
    iterations: int = 50  #: MuJoCo solver iterations
    ls_iterations: int = 20  #: MuJoCo line-search iterations
    #: MuJoCo constraint-solver tolerance (relative cost improvement that stops the iterations); None = MuJoCo's
    #: 1e-8 (MuJoCo Warp, float32, raises it to 1e-6 itself). On MuJoCo Warp every world iterates until the slowest
    #: converges.
    tolerance: float | None = None
    ccd_iterations: int | None = None  #: MuJoCo convex-collision (GJK/EPA) iterations; None = MuJoCo's 35

    def __post_init__(self) -> None:
        c = Checks(self)
        c.positive("dt")
        c.option("solver", ConstraintSolver)
        c.option("integrator", Integrator)
        c.integer("iterations", "ls_iterations", lo=1)
        c.positive("tolerance", optional=True)
        c.integer("ccd_iterations", lo=1, optional=True)


@dataclass
class ContactCfg(ConfigIO):
    """The MuJoCo contact model: friction cone, softness, detection distance and friction coefficients.
    Calibration: docs/simulation.md, *Calibration*."""

    #: friction cone; elliptic: pyramidal cones lose success through friction creep (MuJoCo #3328)
    cone: FrictionCone = FrictionCone.ELLIPTIC
    impratio: float = 10.0  #: frictional/normal impedance ratio (DexGraspBench: 10)
    condim: int | None = 4  #: MuJoCo contact dimensionality (3 = sliding, 4 = + torsional friction, 6 = + rolling)
    #: [m] contact detection distance of every shape (Newton's ``rigid_gap``; Newton's default 0.1 m). MuJoCo generates
    #: contacts for pairs closer than this and keeps only the touching ones in the solver. 5 mm: 5x a step's motion;
    #: with ``timeconst`` 0.01 s the verdicts match 0.1 m, with about 40 instead of 540 contacts per mug trial per step
    gap: float = 0.005
    #: [s] MuJoCo contact time constant (every geom's solref, damping ratio 1); None = MuJoCo's 0.02 s, under which
    #: caged boxes sink into the fingers during the shakes and the outcome depends on ``gap``. 0.01 s: the cage holds
    #: at every detection distance (MuJoCo's floor is 2 steps)
    timeconst: float | None = 0.01
    hand_friction: float = 1.0  #: Coulomb mu of the hand boxes (MuJoCo takes the max of the pair)
    object_friction: float = 1.0  #: Coulomb mu of the object (DexGraspBench 0.6; Get a Grip 5 on LEAP)

    def __post_init__(self) -> None:
        c = Checks(self)
        c.option("cone", FrictionCone)
        c.positive("impratio", "gap")
        if self.condim is not None and self.condim not in (1, 3, 4, 6):
            c.fail("condim", self.condim, "None or one of MuJoCo's contact dimensions 1, 3, 4, 6")
        c.integer("condim", lo=1, optional=True)
        c.positive("timeconst", optional=True)
        c.nonnegative("hand_friction", "object_friction")


@dataclass
class ObjectCfg(ConfigIO):
    """The simulated object: mass, convex decomposition, an optional table, gravity while the hand closes.
    Calibration: docs/simulation.md, *Calibration*."""

    density: float = 500.0  #: [kg/m^3] (Get a Grip: 500)
    mass: float | None = None  #: [kg] overrides the density when set (DexGraspBench: 0.1)
    decompose: Decompose = Decompose.AUTO  #: convex decomposition: "auto" (when concave), "always", "never"
    #: CoACD concavity threshold; 0.02 keeps the pieces' volume within 0-18 % of the built-in objects' (at 0.05 the
    #: knife is one hull of 1.44x its volume)
    decompose_threshold: float = 0.02
    decompose_max_hulls: int = 32  #: most convex pieces CoACD returns (and a shell's wall is cut into)
    #: [s] wall-clock limit of one CoACD run (None = no limit); CoACD runs in a child process that is stopped then, and
    #: the object is decomposed into grid cells instead (coarser) with a ``DecompositionWarning``. The built-in objects
    #: take 3-50 s on 2 CPU cores; results are cached (docs/objects.md, *Convex decomposition*)
    decompose_timeout: float | None = 120.0
    #: meshes with more faces are decimated (quadric error metrics) to this many before CoACD (None = never); the
    #: built-in objects have at most 14k
    decompose_max_faces: int | None = 20_000
    #: vertices MuJoCo keeps of each convex piece's hull (its ``maxhullvert``; None = Newton's 64); convex collision
    #: (GJK/EPA over the hull vertices) is most of a real object's MuJoCo Warp step
    hull_max_vertices: int | None = None
    table_height: float | None = None  #: z of a static table top in the object frame [m]; None = no table
    gravity_during_close: bool = False  #: if False, the object's weight is cancelled while the hand closes

    def __post_init__(self) -> None:
        c = Checks(self)
        c.positive("density", "decompose_threshold")
        c.positive("mass", optional=True)
        c.option("decompose", Decompose)
        c.integer("decompose_max_hulls", lo=1)
        c.positive("decompose_timeout", optional=True)
        c.integer("decompose_max_faces", lo=4, optional=True)
        c.integer("hull_max_vertices", lo=4, optional=True)
        c.number("table_height", optional=True)
        c.flag("gravity_during_close")


@dataclass
class DriveCfg(ConfigIO):
    """The hand's drives (LEAP: Dynamixel XC330, 0.95 N*m) and the PD-driven 6-DoF wrist."""

    finger_ke: float = 3.0  #: finger position gain [N*m/rad] (LEAP sim/hardware use ~3 for Kp in these units)
    finger_kd: float = 0.1  #: finger velocity gain [N*m*s/rad]
    finger_effort: float = 0.95  #: finger torque limit [N*m] (URDF effort)
    finger_armature: float = 0.001  #: rotor inertia [kg*m^2] (stabilises the light links)
    finger_damping: float = 0.01  #: passive joint damping [N*m*s/rad] (URDF value overridden)
    finger_friction: float = 0.0  #: joint dry friction [N*m] (URDF value overridden)
    wrist_ke_lin: float = 5000.0  #: wrist D6 translational gain [N/m]
    wrist_kd_lin: float = 300.0  #: [N*s/m]
    wrist_ke_ang: float = 500.0  #: wrist D6 rotational gain [N*m/rad]
    wrist_kd_ang: float = 20.0  #: [N*m*s/rad]
    wrist_armature: float = 0.01  #: wrist D6 armature [kg or kg*m^2]
    hand_gravcomp: bool = True  #: MuJoCo gravity compensation on the hand links (the arm carries the hand)

    def __post_init__(self) -> None:
        c = Checks(self)
        c.positive("finger_effort")
        c.nonnegative("finger_ke", "finger_kd", "finger_armature", "finger_damping", "finger_friction",
                      "wrist_ke_lin", "wrist_kd_lin", "wrist_ke_ang", "wrist_kd_ang", "wrist_armature")
        c.flag("hand_gravcomp")


@dataclass
class ProtocolCfg(ConfigIO):
    """The trial's schedule [s] and the noise of the smooth label's perturbed trials."""

    #: "sequential" (Get a Grip's order): one run per trial; Lift is judged at the end of its hold, Pick & Shake
    #: continues from there with the shakes (lifted ``lift_height``). "separate": one run per task, Pick & Shake
    #: lifting only ``shake_lift_height`` before shaking. Sequential simulates the shared close/squeeze/lift
    #: once: the Lift outcomes are identical to separate runs (tested), P&S is judged over lift + shake.
    order: Protocol = Protocol.SEQUENTIAL
    #: [s] before the close: the hand holds its pregrasp pose and the free bodies rest under gravity (scenes: the
    #: neighbours come to rest on their own convex pieces; their displacement is measured from its end). 0: none
    rest_time: float = 0.0
    close_time: float = 0.25  #: pregrasp -> grasp (Get a Grip: 15 steps at 60 Hz)
    squeeze_time: float = 0.15  #: grasp -> squeeze
    settle_time: float = 0.15  #: gravity on, wrist still
    lift_height: float = 0.20  #: [m] (Get a Grip, DexGraspNet 2.0: 0.2 m)
    lift_time: float = 0.5
    hold_time: float = 0.3
    shake_lift_height: float = 0.05  #: [m] "lift a little" before shaking (``order="separate"`` only)
    shake_lift_time: float = 0.25  #: (``order="separate"`` only)
    shake_amplitude: float = 0.03  #: [m] (Get a Grip: +-3 cm)
    shake_frequency: float = 2.5  #: [Hz] (peak acceleration 7.4 m/s^2 at 3 cm)
    shake_cycles: int = 1  #: cycles per axis
    shake_axes: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  #: world axes shaken in turn
    joint_noise_std: float = 0.05  #: [rad] noise on grasp and squeeze joint targets of perturbed trials
    seed: int = 0  #: seed of that noise
    #: [kg] an object heavier than this is squeezed harder: the squeeze targets' closing beyond the grasp (the
    #: grasps' ``squeeze_q - grasp_q``) grows in proportion to the mass, ``mass / squeeze_load_mass`` times, up to
    #: ``squeeze_load_max`` times (grip force for the load; 0.4 helps heavy objects held by a small part,
    #: docs/pipeline.md). None (the default): the grasps' squeeze targets as given
    squeeze_load_mass: float | None = None
    #: the largest factor on the squeeze (1.5: 0.2 rad -> 0.3 rad, about 0.9 N*m at the drives' 3 N*m/rad, under
    #: their 0.95 N*m)
    squeeze_load_max: float = 1.5

    def __post_init__(self) -> None:
        c = Checks(self)
        c.option("order", Protocol)
        c.positive("close_time", "lift_time", "shake_frequency")
        c.nonnegative("rest_time", "squeeze_time", "settle_time", "hold_time", "shake_lift_time", "lift_height",
                      "shake_lift_height", "shake_amplitude", "joint_noise_std")
        c.integer("shake_cycles", lo=0)
        c.integer("seed")
        c.positive("squeeze_load_mass", optional=True)
        c.number("squeeze_load_max", lo=1)
        axes = self.shake_axes
        try:
            axes = tuple(tuple(float(x) for x in a) for a in axes)
            ok = all(len(a) == 3 and all(abs(x) < float("inf") for x in a) and any(a) for a in axes)
        except (TypeError, ValueError):
            ok = False
        if isinstance(self.shake_axes, str) or not ok:
            c.fail("shake_axes", self.shake_axes, "a sequence of nonzero 3-vectors of finite numbers")
        self.shake_axes = axes

    def squeeze_scale(self, mass: float) -> float:
        """The factor on the squeeze targets' closing for an object of ``mass`` [kg] (1 at or below
        ``squeeze_load_mass``)."""
        if self.squeeze_load_mass is None:
            return 1.0
        return float(min(max(float(mass) / float(self.squeeze_load_mass), 1.0), float(self.squeeze_load_max)))


@dataclass
class SuccessCfg(ConfigIO):
    """When a trial counts as a success, and the start-collision check."""

    max_pos_change: float = 0.05  #: [m] COM displacement in the palm frame (DexGraspBench 5 cm; Get a Grip 10 cm)
    max_rot_change: float = 30.0  #: [deg] rotation relative to the palm (DexGraspBench 15; Get a Grip 45)
    drop_distance: float = 0.10  #: [m] final displacement classed as "dropped" (Get a Grip's 10 cm limit)
    start_penetration_tol: float = 0.003  #: [m] deeper hand-object overlap at placement = start_collision
    #: [m] spacing of the object-surface samples of the start-collision check (besides the pieces' vertices;
    #: ``start_check.piece_check_points``); None = vertices only, which miss a thin part passing through a finger box
    start_check_spacing: float | None = 0.002

    def __post_init__(self) -> None:
        c = Checks(self)
        c.positive("max_pos_change", "max_rot_change", "drop_distance")
        c.nonnegative("start_penetration_tol")
        c.positive("start_check_spacing", optional=True)


@dataclass
class BackendCfg(ConfigIO):
    """Which simulator runs the trials, how they are batched, and MuJoCo Warp's buffers and speed knobs (the
    MuJoCo C backend ignores the ``gpu_*``, ``cuda_graph`` and ``graph_steps`` settings). Calibration:
    docs/simulation.md, *Backends*."""

    name: Backend = Backend.AUTO  #: "auto" (MuJoCo C on CPU, MuJoCo Warp on CUDA), "mujoco_c", "mujoco_warp"
    #: MuJoCo Warp contacts per world (pooled over the worlds; broadphase pairs count against it too). None =
    #: 64 + 16 per convex piece of the object and its neighbours (:func:`~ifg_warp.sim.solver.gpu_capacity`): Newton's estimate (48)
    #: overflows the broadphase on the mug (32 pieces) and the spoon.
    nconmax: int | None = None
    #: MuJoCo Warp constraint rows per world. None = 512, plus 48 per convex piece of the neighbours in a scene
    #: (:func:`~ifg_warp.sim.solver.gpu_capacity`): Newton's estimate (64) overflows on the mug and the spoon
    #: (elliptic cones: 3 rows per contact, plus joint-limit rows).
    njmax: int | None = None
    cpu_batch_size: int = 32  #: trials packed into one MuJoCo C world
    cpu_workers: int = 1  #: CPU processes (MuJoCo C is single-threaded: one per core scales ~linearly)
    gpu_batch_size: int = 4096  #: Newton worlds per MuJoCo Warp batch
    copy_spacing: float = 2.0  #: [m] grid spacing of packed CPU copies (> hand + object + motion)
    record_every: int = 5  #: steps between pose checks
    gpu_iterations: int | None = None  #: MuJoCo Warp solver iterations (None = ``physics.iterations``)
    gpu_ls_iterations: int | None = None  #: MuJoCo Warp line-search iterations (None = ``physics.ls_iterations``)
    #: MuJoCo Warp constraint-Jacobian layout: "sparse", "dense" or "auto" (MuJoCo's rule: sparse above 32 DoFs; hand
    #: + wrist + object have 28, so dense). The same equations in another layout (another kernel set), a pure speed
    #: knob: sparse steps faster (the dense layout's cone Hessian is 42 % of a box-cage step)
    gpu_jacobian: JacobianLayout = JacobianLayout.SPARSE
    cuda_graph: bool = True  #: on CUDA, capture ``graph_steps`` steps into one CUDA graph and replay it
    graph_steps: int = 10  #: steps per captured graph (even: the two state buffers swap back)
    #: let MuJoCo Warp printf "solver/linesearch iterations limit reached" (per world and step; a flood with reduced
    #: iterations; the limits are an accuracy knob, not an error)
    gpu_iteration_warnings: bool = False

    def __post_init__(self) -> None:
        c = Checks(self)
        c.option("name", Backend)
        c.integer("nconmax", "njmax", "gpu_iterations", "gpu_ls_iterations", lo=1, optional=True)
        c.integer("cpu_batch_size", "cpu_workers", "gpu_batch_size", "record_every", lo=1)
        c.positive("copy_spacing")
        c.option("gpu_jacobian", JacobianLayout)
        c.flag("cuda_graph", "gpu_iteration_warnings")
        c.integer("graph_steps", lo=2, even=True)


@dataclass
class SimCfg(ConfigIO):
    """All constants of the evaluation (SI units), in groups. Defaults are compared with Get a Grip (Isaac Gym,
    60 Hz x 2 substeps, object density 500, LEAP friction raised to 5, close over 15 steps = 0.25 s, lift
    0.2 m, shake +-3 cm along x/y/z, success: pose change vs palm < 0.1 m and < 45 deg, 5 noisy trials)
    and DexGraspBench (MuJoCo 250 Hz, elliptic cones, impratio 10, mu 0.6, object 0.1 kg, < 5 cm / < 15 deg).

    Each group may be given as its Cfg or as a mapping of its fields (``SimCfg(contact={"gap": 0.01})``);
    :meth:`~ifg_warp.config_io.ConfigIO.override` takes dotted paths (``cfg.override({"physics.dt": 0.002})``).

    Attributes:
        physics: time step and constraint solver (:class:`PhysicsCfg`).
        contact: contact model and friction (:class:`ContactCfg`).
        object: the simulated object (:class:`ObjectCfg`).
        drives: finger and wrist drives (:class:`DriveCfg`).
        protocol: task order, schedule and perturbation noise (:class:`ProtocolCfg`).
        success: success thresholds and the start-collision check (:class:`SuccessCfg`).
        backend: simulator, batching and MuJoCo Warp settings (:class:`BackendCfg`).
    """

    physics: PhysicsCfg = field(default_factory=PhysicsCfg)
    contact: ContactCfg = field(default_factory=ContactCfg)
    object: ObjectCfg = field(default_factory=ObjectCfg)
    drives: DriveCfg = field(default_factory=DriveCfg)
    protocol: ProtocolCfg = field(default_factory=ProtocolCfg)
    success: SuccessCfg = field(default_factory=SuccessCfg)
    backend: BackendCfg = field(default_factory=BackendCfg)

    def __post_init__(self) -> None:
        c = Checks(self)
        for name, cls in (("physics", PhysicsCfg), ("contact", ContactCfg), ("object", ObjectCfg),
                          ("drives", DriveCfg), ("protocol", ProtocolCfg), ("success", SuccessCfg),
                          ("backend", BackendCfg)):
            c.nested(name, cls)


__all__ = ["SimCfg", "PhysicsCfg", "ContactCfg", "ObjectCfg", "DriveCfg", "ProtocolCfg", "SuccessCfg", "BackendCfg"]
