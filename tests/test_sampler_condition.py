"""Sampling with the condition computed once per call (the BPS tokens' and every block's cross-attention keys and
values, the timesteps' embeddings) gives the grasps of the plain path that runs the whole forward at every step, for
the same seed: the denoiser's parts against its forward, ``sample_vectors`` against ``plain=True`` (DDIM and
DPM-Solver++, with and without a prompt) and ``sample_grasps`` against the plain path decoded by hand. (Tiny random
models with a random head, so the output depends on the condition; CPU.)"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")

from ifg_warp.sampler import Bps, BpsCfg, centre_cloud, sample_grasps  # noqa: E402
from ifg_warp.sampler.config import DenoiserCfg, DiffusionCfg  # noqa: E402
from ifg_warp.sampler.diffusion import sample_vectors  # noqa: E402
from ifg_warp.sampler.model import GraspCodec, GraspDenoiser  # noqa: E402

N_BPS = 48


def random_model(prompt_dim=0, seed=0):
    torch.manual_seed(seed)
    m = GraspDenoiser(25, N_BPS, DenoiserCfg(d_model=32, heads=4, layers=2, query_tokens=2, cond_tokens=3,
                                             prompt_dim=prompt_dim)).eval()
    with torch.no_grad():
        m.head.weight.normal_(0, 0.05)
        m.head.bias.normal_(0, 0.05)
    return m


@pytest.mark.parametrize("prompt_dim", [0, 8])
def test_denoise_from_the_precomputed_condition_equals_the_forward(prompt_dim):
    m = random_model(prompt_dim)
    B = 6
    x, t = torch.randn(B, 25), torch.tensor([999, 900, 500, 100, 1, 0])
    bps = torch.rand(B, N_BPS) * 0.3
    p = torch.randn(B, prompt_dim) if prompt_dim else None
    with torch.inference_mode():
        ref = m(x, t, bps, p)
        out = m.denoise(x, m.time_embedding(t), m.condition(bps, p))
        torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)  # float32 rounding of other torch builds' kernels
        # one condition row for B grasps, one timestep for all: the forward on repeated rows
        one = None if p is None else p[:1]
        ref1 = m(x, t[:1].expand(B), bps[:1].expand(B, -1), None if one is None else one.expand(B, -1))
        out1 = m.denoise(x, m.time_embedding(t[:1]), m.condition(bps[:1], one, batch=B))
        torch.testing.assert_close(out1, ref1, rtol=1e-5, atol=1e-5)
        assert not torch.allclose(out1, out[0:1].expand(B, -1))  # the output depends on x
        with pytest.raises(ValueError, match="cannot serve"):
            m.condition(bps[:2], None if p is None else p[:2], batch=B)


@pytest.mark.parametrize("sampler", ["ddim", "dpm"])
@pytest.mark.parametrize("prompt_dim", [0, 8])
def test_sample_vectors_equal_the_plain_path(sampler, prompt_dim):
    m = random_model(prompt_dim, seed=1)
    cfg = DiffusionCfg(sampler=sampler, sample_steps=10)
    bps = torch.rand(1, N_BPS) * 0.3
    p = torch.randn(1, prompt_dim) if prompt_dim else None

    def run(**kw):
        return sample_vectors(m, cfg, bps, p, generator=torch.Generator().manual_seed(7), n=16, **kw)

    fast, plain = run(), run(plain=True)
    assert fast.shape == (16, 25) and float(fast.std()) > 0.1
    torch.testing.assert_close(fast, plain, rtol=1e-4, atol=1e-4)  # 10 steps of float32 rounding
    torch.testing.assert_close(run(), fast, rtol=0, atol=0)  # the same seed, the same vectors
    # one condition per row
    rows = torch.rand(5, N_BPS) * 0.3
    pr = None if p is None else torch.randn(5, prompt_dim)
    a = sample_vectors(m, cfg, rows, pr, generator=torch.Generator().manual_seed(3))
    b = sample_vectors(m, cfg, rows, pr, generator=torch.Generator().manual_seed(3), plain=True)
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="one condition"):
        sample_vectors(m, cfg, rows, pr, n=4)


def test_sample_grasps_equal_the_plain_path_decoded():
    import warp as wp

    from ifg_warp.hand import load_hand
    from ifg_warp.sampler.training import warp_device

    # the CPU where Warp has it (CI); a GPU-only Warp build runs the same comparison on CUDA
    dev = "cpu" if wp.is_cpu_available() else "cuda"
    hand = load_hand("leap_hand_right")
    rng = np.random.default_rng(0)
    codec = GraspCodec(hand.joint_names)
    codec.fit(rng.normal(scale=0.3, size=(50, codec.dim)))
    bps = Bps(BpsCfg(n_points=N_BPS, seed=0))
    torch.manual_seed(2)
    model = GraspDenoiser(codec.dim, N_BPS, DenoiserCfg(d_model=32, heads=4, layers=2, query_tokens=2,
                                                        cond_tokens=3)).eval()
    with torch.no_grad():
        model.head.weight.normal_(0, 0.05)
    cfg = DiffusionCfg(sample_steps=10)
    ck = {"model": model, "codec": codec, "bps": bps, "hand": hand.name, "step": 0, "diffusion_cfg": cfg}
    cloud = rng.normal(scale=0.04, size=(300, 3)) + [0.1, -0.2, 0.05]
    timings = {}
    g = sample_grasps(ck, cloud, 12, device=dev, seed=5, timings=timings)
    assert set(timings) == {"observation_s", "denoise_s", "decode_s"} and min(timings.values()) > 0
    centred, centre = centre_cloud(cloud)
    feats = torch.as_tensor(bps.encode(centred, device=warp_device(dev)).dist, device=dev).repeat(12, 1)
    z = sample_vectors(model.to(dev), cfg, feats, generator=torch.Generator(device=dev).manual_seed(5), plain=True)
    ref = codec.decode(z.double().cpu().numpy())
    np.testing.assert_allclose(g.wrist_pos, ref["wrist_pos"] + centre, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(g.wrist_rot, ref["wrist_rot"], atol=1e-5)
    np.testing.assert_allclose(g.grasp_q, np.clip(ref["grasp_q"], hand.lower, hand.upper), atol=1e-5)
    again = sample_grasps(ck, cloud, 12, device=dev, seed=5)
    np.testing.assert_array_equal(again.wrist_pos, g.wrist_pos)
    assert np.abs(sample_grasps(ck, cloud, 12, device=dev, seed=6).wrist_pos - g.wrist_pos).max() > 1e-3


def test_cuda_graph_is_ignored_on_the_cpu():
    m = random_model(8, seed=3)
    cfg = DiffusionCfg(sample_steps=10)
    bps, p = torch.rand(1, N_BPS) * 0.3, torch.randn(1, 8)
    a = sample_vectors(m, cfg, bps, p, generator=torch.Generator().manual_seed(1), n=9, cuda_graph=True)
    b = sample_vectors(m, cfg, bps, p, generator=torch.Generator().manual_seed(1), n=9)
    torch.testing.assert_close(a, b, rtol=0, atol=0)


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("sampler", ["ddim", "dpm"])
def test_cuda_graph_replays_the_eager_steps(sampler):
    from ifg_warp.sampler.diffusion import SamplerGraph

    m = random_model(8, seed=4).cuda()
    cfg = DiffusionCfg(sampler=sampler, sample_steps=10)
    bps, p = torch.rand(1, N_BPS, device="cuda") * 0.3, torch.randn(1, 8, device="cuda")

    def run(seed, **kw):
        g = torch.Generator(device="cuda").manual_seed(seed)
        return sample_vectors(m, cfg, bps, p, generator=g, n=32, **kw)

    eager = run(1)
    graphed = run(1, cuda_graph=True)  # the capture
    torch.testing.assert_close(graphed, eager, rtol=1e-5, atol=1e-5)
    graph = SamplerGraph.cached(m, cfg, bps, p, 32)
    assert graph is not None and SamplerGraph.cached(m, cfg, bps, p, 32) is graph  # captured once
    torch.testing.assert_close(run(2, cuda_graph=True), run(2), rtol=1e-5, atol=1e-5)  # a replay, new noise
    bps2 = torch.rand(1, N_BPS, device="cuda") * 0.3
    g1, g2 = torch.Generator(device="cuda").manual_seed(3), torch.Generator(device="cuda").manual_seed(3)
    torch.testing.assert_close(sample_vectors(m, cfg, bps2, p, generator=g1, n=32, cuda_graph=True),
                               sample_vectors(m, cfg, bps2, p, generator=g2, n=32), rtol=1e-5, atol=1e-5)
