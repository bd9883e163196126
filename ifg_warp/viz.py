"""Pictures with no setup.

* Grasps and regions, ray-cast and shaded with Warp (:mod:`ifg_warp.rendering.shading`): :func:`render_grasps` (an
  (H, W, 3) uint8 grid of grasps on an object, captioned), :func:`save_grasps_picture` (the same as a PNG),
  :func:`render_region`; the pieces they are made of: :func:`object_scene`, :func:`grasp_scene`, :func:`hand_mesh`,
  :func:`grasp_camera`, :func:`draw_markers`, :func:`grasp_captions`, :func:`compose_grid`.
* Matplotlib (Agg) figures: :func:`render_hand_contacts` (the hand's contact candidates), :func:`render_parts`
  (labelled parts), and the axes helpers :func:`draw_mesh`, :func:`draw_hand`, :func:`set_equal`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_BOX_FACES = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
GROUP_COLOURS = ["#1f77b4", "#2ca02c", "#9467bd", "#d62728", "#7f7f7f", "#8c564b", "#e377c2"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def hand_box_polys(hand, link_pos: np.ndarray, link_rot: np.ndarray) -> list[np.ndarray]:
    """World-frame quads (6 per collision box) for one hand: link_pos (L,3), link_rot (L,3,3)."""
    polys = []
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    for k in range(len(hand.box_link)):
        li = hand.box_link[k]
        corners = hand.box_pos[k] + (signs * hand.box_half[k]) @ hand.box_rot[k].T
        world = link_pos[li] + corners @ link_rot[li].T
        polys += [world[f] for f in _BOX_FACES]
    return polys


def draw_hand(ax, hand, link_pos, link_rot, colour="#c8c8d0", alpha=0.35, edge="#444444"):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ax.add_collection3d(Poly3DCollection(hand_box_polys(hand, link_pos, link_rot), facecolor=colour, edgecolor=edge,
                                         linewidths=0.3, alpha=alpha))


def draw_mesh(ax, vertices, faces, face_colours=None, colour="#b0c4de", alpha=0.6, max_faces=6000):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    faces = np.asarray(faces)
    idx = np.arange(len(faces))
    if len(faces) > max_faces:  # keep pictures fast: subsample faces evenly
        idx = idx[:: int(np.ceil(len(faces) / max_faces))]
    tris = np.asarray(vertices)[faces[idx]]
    fc = colour if face_colours is None else np.asarray(face_colours)[idx]
    ax.add_collection3d(Poly3DCollection(tris, facecolors=fc, edgecolor="none", alpha=alpha))


def set_equal(ax, pts: np.ndarray, pad: float = 0.01):
    lo, hi = pts.min(0) - pad, pts.max(0) + pad
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


def render_hand_contacts(hand, path: str | Path, q: np.ndarray | None = None, normal_len: float = 0.008,
                         views=((25, -60), (-35, -130))) -> Path:
    """Picture of ``hand`` at pose ``q`` (canonical by default) with power (dots, by finger) and precision
    (orange crosses) contact candidates and their hand-side normals, from two viewpoints."""
    plt = _plt()
    q = hand.canonical_q if q is None else np.asarray(q)
    pos, rot = hand.fk_numpy(np.zeros((1, 3)), np.eye(3)[None], q[None])
    pw, pwn = hand.points_numpy(pos, rot, hand.contacts["power"])
    pr, _ = hand.points_numpy(pos, rot, hand.contacts["precision"])
    fig = plt.figure(figsize=(6 * len(views), 6))
    for vi, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), vi + 1, projection="3d")
        draw_hand(ax, hand, pos[0], rot[0])
        groups = hand.contacts["power"].group
        for g, name in enumerate(hand.group_names):
            m = groups == g
            ax.scatter(*pw[0, m].T, s=6, c=GROUP_COLOURS[g % len(GROUP_COLOURS)], label=f"power: {name}", depthshade=False)
        ax.quiver(*pw[0].T, *(pwn[0] * normal_len).T, color="k", linewidth=0.4, arrow_length_ratio=0.0)
        ax.scatter(*pr[0].T, s=14, marker="x", c="#ff7f0e", label="precision (pads)", depthshade=False)
        set_equal(ax, np.concatenate(hand_box_polys(hand, pos[0], rot[0])), pad=0.0)
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x [m]"); ax.set_ylabel("y [m]"); ax.set_zlabel("z [m]")
        if vi == 0:
            ax.legend(loc="upper left", fontsize=7)
    fig.suptitle(f"{hand.name}: canonical pose, {len(hand.contacts['power'])} power + "
                 f"{len(hand.contacts['precision'])} precision contact candidates (palm frame)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def render_region(obj, path: str | Path, *, region_faces=None, title: str | None = None,
                  views=((20.0, -60.0), (20.0, 120.0), (89.0, -90.0)), size: int = 300, cfg=None,
                  device=None) -> Path:
    """The object from a few views (``(elevation, azimuth)`` [deg] each, ``size`` px square), ray-cast and shaded
    (:func:`~ifg_warp.rendering.render_scenes`, ``cfg`` a :class:`~ifg_warp.rendering.ShadeCfg`), the region's
    faces orange, written to the PNG ``path`` atomically; returns the path."""
    from .rendering import render_scenes, write_png
    from .rendering.cameras import view_cameras

    scene = object_scene(obj, region_faces)
    cams, caps = view_cameras(getattr(obj, "trimesh", obj), views, size=size, fov_deg=30.0)
    img = compose_grid(render_scenes(scene, cams, cfg=cfg, device=device), title=title, cols=len(caps))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_png(path, img)
    return path


#: colours of labelled parts in :func:`render_parts`, by name (part i takes colour i modulo their count)
PART_COLOURS = {"orange": "#e4572e", "green": "#29a35a", "blue": "#3f6fd8", "yellow": "#f0b429", "purple": "#8e5ad8",
                "teal": "#17a2b8"}
_VIEWS = {"front-right": (1.0, -1.0, 0.6), "back-left": (-1.0, 1.0, 0.6), "side (-y)": (0.0, -1.0, 0.05),
          "top": (0.0, 0.0, 1.0)}


def render_parts(mesh, path: str | Path, *, size: int = 240, device=None, title: str | None = None) -> Path:
    """Four ray-cast views of ``mesh`` (``ObjectMesh`` or ``trimesh.Trimesh``, z up) with each labelled part
    (``metadata["face_labels"]`` / ``ObjectMesh.face_labels``) in its own colour and unlabelled faces grey: the
    picture to check a part label by. ``size``: pixels per view. Returns the PNG's path."""
    from .rendering import Cameras, look_at, render
    from .rendering.cameras import bounding_sphere

    plt = _plt()
    tm = getattr(mesh, "trimesh", mesh)
    labels = getattr(mesh, "face_labels", None)
    names = getattr(mesh, "part_names", None)
    if labels is None:
        labels, names = tm.metadata.get("face_labels"), tm.metadata.get("part_names")
    labels = np.full(len(tm.faces), -1) if labels is None else np.asarray(labels)
    names = list(names or [])
    c, r = bounding_sphere(tm)
    f = 0.5 * size / np.tan(np.deg2rad(20.0))  # 40 degree field of view
    dirs = np.array(list(_VIEWS.values()))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    eye = c + 1.15 * r / np.sin(np.deg2rad(20.0)) * dirs
    rots = np.stack([look_at(e, c, up=(0, 0, 1) if abs(d[2]) < 0.95 else (0, 1, 0)) for e, d in zip(eye, dirs)])
    cams = Cameras(eye, rots, f, f, (size - 1) / 2, (size - 1) / 2, size, size)
    res = render(tm, cams, device=device, outputs=("face_ids", "normals"), to_numpy=True)
    from matplotlib.colors import to_rgb

    colours = list(PART_COLOURS)
    palette = np.array([to_rgb(PART_COLOURS[colours[i % len(colours)]]) for i in range(max(len(names), 1))])
    fig, axs = plt.subplots(1, len(_VIEWS), figsize=(2.6 * len(_VIEWS), 2.9))
    for v, (ax, view) in enumerate(zip(axs, _VIEWS)):
        fid = res.face_ids[v]
        hit = fid >= 0
        lab = labels[np.clip(fid, 0, None)]
        base = np.where((lab >= 0)[..., None], palette[np.clip(lab, 0, len(palette) - 1)], np.array([0.75, 0.78, 0.85]))
        shade = 0.35 + 0.65 * np.abs((res.normals[v] * -rots[v][:, 2]).sum(-1))
        img = np.ones(fid.shape + (3,))
        img[hit] = (base * shade[..., None])[hit]
        ax.imshow(img)
        ax.set_title(view, fontsize=8)
        ax.set_axis_off()
    legend = ", ".join(f"{n}: {colours[i % len(colours)]}" for i, n in enumerate(names)) or "no labelled part"
    fig.suptitle(f"{title + ': ' if title else ''}{legend}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path



# -- shaded grasp pictures (the Warp ray caster of ifg_warp.rendering.shading) ------------------------------------

#: RGB colours [0-1] of the grasp pictures (:func:`render_grasps`)
GRASP_COLOURS = {"object": (0.80, 0.80, 0.82), "region": (0.96, 0.55, 0.15), "hand": (0.60, 0.72, 0.90),
                 "fingertip": (0.20, 0.38, 0.78), "contact": (0.86, 0.08, 0.10)}
_TASK_NAMES = {"lift": "Lift", "pick_shake": "Pick & Shake"}


def hand_mesh(hand, link_pos: np.ndarray, link_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hand's collision boxes as one triangle mesh in the world frame, for one pose (``link_pos`` (L, 3) and
    ``link_rot`` (L, 3, 3) from ``hand.fk_numpy``): ``(vertices (24K, 3), faces (12K, 3), box (12K,))``, four
    vertices per box side, ``box[f]`` the collision box of face ``f``."""
    quads = hand_box_polys(hand, np.asarray(link_pos, np.float64), np.asarray(link_rot, np.float64))
    base = 4 * np.arange(len(quads))[:, None]
    faces = np.stack([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])], axis=1).reshape(-1, 3)
    return np.concatenate(quads), faces, np.repeat(np.arange(len(quads)) // 6, 2)


def object_scene(obj, region_faces=None):
    """The :class:`~ifg_warp.rendering.Scene` of an object (``ObjectMesh`` or ``trimesh.Trimesh``): grey, the
    ``region_faces`` orange, part 0."""
    from .rendering import Scene

    tm = getattr(obj, "trimesh", obj)
    fc = np.tile(np.array(GRASP_COLOURS["object"]), (len(tm.faces), 1))
    if region_faces is not None:
        rf = np.asarray(region_faces, dtype=np.int64).reshape(-1)
        if rf.size and (rf.min() < 0 or rf.max() >= len(tm.faces)):
            raise ValueError(f"region_faces out of range for a mesh of {len(tm.faces)} faces")
        fc[rf] = GRASP_COLOURS["region"]
    return Scene(tm.vertices, tm.faces, fc, np.zeros(len(tm.faces), np.int64))


def grasp_scene(hand, obj_scene, link_pos, link_rot):
    """A :class:`~ifg_warp.rendering.Scene` of one grasp: ``obj_scene`` (:func:`object_scene`) and the hand's
    collision boxes at one pose (light blue, fingertip links dark blue). Parts (outlined where they meet): 0 the
    object, 1 + k box k."""
    from .rendering import Scene

    hv, hf, box = hand_mesh(hand, link_pos, link_rot)
    tips = [hand.link_index[f["links"][-1]] for f in hand.cfg["fingers"].values()]
    is_tip = np.isin(hand.box_link[box], tips)
    hc = np.where(is_tip[:, None], np.array(GRASP_COLOURS["fingertip"]), np.array(GRASP_COLOURS["hand"]))
    return Scene.concat([obj_scene, Scene(hv, hf, hc, 1 + box)])


def draw_markers(img: np.ndarray, camera, depth: np.ndarray, points, *, radius_px: float = 4.0,
                 tolerance: float = 0.004, colour=None) -> np.ndarray:
    """``img`` (h, w, 3) uint8 of ``camera`` (one view) with a dot at each world point (n, 3): filled where the
    point is in sight, a ring where the scene hides it (``depth`` (h*s, w*s) from
    :func:`~ifg_warp.rendering.render_scenes`, nearer than the point by more than ``tolerance`` [m])."""
    import cv2

    img = np.ascontiguousarray(img).copy()
    h, w = img.shape[:2]
    s = depth.shape[0] // h
    rgb = tuple(int(255 * c) for c in (colour or GRASP_COLOURS["contact"]))
    dark = tuple(int(0.45 * c) for c in rgb)
    uv, z = camera.project(np.asarray(points, np.float64).reshape(-1, 3))
    shift = 4  # sub-pixel positions for cv2 (coordinates x 16)
    for (u, v), zc in zip(uv[0], z[0]):
        if not (np.isfinite(u) and np.isfinite(v) and zc > 0 and -radius_px <= u < w + radius_px
                and -radius_px <= v < h + radius_px):
            continue
        i = int(np.clip(round((v + 0.5) * s - 0.5), 0, depth.shape[0] - 1))
        j = int(np.clip(round((u + 0.5) * s - 0.5), 0, depth.shape[1] - 1))
        hidden = 0.0 < depth[i, j] < zc - tolerance
        c = (int(round(u * 16)), int(round(v * 16)))
        r = int(round(radius_px * 16))
        if hidden:
            cv2.circle(img, c, r, rgb, 2, cv2.LINE_AA, shift)
        else:
            cv2.circle(img, c, r, rgb, -1, cv2.LINE_AA, shift)
            cv2.circle(img, c, r, dark, 1, cv2.LINE_AA, shift)
    return img


def grasp_camera(hand, wrist_rot, points, *, size: int = 320, view="auto", fov_deg: float = 30.0,
                 min_elevation_deg: float = 20.0):
    """``(camera, target, radius)``: one camera framing ``points`` (N, 3) of a grasp (the hand's box corners and
    contacts) whose wrist rotation is ``wrist_rot`` (3, 3), looking at their bounds' centre ``target`` from where the
    sphere of ``radius`` around it fits the field of view. ``view="auto"``: from the side of the hand (across its
    palm normal and finger direction, the side seen more from above) and the open side of the palm, raised to at
    least ``min_elevation_deg``; or ``(elevation, azimuth)`` [deg]."""
    from .rendering import Cameras, look_at

    pts = np.asarray(points, np.float64).reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    target = 0.5 * (lo + hi)
    radius = max(float(np.linalg.norm(pts - target, axis=1).max()), 1e-3)
    if isinstance(view, str):
        if view != "auto":
            raise ValueError(f"view must be 'auto' or (elevation, azimuth) in degrees, got {view!r}")
        r = np.asarray(wrist_rot, np.float64).reshape(3, 3)
        side = np.cross(r @ hand.approach_axis, r @ hand.finger_axis)
        side /= max(np.linalg.norm(side), 1e-12)
        d = side if side[2] >= 0 else -side
        d = d + 0.5 * (r @ hand.approach_axis)  # and from the open side of the palm
        d /= np.linalg.norm(d)
        s_min = np.sin(np.deg2rad(min_elevation_deg))
        if d[2] < s_min:
            h = d.copy()
            h[2] = 0.0
            nh = np.linalg.norm(h)
            h = h / nh if nh > 1e-9 else np.array([1.0, 0.0, 0.0])
            d = h * np.sqrt(1.0 - s_min ** 2) + np.array([0.0, 0.0, s_min])
    else:
        ea = np.asarray(view, dtype=np.float64).reshape(-1)
        if ea.shape != (2,) or not np.isfinite(ea).all():
            raise ValueError(f"view must be 'auto' or (elevation, azimuth) in degrees, got {view!r}")
        elev, azim = np.deg2rad(ea)
        d = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    eye = target + 1.08 * radius / np.sin(np.deg2rad(fov_deg) / 2.0) * d
    f = 0.5 * size / np.tan(np.deg2rad(fov_deg) / 2.0)
    return Cameras(eye[None], look_at(eye[None], target), f, f, (size - 1) / 2.0, (size - 1) / 2.0, size, size), \
        target, radius


def grasp_captions(indices, result=None, evaluation=None, evaluated=None) -> list[str]:
    """Caption lines per grasp ``indices[k]``: ``"grasp i   E = ...   valid"`` from a ``GraspResult`` ``result``
    and, from an ``EvalResult`` ``evaluation`` whose rows are the grasps ``evaluated`` (default ``indices``), a
    second line per task: ✓ (every trial held), ✗ (none did) or the share of trials that held."""
    idx = [int(i) for i in np.asarray(indices).reshape(-1)]
    rows = {int(g): r for r, g in enumerate(np.asarray(idx if evaluated is None else evaluated).reshape(-1))}
    out = []
    for i in idx:
        line = f"grasp {i}"
        if result is not None:
            line += f"   E = {float(result.energy[i]):.3g}   {'valid' if bool(result.valid[i]) else 'invalid'}"
        if evaluation is not None:
            if i in rows:
                ok = np.asarray(evaluation.success)[rows[i]]
                verdicts = []
                for t, task in enumerate(evaluation.tasks):
                    k, n = int(ok[t].sum()), int(ok[t].size)
                    mark = "✓" if k == n else "✗" if k == 0 else f"{k}/{n}"
                    verdicts.append(f"{_TASK_NAMES.get(task, task)} {mark}")
                line += "\n" + "   ".join(verdicts)
            else:
                line += "\nnot simulated"
        out.append(line)
    return out


def _font(px: int):
    from matplotlib import font_manager
    from PIL import ImageFont

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), px)


def compose_grid(images, captions=None, *, title: str | None = None, cols: int | None = None,
                 font_px: int = 13) -> np.ndarray:
    """uint8 (H, W, 3) picture of equally sized RGB ``images`` (N, h, w, 3) in a grid of ``cols`` columns (default:
    all in one row up to 4, else 3), each with its caption (lines split at ``\\n``) below, ``title`` on top."""
    from PIL import Image, ImageDraw

    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3 or len(images) == 0:
        raise ValueError(f"compose_grid takes (N, h, w, 3) images, N >= 1; got shape {images.shape}")
    n, h, w = images.shape[:3]
    cols = int(cols or (n if n <= 4 else 3))
    rows = -(-n // cols)
    captions = list(captions or [""] * n)
    if len(captions) != n:
        raise ValueError(f"{len(captions)} captions for {n} images")
    font, line_h = _font(font_px), int(font_px * 1.35)
    cap_h = max(1, max(c.count("\n") + 1 for c in captions)) * line_h + 8 if any(captions) else 0
    top = int(font_px * 2.2) if title else 0
    canvas = Image.new("RGB", (cols * w, top + rows * (h + cap_h)), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    if title:
        tf = _font(int(font_px * 1.15))
        draw.text((cols * w / 2, top / 2), title, fill=(0, 0, 0), font=tf, anchor="mm")
    for k in range(n):
        x, y = (k % cols) * w, top + (k // cols) * (h + cap_h)
        canvas.paste(Image.fromarray(np.ascontiguousarray(images[k], dtype=np.uint8)), (x, y))
        for li, line in enumerate(captions[k].split("\n") if captions[k] else []):
            draw.text((x + w / 2, y + h + 2 + li * line_h), line, fill=(30, 30, 30), font=font, anchor="ma")
    return np.asarray(canvas)


def render_grasps(obj, grasps, *, hand=None, region_faces=None, contact_points=None, order=None, max_grasps: int = 4,
                  captions=None, title: str | None = None, size: int = 320, cols: int | None = None, view="auto",
                  cfg=None, device=None) -> np.ndarray:
    """Shaded pictures of grasps on ``obj``, one panel per grasp in a grid: uint8 (H, W, 3) RGB.

    Each panel is ray-cast with Warp (:func:`~ifg_warp.rendering.render_scenes`: key light and shadows on a floor,
    outlines, ``cfg.samples``\\ :sup:`2` rays per pixel): the object grey with ``region_faces`` orange, the hand's
    collision boxes posed by forward kinematics (fingertips dark blue), ``contact_points`` (B, n, 3) as red dots.

    Args:
        obj: ``ObjectMesh`` or ``trimesh.Trimesh`` (the grasps' object frame).
        grasps: ``GraspSet`` (wrist pose, grasp joints).
        hand: ``HandModel`` (default: ``load_hand(grasps.hand)``).
        order: grasp indices to draw, first ``max_grasps`` of them (default: ``0..B-1``).
        captions: one string per drawn grasp (default ``"grasp i"``; :func:`grasp_captions` writes energies,
            validity and simulation verdicts); title: a line above the grid.
        size: panel width and height [px]; cols: grid columns (default: one row up to 4 panels, else 3).
        view: ``"auto"`` (each grasp from the side of its hand) or ``(elevation, azimuth)`` [deg] for all.
        cfg: :class:`~ifg_warp.rendering.ShadeCfg`; device: Warp device (None: ``resolve_device``).
    """
    from .hand import load_hand
    from .rendering import Cameras, ShadeCfg, render_scenes

    hand = load_hand(grasps.hand) if hand is None else (load_hand(hand) if isinstance(hand, str) else hand)
    order = np.arange(len(grasps)) if order is None else np.asarray(order, dtype=np.int64).reshape(-1)
    if isinstance(max_grasps, bool) or not isinstance(max_grasps, (int, np.integer)) or max_grasps < 1:
        raise ValueError(f"max_grasps must be a positive integer, got {max_grasps!r}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 16 <= size <= 4096:
        raise ValueError(f"size must be an integer number of pixels in [16, 4096], got {size!r}")
    idx = order[: int(max_grasps)]
    if len(idx) == 0:
        raise ValueError("no grasp to draw (empty order or grasp set)")
    if idx.min() < 0 or idx.max() >= len(grasps):
        raise ValueError(f"grasp indices {idx.tolist()} out of range for {len(grasps)} grasps")
    if captions is None:
        captions = [f"grasp {i}" for i in idx]
    elif len(captions) != len(idx):
        raise ValueError(f"{len(captions)} captions for {len(idx)} drawn grasps")
    pos, rot = hand.fk_numpy(grasps.wrist_pos[idx], grasps.wrist_rot[idx], grasps.grasp_q[idx])
    cp = None if contact_points is None else np.asarray(contact_points, np.float64)
    tm = getattr(obj, "trimesh", obj)
    lowest = float(np.asarray(tm.vertices)[:, 2].min())
    if cp is not None and (cp.ndim != 3 or cp.shape[0] != len(grasps) or cp.shape[2] != 3):
        raise ValueError(f"contact_points must be (B={len(grasps)}, n, 3), got shape {cp.shape}")
    obj_sc = object_scene(obj, region_faces)
    scenes, cams, floors = [], [], []
    for k, b in enumerate(idx):
        sc = grasp_scene(hand, obj_sc, pos[k], rot[k])
        corners = np.concatenate(hand_box_polys(hand, pos[k], rot[k]))
        pts = corners if cp is None else np.concatenate([corners, cp[b]])
        cam, target, radius = grasp_camera(hand, grasps.wrist_rot[b], pts, size=size, view=view)
        scenes.append(sc)
        cams.append(cam)
        floors.append((min(lowest, float(corners[:, 2].min())) - 1e-3, target[0], target[1], 3.0 * radius))
    cameras = Cameras(np.concatenate([c.positions for c in cams]), np.concatenate([c.rotations for c in cams]),
                      cams[0].fx, cams[0].fy, cams[0].cx, cams[0].cy, size, size)
    imgs, _, depth = render_scenes(scenes, cameras, floors=np.array(floors), cfg=cfg or ShadeCfg(), device=device,
                                   return_buffers=True)
    if cp is not None:
        imgs = np.stack([draw_markers(imgs[k], cams[k], depth[k], cp[b], radius_px=size / 80.0)
                         for k, b in enumerate(idx)])
    return compose_grid(imgs, captions, title=title, cols=cols)


def save_grasps_picture(path: str | Path, obj, grasps, **kwargs) -> Path:
    """:func:`render_grasps` (same keyword arguments) written to the PNG ``path`` atomically; returns the path."""
    from .rendering import write_png

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_png(path, render_grasps(obj, grasps, **kwargs))
    return path
