"""Settings of the grasp-synthesis stage: the energy, the initial placement, the optimiser and the validity
thresholds (SI units)."""

from __future__ import annotations

import numpy as np
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from ..config_io import Checks, ConfigIO
from ..enums import ContactSet, OptimizerMethod, RollMode, SampleMethod

WEIGHTS = ("w_fc", "w_dis", "w_pen", "w_spen", "w_joints", "w_table", "w_scene", "w_region", "w_align")


@dataclass
class EnergyCfg(ConfigIO):
    """Weights and sampling of the grasp energy (defaults: IFG power grasps on the LEAP Hand).

    Attributes:
        w_fc: force-closure residual weight (dimensionless; torque normalised by object size).
        w_dis: contact distance weight [1/m].
        w_pen: penetration weight [1/m] (object samples in hand boxes + hand samples in the object).
        w_spen: self-penetration weight [1/m] (sphere pairs of non-adjacent links); 50, 5x DexGraspNet's 10, so
            that the optimised grasps pass the self-penetration threshold (calibration: docs/pipeline.md,
            *The energy*).
        w_joints: joint-limit violation weight [1/rad].
        w_table: hand-below-table weight [1/m] (used only when ``table`` is set).
        w_scene: hand-inside-scene-mesh weight [1/m] (clutter; used only with scene meshes).
        w_region: attraction of contacts to the useful region's surface [1/m] (IFG seeding keeps grasps
            on the region; this term holds them there when region_faces are given).
        w_align: hand contact normal vs object normal alignment (dimensionless, 0 = facing).
        fc_min_force: lower bound w_min of the per-contact force magnitudes in E_fc (mean magnitude 1);
            1.0 = DexGraspNet's equal unit forces, smaller lets contacts share the load unevenly.
        fc_iters: Frank-Wolfe iterations for the force magnitudes.
        contact_set: "power" (inner surfaces of all phalanges and the palm, IFG) or "precision" (pads).
        contacts_per_group: minimum number of contacts drawn from each finger group ("palm" allowed);
            None = no quotas (DexGraspNet).
        n_extra_contacts: contacts drawn from all groups on top of the quotas.
        extra_contact_groups: groups the ``n_extra_contacts`` free contacts draw from (None = every group).
        small_part_extent: [m] an object whose region (region_faces given) has an oriented bounding box with its
            longest side below this is optimised with :meth:`small_part_scheme` of this cfg (``optimize`` /
            ``optimize_batch`` split mixed batches; ``GraspSet.meta["contact_scheme"]`` says which); 0 = never.
            Default 0.115 = the LEAP finger row's outer span (2 x 45.4 mm finger pitch + a 24 mm pad): a shorter
            part cannot take a contact from each of index, middle and ring side by side, so per-finger quotas put
            contacts off the part. On the built-in task parts it applies to the mug handle (72 mm), bottle neck (37),
            spray-bottle neck (88), drill grip (93), screwdriver (106), knife (110) and spoon handle (111); the pan
            (204) and hammer (271) handles keep the quotas. Calibration: docs/pipeline.md, *Contact schemes*.
        small_part_palm_extent: [m] regions of the small-part scheme at least this long keep the palm's candidates in
            its free contacts (0.10 m, about the palm's length); on shorter ones the palm's face meets the body next
            to the part. Calibration: docs/pipeline.md, *Contact schemes*.
        n_object_samples: object surface samples (farthest-point) for the penetration term; 2048 with
            ``hand_sample_spacing`` 0.01 m: shallower grasps under the dense check than 1024 / 0.015 m, for about
            20 % more time per step (calibration: docs/pipeline.md, *The energy*).
        region_sample_fraction: share of those samples placed on the region's faces when a region is given
            (0: the configuration the benchmark figures are measured with; docs/pipeline.md, *The energy*).
        object_sample_method: "fps" (farthest-point, even coverage; the optimiser) or "uniform" (area-uniform
            random points, cheap for the many samples of the final penetration check).
        hand_sample_spacing: grid spacing of hand-surface samples on the collision boxes [m].
        table: (normal (3,), offset) plane in the object frame, hand must stay on the +normal side; None = off.
        max_contact_query: BVH query radius for contact distances [m] (larger inits are clamped to it).
    """

    w_fc: float = 1.0
    w_dis: float = 100.0
    w_pen: float = 100.0
    w_spen: float = 50.0
    w_joints: float = 1.0
    w_table: float = 100.0
    w_scene: float = 100.0
    w_region: float = 30.0
    w_align: float = 1.0
    fc_min_force: float = 0.5
    fc_iters: int = 24
    contact_set: ContactSet = ContactSet.POWER
    contacts_per_group: dict | None = field(default_factory=lambda: {"index": 1, "middle": 1, "ring": 1, "thumb": 1})
    n_extra_contacts: int = 2
    extra_contact_groups: tuple | None = None
    small_part_extent: float = 0.115
    small_part_palm_extent: float = 0.10
    n_object_samples: int = 2048
    region_sample_fraction: float = 0.0
    object_sample_method: SampleMethod = SampleMethod.FPS
    hand_sample_spacing: float = 0.01
    table: tuple | None = None
    max_contact_query: float = 1.0

    @classmethod
    def dexgraspnet(cls) -> "EnergyCfg":
        """DexGraspNet-compatible preset (E_fc + 100 E_dis + 100 E_pen + 10 E_spen + E_joints, 4 contacts
        anywhere on the power set, no region/alignment terms, no small-part scheme) for like-for-like speed
        comparisons."""
        return cls(w_fc=1.0, w_dis=100.0, w_pen=100.0, w_spen=10.0, w_joints=1.0, w_region=0.0, w_align=0.0,
                   fc_min_force=1.0, contacts_per_group=None, n_extra_contacts=4, small_part_extent=0.0)

    def small_part_scheme(self, extent: float | None = None) -> "EnergyCfg":
        """This cfg with the contact scheme for regions shorter than the finger row (``small_part_extent``), for a
        region ``extent`` [m] long (None = shortest): a thumb quota and 5 free contacts on the fingers and thumb
        (and the palm where ``extent >= small_part_palm_extent``; on a shorter part the palm lands on the body
        next to it), contacts attracted to the region's surface only (the E_dis weight moved into E_region:
        w_dis 0, w_region 220), 3x the force-closure weight (it keeps the valid share that the free contacts and
        the missing E_dis would cost) and 1.5x the penetration weight (shallower grasps at the same valid share;
        2x costs valid grasps). ``OptimizeCfg.small_part_iters_scale`` gives these objects more steps.
        Calibration: docs/pipeline.md, *Contact schemes*."""
        import dataclasses

        palm = extent is not None and extent >= self.small_part_palm_extent
        groups = ("index", "middle", "ring", "thumb") + (("palm",) if palm else ())
        return dataclasses.replace(self, contacts_per_group={"thumb": 1}, n_extra_contacts=5,
                                   extra_contact_groups=groups, w_dis=0.0,
                                   w_region=220.0, w_fc=3.0 * self.w_fc, w_pen=1.5 * self.w_pen, small_part_extent=0.0)

    def weights(self) -> np.ndarray:
        """(9,) float32 term weights in the kernels' term order (:data:`WEIGHTS`)."""
        return np.array([self.w_fc, self.w_dis, self.w_pen, self.w_spen, self.w_joints, self.w_table, self.w_scene,
                         self.w_region, self.w_align], dtype=np.float32)

    def __post_init__(self) -> None:
        c = Checks(self)
        c.nonnegative(*WEIGHTS)
        c.fraction("fc_min_force", "region_sample_fraction")
        c.integer("fc_iters", "n_object_samples", lo=1)
        c.option("contact_set", ContactSet)
        quotas = self.contacts_per_group
        if quotas is not None:
            if not isinstance(quotas, Mapping) or not all(
                    isinstance(g, str) and isinstance(k, (int, np.integer)) and not isinstance(k, bool) and k >= 0
                    for g, k in quotas.items()):
                c.fail("contacts_per_group", quotas, "None or a mapping of group names to integer counts >= 0")
            self.contacts_per_group = {g: int(k) for g, k in quotas.items()}
        c.integer("n_extra_contacts", lo=0)
        groups = self.extra_contact_groups
        if groups is not None:
            if isinstance(groups, str) or not isinstance(groups, Sequence) or not groups or not all(
                    isinstance(g, str) for g in groups):
                c.fail("extra_contact_groups", groups, "None or a non-empty sequence of group names")
            self.extra_contact_groups = tuple(groups)
        if sum((self.contacts_per_group or {}).values()) + self.n_extra_contacts < 1:
            c.fail("n_extra_contacts", self.n_extra_contacts, "at least 1 when contacts_per_group asks for none")
        c.nonnegative("small_part_extent", "small_part_palm_extent")
        c.option("object_sample_method", SampleMethod)
        c.positive("hand_sample_spacing", "max_contact_query")
        if self.table is not None:
            try:
                normal, offset = self.table
                normal = tuple(float(x) for x in normal)
                offset = float(offset)
                ok = len(normal) == 3 and all(np.isfinite(normal)) and any(normal) and np.isfinite(offset)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                c.fail("table", self.table, "None or (normal: 3 finite numbers, not all 0, offset: a finite number)")
            self.table = (normal, offset)




