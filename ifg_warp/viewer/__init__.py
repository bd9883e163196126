"""``ifg-warp view PATH``: an interactive 3-D view in the browser of a dataset folder or a grasp file (viser).

* :func:`view` serves it and returns the running :class:`Viewer` (``viewer.url``, ``viewer.show(...)``,
  ``viewer.stop()``);
* :func:`load_view_units` / :class:`ViewUnit`: what is shown, read from the folder or file (no browser needed);
  :func:`select_grasps` the task filters, :func:`grasp_lines` a grasp's labels and failure reasons;
* :func:`screenshot`: a picture of a served page from headless Chromium (the tests and the docs' picture).

viser comes with the ``view`` extra (``pip install 'ifg-warp[view]'``); its web client is inside its wheel, so
the view works without a network.
"""

from .app import DEFAULT_PORT, Viewer, view
from .browser import BrowserError, find_chromium, screenshot
from .data import POSES, TASK_NAMES, ViewerError, ViewUnit, grasp_lines, hand_triangles, select_grasps
from .sources import load_view_units

__all__ = [
    "view", "Viewer", "DEFAULT_PORT", "load_view_units", "ViewUnit", "ViewerError", "select_grasps", "grasp_lines",
    "hand_triangles", "POSES", "TASK_NAMES", "screenshot", "find_chromium", "BrowserError",
]
