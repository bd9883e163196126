"""The learned sampler's inputs: the BPS kernel against a brute-force float64 reference, the basis and its round
trip, depth observations against the mesh they see, the noise model's statistics, back-projection and clouds from
files."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from ifg_warp.rendering import Cameras, look_at
from ifg_warp.sampler import (Bps, BpsCfg, BpsError, DepthNoiseCfg, ObservationCfg, ObservationError, add_depth_noise,
                              backproject, ball_points, centre_cloud, load_point_cloud, observe)

TOL_M = 2e-6  # float32 distances of points within 0.5 m: a few ulps


def reference_bps(basis: np.ndarray, cloud: np.ndarray):
    """Brute-force float64 nearest-point distance and offset per basis point."""
    b = basis.astype(np.float64)[:, None, :]
    c = cloud.astype(np.float64)[None, :, :]
    d2 = ((c - b) ** 2).sum(-1)
    k = d2.argmin(1)
    return np.sqrt(d2.min(1)), cloud.astype(np.float64)[k] - basis.astype(np.float64)


def test_ball_points_are_uniform_in_the_ball_and_seeded():
    p = ball_points(20000, 0.3, (0.1, 0.0, -0.2), seed=3)
    r = np.linalg.norm(p - [0.1, 0.0, -0.2], axis=1)
    assert r.max() <= 0.3 + 1e-12
    # uniform in volume: P(r < 0.3 s) = s^3
    for s in (0.5, 0.8):
        assert abs((r < 0.3 * s).mean() - s**3) < 0.015
    assert np.abs(p.mean(0) - [0.1, 0.0, -0.2]).max() < 0.01
    np.testing.assert_array_equal(p, ball_points(20000, 0.3, (0.1, 0.0, -0.2), seed=3))
    assert not np.array_equal(p, ball_points(20000, 0.3, (0.1, 0.0, -0.2), seed=4))


def test_bps_kernel_matches_the_float64_reference():
    rng = np.random.default_rng(0)
    bps = Bps(BpsCfg(n_points=257, radius=0.3, seed=1))
    clouds = [rng.normal(scale=0.08, size=(n, 3)) for n in (1, 50, 333)] + [np.zeros((0, 3))]
    res = bps.encode(clouds, offsets=True, device="cpu")
    assert res.dist.shape == (4, 257) and res.offset.shape == (4, 257, 3)
    np.testing.assert_array_equal(res.counts, [1, 50, 333, 0])
    for i, c in enumerate(clouds[:3]):
        d, o = reference_bps(bps.basis, c.astype(np.float32))
        np.testing.assert_allclose(res.dist[i], d, atol=TOL_M, rtol=0)
        np.testing.assert_allclose(res.offset[i], o, atol=TOL_M, rtol=0)
        # the offset lands on a cloud point
        np.testing.assert_allclose(np.linalg.norm(res.offset[i], axis=1), res.dist[i], atol=TOL_M)
    assert np.all(res.dist[3] == bps.cfg.empty_value) and np.all(res.offset[3] == 0)
    one = bps.encode(clouds[2], device="cpu")
    assert one.offset is None
    np.testing.assert_array_equal(one.dist[0], res.dist[2])


def test_bps_round_trip_and_corruption_is_refused():
    bps = Bps(BpsCfg(n_points=64, seed=5))
    back = Bps.from_dict(bps.to_dict())
    np.testing.assert_array_equal(back.basis, bps.basis)
    assert back.digest() == bps.digest() and back.cfg == bps.cfg
    assert Bps(BpsCfg(n_points=64, seed=6)).digest() != bps.digest()
    d = bps.to_dict()
    d["basis"] = d["basis"].copy()
    d["basis"][0, 0] += 1e-3
    with pytest.raises(BpsError, match="corrupt"):
        Bps.from_dict(d)
    with pytest.raises(BpsError, match="missing"):
        Bps.from_dict({"basis": bps.basis})
    with pytest.raises(BpsError, match="NaN"):
        bps.encode(np.array([[0.0, np.nan, 0.0]]), device="cpu")
    with pytest.raises(BpsError, match=r"\(N, 3\)"):
        Bps(basis=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="n_points"):
        BpsCfg(n_points=0)


def _camera(eye, target, w=64, h=48, f=50.0):
    eye = np.asarray([eye], np.float64)
    return Cameras(eye, look_at(eye, np.asarray(target, np.float64)), f, f, (w - 1) / 2, (h - 1) / 2, w, h)


def test_noiseless_observation_lies_on_the_seen_surface():
    box = trimesh.creation.box((0.1, 0.08, 0.06))
    cams = _camera([0.0, 0.0, 0.5], [0.0, 0.0, 0.0], f=200.0)  # straight down the -z axis onto the top face
    obs = observe(box, ObservationCfg(noise=None, max_points=100000), cameras=cams, device="cpu")
    assert len(obs.points) > 1000
    # every point on the top face z = 0.03, inside its rectangle
    np.testing.assert_allclose(obs.points[:, 2], 0.03, atol=1e-5)
    assert np.abs(obs.points[:, 0]).max() <= 0.05 + 1e-5 and np.abs(obs.points[:, 1]).max() <= 0.04 + 1e-5
    # the pixel footprint: the face seen from 0.47 m with f = 200 px covers about (0.1 x 0.08) (200/0.47)^2 pixels
    expect = 0.1 * 0.08 * (200.0 / 0.47) ** 2
    assert abs(obs.mask.sum() - expect) < 0.1 * expect
    # a side view sees the side face x = +0.05 only
    side = observe(box, ObservationCfg(noise=None, max_points=100000), cameras=_camera([0.5, 0, 0], [0, 0, 0]),
                   device="cpu")
    np.testing.assert_allclose(side.points[:, 0], 0.05, atol=1e-5)


def test_observation_is_seeded_and_subsampled():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    cfg = ObservationCfg(n_views=2, width=48, height=40, distance=0.25, max_points=200)
    a = observe(sphere, cfg, seed=1, device="cpu")
    b = observe(sphere, cfg, seed=1, device="cpu")
    c = observe(sphere, cfg, seed=2, device="cpu")
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)
    assert len(a.points) == 200 and set(np.unique(a.view)) <= {0, 1}
    r = np.linalg.norm(a.points.astype(np.float64), axis=1)
    # noisy points stay near the sphere (a few mm at 0.6 m), flyers included
    assert np.median(np.abs(r - 0.05)) < 0.002 and r.max() < 0.08


def test_depth_noise_statistics():
    rng = np.random.default_rng(0)
    depth = np.full((200, 200), 0.8)
    cfg = DepthNoiseCfg(sigma0=0.001, sigma2=0.004, dropout=0.1, edge_flyer=0.0)
    out = add_depth_noise(depth, cfg, rng)
    kept = out > 0
    assert abs((~kept).mean() - 0.1) < 0.01
    sigma = 0.001 + 0.004 * 0.8**2
    assert abs(np.std(out[kept] - 0.8) / sigma - 1.0) < 0.05
    # flyers: only next to a depth jump, with values between the two sides
    step = np.where(np.arange(100)[None, :] < 50, 0.5, 0.9) * np.ones((100, 1))
    fl = add_depth_noise(step, DepthNoiseCfg(sigma0=0, sigma2=0, dropout=0, edge_flyer=1.0), rng)
    changed = np.argwhere(fl != step.astype(np.float32))
    assert len(changed) and set(changed[:, 1]) == {50}
    assert np.all((fl[:, 50] >= 0.5) & (fl[:, 50] <= 0.9))


def test_backproject_inverts_the_projection_and_checks_its_input():
    cams = _camera([0.3, -0.2, 0.4], [0.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    flat = rng.choice(cams.width * cams.height, 60, replace=False)
    rows, cols = np.unravel_index(flat, (cams.height, cams.width))
    depth = np.zeros((cams.height, cams.width))
    depth[rows, cols] = rng.uniform(0.3, 0.7, 60)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = cams.rotations[0], cams.positions[0]
    back = backproject(depth, cams.K, cam_to_world=T)  # row-major pixel order
    order = np.argsort(flat)
    uv, z = cams.project(back)
    np.testing.assert_allclose(uv[0], np.stack([cols[order], rows[order]], 1), atol=1e-9)
    np.testing.assert_allclose(z[0], depth[rows[order], cols[order]], atol=1e-12)
    cam = backproject(depth, cams.K, mask=depth > 0.5)
    np.testing.assert_allclose(np.sort(cam[:, 2]), np.sort(depth[depth > 0.5]), atol=1e-12)
    with pytest.raises(ObservationError, match="K"):
        backproject(depth, np.eye(3) * 0)
    with pytest.raises(ObservationError, match="mask"):
        backproject(depth, cams.K, mask=np.ones((2, 2), bool))
    with pytest.raises(ObservationError, match=r"\(H, W\)"):
        backproject(np.zeros(5), cams.K)


def test_point_cloud_files_and_centring(tmp_path):
    pts = np.random.default_rng(2).normal(size=(30, 3))
    np.save(tmp_path / "a.npy", pts)
    np.savez(tmp_path / "b.npz", points=pts)
    trimesh.PointCloud(pts).export(tmp_path / "c.ply")
    for name in ("a.npy", "b.npz", "c.ply"):
        np.testing.assert_allclose(load_point_cloud(tmp_path / name), pts, atol=1e-6)
    bad = pts.copy()
    bad[3] = np.nan
    np.save(tmp_path / "d.npy", bad)
    assert len(load_point_cloud(tmp_path / "d.npy")) == 29
    np.save(tmp_path / "e.npy", np.zeros((4, 2)))
    with pytest.raises(ObservationError, match=r"\(P, 3\)"):
        load_point_cloud(tmp_path / "e.npy")
    with pytest.raises(ObservationError, match="does not exist"):
        load_point_cloud(tmp_path / "missing.ply")
    centred, c = centre_cloud(pts)
    np.testing.assert_allclose(centred.min(0) + centred.max(0), 0, atol=1e-12)
    np.testing.assert_allclose(centred + c, pts)
    with pytest.raises(ObservationError, match="empty"):
        centre_cloud(np.zeros((0, 3)))


def test_sampler_package_and_its_configs_import_without_torch():
    """torch is an optional extra: the package, the BPS and the configs load without it (a plain install)."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['torch'] = None; sys.modules['diffusers'] = None\n"
            "import ifg_warp.sampler as s\n"
            "cfg = s.TrainCfg()\n"
            "assert cfg.model.d_model > 0 and cfg.diffusion.sample_steps > 0\n"
            "print(s.Bps(s.BpsCfg(n_points=8)).n_points)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("8")


