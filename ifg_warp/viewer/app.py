"""The interactive 3-D view (viser: a web server whose client, built into the viser wheel, runs in the browser and
fetches nothing else): the object with its region, the LEAP hand's collision boxes at the pregrasp, grasp or
squeeze pose, the contacts, and a panel to pick the unit, the grasp, the pose and the task filters, with each
grasp's labels and failure reasons."""

from __future__ import annotations

import threading
import webbrowser
from pathlib import Path

import numpy as np

from .data import DEFAULT_MIN_LABEL, POSES, TASK_NAMES, ViewerError, ViewUnit, grasp_lines, hand_triangles, \
    near_surface_contacts, pose_q, select_grasps
from .sources import load_view_units

#: colours (RGB 0-255): the object, its region, the hand's boxes, the contacts
OBJECT_RGB = (120, 146, 190)
REGION_RGB = (240, 128, 32)
HAND_RGB = (150, 150, 162)
CONTACT_RGB = (214, 24, 24)
#: the hand's opacity (the object shows through it)
HAND_OPACITY = 0.55
#: drawn size of a contact point [m]
CONTACT_SIZE_M = 0.005
#: the first camera: distance from the scene's centre [scene radii along (0.75, -0.75, 0.5)], and how far right of
#: the centre it looks [scene radii] (the panel covers the right of the page)
CAMERA_DISTANCE, PANEL_SHIFT = 1.7, 0.45
#: default port of the viewer's web server
DEFAULT_PORT = 8080


def _viser():
    try:
        import viser
    except ImportError as e:
        raise ViewerError("the viewer needs viser: pip install 'ifg-warp[view]'") from e
    return viser


