"""Shaded rendering: the shading kernel against a float64 NumPy ray tracer, analytic checks of whole pictures (sphere
silhouette area, lit side, shadow under a box, region colour), and the grasp pictures of ``ifg_warp.viz``."""

import numpy as np
import pytest
import trimesh
import warp as wp

from conftest import DEVICES
from ifg_warp.rendering import Cameras, Scene, ShadeCfg, look_at, render_scenes, write_png
from ifg_warp.runtime import resolve_device

AMBIENT, KEY, FILL, EPS = 0.3, 0.5, 0.2, 1e-4


def _rays(cams: Cameras, v: int):
    d = cams.ray_directions()[v].reshape(-1, 3)
    return np.broadcast_to(cams.positions[v], d.shape), d


def _intersect(o, d, tri):
    """Möller-Trumbore of every ray (N, 3) against every triangle (F, 3, 3), float64: (t (N, F), inf on a miss;
    smallest barycentric (N, F), how far inside its triangle the hit lies)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d[:, None], e2[None])
    det = (p * e1[None]).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o[:, None] - tri[None, :, 0]
        u = (s * p).sum(-1) * inv
        q = np.cross(s, e1[None])
        v = (d[:, None] * q).sum(-1) * inv
        t = (e2[None] * q).sum(-1) * inv
    inside = np.minimum(np.minimum(u, v), 1.0 - u - v)
    hit = (np.abs(det) > 1e-12) & (inside >= 0) & (t > 0)
    return np.where(hit, t, np.inf), np.where(hit, inside, -1.0)


def _reference(verts, faces, colors, cams, v, light, floor, floor_color, background, max_depth):
    """NumPy float64 shading of view ``v`` (the formulas of kernels/shade.py) and a mask of rays that pass within
    1e-3 (barycentric) of a triangle edge, where float32 and float64 may pick different faces or shadow verdicts."""
    tri = verts[faces]
    o, d = _rays(cams, v)
    t, inside = _intersect(o, d, tri)
    t[t > max_depth] = np.inf
    n = len(d)
    face = np.where(np.isfinite(t.min(1)), t.argmin(1), -1)
    ambiguous = ((inside > -1) & (inside < 1e-3)).any(1)
    e = -d / np.linalg.norm(d, axis=1, keepdims=True)
    color = np.tile(background, (n, 1)).astype(np.float64)
    depth = np.zeros(n)
    t_floor = np.full(n, -1.0)
    down = d[:, 2] < 0
    t_floor[down] = (floor[0] - o[down, 2]) / d[down, 2]
    t_floor[(t_floor <= 0) | (t_floor >= max_depth)] = -1.0
    mesh_hit = (face >= 0) & ((t_floor < 0) | (t.min(1) < t_floor))
    for r in np.nonzero(mesh_hit)[0]:
        f = face[r]
        p = o[r] + d[r] * t[r, f]
        nn = np.cross(tri[f, 1] - tri[f, 0], tri[f, 2] - tri[f, 0])
        nn /= np.linalg.norm(nn)
        if nn @ e[r] < 0:
            nn = -nn
        lam = max(nn @ light, 0.0)
        lit = 0.0
        if lam > 0:
            ts, ins = _intersect((p + nn * EPS)[None], light[None], tri)
            ambiguous[r] |= bool(((ins > -1) & (ins < 1e-3)).any())
            lit = 0.0 if (ts <= max_depth).any() else 1.0
        color[r] = colors[f] * (AMBIENT + KEY * lit * lam + FILL * abs(nn @ e[r]))
        depth[r] = t[r, f]
    for r in np.nonzero(~mesh_hit & (t_floor > 0))[0]:
        p = o[r] + d[r] * t_floor[r]
        lit = 0.0
        if light[2] > 0:
            ts, ins = _intersect((p + np.array([0, 0, EPS]))[None], light[None], tri)
            ambiguous[r] |= bool(((ins > -1) & (ins < 1e-3)).any())
            lit = 0.0 if (ts <= max_depth).any() else 1.0
        lz = max(light[2], 0.0)
        shade = floor_color * (AMBIENT + KEY * lit * lz + FILL * e[r, 2]) / (AMBIENT + KEY * lz + FILL * e[r, 2])
        w = np.clip(1.0 - np.hypot(p[0] - floor[1], p[1] - floor[2]) / floor[3], 0.0, 1.0)
        color[r] = background * (1 - w) + shade * w
        depth[r] = t_floor[r]
    face[~mesh_hit] = -1
    shape = (cams.height, cams.width)
    return color.reshape(*shape, 3), face.reshape(shape), depth.reshape(shape), ambiguous.reshape(shape)


@pytest.mark.parametrize("device", DEVICES)
def test_shade_kernel_matches_numpy_ray_tracer(device):
    """Two views of two scenes (a box on a floor with a smaller box floating over it; a tetrahedron): face id, depth
    and colour of every ray against a brute-force float64 NumPy tracer (shadows and floor included)."""
    from ifg_warp.kernels import shade as kshade

    dev = resolve_device(device)
    b1 = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    b1.apply_translation((0, 0, 0.1))
    b2 = trimesh.creation.box(extents=(0.08, 0.08, 0.08))
    b2.apply_translation((0.05, -0.05, 0.32))
    boxes = trimesh.util.concatenate([b1, b2])
    tet_v = np.array([[0, 0, 0.02], [0.25, 0, 0.02], [0, 0.25, 0.02], [0.05, 0.05, 0.3]])
    tet_f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    scenes = [(np.asarray(boxes.vertices), np.asarray(boxes.faces)), (tet_v, tet_f)]
    rng = np.random.default_rng(0)
    colors = [rng.uniform(0.2, 1.0, (len(f), 3)) for _, f in scenes]
    eye = np.array([[0.6, -0.7, 0.55], [-0.5, -0.6, 0.5]])
    W, H = 40, 32
    cams = Cameras(eye, look_at(eye, np.array([0.03, 0.0, 0.12])), 90.0, 90.0, (W - 1) / 2, (H - 1) / 2, W, H)
    light = np.array([[0.3, 0.2, 0.93], [-0.4, 0.1, 0.9]])
    light /= np.linalg.norm(light, axis=1, keepdims=True)
    floors = np.array([[0.0, 0.0, 0.0, 0.6], [0.0, 0.05, 0.05, 0.4]])
    floor_c, bg, max_depth = np.array([0.9, 0.85, 0.8]), np.array([1.0, 1.0, 1.0]), 3.0

    meshes = [wp.Mesh(points=wp.array(v.astype(np.float32), dtype=wp.vec3, device=dev),
                      indices=wp.array(f.astype(np.int32).reshape(-1), dtype=wp.int32, device=dev)) for v, f in scenes]
    color = wp.empty((2, H, W), dtype=wp.vec3, device=dev)
    face = wp.empty((2, H, W), dtype=wp.int32, device=dev)
    depth = wp.empty((2, H, W), dtype=float, device=dev)
    kshade.launch_shade(
        wp.array(np.array([m.id for m in meshes], np.uint64), dtype=wp.uint64, device=dev),
        wp.array(np.concatenate(colors).astype(np.float32), dtype=wp.vec3, device=dev),
        wp.array(np.array([0, len(colors[0])], np.int32), dtype=wp.int32, device=dev),
        wp.array(cams.positions.astype(np.float32), dtype=wp.vec3, device=dev),
        wp.array(cams.rotations.astype(np.float32), dtype=wp.mat33, device=dev),
        wp.vec4(cams.fx, cams.fy, cams.cx, cams.cy), max_depth,
        wp.array(light.astype(np.float32), dtype=wp.vec3, device=dev), wp.vec4(AMBIENT, KEY, FILL, EPS),
        wp.array(floors.astype(np.float32), dtype=wp.vec4, device=dev), wp.vec3(*floor_c), wp.vec3(*bg),
        color, face, depth, device=dev)
    got_c, got_f, got_d = color.numpy().reshape(2, H, W, 3), face.numpy(), depth.numpy()
    for v, (verts, faces) in enumerate(scenes):
        ref_c, ref_f, ref_d, amb = _reference(verts, faces, colors[v], cams, v, light[v], floors[v], floor_c, bg,
                                              max_depth)
        ok = ~amb
        assert ok.mean() > 0.9  # few rays graze an edge
        assert (ref_f[ok] >= 0).sum() > 200 and (ref_f[ok] < 0).sum() > 200  # both mesh and floor/background rays
        np.testing.assert_array_equal(got_f[v][ok], ref_f[ok])
        np.testing.assert_allclose(got_d[v][ok], ref_d[ok], atol=1e-5)
        np.testing.assert_allclose(got_c[v][ok], ref_c[ok], atol=1e-4)
        # the shadows are in there: some lit mesh rays and some shadowed floor rays
        shadowed_floor = (ref_f < 0) & (ref_d > 0) & (ref_c.sum(-1) < floor_c.sum() - 0.2)
        assert shadowed_floor[ok].sum() > 5


def _sphere_scene(radius=0.1, subdivisions=4, colour=(0.8, 0.8, 0.8)):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return s, Scene(s.vertices, s.faces, np.tile(colour, (len(s.faces), 1)))


@pytest.mark.parametrize("device", DEVICES)
def test_sphere_silhouette_area_and_lit_side(device):
    """A sphere of radius r seen from distance D on the optical axis covers a disc of radius f tan(asin(r / D)) [px];
    with the key light from the image's left the left half is brighter than the right half."""
    r, D, size, f = 0.1, 0.5, 96, 120.0
    mesh, scene = _sphere_scene(r)
    eye = np.array([[0.0, -D, 0.0]])
    rot = look_at(eye, np.zeros(3))
    cams = Cameras(eye, rot, f, f, (size - 1) / 2, (size - 1) / 2, size, size)
    cfg = ShadeCfg(floor=False, outline=0.0, samples=2)
    left = -rot[0][:, 0]  # world direction of the image's left
    img, fid, depth = render_scenes(scene, cams, light_dirs=left + 0.2 * np.array([0, -1.0, 0]), cfg=cfg,
                                    device=device, return_buffers=True)
    assert img.shape == (1, size, size, 3) and img.dtype == np.uint8 and fid.shape == (1, 2 * size, 2 * size)
    area = (fid[0] >= 0).sum() / 4.0
    expect = np.pi * (f * np.tan(np.arcsin(r / D))) ** 2
    assert area == pytest.approx(expect, rel=0.02)  # the icosphere is inscribed: a little smaller
    # depth of the central ray: D - r
    assert depth[0, size, size] == pytest.approx(D - r, abs=2e-4)
    grey = img[0].astype(float).mean(-1)
    on = (fid[0].reshape(size, 2, size, 2) >= 0).all(axis=(1, 3))
    half = np.arange(size)[None, :] < size / 2
    assert grey[on & half].mean() > grey[on & ~half].mean() + 40
    assert (img[0][~(fid[0].reshape(size, 2, size, 2) >= 0).any(axis=(1, 3))] == 255).all()  # white background


