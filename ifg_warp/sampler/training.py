"""Training the learned sampler on a dataset folder: :class:`TrainCfg` -> :func:`train` -> :class:`TrainResult`.

The data (:mod:`ifg_warp.sampler.data`): every kept grasp of the dataset with the depth views of its unit's object;
a sample is (grasp, one of its unit's views at random), the wrist position in that view's centred frame. The codec's
statistics are those of every (grasp, view) pair.

A step draws the global batch (grasp indices, views, diffusion timesteps and noise) from one CPU generator seeded
by ``seed``, so a run is a function of its config; AdamW with a linear warmup then a cosine decay of the learning
rate, gradient clipping, an exponential moving average of the weights (``torch.optim.swa_utils.AveragedModel``;
the EMA weights are what a checkpoint samples with), bf16 autocast on CUDA.

Files in ``out``: ``config.yaml`` (the TrainCfg), ``data-<key>.npz`` (the prepared data), ``last.pt`` (every
``checkpoint_every`` steps and at the end, with the optimiser, scheduler, step and RNG states) and ``final.pt``
(the finished run, without optimiser states), all written atomically. A rerun resumes from ``last.pt``: the
resumed run ends with the weights an uninterrupted run ends with. ``IFG_WARP_TRAIN_KILL_AT=K`` is a crash-test
hook that SIGKILLs the process right after step K (tests/test_sampler_train.py; leave it unset).
"""

from __future__ import annotations

import math
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config_io import Checks, ConfigIO
from .bps import Bps, BpsCfg
from .data import TrainError, TrainingData, prepare_data
from .config import DenoiserCfg, DiffusionCfg
from .observations import ObservationCfg

#: TrainCfg fields that may change when a run resumes from ``last.pt`` (with another ``steps`` the cosine
#: schedule follows the new total from the step reached)
RESUME_FREE = ("dataset", "out", "steps", "checkpoint_every", "device")
#: tasks a ``min_label`` entry may name (the dataset's simulated tasks)
TASKS = ("lift", "pick_shake")