class Viewer:
    """A running viewer: a viser server showing ``units``; :meth:`show` picks what it shows, :meth:`stop` ends it.

    Attributes:
        server: the ``viser.ViserServer``; url: where a browser opens it; units: the :class:`ViewUnit` shown.
        unit, grasp, pose: what is shown now (unit index, grasp index within the unit, one of :data:`POSES`);
        shown: the grasp indices of the current unit that pass the filters.
    """

    def __init__(self, units: list[ViewUnit], *, title: str, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 verbose: bool = False):
        viser = _viser()
        if not units:
            raise ViewerError("nothing to show: no unit")
        self.units = units
        self.server = viser.ViserServer(host=host, port=port, label="ifg-warp view", verbose=verbose)
        shown_host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        self.url = f"http://{shown_host}:{self.server.get_port()}"
        self._lock = threading.RLock()
        self.unit, self.grasp, self.pose = 0, 0, "grasp"
        self.shown = np.arange(len(units[0]))
        self._hands: dict = {}
        self.server.scene.set_up_direction("+z")
        self._build_gui(title)
        self._set_unit(0, frame=True)

    # ----------------------------------------------------------------------------------------------------------
    # the panel

    def _build_gui(self, title: str) -> None:
        gui = self.server.gui
        gui.add_markdown(f"**{title}**")
        self._unit_dd = gui.add_dropdown("unit", [u.title for u in self.units], initial_value=self.units[0].title,
                                         visible=len(self.units) > 1)
        self._pose_dd = gui.add_dropdown("hand pose", POSES, initial_value=self.pose)
        self._slider = gui.add_slider("grasp", min=0, max=1, step=1, initial_value=0)
        self._contacts_cb = gui.add_checkbox("contacts", initial_value=True)
        tasks = list(dict.fromkeys(t for u in self.units for t in u.tasks))
        with gui.add_folder("filters"):
            self._task_cb = {t: gui.add_checkbox(f"passes {TASK_NAMES.get(t, t)}", initial_value=False) for t in tasks}
            self._min_label = gui.add_slider("min label", min=0.0, max=1.0, step=0.05, initial_value=DEFAULT_MIN_LABEL,
                                             visible=bool(tasks))
            self._valid_cb = gui.add_checkbox("valid only", initial_value=False)
        self._info = gui.add_markdown("")
        self._unit_dd.on_update(lambda _: self._set_unit([u.title for u in self.units].index(self._unit_dd.value)))
        self._pose_dd.on_update(lambda _: self.show(pose=self._pose_dd.value))
        self._slider.on_update(lambda _: self._pick(int(self._slider.value)))
        self._contacts_cb.on_update(lambda _: self._draw_grasp())
        for cb in [*self._task_cb.values(), self._min_label, self._valid_cb]:
            cb.on_update(lambda _: self._refilter())

    def filters(self) -> dict:
        """The panel's filters: required tasks, the least label, valid only."""
        u = self.units[self.unit]
        return {"require": tuple(t for t, cb in self._task_cb.items() if cb.value and t in u.tasks),
                "min_label": float(self._min_label.value), "only_valid": bool(self._valid_cb.value)}

    def show(self, *, unit: int | None = None, grasp: int | None = None, pose: str | None = None,
             require: tuple | None = None, min_label: float | None = None, only_valid: bool | None = None) -> None:
        """Show ``unit`` (index), its ``grasp`` (index in the unit; it must pass the filters) at ``pose``, with the
        filters ``require`` (tasks), ``min_label`` and ``only_valid``; the panel follows."""
        with self._lock:
            if unit is not None:
                if not 0 <= int(unit) < len(self.units):
                    raise ViewerError(f"unit {unit} out of range [0, {len(self.units)})")
                self._unit_dd.value = self.units[int(unit)].title
            if pose is not None:
                if pose not in POSES:
                    raise ViewerError(f"pose {pose!r}: choose one of {', '.join(POSES)}")
                self.pose = pose
                self._pose_dd.value = pose
            if require is not None:
                bad = [t for t in require if t not in self._task_cb]
                if bad:
                    raise ViewerError(f"no unit was simulated in {bad}; tasks: {list(self._task_cb)}")
                for t, cb in self._task_cb.items():
                    cb.value = t in require
            if min_label is not None:
                self._min_label.value = float(min_label)
            if only_valid is not None:
                self._valid_cb.value = bool(only_valid)
            if grasp is not None:
                pos = np.nonzero(self.shown == int(grasp))[0]
                if not len(pos):
                    raise ViewerError(f"grasp {grasp} of {self.units[self.unit].title!r} does not pass the filters")
                self._slider.value = int(pos[0])
            self._draw_grasp()

    # ----------------------------------------------------------------------------------------------------------
    # the scene

    def _set_unit(self, k: int, frame: bool = False) -> None:
        with self._lock:
            self.unit = k
            u = self.units[k]
            obj = u.object()
            scene = self.server.scene
            if obj is not None:
                tm = obj.trimesh
                v, f = np.asarray(tm.vertices, np.float32), np.asarray(tm.faces, np.uint32)
                inside = np.zeros(len(f), bool)
                if u.region_faces is not None and len(u.region_faces):
                    inside[u.region_faces] = True
                scene.add_mesh_simple("/object/body", v, f[~inside], color=OBJECT_RGB, side="double")
                scene.add_mesh_simple("/object/region", v, f[inside], color=REGION_RGB, side="double",
                                      visible=bool(inside.any()))
            else:
                for name in ("/object/body", "/object/region"):
                    scene.add_mesh_simple(name, np.zeros((3, 3), np.float32), np.zeros((1, 3), np.uint32),
                                          visible=False)
            if frame:
                self._frame(u)
            self._refilter()

    def _frame(self, u: ViewUnit) -> None:
        """Point the initial (and Reset View) camera at the object and the unit's first grasp."""
        pts = [np.asarray(u.grasps.wrist_pos[:1])]
        obj = u.object()
        if obj is not None:
            pts.append(np.asarray(obj.bounds))
        pts = np.concatenate(pts) if any(len(p) for p in pts) else np.zeros((1, 3))
        centre = (pts.min(0) + pts.max(0)) / 2
        radius = max(float(np.linalg.norm(pts.max(0) - pts.min(0))) / 2, 0.08)
        view_dir = np.array([0.75, -0.75, 0.5])
        right = np.cross(-view_dir, [0.0, 0.0, 1.0])
        # look a little right of the centre: the panel covers the right of the page
        aim = centre + right / np.linalg.norm(right) * radius * PANEL_SHIFT
        cam = self.server.initial_camera
        cam.look_at = tuple(aim)
        cam.position = tuple(aim + radius * CAMERA_DISTANCE * view_dir)

    def _refilter(self) -> None:
        with self._lock:
            u = self.units[self.unit]
            for t, cb in self._task_cb.items():
                cb.disabled = t not in u.tasks
            self._valid_cb.disabled = u.valid is None
            self.shown = select_grasps(u, **self.filters())
            n = len(self.shown)
            self._slider.max = max(n - 1, 1)
            self._slider.disabled = n <= 1
            if int(self._slider.value) >= max(n, 1):
                self._slider.value = 0
            self._pick(int(self._slider.value))

    def _pick(self, pos: int) -> None:
        with self._lock:
            self.grasp = int(self.shown[pos]) if 0 <= pos < len(self.shown) else -1
            self._draw_grasp()

    def _hand(self, name: str):
        if name not in self._hands:
            from ..hand import load_hand

            self._hands[name] = load_hand(name)
        return self._hands[name]

    def _draw_grasp(self) -> None:
        with self._lock:
            u, i, scene = self.units[self.unit], self.grasp, self.server.scene
            self.pose = self._pose_dd.value
            lines = [f"{k}: {v}" for k, v in u.info.items() if v]
            if u.region_source:
                lines.append(f"region (orange): {len(u.region_faces)} faces, {u.region_source}")
            if u.object_error:
                lines.append(f"**object not shown**: {u.object_error}")
            lines += [f"note: {n}" for n in u.notes]
            lines.append(f"{len(self.shown)} of {len(u)} grasps pass the filters")
            if i < 0:
                for name in ("/hand", "/contacts"):
                    scene.add_point_cloud(name, np.zeros((1, 3)), CONTACT_RGB, visible=False)
                self._info.content = "  \n".join(lines)
                return
            g = u.grasps
            hand = self._hand(g.hand)
            q = pose_q(g, i, self.pose)
            v, f = hand_triangles(hand, g.wrist_pos[i], g.wrist_rot[i], q)
            scene.add_mesh_simple("/hand", v, f, color=HAND_RGB, opacity=HAND_OPACITY, side="double",
                                  flat_shading=True)
            pts = self._contacts(u, hand, i)
            scene.add_point_cloud("/contacts", pts if len(pts) else np.zeros((1, 3)), CONTACT_RGB,
                                  point_size=CONTACT_SIZE_M, point_shape="circle",
                                  visible=bool(self._contacts_cb.value and len(pts)))
            what = "contacts (red): the optimiser's" if u.contact_points is not None else \
                "contacts (red): hand contact candidates within 5 mm of the surface"
            self._info.content = "  \n".join(lines + [what, *grasp_lines(u, i)])

    def _contacts(self, u: ViewUnit, hand, i: int) -> np.ndarray:
        """The contact points of grasp ``i`` (at the grasp pose) [m]."""
        if u.contact_points is not None:
            return np.asarray(u.contact_points[i], np.float64)
        obj = u.object()
        if obj is None:
            return np.zeros((0, 3))
        g = u.grasps
        return near_surface_contacts(hand, obj, g.wrist_pos[i], g.wrist_rot[i], g.grasp_q[i])

    def stop(self) -> None:
        """Stop the web server."""
        self.server.stop()


