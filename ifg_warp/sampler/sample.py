"""Grasps from a trained sampler: :func:`sample_grasps` (checkpoint + what the camera saw -> GraspSet).

The input is a point cloud in the object frame [m], an :class:`~ifg_warp.sampler.observations.Observation`, or a
mesh (an ``ObjectMesh`` / ``trimesh.Trimesh``, observed with the checkpoint's observation settings). The cloud is
centred (:func:`~ifg_warp.sampler.observations.centre_cloud`), encoded with the checkpoint's BPS basis, ``n``
grasp vectors are sampled with its few-step sampler and decoded; the wrist positions move back to the object frame
by the cloud's centre. The pregrasp joints are the model's when it was trained with them, else the grasp opened as
the optimiser opens it (``OptimizeCfg.pregrasp_open`` along the hand's closing directions; without a mesh there is
no penetration check, so the full opening); the squeeze targets are the grasp closed by ``OptimizeCfg.squeeze``.
"""

from __future__ import annotations

import functools

import numpy as np


class SampleError(ValueError):
    """A sampling request that cannot run: a bad cloud, a bad count, an unknown source."""


def as_cloud(source, obs_cfg, seed: int, device) -> np.ndarray:
    """The (P, 3) object-frame cloud [m] of ``source``: a cloud, an Observation or a mesh (observed with
    ``obs_cfg``)."""
    from .observations import Observation, observe

    if isinstance(source, Observation):
        return np.asarray(source.points, np.float64)
    if hasattr(source, "trimesh") or hasattr(source, "faces"):  # ObjectMesh or trimesh.Trimesh
        if obs_cfg is None:
            raise SampleError("this checkpoint holds no observation settings: pass a point cloud or an Observation")
        return np.asarray(observe(source, obs_cfg, seed=seed, device=device).points, np.float64)
    try:
        p = np.asarray(source, np.float64)
    except (TypeError, ValueError) as e:
        raise SampleError(f"a cloud is a (P, 3) array of numbers, an Observation or a mesh; got "
                          f"{type(source).__name__}") from e
    if p.ndim != 2 or p.shape[1] != 3:
        raise SampleError(f"a cloud is a (P, 3) array in the object frame [m], got shape {p.shape}")
    if not np.isfinite(p).all():
        raise SampleError("the cloud holds NaN or inf points: drop them (p[np.isfinite(p).all(1)]) first")
    return p


def prompt_embedding(ck: dict, prompt) -> "np.ndarray | None":
    """(384,) float32 embedding of ``prompt`` for the checkpoint ``ck`` (None when its model takes no prompt): the
    training prompts' stored embeddings, else MiniLM's. Refuses a missing prompt for a prompted model and a prompt
    for one trained without."""
    table = ck["extra"].get("prompts") if isinstance(ck.get("extra"), dict) else None
    conditioned = ck["model"].prompt_proj is not None
    if not conditioned:
        if prompt is not None:
            raise SampleError(f"prompt {prompt!r}: this checkpoint was trained without prompts (TrainCfg.prompt "
                              "false); leave the prompt out")
        return None
    known = sorted(table or {})
    if prompt is None:
        raise SampleError(f"this checkpoint is conditioned on a prompt: pass one (trained on {known})")
    if not isinstance(prompt, str) or not prompt.strip():
        raise SampleError(f"prompt must be a non-empty string, got {prompt!r}")
    if table and prompt in table:
        return np.asarray(table[prompt], np.float32)
    from ..regions.segmenters.text_embedding import TextEmbeddingError, embed_texts

    try:
        return embed_texts([prompt])[0]
    except TextEmbeddingError as e:
        raise SampleError(f"prompt {prompt!r} is not one of the training prompts {known}, and {e}") from e


