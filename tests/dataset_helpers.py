"""What the dataset tests share: a tiny dataset config (the built-in mug, few views, grasps and steps) and the
comparison of two dataset folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from ifg_warp.dataset import DatasetCfg, read_shard

#: a tiny grid without simulation: 2 prompts x 2 scales x 3 seeds of the mug = 12 units of ~1 s each
TINY = {"objects": ["builtin:mug"], "prompts": ["handle", "body"], "scales": [1.0, 0.9], "seeds": [0, 1, 2],
        "n_views": 4, "n_grasps": 4, "evaluate": False, "keep_invalid": True,
        "optimize": {"n_iters": 10, "refine_iters": 0}}


def write_config(path: Path, out: Path, **changes) -> Path:
    """A dataset config file of :data:`TINY` with ``changes``, its ``out`` set."""
    doc = {**TINY, **changes, "out": str(out)}
    path.write_text(yaml.safe_dump(doc))
    return path


def tiny_cfg(out: Path, **changes) -> DatasetCfg:
    return DatasetCfg.from_dict({**TINY, **changes, "out": str(out)})


def assert_same_dataset(a: Path, b: Path) -> None:
    """Two dataset folders hold the same units in the same states and the same shards: every array bit for bit,
    every attribute but the timings; no extra, temporary or unreadable file."""
    ma, mb = (json.loads((d / "manifest.json").read_text()) for d in (a, b))
    strip = lambda m: {u: {k: v for k, v in r.items() if k != "attempts"} for u, r in m["units"].items()}  # noqa: E731
    assert strip(ma) == strip(mb)
    assert ma["settings_digest"] == mb["settings_digest"]
    done = sorted(u for u, r in ma["units"].items() if r["state"] == "done")
    for d in (a, b):
        assert sorted(p.name for p in (d / "shards").iterdir()) == [f"{u}.h5" for u in done], d
        assert not list(d.glob("*.tmp"))
    for u in done:
        sa, sb = read_shard(a / "shards" / f"{u}.h5", u), read_shard(b / "shards" / f"{u}.h5", u)
        assert sorted(sa.arrays) == sorted(sb.arrays)
        for k in sa.arrays:
            x, y = sa.arrays[k], sb.arrays[k]
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), (u, k)
        ta = {k: v for k, v in sa.attrs.items() if k != "timings"}
        tb = {k: v for k, v in sb.attrs.items() if k != "timings"}
        assert json.dumps(ta, sort_keys=True, default=str) == json.dumps(tb, sort_keys=True, default=str), u
        assert len(sa) == ma["units"][u]["n_grasps"]
    assert np.sum([ma["units"][u]["n_grasps"] for u in done]) >= 0
