"""The learned sampler's speed: grasps sampled per call and training samples per second, at the default model size::

    ifg-warp bench sampler --n 64 --out docs/bench/sampler_cpu.json
    ifg-warp bench sampler --device cuda --n 1024 --train-batch 256

The weights are random (speed does not depend on them): the default ``DenoiserCfg`` (d_model 128, 4 blocks), the
default BPS (4,096 basis points) and sampler (DDIM, 10 steps). ``sample`` rows time :func:`sample_grasps` on one
single-view depth cloud of the built-in mug (BPS encoding, the sampler's steps, decoding, the pregrasp and squeeze
joints), best of ``repeats`` after a warm-up, with that call's phases (``sample_grasps(timings=)``):
``observation_s`` (the cloud's BPS features on the device), ``denoise_s`` (the condition and the sampler's steps;
``step_s`` per step), ``decode_s`` (the vectors back on the host, decoded); the rest of ``seconds`` is the call's
set-up. ``train`` rows time a training step (diffusion loss, backward, AdamW) at ``train_batch`` samples. Goals: 1,024 grasps < 50 ms on an H100, 64 grasps < 2 s on the CPU.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .common import BenchConfigError, Recorder, check_positive


@dataclasses.dataclass
class SamplerBench:
    """Sampling latency and training throughput of the diffusion sampler (random weights, default sizes)."""

    device: str = "cpu"
    """torch device (cpu, cuda); the BPS runs on the matching Warp device"""
    n: tuple[int, ...] = (64,)
    """grasps per sample_grasps call (one row each)"""
    sample_steps: int = 10
    """sampler steps"""
    sampler: str = "ddim"
    """few-step sampler: ddim or dpm"""
    train_batch: int = 256
    """samples per training step (0: no training row)"""
    repeats: int = 3
    """timed repeats (the best is reported)"""
    cuda_graph: bool = False
    """replay the sampler's steps as one CUDA graph (sample_grasps(cuda_graph=True); ignored on the CPU)"""
    out: Path = Path("outputs/bench/sampler.json")
    """JSON output [path]"""


def _checkpoint(cfg: SamplerBench, hand):
    """A checkpoint dict as :func:`load_checkpoint` returns it, with random weights and unit statistics."""
    from ifg_warp.sampler import Bps, ObservationCfg
    from ifg_warp.sampler.config import DenoiserCfg, DiffusionCfg
    from ifg_warp.sampler.model import GraspCodec, GraspDenoiser

    codec = GraspCodec(hand.joint_names)
    bps = Bps()
    model = GraspDenoiser(codec.dim, bps.n_points, DenoiserCfg())
    return {"model": model, "codec": codec, "bps": bps, "hand": hand.name, "step": 0,
            "diffusion_cfg": DiffusionCfg(sampler=cfg.sampler, sample_steps=cfg.sample_steps),
            "observation_cfg": ObservationCfg()}


def run(cfg: SamplerBench) -> dict:
    """Run the benchmark; writes ``cfg.out`` after every row and returns the JSON document."""
    import time

    import torch

    from ifg_warp.hand import load_hand
    from ifg_warp.objects import builtin_object
    from ifg_warp.sampler import observe, sample_grasps
    from ifg_warp.sampler.diffusion import diffusion_loss, train_scheduler
    from ifg_warp.runtime import resolve_device
    from ifg_warp.sampler.training import warp_device

    check_positive(n=cfg.n, sample_steps=cfg.sample_steps, repeats=cfg.repeats)
    if cfg.train_batch < 0:
        raise BenchConfigError(f"--train-batch must be >= 0, got {cfg.train_batch}")
    try:
        dev = torch.device(cfg.device)
    except RuntimeError as e:
        raise BenchConfigError(f"--device {cfg.device!r} is not a torch device ({e})") from e
    wdev = warp_device(dev)
    hand = load_hand("leap_hand_right")
    ck = _checkpoint(cfg, hand)
    ck["model"].to(dev)
    rec = Recorder("sampler", cfg, resolve_device(wdev), torch=True)
    rec.config("denoiser", ck["model"].cfg)
    rec.config("diffusion", ck["diffusion_cfg"])
    params = sum(p.numel() for p in ck["model"].parameters())
    cloud = observe(builtin_object("mug"), ck["observation_cfg"], seed=0, device=wdev).points

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    for n in cfg.n:
        sample_grasps(ck, cloud, n, device=dev, cuda_graph=cfg.cuda_graph)  # warm-up: BPS kernel JIT, allocator, graph
        best, split = float("inf"), {}
        for r in range(cfg.repeats):
            sync()
            t0, phases = time.perf_counter(), {}
            g = sample_grasps(ck, cloud, n, device=dev, seed=r, timings=phases, cuda_graph=cfg.cuda_graph)
            sync()
            if (s := time.perf_counter() - t0) < best:
                best, split = s, phases
        rec.add({"kind": "sample", "grasps": n, "cloud_points": len(cloud), "seconds": best,
                 "grasps_per_s": n / best, "parameters": params, "returned": len(g), **split,
                 "step_s": split["denoise_s"] / cfg.sample_steps,
                 "cuda_graph": bool(cfg.cuda_graph and dev.type == "cuda")})
    if cfg.train_batch:
        model = ck["model"].train()
        sched = train_scheduler(ck["diffusion_cfg"])
        opt = torch.optim.AdamW(model.parameters(), lr=2e-4)
        x0 = torch.randn(cfg.train_batch, model.grasp_dim, device=dev)
        bps = torch.rand(cfg.train_batch, model.bps_points, device=dev) * 0.3

        def step():
            loss = diffusion_loss(model, sched, x0, bps)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        step()
        best = float("inf")
        for _ in range(cfg.repeats):
            sync()
            t0 = time.perf_counter()
            step()
            sync()
            best = min(best, time.perf_counter() - t0)
        rec.add({"kind": "train", "batch": cfg.train_batch, "seconds_per_step": best,
                 "samples_per_s": cfg.train_batch / best, "parameters": params})
    return rec.write()


def sampler_command(d: dict, name: str) -> str:
    """The ``bench sampler`` command that reruns the file ``name``, from the options it recorded."""
    c = d["config"]["benchmark"]
    return ("ifg-warp bench sampler" + ("" if c["device"] == "cpu" else f" --device {c['device']}")
            + " --n " + " ".join(str(n) for n in c["n"])
            + ("" if c.get("train_batch", 256) == 256 else f" --train-batch {c['train_batch']}")
            + (" --cuda-graph" if c.get("cuda_graph") else "") + f" --out docs/bench/{name}")
