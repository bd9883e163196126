"""Pictures with no setup: matplotlib (Agg) renderings of hands, contacts, meshes and grasps."""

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


def save_figure(fig, path: str | Path, title: str | None = None) -> Path:
    """Write a matplotlib figure (with an optional suptitle) to ``path`` at 100 dpi, creating the folder; closes it."""
    plt = _plt()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def render_grasps(hand, obj, grasps, path: str | Path, *, region_faces=None, contact_points=None, order=None,
                  max_grasps: int = 6, title: str | None = None, elev: float = 20.0, azim: float = -60.0) -> Path:
    """A grid of pictures, one grasp each: object (region highlighted), hand boxes, contacts."""
    plt = _plt()
    n = min(max_grasps, len(grasps))
    order = np.arange(len(grasps)) if order is None else np.asarray(order)
    order = order[:n]
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(4.2 * cols, 4.2 * rows))
    tm = obj.trimesh if hasattr(obj, "trimesh") else obj
    fc = np.tile(np.array([0.70, 0.76, 0.86, 1.0]), (len(tm.faces), 1))
    if region_faces is not None:
        fc[np.asarray(region_faces)] = [0.95, 0.55, 0.15, 1.0]
    pos, rot = hand.fk_numpy(grasps.wrist_pos[order], grasps.wrist_rot[order], grasps.grasp_q[order])
    for k, b in enumerate(order):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        draw_mesh(ax, tm.vertices, tm.faces, face_colours=fc, alpha=0.55, max_faces=4000)
        draw_hand(ax, hand, pos[k], rot[k], alpha=0.25)
        if contact_points is not None:
            ax.scatter(*np.asarray(contact_points)[b].T, s=18, c="red", depthshade=False)
        # frame the hand and the object part it holds (long objects would otherwise shrink the grasp)
        pts = np.concatenate(hand_box_polys(hand, pos[k], rot[k]))
        set_equal(ax, pts, pad=0.01)
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        ax.set_title(f"grasp {b}", fontsize=9)
    return save_figure(fig, path, title)



def render_region(obj, path: str | Path, *, region_faces=None, title: str | None = None,
                  views=((20.0, -60.0), (20.0, 120.0), (89.0, -90.0))) -> Path:
    """The object from a few views (``(elevation, azimuth)`` [deg] each), the region's faces in orange."""
    plt = _plt()
    tm = obj.trimesh if hasattr(obj, "trimesh") else obj
    fc = np.tile(np.array([0.70, 0.76, 0.86, 1.0]), (len(tm.faces), 1))
    if region_faces is not None:
        fc[np.asarray(region_faces, dtype=np.int64)] = [0.95, 0.55, 0.15, 1.0]
    fig = plt.figure(figsize=(4.0 * len(views), 4.2))
    for k, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        draw_mesh(ax, tm.vertices, tm.faces, face_colours=fc, alpha=0.8, max_faces=6000)
        set_equal(ax, np.asarray(tm.vertices), pad=0.005)
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
    return save_figure(fig, path, title)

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
