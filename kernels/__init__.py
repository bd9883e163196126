"""Hand-written Warp kernels of ifg_warp (installed as ``ifg_warp.kernels``)."""