@dataclass
class TrainCfg(ConfigIO):
    """Training the BPS-conditioned diffusion sampler.

    Attributes:
        dataset: the dataset folder (``ifg-warp dataset``'s ``out``: ``manifest.json`` and ``shards/``).
        out: the training folder (checkpoints, the prepared data, ``config.yaml``).
        min_label: grasps of simulated shards are kept when their smooth label reaches the threshold of every task
            named here, task -> threshold [0-1] (default Lift >= 0.5).
        valid_only: grasps of unsimulated shards (``evaluate: false``) are kept when the optimiser found them valid
            (False: all of them).
        views_per_unit: rendered observations of each unit's object (seeded by the unit id and the view number).
        observation: the depth views (:class:`ObservationCfg`).
        bps: the basis point set (:class:`BpsCfg`).
        model: the denoiser's shape (:class:`DenoiserCfg`).
        diffusion: the noise schedule and the sampler (:class:`DiffusionCfg`).
        batch_size: grasps per step (the global batch, over every process of a data-parallel run).
        steps: optimiser steps.
        lr: peak learning rate of AdamW.
        weight_decay: AdamW's decoupled weight decay.
        warmup_steps: steps of the linear warmup from 0 to ``lr``, then a cosine decay to 0 at ``steps``.
        ema_decay: decay of the exponential moving average of the weights per step, in [0, 1).
        ema_warmup: the decay of the n-th update is ``min(ema_decay, (1 + n) / (10 + n))`` (as diffusers'
            ``EMAModel``): a short run's average forgets the random initial weights (at 0.999 without it, 22 % of
            them are left after 1,500 steps).
        grad_clip: the gradients' global norm is clipped to this (0: no clipping).
        checkpoint_every: ``last.pt`` is written every this many steps (and at the end).
        seed: seed of the weights' initialisation and of every batch draw.
        device: torch device (cpu, cuda, cuda:1); the observations and BPS run on the matching Warp device.
        mixed_precision: bf16 autocast of the forward pass on CUDA (ignored on the CPU).
        pregrasp: the grasp vector carries the pregrasp joints too (else the sampler derives them).
        yaw_augmentation: every view sees the object turned about +z by its own seeded yaw, its grasps turned with
            it (:func:`~ifg_warp.sampler.data.view_yaw`): the model then takes clouds of the object at any yaw in a
            gravity-aligned frame (+z up), as a camera over a table sees it; off, clouds in the object frame only.
        prompt: condition the model on each unit's prompt, embedded by the shipped MiniLM (extra ``embed``;
            ``model.prompt_dim`` becomes its width, 384), so one model serves several parts of one object;
            sampling then takes a prompt.
    """

    dataset: str = ""
    out: str = "outputs/sampler"
    min_label: dict = field(default_factory=lambda: {"lift": 0.5})
    valid_only: bool = True
    views_per_unit: int = 8
    observation: ObservationCfg = field(default_factory=ObservationCfg)
    bps: BpsCfg = field(default_factory=BpsCfg)
    model: DenoiserCfg = field(default_factory=DenoiserCfg)
    diffusion: DiffusionCfg = field(default_factory=DiffusionCfg)
    batch_size: int = 256
    steps: int = 20000
    lr: float = 2e-4
    weight_decay: float = 0.01
    warmup_steps: int = 500
    ema_decay: float = 0.999
    ema_warmup: bool = True
    grad_clip: float = 1.0
    checkpoint_every: int = 1000
    seed: int = 0
    device: str = "cpu"
    mixed_precision: bool = True
    pregrasp: bool = False
    yaw_augmentation: bool = False
    prompt: bool = False

    def __post_init__(self) -> None:
        c = Checks(self)
        c.text("out")
        for name, cls in (("observation", ObservationCfg), ("bps", BpsCfg), ("model", DenoiserCfg),
                          ("diffusion", DiffusionCfg)):
            c.nested(name, cls)
        if not isinstance(self.min_label, dict) or any(t not in TASKS for t in self.min_label) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1
                for v in self.min_label.values()):
            c.fail("min_label", self.min_label, f"a mapping of tasks of {TASKS} to thresholds in [0, 1]")
        self.min_label = {str(k): float(v) for k, v in self.min_label.items()}
        c.flag("valid_only", "mixed_precision", "pregrasp", "yaw_augmentation", "prompt", "ema_warmup")
        from ..regions.segmenters.text_embedding import TEXT_EMBEDDING_DIM

        if self.prompt and self.model.prompt_dim == 0:
            self.model = self.model.override(prompt_dim=TEXT_EMBEDDING_DIM)
        if self.model.prompt_dim not in ((TEXT_EMBEDDING_DIM,) if self.prompt else (0,)):
            c.fail("model", {"prompt_dim": self.model.prompt_dim},
                   f"prompt_dim {TEXT_EMBEDDING_DIM} (the MiniLM embedding) with prompt: true, 0 without")
        c.integer("views_per_unit", "batch_size", "steps", "checkpoint_every", lo=1)
        c.integer("warmup_steps", "seed", lo=0)
        c.positive("lr")
        c.nonnegative("weight_decay", "grad_clip")
        c.number("ema_decay", lo=0, hi=1, hi_open=True)
        c.text("device")


@dataclass
class TrainResult:
    """What a training run left: ``final`` / ``last`` checkpoint paths, ``step`` reached, ``losses`` (steps,) the
    loss of every step since the start (resumed runs included), ``resumed_from`` (the step of ``last.pt`` it
    continued from, 0 for a fresh run) and the data's size (``n_grasps``, ``n_units``, ``n_views``)."""

    final: Path
    last: Path
    step: int
    losses: np.ndarray
    resumed_from: int
    n_grasps: int
    n_units: int
    n_views: int

    def summary(self) -> dict:
        tail = self.losses[-min(len(self.losses), 100):]
        return {"final": str(self.final), "last": str(self.last), "step": self.step,
                "resumed_from": self.resumed_from, "n_grasps": self.n_grasps, "n_units": self.n_units,
                "n_views": self.n_views, "loss_first": float(self.losses[0]) if len(self.losses) else None,
                "loss_last100": float(np.mean(tail)) if len(tail) else None}


def warp_device(torch_device) -> str:
    """The Warp device of a torch device (``cuda`` -> ``cuda:0``)."""
    import torch

    d = torch.device(torch_device)
    return "cpu" if d.type == "cpu" else f"cuda:{d.index or 0}"