@dataclass
class InitCfg(ConfigIO):
    """Initial hand placement on the inflated convex hull of the region. Calibration: docs/pipeline.md, *Seeding*.

    Attributes:
        inflate: hull inflation along its outward normals [m].
        distance: (min, max) extra palm-to-hull gap, uniform [m].
        tilt_deg: maximum angle between the approach axis and the hull's inward normal [deg].
        roll: "auto": for elongated regions (principal-axis ratio >= ``elongation``) the fingers are
            rolled to wrap around the region's long axis (power grasp of a handle) within
            +-``roll_noise_deg``, otherwise uniform; "uniform"; or a (min, max) range in radians.
        elongation: principal-axis ratio from which ``roll="auto"`` wraps the fingers around the long axis;
            1.2 takes the short parts too (bottle neck 1.3, drill grip 1.75), not only the long handles.
        roll_noise_deg: the wrapped roll is uniform within +- this angle of the wrapping one [deg].
        joint_noise: std of the joint noise as a fraction of each joint's range (truncated at 2 sigma).
        n_hull_samples: dense hull samples before farthest-point sampling.
        n_candidates: initial poses drawn per grasp (the same farthest-point hull samples shuffled over the
            grasps, each with its own noise); per grasp the one with the least collision energy at the start
            (E_pen: hand points in the object + object samples in the hand boxes, plus E_table / E_scene when set)
            is kept, ties to the first (1 = off: plain IFG seeding). With the fingers open in front of the palm, a
            palm on the region's hull often starts with fingers through the rest of the object (the mug's cup
            behind its handle, the drill housing above its grip), where the optimiser can stay stuck, thin walls
            especially. Costs K-1 energy evaluations of the batch (no gradient) and host-side noise.
        approach_clearance: hull samples are kept only where the approach ray from the hull point outwards
            (points every 2 mm, thin walls included, up to ``inflate + approach_clearance`` [m]) stays outside the
            object. The hull of a part joined to a body (drill grip, bottle neck, mug handle) has faces *inside*
            the object where the part meets the rest, and palms seeded there start buried in the body. 0 = off;
            when fewer than ``n`` samples pass, the least-blocked ones fill up.
        obstacle_clearance: with obstacles (a scene's neighbours and table, ``optimize_batch(obstacles=)``), hull
            samples are kept only where the hull point and its approach ray (points every 2 mm up to
            ``inflate + distance[1] + obstacle_reach`` [m] outwards) keep this distance [m] from every obstacle and
            stay this far above the table: points buried in a neighbour, below the table or whose approach runs
            through a neighbour are dropped. When fewer than ``n`` pass, the least-blocked ones fill up.
        obstacle_reach: how far beyond the palm's start the approach ray is checked against the obstacles [m]
            (the palm, the fingers in front of it and the wrist behind it sit on this ray).
    """

    inflate: float = 0.01
    distance: tuple = (0.0, 0.02)
    tilt_deg: float = 20.0
    roll: RollMode | tuple = RollMode.AUTO
    elongation: float = 1.2
    roll_noise_deg: float = 25.0
    joint_noise: float = 0.08
    n_hull_samples: int = 4096
    approach_clearance: float = 0.02
    n_candidates: int = 4
    obstacle_clearance: float = 0.01
    obstacle_reach: float = 0.04

    def __post_init__(self) -> None:
        c = Checks(self)
        c.nonnegative("inflate", "roll_noise_deg", "joint_noise", "approach_clearance", "obstacle_clearance",
                      "obstacle_reach")
        c.interval("distance")
        c.number("tilt_deg", lo=0, hi=180)
        if isinstance(self.roll, str):
            c.option("roll", RollMode)
        else:
            try:
                c.interval("roll")
            except ValueError:
                c.fail("roll", self.roll, f"one of {RollMode.choices()} or a (min, max) range [rad] with min <= max")
        c.positive("elongation")
        c.integer("n_hull_samples", "n_candidates", lo=1)



