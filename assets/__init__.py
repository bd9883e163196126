"""Package data: hand descriptions (installed as ``ifg_warp.assets``)."""
