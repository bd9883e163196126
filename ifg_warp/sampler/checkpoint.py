"""Checkpoints of the learned sampler: one ``torch.save`` file that holds everything a sample needs.

A checkpoint carries the denoiser's weights (and their EMA), the denoiser, diffusion and observation configs, the
hand and its joint names, the grasp codec's normalisation statistics and the BPS basis with its digest, the training
step and, for resuming, the optimiser and scheduler states. It is written atomically (a temporary file, then
``os.replace``). :func:`load_checkpoint` refuses a file that is not a checkpoint, a corrupt one, or one made for
another hand or another BPS basis, with a :class:`CheckpointError` that says which.
"""

from __future__ import annotations

import os
from pathlib import Path

FORMAT = "ifg_warp.sampler.checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, not a checkpoint, or made for another hand or BPS."""


def save_checkpoint(path, *, model, codec, bps, hand: str, diffusion_cfg, ema=None, step: int = 0,
                    optimizer=None, lr_scheduler=None, observation_cfg=None, extra: dict | None = None) -> Path:
    """Write the checkpoint to ``path`` atomically; returns the path. ``observation_cfg``: the
    :class:`~ifg_warp.sampler.observations.ObservationCfg` of the training views (a mesh given to the sampler is
    observed with it)."""
    import torch

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "format": FORMAT, "step": int(step), "hand": str(hand), "joint_names": list(codec.joint_names),
        "model": model.state_dict(), "model_cfg": model.cfg.to_dict(),
        "grasp_dim": int(model.grasp_dim), "bps_points": int(model.bps_points),
        "ema": None if ema is None else ema.state_dict(), "codec": codec.to_dict(), "bps": bps.to_dict(),
        "diffusion_cfg": diffusion_cfg.to_dict(),
        "observation_cfg": None if observation_cfg is None else observation_cfg.to_dict(),
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "lr_scheduler": None if lr_scheduler is None else lr_scheduler.state_dict(), "extra": dict(extra or {}),
    }
    tmp = p.with_name(p.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, p)
    return p


def load_checkpoint(path, *, hand: str | None = None, bps_digest: str | None = None, map_location="cpu") -> dict:
    """The checkpoint at ``path`` as a dict with ``model`` (a :class:`~ifg_warp.sampler.model.GraspDenoiser` with
    the EMA weights when present), ``codec``, ``bps``, ``diffusion_cfg``, ``hand``, ``step`` and the raw ``state``.

    ``hand`` / ``bps_digest``: refuse a checkpoint made for another hand or another basis.
    """
    import torch

    from .bps import Bps, BpsError
    from .diffusion import DiffusionCfg
    from .model import DenoiserCfg, GraspCodec, GraspDenoiser

    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"checkpoint {str(p)!r} does not exist")
    try:
        state = torch.load(p, map_location=map_location, weights_only=False)
    except Exception as e:
        raise CheckpointError(f"cannot read checkpoint {str(p)!r} ({type(e).__name__}: {e}): the file is corrupt or "
                              "not a torch file") from e
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{str(p)!r} is not an ifg_warp sampler checkpoint (format "
                              f"{state.get('format') if isinstance(state, dict) else type(state).__name__!r}, "
                              f"expected {FORMAT!r})")
    if hand is not None and state["hand"] != hand:
        raise CheckpointError(f"checkpoint {str(p)!r} was trained for the hand {state['hand']!r}, not {hand!r}")
    try:
        bps = Bps.from_dict(state["bps"])
    except BpsError as e:
        raise CheckpointError(f"checkpoint {str(p)!r}: {e}") from e
    if bps_digest is not None and bps.digest() != bps_digest:
        raise CheckpointError(f"checkpoint {str(p)!r} was trained on the BPS basis {bps.digest()}, not {bps_digest}: "
                              "its features would mean something else")
    codec = GraspCodec.from_dict(state["codec"])
    if list(codec.joint_names) != list(state["joint_names"]):
        raise CheckpointError(f"checkpoint {str(p)!r}: its codec's joint names differ from its hand's")
    model = GraspDenoiser(state["grasp_dim"], state["bps_points"], DenoiserCfg.from_dict(state["model_cfg"]))
    weights = state["model"]
    if state.get("ema") is not None:  # torch.optim.swa_utils.AveragedModel: the averaged module under "module."
        weights = {k[len("module."):]: v for k, v in state["ema"].items() if k.startswith("module.")}
    try:
        model.load_state_dict(weights)
    except RuntimeError as e:
        raise CheckpointError(f"checkpoint {str(p)!r}: its weights do not fit its own model config ({e})") from e
    if model.bps_points != bps.n_points or codec.dim != model.grasp_dim:
        raise CheckpointError(f"checkpoint {str(p)!r}: the model takes {model.bps_points} BPS features and "
                              f"{model.grasp_dim}-D grasps, its basis has {bps.n_points} points and its codec "
                              f"{codec.dim} dimensions")
    model.eval()
    from .observations import ObservationCfg

    obs = state.get("observation_cfg")
    return {"model": model, "codec": codec, "bps": bps, "diffusion_cfg": DiffusionCfg.from_dict(state["diffusion_cfg"]),
            "observation_cfg": None if obs is None else ObservationCfg.from_dict(obs),
            "hand": state["hand"], "step": int(state["step"]), "extra": dict(state.get("extra") or {}), "state": state}