@dataclass
class ValidityCfg(ConfigIO):
    """Thresholds that make a grasp *valid*; a threshold may be ``inf`` (no limit). Calibration: docs/pipeline.md,
    *Refinement, validity, pregrasp and squeeze*.

    Attributes:
        max_penetration: [m] deepest hand/object interpenetration, by the dense check below: the optimiser's
            sparser samples miss box edges and corners between them.
        check_hand_spacing: [m] hand-surface sample spacing of the dense check.
        check_object_samples: area-uniform object samples of the dense check.
        max_contact_distance: [m] mean |signed distance| of the grasp's contacts.
        max_fc: force-closure residual |sum n|^2 + |sum (x-c) x n / s|^2 (dimensionless; DexGraspNet's 4-contact
            grasps reach < 0.3).
        max_spen: [m] summed self-penetration.
        max_joint_violation: [rad] summed joint-limit violation.
    """

    max_penetration: float = 0.003
    check_hand_spacing: float = 0.004
    check_object_samples: int = 16384
    max_contact_distance: float = 0.005
    max_fc: float = 0.6
    max_spen: float = 0.002
    max_joint_violation: float = 0.01

    def __post_init__(self) -> None:
        c = Checks(self)
        c.number("max_penetration", "max_contact_distance", "max_fc", "max_spen", "max_joint_violation", lo=0,
                 finite=False)
        c.positive("check_hand_spacing")
        c.integer("check_object_samples", lo=1)