def test_floor_shadow_under_a_box_and_region_colour():
    """Light straight from above: the floor under a floating box is darker than the lit floor by the ratio of the
    shading formula; faces coloured orange show orange, the others grey."""
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    box.apply_translation((0, 0, 0.15))
    fc = np.tile([0.8, 0.8, 0.8], (12, 1))
    top = box.triangles_center[:, 2] > 0.199
    fc[top] = (0.96, 0.55, 0.15)
    scene = Scene(box.vertices, box.faces, fc, np.zeros(12))
    eye = np.array([[0.35, -0.45, 0.5]])
    size, f = 80, 90.0
    cams = Cameras(eye, look_at(eye, np.array([0.0, 0.0, 0.08])), f, f, (size - 1) / 2, (size - 1) / 2, size, size)
    cfg = ShadeCfg(ambient=0.3, key=0.5, fill=0.2, outline=0.0, samples=1, floor_color=(0.9, 0.9, 0.9))
    floors = np.array([[0.0, 0.0, 0.0, 10.0]])  # nearly no fade over the picture
    img, fid, _ = render_scenes(scene, cams, light_dirs=(0, 0, 1), floors=floors, cfg=cfg, return_buffers=True)
    uv, _ = cams.project(np.array([[0.0, 0.0, 0.0], [0.0, 0.3, 0.0]]))
    (u0, v0), (u1, v1) = np.round(uv[0]).astype(int)
    assert fid[0, v0, u0] == -1 and fid[0, v1, u1] == -1  # both on the floor
    # shadowed floor (the origin): colour x (ambient + fill e_z) / (ambient + key + fill e_z); the lit floor at
    # y = 0.3 m: the floor colour; both mixed into the white background by 1 - rho / radius
    e_z = eye[0, 2] / np.linalg.norm(eye[0])
    ratio = (0.3 + 0.2 * e_z) / (0.3 + 0.5 + 0.2 * e_z)
    assert img[0, v0, u0, 0] == pytest.approx(255 * 0.9 * ratio, abs=2)
    w1 = 1.0 - 0.3 / 10.0
    assert img[0, v1, u1, 0] == pytest.approx(255 * (0.9 * w1 + (1 - w1)), abs=2)
    seen = fid[0] >= 0
    rgb = img[0].astype(int)
    orange = seen & top[np.clip(fid[0], 0, None)]
    assert orange.sum() > 50 and (rgb[orange, 0] - rgb[orange, 2] > 80).all()
    grey = seen & ~top[np.clip(fid[0], 0, None)]
    assert grey.sum() > 50 and (np.abs(rgb[grey, 0] - rgb[grey, 2]) <= 1).all()