def sample_grasps(checkpoint, source, n: int = 64, *, device="cpu", seed: int = 0, hand=None, open_angle=None,
                  squeeze=None, prompt: str | None = None, timings: dict | None = None, cuda_graph: bool = False):
    """``n`` grasps (a :class:`~ifg_warp.hand.grasp_set.GraspSet` in the object frame) for the object that
    ``source`` shows (see the module docstring).

    Args:
        checkpoint: a checkpoint path (``final.pt`` of :func:`~ifg_warp.sampler.training.train`) or the dict
            :func:`~ifg_warp.sampler.checkpoint.load_checkpoint` returns.
        source: (P, 3) cloud in the object frame [m], an ``Observation``, or a mesh.
        n: grasps to sample (>= 1).
        device: torch device of the model (cpu, cuda); the BPS runs on the matching Warp device.
        seed: seed of the sampler's noise (and of the views of a mesh); the same seed gives the same grasps.
        hand: the hand model (default: the checkpoint's hand, built in).
        open_angle, squeeze: pregrasp opening and squeeze angles [rad] (default: ``OptimizeCfg``'s).
        prompt: the part to hold, for a checkpoint trained with ``TrainCfg.prompt`` (required there, refused
            elsewhere); a training prompt uses its stored embedding, another one MiniLM's (extra ``embed``).
        timings: a dict that receives the call's phases [s]: ``observation_s`` (the cloud, its BPS features and
            the prompt's embedding on the device), ``denoise_s`` (the condition and the sampler's steps),
            ``decode_s`` (the vectors back on the host, decoded into the GraspSet). The device is synchronised at
            the phases' ends only when it is given.
        cuda_graph: on a CUDA device, replay the sampler's steps as one CUDA graph, captured at the first call of a
            checkpoint and ``n`` (:class:`~ifg_warp.sampler.diffusion.SamplerGraph`; the same grasps, less launch
            overhead); ignored on the CPU.
    """
    import time

    import torch

    from ..hand import GraspSet, load_hand
    from .checkpoint import load_checkpoint
    from .diffusion import sample_vectors
    from .observations import centre_cloud
    from .training import warp_device

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise SampleError(f"n must be an integer >= 1, got {n!r}")
    ck = checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint)
    try:
        dev = torch.device(device)
    except RuntimeError as e:
        raise SampleError(f"device {device!r} is not a torch device ({e})") from e

    def lap(key, t0):
        if timings is not None:
            if dev.type == "cuda":
                torch.cuda.synchronize(dev)
            timings[key] = time.perf_counter() - t0
        return time.perf_counter()

    t0 = time.perf_counter()
    wdev = warp_device(dev)
    emb = prompt_embedding(ck, prompt)
    cloud = as_cloud(source, ck.get("observation_cfg"), seed, wdev)
    centred, centre = centre_cloud(cloud)
    feats = torch.as_tensor(ck["bps"].encode(centred, device=wdev).dist, device=dev)  # (1, N): one cloud
    cond = None if emb is None else torch.as_tensor(emb, device=dev)[None]
    t0 = lap("observation_s", t0)
    model = on_device(ck["model"], dev)
    gen = torch.Generator(device=dev).manual_seed(int(seed))
    z = sample_vectors(model, ck["diffusion_cfg"], feats, cond, generator=gen, n=int(n), cuda_graph=cuda_graph)
    t0 = lap("denoise_s", t0)
    z = z.cpu().double().numpy()
    codec = ck["codec"]
    g = codec.decode(z)
    h = load_hand(hand or ck["hand"])
    if list(h.joint_names) != list(codec.joint_names):
        raise SampleError(f"the hand {h.name!r} has the joints {list(h.joint_names)}, the checkpoint "
                         f"{list(codec.joint_names)}")
    default_open, default_squeeze = optimiser_angles()
    q = np.clip(g["grasp_q"], h.lower, h.upper)
    pre = (np.clip(g["pregrasp_q"], h.lower, h.upper) if codec.pregrasp
           else h.open_q(q, default_open if open_angle is None else open_angle))
    sq = h.squeeze_q(q, default_squeeze if squeeze is None else squeeze)
    out = GraspSet(hand=ck["hand"], joint_names=list(codec.joint_names), wrist_pos=g["wrist_pos"] + centre,
                   wrist_rot=g["wrist_rot"], grasp_q=q, pregrasp_q=pre, squeeze_q=sq,
                   meta={"sampler": {"step": int(ck["step"]), "seed": int(seed), "cloud_points": int(len(cloud)),
                                     "cloud_centre": centre.tolist(),
                                     "sampler": str(ck["diffusion_cfg"].sampler.value),
                                     "sample_steps": int(ck["diffusion_cfg"].sample_steps),
                                     "pregrasp": "model" if codec.pregrasp else "opened",
                                     "prompt": prompt}})
    lap("decode_s", t0)
    return out


def on_device(model, dev):
    """``model`` in eval mode on the torch device ``dev``, moved only when a parameter or a module is not so
    already (``Module.to`` and ``eval`` walk every module)."""
    import torch

    if dev.type == "cuda" and dev.index is None:
        dev = torch.device("cuda", torch.cuda.current_device())
    if any(p.device != dev for p in model.parameters()):
        model.to(dev)
    if any(m.training for m in model.modules()):
        model.eval()
    return model


@functools.cache
def optimiser_angles() -> tuple[float, float]:
    """The default pregrasp opening and squeeze angles [rad] (``OptimizeCfg.pregrasp_open``, ``.squeeze``)."""
    from ..synthesis import OptimizeCfg

    c = OptimizeCfg()
    return c.pregrasp_open, c.squeeze