def view(path, *, mesh=None, evaluation=None, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
         open_browser: bool = False, device=None, verbose: bool = False) -> Viewer:
    """Serve the interactive 3-D view of ``path`` (a dataset folder of ``ifg-warp dataset`` or a grasp file of
    ``ifg-warp demo`` / ``optimize`` / ``generate``) at ``http://host:port`` and return the running
    :class:`Viewer` (it serves until :meth:`Viewer.stop`; a busy port moves to the next free one, see
    ``Viewer.url``). ``mesh``: a grasp file's mesh when the one it records cannot be found; ``evaluation``: its
    ``evaluation.npz`` (default: the one beside it); ``open_browser``: open the page in the default browser.
    Bad input raises :class:`~ifg_warp.viewer.data.ViewerError` naming it."""
    _viser()
    if not isinstance(port, int) or isinstance(port, bool) or not 0 < port < 65536:
        raise ViewerError(f"--port must be a TCP port in [1, 65535], got {port!r}")
    if not isinstance(host, str) or not host:
        raise ViewerError(f"--host must be a host name or address, got {host!r}")
    from ..runtime import resolve_device

    units = load_view_units(path, mesh=mesh, evaluation=evaluation, device=resolve_device(device))
    kind = "dataset" if Path(path).is_dir() else "grasp file"
    try:
        v = Viewer(units, title=f"{kind} {Path(path).name}", host=host, port=port, verbose=verbose)
    except OSError as e:
        raise ViewerError(f"--host {host!r} --port {port}: cannot serve there ({e.strerror or e})") from e
    if open_browser:
        webbrowser.open(v.url)
    return v
