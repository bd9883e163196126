"""Diffusion over normalised grasp vectors with diffusers' schedulers: DDPM training, few-step sampling.

Training adds the scheduler's noise to a clean vector at a random timestep and regresses the noise
(:func:`diffusion_loss`). Sampling (:func:`sample_vectors`) starts from Gaussian noise and runs ``sample_steps``
steps of DDIM or DPM-Solver++ (diffusers ``DDIMScheduler`` / ``DPMSolverMultistepScheduler``, built from the
training schedule). Sample clipping is off: grasp vectors are normalised per coordinate, not bounded to [-1, 1].
"""

from __future__ import annotations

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
    """The inference scheduler of ``cfg.sampler`` on the training schedule, its timesteps set."""
    from diffusers import DDIMScheduler, DPMSolverMultistepScheduler

    if SamplerKind(cfg.sampler) == SamplerKind.DDIM:
        s = DDIMScheduler(**_schedule(cfg), clip_sample=False, set_alpha_to_one=True, timestep_spacing="trailing")
    else:
        s = DPMSolverMultistepScheduler(**_schedule(cfg), algorithm_type="dpmsolver++", solver_order=2,
                                        timestep_spacing="trailing")
    s.set_timesteps(cfg.sample_steps)
    return s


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


@torch.no_grad()
def sample_vectors(model, cfg: DiffusionCfg, bps: torch.Tensor, prompt=None, generator=None) -> torch.Tensor:
    """Normalised grasp vectors (B, D), one per row of ``bps`` (B, N), by ``cfg.sample_steps`` sampler steps."""
    sched = sample_scheduler(cfg)
    x = torch.randn((bps.shape[0], model.grasp_dim), device=bps.device, generator=generator)
    for t in sched.timesteps:
        tt = torch.full((bps.shape[0],), int(t), device=bps.device, dtype=torch.long)
        eps = model(x, tt, bps, prompt)
        x = sched.step(eps, t, x).prev_sample
    return x