def lr_factor(step: int, warmup: int, total: int) -> float:
    """The learning rate's factor at ``step``: linear warmup over ``warmup`` steps, then cosine to 0 at ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total - warmup))))


def prompt_table(prompts) -> dict:
    """{prompt: (384,) float32 MiniLM embedding} of the distinct ``prompts``."""
    from ..regions.segmenters.text_embedding import TextEmbeddingError, embed_texts

    names = sorted(set(prompts))
    try:
        return dict(zip(names, embed_texts(names)))
    except TextEmbeddingError as e:
        raise TrainError(f"TrainCfg.prompt: {e}") from e


def ema_update(decay: float, warmup: bool):
    """The ``multi_avg_fn`` of the EMA (``AveragedModel``): ``ema = d ema + (1 - d) w`` over every parameter, ``d``
    the decay of update ``n`` (``num_averaged``; see ``TrainCfg.ema_warmup``)."""
    import torch

    @torch.no_grad()
    def update(ema_params, params, num_averaged):
        n = float(num_averaged.item() if torch.is_tensor(num_averaged) else num_averaged)
        d = min(decay, (1.0 + n) / (10.0 + n)) if warmup else decay
        for e, w in zip(ema_params, params, strict=True):
            e.lerp_(w, 1.0 - d) if e.is_floating_point() else e.copy_(w)

    return update


def identity(cfg: TrainCfg) -> dict:
    """The settings a resumed run must share with ``last.pt``."""
    return {k: v for k, v in cfg.to_dict().items() if k not in RESUME_FREE}


class Trainer:
    """The state of a run: data as tensors, model, EMA, optimiser, scheduler, generator; :meth:`step` runs one.

    ``rank`` / ``world``: this process's place in a data-parallel run (each takes its slice of the global batch).
    """

    def __init__(self, cfg: TrainCfg, data: TrainingData, *, rank: int = 0, world: int = 1):
        import torch
        from torch.optim.swa_utils import AveragedModel

        from .bps import Bps
        from .diffusion import train_scheduler
        from .model import GraspCodec, GraspDenoiser

        self.cfg, self.data, self.rank, self.world = cfg, data, rank, world
        self.dev = dev = torch.device(cfg.device)
        if cfg.batch_size % world:
            raise TrainError(f"TrainCfg.batch_size {cfg.batch_size} does not split over {world} processes")
        self.bps = Bps(cfg.bps)
        self.codec = GraspCodec(data.joint_names, pregrasp=cfg.pregrasp).fit(data.view_vectors())
        f32 = torch.float32
        self.raw = torch.as_tensor(data.raw, dtype=f32, device=dev)
        self.unit = torch.as_tensor(data.unit, device=dev)
        self.centres = torch.as_tensor(data.centres, dtype=f32, device=dev)
        self.feats = torch.as_tensor(data.feats, dtype=f32, device=dev)
        self.n_views = torch.as_tensor(data.n_views, device=dev)
        self.yaw_cos = torch.as_tensor(np.cos(data.yaws), dtype=f32, device=dev)
        self.yaw_sin = torch.as_tensor(np.sin(data.yaws), dtype=f32, device=dev)
        self.prompt_table = prompt_table(data.prompts) if cfg.prompt else None
        self.prompt_emb = (torch.as_tensor(np.stack([self.prompt_table[p] for p in data.prompts]), device=dev)
                           if cfg.prompt else None)
        self.mean = torch.as_tensor(self.codec.mean, dtype=f32, device=dev)
        self.std = torch.as_tensor(self.codec.std, dtype=f32, device=dev)
        torch.manual_seed(cfg.seed)
        self.model = GraspDenoiser(self.codec.dim, self.bps.n_points, cfg.model).to(dev)
        self.ema = AveragedModel(self.model, multi_avg_fn=ema_update(cfg.ema_decay, cfg.ema_warmup))
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps))
        self.noise_sched = train_scheduler(cfg.diffusion)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.step_count = 0
        self.losses: list[float] = []
        self.ddp = None

    def draw(self):
        """The global batch of the next step: grasp indices (B,), view of each (B,), timesteps (B,), noise (B, D),
        all drawn on the CPU from the run's generator."""
        import torch

        B, g = self.cfg.batch_size, self.gen
        idx = torch.randint(0, len(self.data), (B,), generator=g)
        r = torch.rand(B, generator=g, dtype=torch.float64)
        t = torch.randint(0, self.noise_sched.config.num_train_timesteps, (B,), generator=g)
        noise = torch.randn((B, self.codec.dim), generator=g)
        return idx, r, t, noise

    def batch(self, idx, r):
        """Normalised grasp vectors (b, D) in their views' centred frames, the views' BPS features (b, N) and the
        units' prompt embeddings (b, 384; None without ``cfg.prompt``)."""
        import torch

        idx = idx.to(self.dev)
        u = self.unit[idx]
        nv = self.n_views[u]
        v = torch.minimum((r.to(self.dev) * nv).long(), nv - 1)
        x = self.raw[idx].clone()
        c, s = self.yaw_cos[u, v][:, None], self.yaw_sin[u, v][:, None]
        for k in (0, 3, 6):  # the view's yaw turns the position and the rotation's two columns (data.turn_raw)
            a, b = x[:, k:k + 1].clone(), x[:, k + 1:k + 2].clone()
            x[:, k:k + 1], x[:, k + 1:k + 2] = c * a - s * b, s * a + c * b
        x[:, :3] -= self.centres[u, v]
        prompt = None if self.prompt_emb is None else self.prompt_emb[u]
        return (x - self.mean) / self.std, self.feats[u, v], prompt

    def step(self) -> float:
        """One optimiser step on this process's slice of the global batch; returns the global batch's loss."""
        import torch

        from .diffusion import noise_loss

        idx, r, t, noise = self.draw()
        b = self.cfg.batch_size // self.world
        sl = slice(self.rank * b, (self.rank + 1) * b)
        x0, feats, prompt = self.batch(idx[sl], r[sl])
        model = self.ddp or self.model
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=self.dev.type == "cuda" and self.cfg.mixed_precision):
            loss = noise_loss(model, self.noise_sched, x0, feats, t[sl].to(self.dev), noise[sl].to(self.dev), prompt)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        self.opt.step()
        self.sched.step()
        self.ema.update_parameters(self.model)
        value = loss.detach().float()
        if self.world > 1:
            torch.distributed.all_reduce(value)
            value /= self.world
        self.step_count += 1
        self.losses.append(float(value))
        return self.losses[-1]

    def save(self, path: Path, *, final: bool = False) -> Path:
        """``last.pt`` (with every state a resume needs) or, with ``final``, ``final.pt`` (weights only)."""
        import torch

        from .checkpoint import save_checkpoint

        extra = {"train_cfg": self.cfg.to_dict(), "data_key": self.data.key, "losses": list(self.losses)}
        if self.prompt_table is not None:  # the training prompts' embeddings: sampling them needs no MiniLM
            extra["prompts"] = {p: e.tolist() for p, e in self.prompt_table.items()}
        if not final:
            extra["rng"] = {"generator": self.gen.get_state(), "torch": torch.get_rng_state(),
                            "cuda": torch.cuda.get_rng_state_all() if self.dev.type == "cuda" else None}
        return save_checkpoint(path, model=self.model, codec=self.codec, bps=self.bps, hand=self.data.hand,
                               diffusion_cfg=self.cfg.diffusion, ema=self.ema, step=self.step_count,
                               optimizer=None if final else self.opt, lr_scheduler=None if final else self.sched,
                               observation_cfg=self.cfg.observation, extra=extra)

    def resume(self, path: Path) -> int:
        """Load the run's state from ``last.pt``; the step it continues from. A :class:`TrainError` when it was made
        with other settings or other data."""
        import torch

        from .checkpoint import load_checkpoint

        ck = load_checkpoint(path, hand=self.data.hand, bps_digest=self.bps.digest())
        st = ck["state"]
        ex = st.get("extra") or {}
        if "train_cfg" not in ex or "rng" not in ex:
            raise TrainError(f"{str(path)!r} is not a training state (no optimiser and RNG states): choose another out")
        theirs = identity(TrainCfg.from_dict(ex["train_cfg"]))
        diff = sorted(k for k, v in identity(self.cfg).items() if theirs.get(k) != v)
        if diff:
            raise TrainError(f"{str(path)!r} was trained with other settings ({', '.join(diff)} differ): choose "
                             "another out, or the settings of that run")
        if ex.get("data_key") != self.data.key:
            raise TrainError(f"{str(path)!r} was trained on other data (data key {ex.get('data_key')} != "
                             f"{self.data.key}: the dataset changed): choose another out")
        self.model.load_state_dict(st["model"])
        self.ema.load_state_dict(st["ema"])
        self.opt.load_state_dict(st["optimizer"])
        self.sched.load_state_dict(st["lr_scheduler"])
        self.gen.set_state(ex["rng"]["generator"])
        torch.set_rng_state(ex["rng"]["torch"])
        if self.dev.type == "cuda" and ex["rng"].get("cuda") is not None:
            torch.cuda.set_rng_state_all(ex["rng"]["cuda"])
        self.step_count = int(st["step"])
        self.losses = [float(x) for x in ex.get("losses", [])]
        return self.step_count