def test_render_scenes_refuses_bad_input():
    _, scene = _sphere_scene(subdivisions=1)
    eye = np.array([[0.0, -1.0, 0.0]])
    cams = Cameras(eye, look_at(eye, np.zeros(3)), 10.0, 10.0, 4.5, 4.5, 10, 10)
    with pytest.raises(ValueError, match="2 scenes for 1 cameras"):
        render_scenes([scene, scene], cams)
    with pytest.raises(ValueError, match="light_dirs"):
        render_scenes(scene, cams, light_dirs=(0, 0, 0))
    with pytest.raises(ValueError, match="face_colors"):
        Scene(scene.vertices, scene.faces, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="samples"):
        ShadeCfg(samples=0)
    with pytest.raises(ValueError, match="no faces"):
        Scene(np.zeros((3, 3)), np.zeros((0, 3), int), np.zeros((0, 3)))


# -- grasp pictures -------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def grasp_case():
    """Two open hands (canonical pose) over a box, contacts at the fingertip pads, the box's top faces the region."""
    from ifg_warp.hand import GraspSet, load_hand

    hand = load_hand("leap")
    box = trimesh.creation.box(extents=(0.06, 0.2, 0.06))
    box.apply_translation((0, 0, 0.03))
    rot = np.stack([np.eye(3), np.diag([-1.0, -1.0, 1.0])])  # palm (approach axis -z) facing down
    pos = np.array([[0.0, 0.0, 0.16], [0.01, 0.0, 0.17]])
    q = np.tile(hand.canonical_q, (2, 1))
    g = GraspSet(hand.name, hand.joint_names, pos, rot, q, q, q)
    lp, lr = hand.fk_numpy(pos, rot, q)
    pads, _ = hand.points_numpy(lp, lr, hand.contacts["precision"])
    region = np.nonzero(box.triangles_center[:, 2] > 0.059)[0]
    return hand, box, g, pads, region