def test_scene_observation_keeps_the_targets_points_behind_its_neighbours():
    """observe_scene: the whole tabletop scene is rendered, the cloud holds the target's points only (world frame, on
    its surface), and a neighbour in front of the camera hides part of it."""
    from ifg_warp.sampler import observe_scene
    from ifg_warp.scenes import SceneObject, Table, TableScene, build_scene_mesh
    from ifg_warp.scenes.scene import SceneError

    cfg = ObservationCfg(width=160, height=120, noise=None, max_points=100000)
    alone = build_scene_mesh(TableScene(Table(), [SceneObject(id="mug", builtin="mug")]))
    o = observe_scene(alone, "mug", cfg, seed=2)
    mug_world = alone.trimesh.submesh([alone.object_faces("mug")], append=True)
    d = np.abs(trimesh.proximity.signed_distance(mug_world, o.points.astype(np.float64)))
    assert len(o.points) > 300 and np.max(d) < 1e-3
    # a box between the camera and the mug: fewer mug points, none of them on the box
    eye = o.cameras.positions[0]
    box_at = 0.2 * eye[:2]  # on the line of sight, near the mug, standing on the table
    wall = trimesh.creation.box(extents=(0.02, 0.04, 0.3))
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        wall.export(Path(tmp) / "wall.stl")
        scene = TableScene(Table(), [SceneObject(id="mug", builtin="mug"),
                                     SceneObject(id="wall", file="wall.stl", position=(*box_at, 0.0),
                                                 quaternion=yaw_q(np.arctan2(eye[1], eye[0])))], base_dir=tmp)
        sm = build_scene_mesh(scene)
    hidden = observe_scene(sm, "mug", cfg, seed=2)
    assert 0 < len(hidden.points) < 0.7 * len(o.points), (len(hidden.points), len(o.points))
    mug2 = sm.trimesh.submesh([sm.object_faces("mug")], append=True)
    assert np.abs(trimesh.proximity.signed_distance(mug2, hidden.points.astype(np.float64))).max() < 1e-3
    with pytest.raises(SceneError, match="no object 'cup'"):
        observe_scene(sm, "cup", cfg)


def yaw_q(yaw: float):
    return (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
