import numpy as np
import pytest
import torch

from intentnav.errors import CheckpointError, ConfigError, DataError
from intentnav.model.config import GanConfig
from intentnav.model.discriminator import Discriminator
from intentnav.model.generator import Generator, displacements
from intentnav.model.motion import sample_futures


def test_shapes_and_relative_output():
    cfg = GanConfig(obs_len=8, pred_len=12)
    g = Generator(cfg)
    rel = g(torch.randn(5, 8, 2), k=7)
    assert rel.shape == (5, 7, 12, 2)
    assert Discriminator(cfg)(torch.randn(5, 20, 2)).shape == (5,)
    # sgan's discriminator ends in a ReLU: its scores, read as logits, are never below 0
    torch.manual_seed(0)
    plain = Discriminator(cfg)(torch.randn(200, 20, 2))
    torch.manual_seed(0)
    sgan = Discriminator(GanConfig.sgan_20v_20(obs_len=8, pred_len=12))(torch.randn(200, 20, 2))
    assert plain.min() < 0 and torch.equal(sgan, plain.clamp(min=0))
    past = np.cumsum(np.random.default_rng(0).normal(size=(5, 8, 2)), axis=1) + 100.0
    samples = sample_futures(g, past, 7, seed=3)
    assert samples.shape == (5, 7, 12, 2) and samples.dtype == np.float64
    # Predictions are displacements accumulated from the last observed position.
    with torch.no_grad():
        noise = torch.randn(5, 7, cfg.noise_dim, generator=torch.Generator().manual_seed(3))
        rel = g(torch.as_tensor(displacements(past), dtype=torch.float32), 7, noise=noise).double().numpy()
    np.testing.assert_allclose(samples[:, :, 0], past[:, None, -1] + rel[:, :, 0], atol=1e-4)


def test_sampling_is_seeded_and_noise_matters():
    g = Generator(GanConfig())
    past = np.cumsum(np.random.default_rng(0).normal(size=(3, 8, 2)), axis=1)
    a, b = sample_futures(g, past, 4, seed=1), sample_futures(g, past, 4, seed=1)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, sample_futures(g, past, 4, seed=2))
    assert np.std(a[:, :, -1], axis=1).min() > 0  # different noise, different futures
    with pytest.raises(DataError, match=r"\(n x 8 x 2\)"):
        sample_futures(g, past[:, :5], 4)


def test_config_validation_and_mismatch_report():
    with pytest.raises(ConfigError, match="noise_dim"):
        GanConfig(noise_dim=40)
    a, b = GanConfig(), GanConfig(hidden_dim=64, pred_len=12, g_lr=1.0)
    assert a.mismatches(b) == ["pred_len: 8 != 12", "hidden_dim: 32 != 64"]
    with pytest.raises(CheckpointError, match="unknown fields: bogus"):
        GanConfig.from_dict({**a.to_dict(), "bogus": 1})


def test_the_papers_gan_is_the_replica_with_the_adopted_departures_on_sgans_schedule():
    paper, replica = GanConfig.paper(seed=3), GanConfig.sgan_20v_20(seed=3)
    changed = {f for f, v in paper.to_dict().items() if v != getattr(replica, f)}
    assert changed == set(GanConfig.ADOPTED) == {"g_lr"} and paper.g_lr == GanConfig().g_lr
    assert paper.epoch_steps(4740) == 14812  # the default bags' training windows, 200 epochs of 64
    assert GanConfig.paper(g_lr=1e-4, seed=3) == replica  # overrides win
    with pytest.raises(ConfigError, match="batches of windows"):
        GanConfig().epoch_steps(4740)


def test_folded_rollout_equals_step_by_step_decoder():
    """The fused rollout is the sgan decoder: feed embed(displacement) back at every step."""
    torch.manual_seed(0)
    cfg = GanConfig(obs_len=8, pred_len=12)
    g = Generator(cfg)
    past_rel = torch.randn(3, 8, 2) * 0.3
    noise = torch.randn(3, 5, cfg.noise_dim)
    fast = g(past_rel, 5, noise=noise)
    _, (h_enc, _) = g.encoder(g.embed(past_rel))
    ctx = g.context(h_enc[0])
    h = torch.cat([ctx[:, None].expand(3, 5, -1), noise], 2).reshape(15, -1)
    c = torch.zeros_like(h)
    step = past_rel[:, -1].repeat_interleave(5, 0)
    outs = []
    for _ in range(cfg.pred_len):
        h, c = g.decoder(g.embed(step), (h, c))
        step = g.out(h)
        outs.append(step)
    slow = torch.stack(outs, 1).reshape(3, 5, 12, 2)
    torch.testing.assert_close(fast, slow, atol=1e-5, rtol=1e-4)
    # Gradients flow through the folded weights to every parameter.
    fast.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in g.parameters())


def test_sampling_in_blocks_gives_the_numbers_of_one_block(monkeypatch):
    """Blocks of whole windows (SAMPLE_ROWS) change the speed, not the samples beyond float32
    rounding: 7 windows of 5 draws in blocks of 2, the last one shorter; no window at all."""
    torch.manual_seed(0)
    g = Generator(GanConfig(obs_len=4, pred_len=3)).eval()
    past = np.cumsum(np.random.default_rng(0).normal(size=(7, 4, 2)), axis=1)
    noise = torch.randn(7, 5, g.cfg.noise_dim)
    with torch.inference_mode():  # as sample_offsets calls it
        whole = g.offsets(past, noise)
        monkeypatch.setattr(Generator, "SAMPLE_ROWS", 10)
        np.testing.assert_allclose(g.offsets(past, noise), whole, rtol=0, atol=1e-5)
        assert g.offsets(past[:0], noise[:0]).shape == (0, 5, 3, 2)
