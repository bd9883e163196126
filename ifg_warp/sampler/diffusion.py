"""Diffusion over normalised grasp vectors with diffusers' schedulers: DDPM training, few-step sampling.

Training adds the scheduler's noise to a clean vector at a random timestep and regresses the noise
(:func:`diffusion_loss`). Sampling (:func:`sample_vectors`) starts from Gaussian noise and runs ``sample_steps``
steps of DDIM or DPM-Solver++ (diffusers ``DDIMScheduler`` / ``DPMSolverMultistepScheduler``, built from the
training schedule). Sample clipping is off: grasp vectors are normalised per coordinate, not bounded to [-1, 1].
"""

from __future__ import annotations

import copy
import dataclasses

import torch

from ..enums import SamplerKind
from .config import DiffusionCfg


def _schedule(cfg: DiffusionCfg) -> dict:
    return dict(num_train_timesteps=cfg.train_timesteps, beta_start=cfg.beta_start, beta_end=cfg.beta_end,
                beta_schedule="linear", prediction_type="epsilon")


def train_scheduler(cfg: DiffusionCfg):
    """diffusers ``DDPMScheduler`` of the training schedule (clipping off)."""
    from diffusers import DDPMScheduler

    return DDPMScheduler(**_schedule(cfg), clip_sample=False)


def sample_scheduler(cfg: DiffusionCfg):
    """The inference scheduler of ``cfg.sampler`` on the training schedule, its timesteps set: a fresh one per call
    (DPM-Solver++ keeps its past outputs in it), a shallow copy of one built once per schedule."""
    key = (cfg.train_timesteps, cfg.beta_start, cfg.beta_end, SamplerKind(cfg.sampler))
    if key not in _SCHEDULERS:
        from diffusers import DDIMScheduler, DPMSolverMultistepScheduler

        if key[-1] == SamplerKind.DDIM:
            s = DDIMScheduler(**_schedule(cfg), clip_sample=False, set_alpha_to_one=True, timestep_spacing="trailing")
        else:
            s = DPMSolverMultistepScheduler(**_schedule(cfg), algorithm_type="dpmsolver++", solver_order=2,
                                            timestep_spacing="trailing")
        _SCHEDULERS[key] = s
    s = copy.copy(_SCHEDULERS[key])
    s.set_timesteps(cfg.sample_steps)
    return s


_SCHEDULERS: dict = {}


def diffusion_loss(model, scheduler, x0: torch.Tensor, bps: torch.Tensor, prompt=None, generator=None):
    """Mean squared error of the predicted noise for clean vectors ``x0`` (B, D) at uniform random timesteps."""
    B = x0.shape[0]
    t = torch.randint(0, scheduler.config.num_train_timesteps, (B,), device=x0.device, generator=generator)
    noise = torch.randn(x0.shape, device=x0.device, generator=generator, dtype=x0.dtype)
    return noise_loss(model, scheduler, x0, bps, t, noise, prompt)


def noise_loss(model, scheduler, x0: torch.Tensor, bps: torch.Tensor, t: torch.Tensor, noise: torch.Tensor,
               prompt=None):
    """Mean squared error of the predicted noise for clean vectors ``x0`` (B, D) noised with the given ``noise``
    (B, D) at the given timesteps ``t`` (B,) (the caller draws them: a data-parallel run draws the global batch's
    on every rank and takes its slice)."""
    xt = scheduler.add_noise(x0, noise, t)
    return torch.nn.functional.mse_loss(model(xt, t, bps, prompt), noise)


@torch.inference_mode()
def sample_vectors(model, cfg: DiffusionCfg, bps: torch.Tensor, prompt=None, generator=None, *, n: int | None = None,
                   plain: bool = False, cuda_graph: bool = False) -> torch.Tensor:
    """Normalised grasp vectors (B, D) by ``cfg.sample_steps`` sampler steps: one per row of ``bps`` (B, N) [m] (and
    of ``prompt`` (B, prompt_dim)), or, with ``n``, ``n`` vectors of one condition (``bps`` (1, N)).

    The condition (the denoiser's key and value tokens and every block's projected cross-attention keys and values)
    and the timesteps' embeddings are computed once before the steps (:meth:`GraspDenoiser.condition`); the steps
    read nothing back to the host. ``plain`` runs the model's whole forward at every step instead (the reference
    path: the same vectors to float32 rounding). ``cuda_graph`` replays the condition and the steps as one CUDA graph
    (:class:`SamplerGraph`, captured at the first call of a model, schedule and batch) on a CUDA device in eval mode,
    and is ignored elsewhere. The noise is drawn from ``generator`` in the same order on every path.
    """
    if n is not None and (bps.shape[0] != 1 or (prompt is not None and prompt.shape[0] != 1)):
        raise ValueError(f"n = {n} grasps of one condition need bps (1, N) and prompt (1, P), got {tuple(bps.shape)}")
    B = bps.shape[0] if n is None else int(n)
    sched = sample_scheduler(cfg)
    x = torch.randn((B, model.grasp_dim), device=bps.device, generator=generator)
    if plain:
        bps = bps.expand(B, -1)
        prompt = None if prompt is None else prompt.expand(B, -1)
        for t in sched.timesteps:
            tt = torch.full((B,), int(t), device=bps.device, dtype=torch.long)
            x = sched.step(model(x, tt, bps, prompt), t, x).prev_sample
        return x
    if cuda_graph and bps.device.type == "cuda" and not model.training:
        graph = SamplerGraph.cached(model, cfg, bps, prompt, B)
        if graph is not None:
            return graph(x, bps, prompt)
    return denoise_steps(model, sched, x, bps, prompt, sched.timesteps.to(device=bps.device, dtype=torch.long))


