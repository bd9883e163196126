"""Diffusion over normalised grasp vectors with diffusers' schedulers: DDPM training, few-step sampling.

Training adds the scheduler's noise to a clean vector at a random timestep and regresses the noise
(:func:`diffusion_loss`). Sampling (:func:`sample_vectors`) starts from Gaussian noise and runs ``sample_steps``
steps of DDIM or DPM-Solver++ (diffusers ``DDIMScheduler`` / ``DPMSolverMultistepScheduler``, built from the
training schedule). Sample clipping is off: grasp vectors are normalised per coordinate, not bounded to [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..config_io import Checks, ConfigIO
from ..enums import SamplerKind


@dataclass
class DiffusionCfg(ConfigIO):
    """The noise schedule and the sampler.

    Attributes:
        train_timesteps: diffusion steps of training (T).
        beta_start, beta_end: the linear beta schedule's ends (DDPM's 1e-4 -> 0.02, as Get a Grip).
        sampler: few-step sampler at inference (``ddim`` or ``dpm``).
        sample_steps: sampler steps at inference.
    """

    train_timesteps: int = 1000
    beta_start: float = 1e-4
    beta_end: float = 0.02
    sampler: SamplerKind = SamplerKind.DDIM
    sample_steps: int = 10

    def __post_init__(self) -> None:
        c = Checks(self)
        c.integer("train_timesteps", lo=2)
        c.number("beta_start", "beta_end", lo=0, hi=1, lo_open=True, hi_open=True)
        if not self.beta_start < self.beta_end:
            c.fail("beta_end", self.beta_end, f"a value above beta_start = {self.beta_start}")
        alpha_bar = float(np.exp(np.sum(np.log1p(-np.linspace(self.beta_start, self.beta_end, self.train_timesteps)))))
        if alpha_bar > 0.01:  # the last step must be (nearly) pure noise, where sampling starts
            c.fail("train_timesteps", self.train_timesteps, f"a schedule that ends in noise: with beta {self.beta_start}"
                   f" -> {self.beta_end} over {self.train_timesteps} steps the signal keeps alpha_bar = {alpha_bar:.3f} "
                   "> 0.01 (more steps or a larger beta_end)")
        c.option("sampler", SamplerKind)
        c.integer("sample_steps", lo=1)
        if self.sample_steps > self.train_timesteps:
            c.fail("sample_steps", self.sample_steps, f"at most train_timesteps = {self.train_timesteps}")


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
