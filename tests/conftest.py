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


def need(what: str, present: bool, hint: str) -> None:
    """Fail the calling test when ``what`` is not present. Tests that call it carry the ``extras`` marker: an install
    without the optional extras (the CMake build's ctest entries, a plain ``.[test]`` install) deselects them with
    ``-m "not extras"`` instead of running them."""
    if not present:
        pytest.fail(f"{what} is missing: {hint} (or deselect the tests that need it: pytest -m 'not extras')")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
