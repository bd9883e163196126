"""Shared helpers of the benchmark scripts: the JSON header of a run and the atomic JSON write."""

from __future__ import annotations

import datetime
import json
import os


def run_header(dev) -> dict:
    """Device fields every benchmark JSON starts with."""
    return {"device": str(dev), "device_name": getattr(dev, "name", str(dev)), "date": datetime.date.today().isoformat()}


def write_json(path: str, obj, indent: int = 1) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (tmp file + rename): a killed run never leaves half a file,
    and scripts call this after every row so that a time-boxed run keeps what it measured."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=indent, default=str)
    os.replace(tmp, path)