@dataclass
class OptimizeCfg(ConfigIO):
    """Grasp synthesis settings. Calibration: docs/pipeline.md, *The optimiser* and *Refinement, validity,
    pregrasp and squeeze*.

    Attributes:
        method: "adam" (default) or "anneal" (DexGraspNet baseline).
        n_iters: optimisation steps.
        lr_pos, lr_rot, lr_joint: Adam step sizes for translation [m], 6-D rotation, joints [rad].
        lr_final: the step sizes decay exponentially to ``lr * lr_final`` at the last step.
        beta1, beta2: Adam's decay rates of the first and second moments.
        joint_margin: Adam projects the joints onto [lower - margin, upper + margin] after every step
            (projected gradient) [rad]; 0 keeps them within the limits, so E_joints stays 0 and the
            returned joints need no clipping (a margin lets E_joints fail grasps).
        resample_every: steps between contact-resampling proposals (adam).
        resample_prob: probability that each contact slot is redrawn in a proposal.
        temperature: (T0, decay, period) Metropolis temperature schedule, T_k = T0 * decay^(k // period).
        anneal_step: (s0, decay, period) DexGraspNet step schedule (anneal): s_k = s0 * decay^(k // period).
        anneal_temperature: (T0, decay, period) DexGraspNet temperature schedule (anneal).
        pregrasp_open: pregrasp = grasp opened by this angle along each joint's closing direction [rad]; per
            grasp the largest of (1, 2/3, 1/3, 0) x this opening whose dense penetration check passes
            ``validity.max_penetration`` is used (opening can swing fingers into the object, e.g. into a pan
            body under its handle, and a simulator then starts in collision).
        squeeze: squeeze = grasp closed by this angle [rad] (the fingers press when driven there).
        energy: EnergyCfg; init: InitCfg; validity: ValidityCfg.
        refine_iters: extra Adam steps after the optimisation with dense penetration samples (0 = off), on the
            grasps selected by ``refine_min_penetration``, keeping the better state (``refine_keep_better``).
            Default 20: the dense-check median penetration of every built-in part stays below 2 mm at about the
            same valid share.
        refine_keep_better: keep a grasp's refined state only where it is better than the unrefined one (valid
            where that was not, or equally valid with a smaller dense-check penetration): alone, the refinement
            turns some valid grasps invalid (it lifts contacts off the surface). Costs one more dense check.
        refine_min_penetration: only grasps that are invalid or whose dense-check penetration exceeds this [m] are
            refined (they are gathered into a smaller batch); 0 refines every grasp. Valid grasps that are already
            shallow gain little from the refinement, and on parts where most grasps are valid this cuts its cost.
        refine_lr_scale: step-size factor of the refinement; refine_hand_spacing [m] / refine_object_samples:
            its sample density (drawn with another seed than the final check's samples).
        small_part_iters_scale: ``n_iters`` factor for the objects optimised with the small-part contact scheme
            (``EnergyCfg.small_part_extent``): its contacts are pulled to the region only (no E_dis), which takes
            longer to close in. 5/3: 500 steps where the others take the default 300, and 5/3 the time for those
            objects (calibration: docs/pipeline.md, *Contact schemes*).
        progress: show a progress bar.
        cuda_graph: on CUDA devices, capture ``resample_every`` steps as a CUDA graph and replay it.
    """

    method: OptimizerMethod = OptimizerMethod.ADAM
    n_iters: int = 300
    lr_pos: float = 0.003
    lr_rot: float = 0.03
    lr_joint: float = 0.03
    lr_final: float = 0.05
    beta1: float = 0.9
    beta2: float = 0.99
    joint_margin: float = 0.0
    resample_every: int = 2
    resample_prob: float = 0.25
    temperature: tuple = (1.0, 0.8, 25)
    anneal_step: tuple = (0.005, 0.95, 50)
    anneal_temperature: tuple = (18.0, 0.95, 30)
    pregrasp_open: float = 0.3
    squeeze: float = 0.2
    energy: EnergyCfg = field(default_factory=EnergyCfg)
    init: InitCfg = field(default_factory=InitCfg)
    validity: ValidityCfg = field(default_factory=ValidityCfg)
    refine_iters: int = 20
    refine_keep_better: bool = True
    refine_min_penetration: float = 0.001
    refine_lr_scale: float = 0.3
    refine_hand_spacing: float = 0.005
    refine_object_samples: int = 8192
    small_part_iters_scale: float = 5.0 / 3.0
    progress: bool = False
    cuda_graph: bool = True

    def __post_init__(self) -> None:
        c = Checks(self)
        c.option("method", OptimizerMethod)
        c.integer("n_iters", "refine_iters", lo=0)
        c.positive("lr_pos", "lr_rot", "lr_joint", "lr_final", "refine_lr_scale", "refine_hand_spacing",
                   "small_part_iters_scale")
        c.number("beta1", "beta2", lo=0, hi=1, hi_open=True)
        c.nonnegative("joint_margin", "pregrasp_open", "squeeze", "refine_min_penetration")
        c.integer("resample_every", "refine_object_samples", lo=1)
        c.fraction("resample_prob")
        for name in ("temperature", "anneal_step", "anneal_temperature"):
            sched = getattr(self, name)
            try:
                start, decay, period = sched
                ok = (all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
                          for x in (start, decay, period))
                      and np.isfinite(start) and start > 0 and np.isfinite(decay) and 0 < decay <= 1
                      and float(period).is_integer() and period >= 1)
            except (TypeError, ValueError):
                ok = False
            if isinstance(sched, str) or not ok:
                c.fail(name, sched, "(start > 0, decay in (0, 1], period: an integer >= 1)")
            setattr(self, name, (float(start), float(decay), int(period)))
        c.flag("refine_keep_better", "progress", "cuda_graph")
        c.nested("energy", EnergyCfg)
        c.nested("init", InitCfg)
        c.nested("validity", ValidityCfg)