def kill_point() -> int | None:
    """The step after which the crash-test hook SIGKILLs the process (``IFG_WARP_TRAIN_KILL_AT``), None unset."""
    v = os.environ.get("IFG_WARP_TRAIN_KILL_AT", "")
    return int(v) if v.strip() else None


def train(cfg: TrainCfg, progress: bool = True) -> TrainResult:
    """Train (or resume training) the sampler of ``cfg`` (see the module docstring); returns the
    :class:`TrainResult`.

    Data-parallel (``torchrun --nproc_per_node=K``, ``torch.distributed`` initialised before the call, gloo on the
    CPU or NCCL): every process draws the same global batch and takes its slice of ``batch_size / K`` samples,
    ``DistributedDataParallel`` averages the gradients, so K processes follow the steps of one; rank 0 prepares the
    data and writes the files.
    """
    import torch
    import torch.distributed as dist
    from tqdm.auto import tqdm

    ddp = dist.is_available() and dist.is_initialized()
    rank, world = (dist.get_rank(), dist.get_world_size()) if ddp else (0, 1)
    if ddp and cfg.device == "cuda":  # one card per process
        cfg = cfg.override(device=f"cuda:{int(os.environ.get('LOCAL_RANK', rank))}")

    if not cfg.dataset:
        raise TrainError("TrainCfg.dataset: give the dataset folder to train on")
    out = Path(cfg.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise TrainError(f"TrainCfg.out {str(out)!r} cannot be created: {e.strerror or e}") from e
    try:
        torch.device(cfg.device)
    except RuntimeError as e:
        raise TrainError(f"TrainCfg.device {cfg.device!r} is not a torch device ({e})") from e
    if torch.device(cfg.device).type == "cuda" and not torch.cuda.is_available():
        raise TrainError(f"TrainCfg.device {cfg.device!r}: this torch sees no CUDA device")
    if rank == 0:
        data = prepare_data(cfg, Bps(cfg.bps), warp_device=warp_device(cfg.device), progress=progress)
    if world > 1:
        dist.barrier()  # the other ranks read what rank 0 prepared from the cache
        if rank:
            data = prepare_data(cfg, Bps(cfg.bps), warp_device=warp_device(cfg.device))
    tr = Trainer(cfg, data, rank=rank, world=world)
    last, final = out / "last.pt", out / "final.pt"
    start = tr.resume(last) if last.is_file() else 0
    if rank == 0:
        tmp = out / "config.yaml.tmp"
        cfg.to_yaml(tmp)
        os.replace(tmp, out / "config.yaml")
    if world > 1:
        tr.ddp = torch.nn.parallel.DistributedDataParallel(tr.model)
        dist.barrier()  # every rank resumed before rank 0 writes
    kill = kill_point()
    bar = tqdm(total=cfg.steps, initial=min(start, cfg.steps), desc="ifg-warp train", unit="step",
               disable=not progress or rank != 0, dynamic_ncols=True)
    with bar:
        while tr.step_count < cfg.steps:
            loss = tr.step()
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
            if kill is not None and tr.step_count == kill:
                os.kill(os.getpid(), signal.SIGKILL)
            if rank == 0 and (tr.step_count % cfg.checkpoint_every == 0 or tr.step_count == cfg.steps):
                tr.save(last)
    if rank == 0 and (not final.is_file() or start < cfg.steps):
        if not last.is_file():
            tr.save(last)
        tr.save(final, final=True)
    if world > 1:
        dist.barrier()  # every rank returns once rank 0 has written final.pt
    return TrainResult(final=final, last=last, step=tr.step_count, losses=np.asarray(tr.losses), resumed_from=start,
                       n_grasps=len(data), n_units=len(data.unit_ids), n_views=int(data.n_views.sum()))
