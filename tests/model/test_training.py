import numpy as np
import pytest
import torch

from intentnav.data.windows import WindowSet
from intentnav.errors import CheckpointError
from intentnav.model.config import GanConfig
from intentnav.model.training import GanTrainer, load_checkpoint, load_model, make_trainer


def _windows(n: int, seed: int, name: str) -> WindowSet:
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi, n)
    v = np.stack([np.cos(heading), np.sin(heading)], 1)[:, None] * 0.4
    traj = np.cumsum(np.repeat(v, 8, axis=1) + rng.normal(0, 0.02, (n, 8, 2)), axis=1)
    return WindowSet(traj[:, :4], traj[:, 4:], np.arange(n) // 2, 0.4, name)


CFG = GanConfig(obs_len=4, pred_len=4, batch_size=16, k=4, steps=6, val_every=3, seed=5)


def _weights(model: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in model.parameters()]


def test_same_seed_same_weights(tmp_path):
    train, val = _windows(64, 0, "train"), _windows(16, 1, "val")
    a = make_trainer(CFG, train, val, tmp_path / "a")
    a.train()
    b = make_trainer(CFG, train, val, tmp_path / "b")
    b.train()
    for x, y in zip(_weights(a.model), _weights(b.model), strict=True):
        assert torch.equal(x, y)
    assert (tmp_path / "a" / "best.pt").exists() and (tmp_path / "a" / "config.json").exists()
    assert [h["step"] for h in a.state.history] == [3, 6]


def test_resume_equals_uninterrupted(tmp_path):
    train, val = _windows(40, 0, "train"), _windows(16, 1, "val")  # 40/16: epochs wrap
    straight = make_trainer(CFG, train, val, tmp_path / "straight")
    straight.train()
    first = make_trainer(CFG.replace(steps=3), train, val, tmp_path / "resumed")
    first.train()
    second = make_trainer(CFG, train, val, tmp_path / "resumed")
    second.resume(tmp_path / "resumed" / "last.pt")
    assert second.state.step == 3
    assert second.state.cpu_s == first.state.cpu_s > 0  # the time spent so far travels with last.pt
    second.train()
    assert second.state.cpu_s > first.state.cpu_s and second.state.wall_s > first.state.wall_s
    for x, y in zip(_weights(straight.model), _weights(second.model), strict=True):
        assert torch.equal(x, y)
    for x, y in zip(_weights(straight.disc), _weights(second.disc), strict=True):
        assert torch.equal(x, y)


def test_training_reduces_the_variety_loss(tmp_path):
    train, val = _windows(256, 0, "train"), _windows(64, 1, "val")
    cfg = CFG.replace(steps=150, val_every=150, g_lr=1e-3)
    t = make_trainer(cfg, train, val, tmp_path)
    before = t.validate()["val_ade"]
    t.train()
    assert t.state.history[-1]["val_ade"] < 0.5 * before


def test_checkpoint_errors(tmp_path):
    train, val = _windows(64, 0, "train"), _windows(16, 1, "val")
    make_trainer(CFG, train, val, tmp_path).train()
    with pytest.raises(CheckpointError, match="incompatible config: hidden_dim: 32 != 64"):
        load_model(tmp_path / "last.pt", expect=CFG.replace(hidden_dim=64))
    with pytest.raises(CheckpointError, match="cannot resume with a different config: k: 4 != 8"):
        make_trainer(CFG.replace(k=8), train, val, tmp_path).resume(tmp_path / "last.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not an intentnav checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_sgan_configuration_batches_windows_and_learns(tmp_path):
    train, val = _windows(256, 0, "train"), _windows(64, 1, "val")  # two agents per window
    # the released models' generator rate (1e-4) would need thousands of steps to show learning
    cfg = GanConfig.sgan_20v_20(obs_len=4, pred_len=4, batch_size=8, k=4, steps=150, val_every=150, g_lr=1e-3)
    assert cfg.loss == "sgan" and not cfg.augment_rotation and cfg.d_steps == 1 and cfg.noise_mix == "window"
    t = make_trainer(cfg, train, val, tmp_path)
    past, _, seg = t._batch()  # type: ignore[attr-defined]
    assert int(seg[-1]) + 1 == 8 and past.shape[0] == 16  # 8 windows of 2 agents
    noise = t._noise(seg, 3)  # type: ignore[attr-defined]
    assert noise.shape == (16, 3, cfg.noise_dim)
    assert torch.equal(noise[0], noise[1]) and not torch.equal(noise[1], noise[2])  # one draw per window
    labels = t._labels(5, real=True)  # type: ignore[attr-defined]
    assert torch.all(labels == labels[0]) and 0.7 <= float(labels[0]) <= 1.2
    assert torch.all(t._labels(5, real=False) == 0)  # type: ignore[attr-defined]
    before = t.validate()["val_ade"]
    t.train()
    assert t.state.history[-1]["val_ade"] < 0.5 * before


@pytest.mark.parametrize("cfg", [CFG, GanConfig.sgan_20v_20(obs_len=4, pred_len=4, batch_size=8, k=4, steps=6)])
def test_generator_step_equals_backpropagating_through_all_k_samples(tmp_path, cfg):
    """The variety loss's gradient flows only through each window's best sample, so the
    generator step that re-runs just that sample (and the adversarial sample 0) must update the
    weights as the textbook step through all k does."""
    import copy

    import torch.nn.functional as F

    train, val = _windows(64, 0, "train"), _windows(16, 1, "val")
    fast = make_trainer(cfg, train, val, tmp_path)
    ref = copy.deepcopy(fast)
    fast._g_step()  # type: ignore[attr-defined]

    past, fut, seg = ref._batch()  # type: ignore[attr-defined]
    b, windows = past.shape[0], int(seg[-1]) + 1
    noise = ref._noise(seg, cfg.k)  # type: ignore[attr-defined]
    fake = ref.gen(past, cfg.k, noise=noise)  # type: ignore[attr-defined]
    per_window = ref._variety_errors(fake, fut, seg, windows).min(dim=1).values  # type: ignore[attr-defined]
    if cfg.loss == "sgan":
        l2 = (per_window / (torch.bincount(seg, minlength=windows) * cfg.pred_len)).sum()
    else:
        l2 = per_window.sum() / b
    logits = ref.disc(torch.cat([past, fake[:, 0]], 1))  # type: ignore[attr-defined]
    adv = F.binary_cross_entropy_with_logits(logits, ref._labels(b, real=True))  # type: ignore[attr-defined]
    ref.opt_g.zero_grad()  # type: ignore[attr-defined]
    (l2 + adv).backward()
    torch.nn.utils.clip_grad_norm_(ref.gen.parameters(), cfg.clip)  # type: ignore[attr-defined]
    ref.opt_g.step()  # type: ignore[attr-defined]
    grads = [(p.grad, q.grad) for p, q in zip(fast.model.parameters(), ref.model.parameters(), strict=True)]
    assert all(g is not None and h is not None for g, h in grads)
    assert sum(float(g.abs().sum()) for g, _ in grads) > 0  # type: ignore[union-attr]
    for g, h in grads:  # the clipped gradients the optimisers used
        torch.testing.assert_close(g, h, rtol=1e-4, atol=1e-7)
    for x, y in zip(_weights(fast.model), _weights(ref.model), strict=True):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6)


def test_a_dead_sgan_discriminator_skips_its_backward_pass_with_the_same_result(tmp_path, monkeypatch):
    """sgan's ReLU'd discriminator dies (every score 0, every gradient through it exactly 0):
    skipping its backward passes must give bit-identical weights to running them."""
    cfg = GanConfig.sgan_20v_20(obs_len=4, pred_len=4, batch_size=8, k=4, steps=6)
    train, val = _windows(64, 0, "train"), _windows(16, 1, "val")
    dead = GanTrainer._dead
    calls: list[bool] = []
    weights = {}
    for skip in (True, False):
        monkeypatch.setattr(
            GanTrainer, "_dead", lambda self, s, skip=skip: calls.append(dead(self, s)) or (skip and calls[-1])
        )
        t = make_trainer(cfg, train, val, tmp_path / str(skip))
        with torch.no_grad():
            t.disc.classify[2].bias.fill_(-50.0)  # type: ignore[attr-defined]
        start = _weights(t.disc)  # type: ignore[attr-defined]
        for _ in range(4):
            t.step()
        weights[skip] = _weights(t.gen) + _weights(t.disc)  # type: ignore[attr-defined]
        # zero gradients from the start: Adam never moves it, and the generator still learns
        assert all(torch.equal(a, b) for a, b in zip(start, _weights(t.disc), strict=True))  # type: ignore[attr-defined]
    assert calls == [True] * 16  # a D and a G step per step, both runs
    for a, b in zip(weights[True], weights[False], strict=True):
        assert torch.equal(a, b)
    monkeypatch.setattr(GanTrainer, "_dead", dead)
    alive = make_trainer(cfg, train, val, tmp_path / "alive")
    assert not alive._dead(torch.tensor([0.0, 0.3]))  # type: ignore[attr-defined]
    assert not make_trainer(CFG, train, val, tmp_path / "ours")._dead(torch.zeros(3))  # type: ignore[attr-defined]


@pytest.mark.parametrize("field", ["noise_mix", "loss", "batch_unit"])
def test_configs_refuse_a_choice_their_literal_does_not_name(field):
    from intentnav.errors import ConfigError
    from intentnav.model.flow import FlowConfig

    with pytest.raises(ConfigError, match=f"{field} must be one of"):
        GanConfig(**{field: "nonsense"})
    with pytest.raises(ConfigError, match="noise_mix must be one of agent, window"):
        FlowConfig(noise_mix="global")  # type: ignore[arg-type]


def test_the_best_of_k_search_in_blocks_trains_the_same_weights(tmp_path, monkeypatch):
    """The generator step finds each window's best sample in blocks of ``SAMPLE_ROWS``
    samples: blocks of 8 rows (two agents of 4 draws) must pick the samples one block picks."""
    from intentnav.model.generator import Generator

    train, val = _windows(64, 0, "train"), _windows(16, 1, "val")
    weights = []
    for rows in (Generator.SAMPLE_ROWS, 8):
        monkeypatch.setattr(Generator, "SAMPLE_ROWS", rows)
        t = make_trainer(CFG, train, val, tmp_path / str(rows))
        for _ in range(4):
            t.step()
        weights.append(_weights(t.model))
    for a, b in zip(*weights, strict=True):
        assert torch.equal(a, b)
