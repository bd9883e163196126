"""The learned sampler's model and schedule settings, importable without torch (the configs of
:mod:`ifg_warp.sampler.model` and :mod:`ifg_warp.sampler.diffusion`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config_io import Checks, ConfigIO
from ..enums import SamplerKind


@dataclass
class DenoiserCfg(ConfigIO):
    """The denoiser's shape.

    Attributes:
        d_model: token width.
        heads: attention heads (divides ``d_model``).
        layers: transformer blocks.
        query_tokens: tokens the grasp vector is split into.
        cond_tokens: tokens the BPS features are projected to (keys and values each).
        prompt_dim: width of the prompt embedding (0: no prompt conditioning; 384 for the shipped MiniLM).
        dropout: dropout in attention and MLPs, in [0, 1).
    """

    d_model: int = 128
    heads: int = 8
    layers: int = 4
    query_tokens: int = 4
    cond_tokens: int = 8
    prompt_dim: int = 0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        c = Checks(self)
        c.integer("d_model", "heads", "layers", "query_tokens", "cond_tokens", lo=1)
        c.integer("prompt_dim", lo=0)
        c.number("dropout", lo=0, hi=1, hi_open=True)
        if self.d_model % self.heads:
            c.fail("heads", self.heads, f"a divisor of d_model = {self.d_model}")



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