def denoise_steps(model, sched, x: torch.Tensor, bps: torch.Tensor, prompt, timesteps: torch.Tensor) -> torch.Tensor:
    """The sampler's steps from the noise ``x`` (B, D): the condition of ``bps`` / ``prompt`` (B or 1 rows) and the
    embeddings of ``timesteps`` (the scheduler's, on the device) once, then one denoiser call and one ``sched`` step
    per timestep."""
    cond = model.condition(bps, prompt, batch=x.shape[0])
    temb = model.time_embedding(timesteps)[:, None]  # (S, 1, 1, d_model)
    for i, t in enumerate(sched.timesteps):
        x = sched.step(model.denoise(x, temb[i], cond), t, x).prev_sample
    return x


class SamplerGraph:
    """:func:`denoise_steps` of one model, schedule, batch and condition shape captured as one CUDA graph. A call
    copies the noise and the condition into the graph's static inputs, replays it and returns a copy of its output.
    The graph reads the model's parameters where they were at the capture: :meth:`cached` captures anew when they
    moved."""

    def __init__(self, model, cfg: DiffusionCfg, bps: torch.Tensor, prompt, batch: int):
        dev = bps.device
        self.bps = bps.clone()
        self.prompt = None if prompt is None else prompt.clone()
        self.x = torch.zeros((batch, model.grasp_dim), device=dev)
        sched = sample_scheduler(cfg)
        self.timesteps = sched.timesteps.to(device=dev, dtype=torch.long)
        side = torch.cuda.Stream(dev)  # warm-up off the capture: cuBLAS handles, attention workspaces
        side.wait_stream(torch.cuda.current_stream(dev))
        with torch.cuda.stream(side):
            denoise_steps(model, sample_scheduler(cfg), self.x, self.bps, self.prompt, self.timesteps)
        torch.cuda.current_stream(dev).wait_stream(side)
        self.graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(self.graph):
            self.out = denoise_steps(model, sched, self.x, self.bps, self.prompt, self.timesteps)

    def __call__(self, x: torch.Tensor, bps: torch.Tensor, prompt=None) -> torch.Tensor:
        self.x.copy_(x)
        self.bps.copy_(bps)
        if prompt is not None:
            self.prompt.copy_(prompt)
        self.graph.replay()
        return self.out.clone()

    @classmethod
    def cached(cls, model, cfg: DiffusionCfg, bps: torch.Tensor, prompt, batch: int) -> SamplerGraph | None:
        """The graph of this model (its parameters where they are now), schedule, batch and condition shape,
        captured at the first call (at most ``MAX_GRAPHS`` kept, the oldest dropped); None, with a warning, when
        the capture fails (the caller then runs the steps without a graph)."""
        import warnings
        import weakref

        key = (id(model), tuple(p.data_ptr() for p in model.parameters()), dataclasses.astuple(cfg), batch,
               tuple(bps.shape), None if prompt is None else tuple(prompt.shape), str(bps.device))
        hit = _GRAPHS.get(key)
        if hit is not None and hit[0]() is model:
            return hit[1]
        try:
            graph = cls(model, cfg, bps, prompt, batch)
        except RuntimeError as e:
            warnings.warn(f"CUDA graph capture of the sampler failed ({e}); sampling without a graph", RuntimeWarning,
                          stacklevel=3)
            graph = None
        while len(_GRAPHS) >= MAX_GRAPHS:
            _GRAPHS.pop(next(iter(_GRAPHS)))
        _GRAPHS[key] = (weakref.ref(model), graph)
        return graph


MAX_GRAPHS = 8
"""CUDA graphs of the sampler kept at once (:meth:`SamplerGraph.cached`): each holds its own memory pool."""
_GRAPHS: dict = {}
