import os

import numpy as np
import pytest

os.environ.setdefault("WARP_CACHE_PATH", os.path.join(os.path.dirname(os.path.dirname(__file__)), ".cache", "warp"))


def _cuda_devices():
    try:
        import warp as wp

        from ifg_warp import runtime

        runtime.init_warp()
        return ["cuda:0"] if wp.get_cuda_device_count() > 0 else []
    except Exception:  # pragma: no cover
        return []


CUDA = _cuda_devices()
# every device test runs on CPU; CUDA is added where a GPU is present
DEVICES = ["cpu"] + CUDA


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "cuda" in item.keywords and not CUDA:
            item.add_marker(pytest.mark.skip(reason="no CUDA device"))


#: set to 1 where a test may skip when an optional extra or the browser it needs is missing (the ctest entries of the
#: CMake build set it: they run on a plain ``.[test]`` install); without it, as under the README's test command (the
#: ``dev`` extra and Chromium), a missing one fails the test that needs it
ALLOW_MISSING = "IFG_WARP_ALLOW_MISSING_EXTRAS"


def need(what: str, present: bool, hint: str) -> None:
    """Fail (or, with ``$IFG_WARP_ALLOW_MISSING_EXTRAS=1``, skip) the calling test when ``what`` is not present."""
    if present:
        return
    if os.environ.get(ALLOW_MISSING) == "1":
        pytest.skip(f"{what} is missing ({hint})")
    pytest.fail(f"{what} is missing: {hint} (or set {ALLOW_MISSING}=1 to skip the tests that need it)")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
