"""The BPS-conditioned diffusion transformer over grasp vectors (torch).

A grasp vector (:class:`GraspCodec`) is the wrist translation in the cloud-centred frame [m], the wrist rotation as
its first two columns (6-D), and the grasp joints [rad] (optionally the pregrasp joints), each coordinate
normalised by the training set's mean and standard deviation.

The denoiser (:class:`GraspDenoiser`) follows the design of IFG's figure (after DexDiffuser / Get a Grip): the BPS
features go through two fully connected branches that give the key and the value tokens of the condition; the
noisy grasp and the diffusion timestep become ``query_tokens`` tokens through a residual MLP; then ``layers``
blocks of self-attention over the grasp tokens, cross-attention to the condition tokens and an MLP; a linear head
predicts the noise. An optional prompt embedding (the shipped MiniLM's 384-D sentence vector) adds one condition
token, so one model can serve several parts of an object.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from .config import DenoiserCfg


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding (B, dim) of integer diffusion timesteps ``t`` (B,)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    a = t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(a), torch.sin(a)], dim=1)
    return nn.functional.pad(emb, (0, dim - 2 * half))


class _Block(nn.Module):
    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__()
        self.n1, self.n2, self.n3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(d, 4 * d), nn.GELU(), nn.Dropout(dropout), nn.Linear(4 * d, d))

    def forward(self, x, keys, values):
        h = self.n1(x)
        x = x + self.self_attn(h, h, h, need_weights=False)[0]
        x = x + self.cross_attn(self.n2(x), keys, values, need_weights=False)[0]
        return x + self.mlp(self.n3(x))

    def cross_kv(self, keys: torch.Tensor, values: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The cross-attention's projected keys and values (B, heads, C, d_model / heads) of the condition tokens
        ``keys`` / ``values`` (B, C, d_model), which :meth:`forward` projects anew at every call."""
        a = self.cross_attn
        _, w_k, w_v = a.in_proj_weight.chunk(3)
        _, b_k, b_v = a.in_proj_bias.chunk(3)
        B, C, d = keys.shape
        split = (B, C, a.num_heads, d // a.num_heads)
        return (nn.functional.linear(keys, w_k, b_k).view(split).transpose(1, 2),
                nn.functional.linear(values, w_v, b_v).view(split).transpose(1, 2))

    def forward_kv(self, x, k, v):
        """:meth:`forward` with the cross-attention's keys and values already projected (:meth:`cross_kv`). Both
        attentions run in ``nn.MultiheadAttention``'s arithmetic (input projection, scaled dot-product attention,
        output projection) without its per-call argument checks."""
        B, Q, d = x.shape
        a = self.self_attn
        split = (B, Q, a.num_heads, d // a.num_heads)
        q, k_s, v_s = nn.functional.linear(self.n1(x), a.in_proj_weight, a.in_proj_bias).chunk(3, dim=-1)
        x = x + self._attend(a, q.reshape(split).transpose(1, 2), k_s.reshape(split).transpose(1, 2),
                             v_s.reshape(split).transpose(1, 2))
        a = self.cross_attn
        q = nn.functional.linear(self.n2(x), a.in_proj_weight.chunk(3)[0], a.in_proj_bias.chunk(3)[0])
        x = x + self._attend(a, q.view(split).transpose(1, 2), k, v)
        return x + self.mlp(self.n3(x))

    def _attend(self, a: nn.MultiheadAttention, q, k, v):
        o = nn.functional.scaled_dot_product_attention(q, k, v, dropout_p=a.dropout if self.training else 0.0)
        B, H, Q, hd = o.shape
        return a.out_proj(o.transpose(1, 2).reshape(B, Q, H * hd))


class Condition(NamedTuple):
    """What the denoiser's output depends on besides the noisy grasp and the timestep, computed once per sampling
    call (:meth:`GraspDenoiser.condition`): per block the cross-attention's projected keys and values, each
    (B, heads, C, d_model / heads) with C the condition tokens (``cond_tokens``, plus one with a prompt)."""

    kv: tuple[tuple[torch.Tensor, torch.Tensor], ...]


class GraspDenoiser(nn.Module):
    """Predicts the noise of a noisy normalised grasp vector ``x`` (B, D) at timesteps ``t`` (B,) given BPS features
    ``bps`` (B, N) [m] and, with ``prompt_dim > 0``, prompt embeddings ``prompt`` (B, prompt_dim)."""

    def __init__(self, grasp_dim: int, bps_points: int, cfg: DenoiserCfg | None = None):
        super().__init__()
        self.cfg = cfg = cfg or DenoiserCfg()
        d, q, c = cfg.d_model, cfg.query_tokens, cfg.cond_tokens
        self.grasp_dim, self.bps_points = int(grasp_dim), int(bps_points)
        self.key_branch = nn.Sequential(nn.Linear(bps_points, 512), nn.GELU(), nn.Linear(512, c * d))
        self.value_branch = nn.Sequential(nn.Linear(bps_points, 512), nn.GELU(), nn.Linear(512, c * d))
        self.prompt_proj = nn.Linear(cfg.prompt_dim, 2 * d) if cfg.prompt_dim else None
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.grasp_in = nn.Linear(grasp_dim, q * d)
        self.res_mlp = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 2 * d), nn.SiLU(), nn.Linear(2 * d, d))
        self.pos = nn.Parameter(torch.zeros(1, q, d))
        self.blocks = nn.ModuleList(_Block(d, cfg.heads, cfg.dropout) for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(q * d, grasp_dim)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def condition_tokens(self, bps: torch.Tensor, prompt: torch.Tensor | None = None):
        """The key and the value tokens (B, C, d_model) of BPS features ``bps`` (B, N) [m] (and of the prompt
        embeddings (B, prompt_dim) as one more token)."""
        B, d, c = bps.shape[0], self.cfg.d_model, self.cfg.cond_tokens
        keys = self.key_branch(bps).view(B, c, d)
        values = self.value_branch(bps).view(B, c, d)
        if self.prompt_proj is not None:
            if prompt is None:
                raise ValueError("this model is conditioned on a prompt: pass its embedding (prompt=)")
            kp, vp = self.prompt_proj(prompt).view(B, 2, 1, d).unbind(1)
            keys, values = torch.cat([keys, kp], 1), torch.cat([values, vp], 1)
        return keys, values

    def time_embedding(self, t: torch.Tensor) -> torch.Tensor:
        """The timestep tokens' offset (B, 1, d_model) of integer diffusion timesteps ``t`` (B,)."""
        return self.time_mlp(timestep_embedding(t, self.cfg.d_model))[:, None, :]

    def forward(self, x: torch.Tensor, t: torch.Tensor, bps: torch.Tensor, prompt: torch.Tensor | None = None):
        keys, values = self.condition_tokens(bps, prompt)
        h = self._tokens(x, self.time_embedding(t))
        for blk in self.blocks:
            h = blk(h, keys, values)
        return self._head(h)

    def condition(self, bps: torch.Tensor, prompt: torch.Tensor | None = None, batch: int | None = None) -> Condition:
        """The :class:`Condition` of BPS features ``bps`` (B, N) [m] (and prompt embeddings (B, prompt_dim)) for
        :meth:`denoise`. With ``batch``, one condition row (B = 1) serves ``batch`` grasps: it is computed once and
        repeated."""
        keys, values = self.condition_tokens(bps, prompt)
        kv = [blk.cross_kv(keys, values) for blk in self.blocks]
        if batch is not None and keys.shape[0] != batch:
            if keys.shape[0] != 1:
                raise ValueError(f"a condition of {keys.shape[0]} rows cannot serve {batch} grasps (one row can)")
            kv = [tuple(a.expand(batch, -1, -1, -1).contiguous() for a in p) for p in kv]
        return Condition(tuple(kv))

    def denoise(self, x: torch.Tensor, temb: torch.Tensor, cond: Condition) -> torch.Tensor:
        """:meth:`forward` from the precomputed parts: the predicted noise (B, D) of noisy vectors ``x`` (B, D) with
        timestep offsets ``temb`` (B or 1, 1, d_model) (:meth:`time_embedding`) and a :class:`Condition` of B rows."""
        h = self._tokens(x, temb)
        for blk, (k, v) in zip(self.blocks, cond.kv):
            h = blk.forward_kv(h, k, v)
        return self._head(h)

    def _tokens(self, x, temb):
        h = self.grasp_in(x).view(x.shape[0], self.cfg.query_tokens, self.cfg.d_model) + self.pos + temb
        return h + self.res_mlp(h)

    def _head(self, h):
        return self.head(self.norm(h).reshape(h.shape[0], self.cfg.query_tokens * self.cfg.d_model))


class GraspCodec:
    """Grasp arrays <-> normalised grasp vectors: ``[translation (3) | rot6d (6) | grasp_q (J) | pregrasp_q (J)?]``.

    ``mean`` / ``std`` (D,) are the training set's statistics (std floored at ``1e-3`` of the unit, so a constant
    coordinate stays finite).
    """

    def __init__(self, joint_names, *, pregrasp: bool = False, mean=None, std=None):
        self.joint_names = list(joint_names)
        self.pregrasp = bool(pregrasp)
        D = 9 + len(self.joint_names) * (2 if self.pregrasp else 1)
        self.mean = np.zeros(D) if mean is None else np.asarray(mean, np.float64)
        self.std = np.ones(D) if std is None else np.asarray(std, np.float64)
        if self.mean.shape != (D,) or self.std.shape != (D,):
            raise ValueError(f"grasp codec statistics must be ({D},), got {self.mean.shape} and {self.std.shape}")

    @property
    def dim(self) -> int:
        return len(self.mean)

    def raw(self, wrist_pos, wrist_rot, grasp_q, pregrasp_q=None) -> np.ndarray:
        """Un-normalised vectors (B, D) of grasps: ``wrist_pos`` (B, 3) [m] in the cloud frame, ``wrist_rot``
        (B, 3, 3), joints (B, J) [rad]."""
        R = np.asarray(wrist_rot, np.float64)
        parts = [np.asarray(wrist_pos, np.float64), R[:, :, 0], R[:, :, 1], np.asarray(grasp_q, np.float64)]
        if self.pregrasp:
            if pregrasp_q is None:
                raise ValueError("this codec encodes the pregrasp: pass pregrasp_q")
            parts.append(np.asarray(pregrasp_q, np.float64))
        return np.concatenate(parts, axis=1)

    def fit(self, raw: np.ndarray) -> GraspCodec:
        """Set ``mean`` / ``std`` from un-normalised vectors (B, D); returns self."""
        raw = np.asarray(raw, np.float64)
        self.mean, self.std = raw.mean(0), np.maximum(raw.std(0), 1e-3)
        return self

    def encode(self, raw: np.ndarray) -> np.ndarray:
        return (np.asarray(raw, np.float64) - self.mean) / self.std

    def decode(self, z: np.ndarray) -> dict:
        """Grasp arrays of normalised vectors (B, D): ``wrist_pos`` (B, 3), ``wrist_rot`` (B, 3, 3) (Gram-Schmidt of
        the 6-D part), ``grasp_q`` (B, J) and, with the pregrasp, ``pregrasp_q``."""
        v = np.asarray(z, np.float64) * self.std + self.mean
        a, b = v[:, 3:6], v[:, 6:9]
        x = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9)
        b = b - (x * b).sum(1, keepdims=True) * x
        y = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-9)
        R = np.stack([x, y, np.cross(x, y)], axis=2)
        J = len(self.joint_names)
        out = {"wrist_pos": v[:, :3], "wrist_rot": R, "grasp_q": v[:, 9:9 + J]}
        if self.pregrasp:
            out["pregrasp_q"] = v[:, 9 + J:9 + 2 * J]
        return out

    def to_dict(self) -> dict:
        return {"joint_names": self.joint_names, "pregrasp": self.pregrasp, "mean": self.mean.tolist(),
                "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> GraspCodec:
        return cls(d["joint_names"], pregrasp=d["pregrasp"], mean=d["mean"], std=d["std"])
