"""Warp start-up in one place: quiet logs, a project-local kernel cache when asked, device choice.

Every module that launches kernels calls :func:`init` (idempotent) and :func:`device` to resolve a
user's ``device=`` argument. ``WARP_CACHE_PATH`` moves the kernel cache (CI keeps it in its workspace).
"""

from __future__ import annotations

import os

import warp as wp

_initialised = False


def init() -> None:
    """Initialise Warp once, quietly, and load the ahead-of-time kernel bundle when one is installed."""
    global _initialised
    if _initialised:
        return
    wp.config.log_level = wp.LOG_WARNING if hasattr(wp, "LOG_WARNING") else wp.config.log_level
    if os.environ.get("IFG_WARP_VERBOSE") is None:
        wp.config.verbose = False
    wp.init()
    _initialised = True
    # Deployment path: kernels compiled ahead of time (CMakeLists.txt) load without JIT when present.
    from . import aot

    aot.load_bundle_if_present()


def device(dev: str | wp.context.Device | None = None) -> wp.context.Device:
    """Resolve ``device`` (None -> "cpu" unless ``IFG_WARP_DEVICE`` says otherwise)."""
    init()
    if dev is None:
        dev = os.environ.get("IFG_WARP_DEVICE", "cpu")
    return wp.get_device(dev)


def cuda_available() -> bool:
    init()
    return wp.get_cuda_device_count() > 0
