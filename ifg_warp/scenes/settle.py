"""Settling a scene in Newton: the objects are dropped a little above their poses onto the table (the plane of its
top) and simulated (MuJoCo C on the CPU) until they rest; their final poses become the scene's. MuJoCo's soft
contacts let a resting object sink a fraction of a millimetre into the table; each settled object is lifted by
that depth, so that its lowest point lies on the table top.

Each object collides as the convex pieces that the grasp evaluation simulates it with
(:func:`ifg_warp.sim.object_pieces_for` with the ``SimCfg.object`` decomposition settings), on the same plane as
the evaluation's table (:func:`ifg_warp.scenes.evaluate_scene`). A pose that rests for the object's convex hull
need not rest for its pieces: the pieces' lowest points differ from the hull's, and a thin or round object (a knife
lying on its handle and blade tip, a drill on its battery pack) that rests on a hull facet tips over onto its
pieces. Settled as pieces, the scene's poses are rest poses of the evaluation's bodies: in the evaluation's control
trial (no hand near) a settled drill that fell 34 cm when settled as a hull stays within 0.1 mm. Between objects
the pieces follow the mesh closely (a mug's handle stays open); the scene generator keeps the footprints apart.
:func:`rest_report` measures the result on the real meshes: each object's height above the table and how deep the
objects reach into one another.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..config_io import Checks, ConfigIO
from .meshes import build_scene_mesh, load_scene_object
from .scene import SceneCfgError, SceneError, TableScene


@dataclass
class SettleCfg(ConfigIO):
    """Options of :func:`settle_scene`.

    Attributes:
        drop_height: the objects start this far above their poses [m].
        duration: simulated time [s].
        dt: time step [s].
        density: density of every object [kg/m^3].
        friction: friction coefficient of objects and table [-] (1: the evaluation's
            ``SimCfg.contact.object_friction``).
        rolling_friction: MuJoCo's rolling friction of every contact [m]; 0: none, as in the evaluation (whose
            contacts have no rolling friction: an object held still by it here would roll there; with 2 mm a spoon's
            pieces kept rocking).
        rest_speed: an object whose speeds at the end stay below this [m/s] (and rad/s) has settled.
    """

    drop_height: float = 0.005
    duration: float = 1.0
    dt: float = 0.002
    density: float = 500.0
    friction: float = 1.0
    rolling_friction: float = 0.0
    rest_speed: float = 0.01

    error_type = SceneCfgError

    def __post_init__(self) -> None:
        c = Checks(self)
        c.nonnegative("drop_height")
        c.positive("duration", "dt", "density", "friction", "rest_speed")
        c.nonnegative("rolling_friction")
        if self.dt > self.duration:
            c.fail("dt", self.dt, f"at most the duration ({self.duration} s)")


@dataclass
class SettleResult:
    """What :func:`settle_scene` returns.

    Attributes:
        scene: the scene with the settled poses.
        displacement: (n,) distance each object's origin moved from its given pose [m].
        speed: (n,) each object's final linear speed [m/s].
        angular_speed: (n,) final angular speed [rad/s].
        settled: (n,) bool, both speeds below ``SettleCfg.rest_speed``.
        sink: (n,) how far each object had sunk into the table when the simulation ended, and was lifted [m].
        seconds: wall time of the build and the simulation [s].
    """

    scene: TableScene
    displacement: np.ndarray
    speed: np.ndarray
    angular_speed: np.ndarray
    settled: np.ndarray
    sink: np.ndarray
    seconds: float


def settle_device() -> str | None:
    """The Warp device of the settling model when none is given: "cpu" where Warp has its CPU device (the same
    scene on every machine), else None, Warp's default device (a GPU-only Warp build). MuJoCo C steps the scene on
    the host either way."""
    import warp as wp

    return "cpu" if wp.is_cpu_available() else None


def settle_scene(scene: TableScene, cfg: SettleCfg | None = None, *, objects=None, device=None,
                 sim=None) -> SettleResult:
    """Drop every object of ``scene`` from ``cfg.drop_height`` above its pose onto the table and simulate
    ``cfg.duration`` seconds in Newton; the result's scene holds the final poses (``objects``: the object meshes,
    already loaded, one per scene object; ``device``: the Warp device of the model, None: :func:`settle_device`;
    ``sim``: the :class:`~ifg_warp.sim.SimCfg` whose ``object``
    decomposition settings give each object's convex pieces, None: the defaults, as the evaluation's)."""
    import newton
    import warp as wp

    from ..runtime.args import check_cfg

    from ..sim import SimCfg, object_pieces_for

    cfg = check_cfg(cfg, SettleCfg, error=SceneError)
    sim = check_cfg(sim, SimCfg, name="sim", error=SceneError)
    device = settle_device() if device is None else device
    t0 = time.perf_counter()
    if objects is None:
        objects = [load_scene_object(scene, o) for o in scene.objects]
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    shape_cfg = newton.ModelBuilder.ShapeConfig(density=cfg.density, mu=cfg.friction, mu_rolling=cfg.rolling_friction)
    t = scene.table
    # the table top as a plane (MuJoCo's plane contacts rest still; the generator keeps footprints on the top)
    b.add_ground_plane(height=t.height, cfg=newton.ModelBuilder.ShapeConfig(mu=cfg.friction,
                                                                            mu_rolling=cfg.rolling_friction))
    bodies = []
    for so, om in zip(scene.objects, objects):
        pieces = object_pieces_for(om, sim.object)  # the evaluation's collision pieces of the object
        w, x, y, z = so.quaternion
        p = np.asarray(so.position, float) + np.array([0.0, 0.0, cfg.drop_height])
        body = b.add_body(xform=wp.transform(wp.vec3(*map(float, p)), wp.quat(x, y, z, w)), label=so.id)
        for pc in pieces:
            b.add_shape_mesh(body, mesh=newton.Mesh(np.asarray(pc.vertices, np.float32),
                                                    np.asarray(pc.faces, np.int32).reshape(-1)), cfg=shape_cfg)
        bodies.append(body)
    if cfg.rolling_friction > 0 and "mujoco:condim" in b.custom_attributes:
        for k in range(b.shape_count):  # rolling friction acts in MuJoCo's 6-D contacts only
            b.custom_attributes["mujoco:condim"].values[k] = 6
    model = b.finalize(device=device)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True, use_mujoco_contacts=True)
    s0, s1, ctl = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    for _ in range(int(round(cfg.duration / cfg.dt))):
        s0.clear_forces()
        solver.step(s0, s1, ctl, None, cfg.dt)
        s0, s1 = s1, s0
    q = s0.body_q.numpy()[bodies].astype(np.float64)  # x, y, z, qx, qy, qz, qw of each body frame
    qd = s0.body_qd.numpy()[bodies].astype(np.float64)  # linear, angular velocity
    if not np.isfinite(q).all():
        raise SceneError("settling the scene in Newton diverged (non-finite poses); check the objects' sizes and "
                         "SettleCfg.dt")
    new, sink = [], np.zeros(len(bodies))
    for k, (so, om, qi) in enumerate(zip(scene.objects, objects, q)):
        o = so.with_pose(position=qi[:3], quaternion=[qi[6], qi[3], qi[4], qi[5]])
        low = float((np.asarray(om.trimesh.vertices) @ o.rotation.T)[:, 2].min() + o.position[2])
        sink[k] = max(0.0, t.height - low)
        new.append(o.with_pose(position=np.asarray(o.position) + [0.0, 0.0, sink[k]]) if sink[k] > 0 else o)
    speed, ang = np.linalg.norm(qd[:, :3], axis=1), np.linalg.norm(qd[:, 3:], axis=1)
    return SettleResult(scene=scene.with_objects(new),
                        displacement=np.linalg.norm(q[:, :3] - np.array([o.position for o in scene.objects]), axis=1),
                        speed=speed, angular_speed=ang, settled=(speed < cfg.rest_speed) & (ang < cfg.rest_speed),
                        sink=sink, seconds=time.perf_counter() - t0)


@dataclass
class RestReport:
    """How the objects of a scene sit.

    Attributes:
        ids: the object ids.
        height_above_table: (n,) lowest point of each object minus the table height [m] (0: resting on it;
            negative: sunk into it).
        penetration: (n, n) ``[i, j]``: how deep object j's surface points reach inside object i [m] (0: not at
            all; the diagonal is 0).
        inside_table: (n,) bool: the object's footprint centre lies over the table top.
    """

    ids: list[str]
    height_above_table: np.ndarray
    penetration: np.ndarray
    inside_table: np.ndarray

    @property
    def max_penetration(self) -> float:
        return float(self.penetration.max()) if self.penetration.size else 0.0


def rest_report(scene: TableScene, *, samples: int = 2000, scene_mesh=None, device=None) -> RestReport:
    """Measure how the objects of ``scene`` sit: their heights above the table and their mutual penetration (the
    signed distance of ``samples`` surface points of each object in every other object's frame)."""
    sm = scene_mesh if scene_mesh is not None else build_scene_mesh(scene, table=False, device=device)
    n = len(scene.objects)
    pen = np.zeros((n, n))
    height = np.zeros(n)
    inside = np.zeros(n, bool)
    (x0, y0), (x1, y1) = scene.table.bounds_xy
    pts_world = []
    for j, om in enumerate(sm.objects):
        pts = np.concatenate([om.sample_surface(samples, seed=j, method="uniform").points, np.asarray(om.trimesh.vertices)])
        pw = pts @ sm.poses[j, :3, :3].T + sm.poses[j, :3, 3]
        pts_world.append(pw)
        v = np.asarray(om.trimesh.vertices) @ sm.poses[j, :3, :3].T + sm.poses[j, :3, 3]
        height[j] = v[:, 2].min() - scene.table.height
        c = 0.5 * (v.min(0) + v.max(0))
        inside[j] = x0 <= c[0] <= x1 and y0 <= c[1] <= y1
    for i, om in enumerate(sm.objects):
        R, p = sm.poses[i, :3, :3], sm.poses[i, :3, 3]
        for j in range(n):
            if i == j:
                continue
            local = (pts_world[j] - p) @ R  # world -> object i's frame
            d = np.asarray(om.sdf(local, device=device).distance)
            pen[i, j] = max(0.0, float(-d.min()))
    return RestReport(ids=scene.ids, height_above_table=height, penetration=pen, inside_table=inside)
