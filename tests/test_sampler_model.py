"""The diffusion model's parts: the grasp codec round trip, a tiny denoiser that overfits two grasps and samples them
back with a 10-step sampler, the checkpoint round trip and the refusal of corrupt or mismatched checkpoints. (Tiny
random models, CPU.)"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")

from ifg_warp.sampler import Bps, BpsCfg  # noqa: E402
from ifg_warp.sampler.checkpoint import CheckpointError, load_checkpoint, save_checkpoint  # noqa: E402
from ifg_warp.sampler.diffusion import DiffusionCfg, diffusion_loss, sample_vectors, train_scheduler  # noqa: E402
from ifg_warp.sampler.model import DenoiserCfg, GraspCodec, GraspDenoiser  # noqa: E402

J = 16
NAMES = [f"j{i}" for i in range(J)]


def random_grasps(rng, k):
    q, _ = np.linalg.qr(rng.normal(size=(k, 3, 3)))
    R = q * np.sign(np.linalg.det(q))[:, None, None]
    return rng.normal(scale=0.05, size=(k, 3)), R, rng.uniform(-0.3, 1.2, size=(k, J))


def rot_deg(A, B):
    c = (np.trace(np.einsum("bij,bkj->bik", A, B), axis1=1, axis2=2) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def test_codec_round_trip_and_statistics():
    rng = np.random.default_rng(0)
    pos, R, q = random_grasps(rng, 20)
    pre = q - 0.2
    codec = GraspCodec(NAMES, pregrasp=True)
    raw = codec.raw(pos, R, q, pre)
    assert raw.shape == (20, 9 + 2 * J) and codec.dim == 9 + 2 * J
    codec.fit(raw)
    z = codec.encode(raw)
    np.testing.assert_allclose(z.mean(0), 0, atol=1e-9)
    out = codec.decode(z)
    np.testing.assert_allclose(out["wrist_pos"], pos, atol=1e-12)
    np.testing.assert_allclose(out["wrist_rot"], R, atol=1e-9)
    np.testing.assert_allclose(out["grasp_q"], q, atol=1e-12)
    np.testing.assert_allclose(out["pregrasp_q"], pre, atol=1e-12)
    back = GraspCodec.from_dict(codec.to_dict())
    np.testing.assert_array_equal(back.std, codec.std)
    # a perturbed 6-D part still decodes to a rotation
    z2 = z + rng.normal(scale=0.3, size=z.shape)
    Rn = codec.decode(z2)["wrist_rot"]
    np.testing.assert_allclose(np.einsum("bji,bjk->bik", Rn, Rn), np.broadcast_to(np.eye(3), Rn.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(Rn), 1, atol=1e-9)
    with pytest.raises(ValueError, match="pregrasp_q"):
        codec.raw(pos, R, q)


def test_denoiser_shapes_and_prompt_conditioning():
    m = GraspDenoiser(25, 32, DenoiserCfg(d_model=16, heads=2, layers=1, query_tokens=2, cond_tokens=2, prompt_dim=8))
    x, t, b, p = torch.randn(3, 25), torch.tensor([0, 5, 999]), torch.rand(3, 32), torch.randn(3, 8)
    assert m(x, t, b, p).shape == (3, 25)
    with pytest.raises(ValueError, match="prompt"):
        m(x, t, b)
    with pytest.raises(ValueError, match="heads"):
        DenoiserCfg(d_model=10, heads=3)
    with pytest.raises(ValueError, match="sample_steps"):
        DiffusionCfg(train_timesteps=500, sample_steps=600)
    with pytest.raises(ValueError, match="ends in noise"):
        DiffusionCfg(train_timesteps=100)


@pytest.fixture(scope="module")
def overfit():
    """A tiny denoiser trained on two grasps, each with its own BPS vector."""
    torch.manual_seed(0)
    torch.set_num_threads(1)
    rng = np.random.default_rng(1)
    pos, R, q = random_grasps(rng, 2)
    codec = GraspCodec(NAMES)
    raw = codec.raw(pos, R, q)
    codec.fit(np.concatenate([raw, raw + rng.normal(scale=0.05, size=raw.shape)]))
    x0 = torch.tensor(codec.encode(raw), dtype=torch.float32)
    bps = Bps(BpsCfg(n_points=32, seed=0))
    feats = torch.tensor(bps.encode([rng.normal(scale=0.05, size=(40, 3)) for _ in range(2)], device="cpu").dist)
    model = GraspDenoiser(codec.dim, 32, DenoiserCfg(d_model=32, heads=2, layers=1, query_tokens=2, cond_tokens=2))
    cfg = DiffusionCfg(sample_steps=10)
    sched, opt = train_scheduler(cfg), torch.optim.AdamW(model.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(4000):
        idx = torch.randint(0, 2, (32,), generator=g)
        loss = diffusion_loss(model, sched, x0[idx], feats[idx], generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    return dict(model=model, codec=codec, bps=bps, feats=feats, cfg=cfg, pos=pos, R=R, q=q, losses=losses)


@pytest.mark.parametrize("sampler", ["ddim", "dpm"])
def test_tiny_model_overfits_and_samples_its_training_grasps(overfit, sampler):
    o = overfit
    assert np.mean(o["losses"][-100:]) < 0.25 * np.mean(o["losses"][:20])
    cfg = DiffusionCfg(sample_steps=10, sampler=sampler)
    cond = o["feats"].repeat_interleave(8, 0)
    z = sample_vectors(o["model"], cfg, cond, generator=torch.Generator().manual_seed(2)).numpy()
    g = o["codec"].decode(z)
    k = np.repeat([0, 1], 8)
    dpos = np.linalg.norm(g["wrist_pos"] - o["pos"][k], axis=1)
    drot = rot_deg(g["wrist_rot"], o["R"][k])
    dq = np.degrees(np.abs(g["grasp_q"] - o["q"][k]).max(1))
    # the two training grasps lie ~7 cm and ~100 deg apart: samples land on the grasp of their own condition
    assert np.median(dpos) < 0.01 and np.median(drot) < 8 and np.median(dq) < 10, (dpos, drot, dq)


def test_checkpoint_round_trip_and_refusals(overfit, tmp_path):
    o = overfit
    p = save_checkpoint(tmp_path / "ck.pt", model=o["model"], codec=o["codec"], bps=o["bps"], hand="leap_hand_right",
                        diffusion_cfg=o["cfg"], step=800)
    assert not list(tmp_path.glob("*.tmp"))
    ck = load_checkpoint(p, hand="leap_hand_right", bps_digest=o["bps"].digest())
    assert ck["step"] == 800 and ck["hand"] == "leap_hand_right" and ck["diffusion_cfg"] == o["cfg"]
    x, t = torch.randn(4, o["codec"].dim), torch.tensor([1, 2, 3, 4])
    with torch.no_grad():
        torch.testing.assert_close(ck["model"](x, t, o["feats"][[0, 1, 0, 1]]), o["model"](x, t, o["feats"][[0, 1, 0, 1]]))
    np.testing.assert_array_equal(ck["bps"].basis, o["bps"].basis)
    with pytest.raises(CheckpointError, match="hand"):
        load_checkpoint(p, hand="allegro")
    with pytest.raises(CheckpointError, match="BPS basis"):
        load_checkpoint(p, bps_digest=Bps(BpsCfg(n_points=32, seed=9)).digest())
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not an ifg_warp sampler checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    state = torch.load(p, weights_only=False)
    state["bps"]["basis"][0, 0] += 0.01
    torch.save(state, tmp_path / "bad_bps.pt")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "bad_bps.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_ema_warmup_forgets_the_initial_weights():
    """TrainCfg.ema_warmup: the n-th update's decay is min(decay, (1 + n) / (10 + n)); against a float64 recurrence,
    and the initial weights' share after 1,500 updates at 0.999 is ~1e-4 with it, 22 % without."""
    torch = pytest.importorskip("torch")
    from torch.optim.swa_utils import AveragedModel

    from ifg_warp.sampler.training import ema_update

    for warmup in (True, False):
        w = torch.nn.Parameter(torch.zeros(3))
        m = torch.nn.Module()
        m.w = w
        ema = AveragedModel(m, multi_avg_fn=ema_update(0.999, warmup))
        ref, share = 0.0, 1.0
        for n in range(1500):
            with torch.no_grad():
                w.fill_(float(n + 1))
            ema.update_parameters(m)
            if n == 0:
                ref = 1.0  # the first update copies the weights
                continue
            d = min(0.999, (1 + n) / (10 + n)) if warmup else 0.999
            ref = d * ref + (1 - d) * (n + 1)
            share *= d
        assert float(ema.module.w[0]) == pytest.approx(ref, rel=1e-5)
        assert (share < 1e-3) if warmup else (0.2 < share < 0.25), share