def test_render_grasps_draws_object_region_hand_and_contacts(grasp_case, tmp_path):
    from ifg_warp.viz import GRASP_COLOURS, grasp_captions, render_grasps, save_grasps_picture

    hand, box, g, pads, region = grasp_case
    img = render_grasps(box, g, hand=hand, region_faces=region, contact_points=pads, size=128, view=(60.0, -60.0),
                        captions=["first", "second\nline"], title="a title")
    assert img.dtype == np.uint8 and img.shape[1] == 2 * 128 and img.shape[0] > 128

    def near(colour, tol=40):  # pixels within tol of a colour at any shading (hue check: ratios)
        c = np.array(colour)
        rgb = img.astype(float) / 255.0
        k = (rgb * c).sum(-1) / (c * c).sum()
        return (np.abs(rgb - k[..., None] * c).max(-1) < tol / 255.0) & (k > 0.3)

    assert near(GRASP_COLOURS["region"]).sum() > 20  # the box's top under the hand
    assert near(GRASP_COLOURS["hand"]).sum() > 200 and near(GRASP_COLOURS["fingertip"]).sum() > 50
    red = (img[..., 0] > 170) & (img[..., 1] < 60) & (img[..., 2] < 60)
    assert red.sum() > 10  # contact markers
    # the picture file: written atomically, the same pixels
    import cv2

    p = save_grasps_picture(tmp_path / "g.png", box, g, hand=hand, region_faces=region, contact_points=pads, size=128,
                            view=(60.0, -60.0), captions=["first", "second\nline"], title="a title")
    back = cv2.imread(str(p))[..., ::-1]
    np.testing.assert_array_equal(back, img)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.png"]
    # captions from results
    class Res:
        energy = np.array([0.5, 1.25])
        valid = np.array([True, False])

    class Ev:
        tasks = ("lift", "pick_shake")
        success = np.array([[[True, True], [False, False]]])

    cap = grasp_captions([1, 0], Res, Ev, evaluated=[0])
    assert cap == ["grasp 1   E = 1.25   invalid\nnot simulated", "grasp 0   E = 0.5   valid\nLift ✓   Pick & Shake ✗"]


def test_render_grasps_auto_view_and_bad_input(grasp_case):
    from ifg_warp.viz import render_grasps

    hand, box, g, pads, region = grasp_case
    img = render_grasps(box, g, hand=hand, order=[1], size=48, cfg=ShadeCfg(samples=1))
    assert img.shape[1:] == (48, 3) and 48 + 10 < img.shape[0] < 48 + 40  # one panel, one caption line
    assert (img[:48] < 200).any()  # something drawn
    with pytest.raises(ValueError, match="out of range"):
        render_grasps(box, g, hand=hand, order=[5])
    with pytest.raises(ValueError, match="contact_points"):
        render_grasps(box, g, hand=hand, contact_points=pads[0])
    with pytest.raises(ValueError, match="region_faces"):
        render_grasps(box, g, hand=hand, region_faces=[12])
    with pytest.raises(ValueError, match="max_grasps"):
        render_grasps(box, g, hand=hand, max_grasps=0)
    with pytest.raises(ValueError, match="captions"):
        render_grasps(box, g, hand=hand, captions=["one"])
    with pytest.raises(ValueError, match="view must be"):
        render_grasps(box, g, hand=hand, view=(10.0, 20.0, 30.0))
    with pytest.raises(ValueError, match="write_png"):
        write_png("x.png", np.zeros((4, 4, 3), np.float32))
