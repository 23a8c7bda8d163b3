import os
import signal

import numpy as np
import pytest
import torch

from intentnav.data.windows import WindowSet
from intentnav.errors import CheckpointError, ConfigError, DataError, Interrupted
from intentnav.model.config import GanConfig
from intentnav.model.flow import FlowConfig, FlowNet, canonical_rotation
from intentnav.model.motion import neighbour_features, sample_futures
from intentnav.model.training import load_model, make_trainer, train_run

CFG = FlowConfig(obs_len=4, pred_len=4, hidden_dim=32, layers=2, ode_steps=4, batch_size=16, k=4, steps=6, val_every=3)


def _windows(n: int, seed: int, name: str, speed: float = 1.0) -> WindowSet:
    """Agents walking straight at ``speed`` m/s (0.4 s steps) in random directions."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi, n)
    v = np.stack([np.cos(heading), np.sin(heading)], 1)[:, None] * 0.4 * speed
    traj = np.cumsum(np.repeat(v, 8, axis=1) + rng.normal(0, 0.01, (n, 8, 2)), axis=1) + rng.normal(0, 50, (n, 1, 2))
    return WindowSet(traj[:, :4], traj[:, 4:], np.arange(n), 0.4, name)


def test_canonical_rotation_turns_the_heading_to_x():
    past = np.array([[[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]], [[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]]])
    rot = canonical_rotation(past)
    np.testing.assert_allclose(rot[0] @ np.array([0.0, 1.0]), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rot[1], np.eye(2))  # standing: world axes kept


@pytest.mark.parametrize("neighbours", [0, 2])
def test_samples_move_with_the_world_frame(neighbours):
    """Rotating and translating the world rotates and translates the samples (same noise),
    with the neighbours' features too."""
    torch.manual_seed(0)
    model = FlowNet(CFG.replace(neighbours=neighbours)).eval()
    past = np.cumsum(np.random.default_rng(0).normal(0.3, 0.1, (5, 4, 2)), axis=1)
    group = np.array([0, 0, 0, 1, 1])
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    shift = np.array([1e5, -3e4])
    moved = sample_futures(model, past @ rot.T + shift, 6, seed=1, group=group)
    np.testing.assert_allclose(moved, sample_futures(model, past, 6, seed=1, group=group) @ rot.T + shift, atol=1e-4)


@pytest.mark.parametrize("kinematics", [False, True])
def test_sampling_in_blocks_gives_the_numbers_of_one_block(monkeypatch, kinematics):
    """Blocks of whole windows (SAMPLE_ROWS) change the speed, not the samples (beyond float32
    rounding: a matrix product's kernel depends on its rows): 7 windows of 5 draws in blocks
    of 2, the last block shorter."""
    torch.manual_seed(0)
    model = FlowNet(CFG.replace(neighbours=2, kinematics=kinematics, reverse=not kinematics)).eval()
    gen = torch.Generator().manual_seed(3)
    past, neigh, noise = torch.randn(7, 4, 2, generator=gen), torch.randn(7, 2, 5), torch.randn(7, 5, CFG.flow_dim)
    kin = torch.randn(7, 4) if kinematics else None
    with torch.inference_mode():
        whole = model.sample_canonical(past, noise, neigh, kin)
        monkeypatch.setattr(FlowNet, "SAMPLE_ROWS", 10)
        torch.testing.assert_close(model.sample_canonical(past, noise, neigh, kin), whole, rtol=0, atol=1e-5)


def test_neighbour_features_are_the_nearest_of_the_group():
    cur = np.array([[0.0, 0.0], [3.0, 0.0], [1.0, 0.0], [0.5, 0.0], [9.0, 9.0]])
    past = np.stack([cur - [0.1, 0.0], cur], axis=1)  # everyone stepping 0.1 m along +x
    f = neighbour_features(past, np.array([4, 4, 4, 5, 6]), 3)
    assert f.shape == (5, 3, 5)
    np.testing.assert_allclose(f[0, :, :2], [[1.0, 0.0], [3.0, 0.0], [0.0, 0.0]])  # nearest first, padded
    np.testing.assert_allclose(f[0, :, 4], [1.0, 1.0, 0.0])
    np.testing.assert_allclose(f[1, 0, :4], [-2.0, 0.0, 0.1, 0.0])  # relative position, their step
    assert not f[3].any() and not f[4].any()  # alone in their groups
    assert not neighbour_features(past, None, 3).any()


def test_flow_uses_its_neighbours(tmp_path):
    """Pairs: one agent stands, another arrives 2 m away in a random direction and stops; the
    first then walks to it. Only a model that sees its neighbour can know where it goes."""

    def pairs(n: int, seed: int) -> WindowSet:
        rng = np.random.default_rng(seed)
        a = rng.uniform(0, 2 * np.pi, n)
        other = 2.0 * np.stack([np.cos(a), np.sin(a)], 1)
        walker = np.concatenate([np.zeros((n, 4, 2)), other[:, None] * np.arange(1, 5)[None, :, None] / 5], 1)
        arrive = np.concatenate([np.arange(-3.0, 1.0), np.zeros(4)])[None, :, None] * 0.3  # then it stands
        stander = other[:, None] + arrive * np.stack([-other[:, 1], other[:, 0]], 1)[:, None] / 2.0
        traj = np.stack([walker, stander], 1).reshape(2 * n, 8, 2) + rng.normal(0, 0.01, (2 * n, 8, 2))
        return WindowSet(traj[:, :4], traj[:, 4:], np.arange(2 * n) // 2, 0.4, f"pairs{seed}")

    train, val = pairs(256, 0), pairs(32, 1)
    errors = {}
    for j in (0, 1):
        cfg = CFG.replace(steps=400, val_every=400, lr=3e-3, hidden_dim=64, neighbours=j)
        train_run(cfg, train, val, tmp_path / f"run{j}")
        model = load_model(tmp_path / f"run{j}" / "best.pt")
        assert model.neighbours == j
        walkers = sample_futures(model, val.past, 50, seed=0, group=val.group)[::2]
        errors[j] = float(np.linalg.norm(walkers.mean(1) - val.future[::2], axis=-1).mean())
    assert errors[1] < 0.5 * errors[0], errors


@pytest.mark.parametrize("mix", ["window", "agent"])
def test_agents_of_a_window_share_noise_only_with_window_mixing(mix):
    """noise_mix window: windows of one group get the same k noise draws (identical pasts,
    identical samples); other groups and agent mixing draw their own. Either way an agent's
    samples are draws of the same model, so their statistics agree."""
    torch.manual_seed(0)
    model = FlowNet(CFG.replace(noise_mix=mix)).eval()
    one = np.cumsum(np.full((4, 2), 0.4), axis=0)
    past = np.repeat(one[None], 3, axis=0)
    out = sample_futures(model, past, 5, seed=2, batch_size=2, group=np.array([7, 7, 9]))
    assert np.array_equal(out[0], out[1]) == (mix == "window")
    assert not np.array_equal(out[1], out[2])
    many = np.repeat(one[None], 400, axis=0)
    shared = sample_futures(model, many, 10, seed=3, group=np.arange(400) // 2)[::2].reshape(-1, 4, 2)
    alone = sample_futures(model, many, 10, seed=4).reshape(-1, 4, 2)
    bound = 5 * alone.std(0) / np.sqrt(len(shared))
    assert np.all(np.abs(shared.mean(0) - alone.mean(0)) < bound)


def test_flow_learns_straight_walking(tmp_path):
    train, val = _windows(512, 0, "train"), _windows(64, 1, "val")
    cfg = CFG.replace(steps=400, val_every=400, lr=3e-3, hidden_dim=64)
    run = train_run(cfg, train, val, tmp_path / "run")
    model = load_model(tmp_path / "run" / "best.pt")
    assert isinstance(model, FlowNet) and model.kind == "flow"
    samples = sample_futures(model, val.past, 50, seed=0)
    # every sample is an independent draw: spread around the straight continuation
    err = np.linalg.norm(samples.mean(axis=1) - val.future, axis=-1).mean()
    assert err < 0.15, err
    assert run.state.history[-1]["val_ade"] < 0.2


def test_scale_augmentation_carries_the_flow_to_speeds_it_never_saw(tmp_path):
    """Trained on walkers at 1 m/s only, asked about walkers at 1.8 m/s: without augmentation
    the flow keeps near its training speed, with exp(U(-0.7, 0.7)) scaling it follows the new one."""
    train, val = _windows(512, 0, "train"), _windows(64, 1, "val", speed=1.8)
    errors = {}
    for a in (0.0, 0.7):
        cfg = CFG.replace(steps=400, val_every=400, lr=3e-3, hidden_dim=64, augment_scale=a)
        train_run(cfg, train, val, tmp_path / f"run{a}")
        samples = sample_futures(load_model(tmp_path / f"run{a}" / "best.pt"), val.past, 50, seed=0)
        errors[a] = float(np.linalg.norm(samples.mean(axis=1) - val.future, axis=-1).mean())
    assert errors[0.7] < 0.5 * errors[0.0], errors


def test_a_basis_of_all_coordinates_maps_futures_back_exactly_and_a_smaller_one_keeps_the_top_directions():
    torch.manual_seed(0)
    fut = torch.randn(200, 4, 2) @ torch.tensor([[3.0, 0.2], [0.0, 0.5]])  # most variance along x
    full = FlowNet(CFG.replace(basis=8))
    full.set_basis(fut)
    assert torch.allclose(full.future(full.coefficients(fut)), fut, atol=1e-4)
    c = full.coefficients(fut)  # unit variance per direction, like the flow's noise
    assert torch.allclose(c.std(0), torch.ones(8), atol=1e-3)
    top = FlowNet(CFG.replace(basis=4))
    top.set_basis(fut)
    back = top.future(top.coefficients(fut))
    resid = (back - fut).pow(2).mean() / (fut - fut.mean(0)).pow(2).mean()
    assert resid < 0.05  # the four x directions hold ~97 % of the variance
    assert top.noise(3, 5, torch.Generator().manual_seed(0)).shape == (3, 5, 4)
    with pytest.raises(ConfigError, match="basis 9"):
        CFG.replace(basis=9)


def test_flow_on_a_basis_learns_straight_walking(tmp_path):
    train, val = _windows(512, 0, "train"), _windows(64, 1, "val")
    train_run(CFG.replace(steps=400, val_every=400, lr=3e-3, hidden_dim=64, basis=3), train, val, tmp_path / "run")
    model = load_model(tmp_path / "run" / "best.pt")
    samples = sample_futures(model, val.past, 50, seed=0)
    assert samples.shape == (64, 50, 4, 2)
    err = np.linalg.norm(samples.mean(axis=1) - val.future, axis=-1).mean()
    assert err < 0.15, err


def test_flow_resume_equals_uninterrupted(tmp_path):
    train, val = _windows(40, 0, "train"), _windows(16, 1, "val")
    straight = make_trainer(CFG, train, val, tmp_path / "straight")
    straight.train()

    def stop_at_4(step: int, losses: dict) -> None:
        if step == 4:
            os.kill(os.getpid(), signal.SIGINT)  # a user's Ctrl-C: step 4 is saved

    with pytest.raises(Interrupted):
        make_trainer(CFG, train, val, tmp_path / "resumed").train(stop_at_4)
    with pytest.raises(CheckpointError, match="different config: steps: 6 != 9"):
        make_trainer(CFG.replace(steps=9), train, val, tmp_path / "resumed").resume(tmp_path / "resumed" / "last.pt")
    second = make_trainer(CFG, train, val, tmp_path / "resumed")
    second.resume(tmp_path / "resumed" / "last.pt")
    second.train()
    for x, y in zip(straight.model.parameters(), second.model.parameters(), strict=True):
        assert torch.equal(x, y)


def test_a_gan_checkpoint_is_not_resumed_as_a_flow(tmp_path):
    train, val = _windows(64, 0, "train"), _windows(16, 1, "val")
    gan = GanConfig(obs_len=4, pred_len=4, batch_size=16, k=4, steps=3, val_every=3)
    make_trainer(gan, train, val, tmp_path).train()
    with pytest.raises(CheckpointError, match="holds a gan model"):
        make_trainer(CFG, train, val, tmp_path).resume(tmp_path / "last.pt")
    with pytest.raises(CheckpointError, match="holds a gan model, not a flow"):
        load_model(tmp_path / "last.pt", expect=CFG)


def test_calibration_draws_see_the_neighbours_of_the_whole_set():
    from intentnav.evaluation.experiments import calibration

    torch.manual_seed(0)
    model = FlowNet(CFG.replace(neighbours=2))
    t = np.cumsum(np.random.default_rng(0).normal(0.3, 0.1, (40, 8, 2)), axis=1)
    grouped = WindowSet(t[:, :4], t[:, 4:], np.arange(40) // 4, 0.4)
    alone = WindowSet(t[:, :4], t[:, 4:], np.arange(40), 0.4)
    # 10 of 40 windows: most of each one's group is outside the subset, and still counts
    a, b = calibration(model, grouped, 0, 50, 10), calibration(model, alone, 0, 50, 10)
    assert a["windows"] == b["windows"] == 10 and a["kde_nll"] != b["kde_nll"]


def _turning(n: int, seed: int) -> WindowSet:
    """Vehicles driving straight at 1 m/s, then turning left or right at 0.5 rad/s: the
    past cannot tell which, the yaw rate at the current step (its kinematics) can."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi, n)
    rate = np.where(rng.random(n) < 0.5, -0.5, 0.5)
    yaw = heading[:, None] + np.concatenate([np.zeros((n, 4)), rate[:, None] * 0.4 * np.arange(1, 5)], 1)
    steps = 0.4 * np.stack([np.cos(yaw), np.sin(yaw)], -1)
    traj = np.cumsum(steps, axis=1) + rng.normal(0, 50, (n, 1, 2))
    kin = np.stack([heading, rate, np.ones(n)], 1)
    return WindowSet(traj[:, :4], traj[:, 4:], np.arange(n), 0.4, f"turning{seed}", {"kinematics": kin})


def test_flow_uses_the_vehicles_kinematics(tmp_path):
    train, val = _turning(512, 0), _turning(64, 1)
    errors = {}
    for kin in (False, True):
        cfg = CFG.replace(steps=400, val_every=400, lr=3e-3, hidden_dim=64, kinematics=kin, reverse=not kin)
        train_run(cfg, train, val, tmp_path / f"run{kin}")
        model = load_model(tmp_path / f"run{kin}" / "best.pt")
        assert model.kinematics == kin
        samples = sample_futures(model, val.past, 50, seed=0, kinematics=val.kinematics)
        errors[kin] = float(np.linalg.norm(samples.mean(1) - val.future, axis=-1).mean())
    assert errors[True] < 0.5 * errors[False], errors
    with pytest.raises(DataError, match="kinematics"):
        sample_futures(model, val.past, 5)  # the kinematics model without them: one line
    with pytest.raises(DataError, match=r"must be \(64, 3\)"):
        sample_futures(model, val.past, 5, kinematics=np.zeros((3, 3)))
    with pytest.raises(DataError, match="non-finite"):
        sample_futures(model, val.past, 5, kinematics=np.full((len(val), 3), np.nan))


def test_kinematics_need_time_reversal_off_and_windows_that_have_them(tmp_path):
    with pytest.raises(ConfigError, match="reverse"):
        FlowConfig(kinematics=True)
    cfg = CFG.replace(kinematics=True, reverse=False)
    with pytest.raises(DataError, match="train windows have none"):
        make_trainer(cfg, _windows(32, 0, "train"), _windows(8, 1, "val"), tmp_path)


def test_kinematics_turn_with_the_world_frame():
    """Rotating the world (and the yaw with it) rotates the samples; mirroring the yaw rate
    is what the flip augmentation assumes, so the canonical features flip sign with it."""
    torch.manual_seed(0)
    model = FlowNet(CFG.replace(kinematics=True, reverse=False)).eval()
    val = _turning(5, 2)
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    kin = val.kinematics
    assert kin is not None
    turned = kin + np.array([a, 0.0, 0.0])
    moved = sample_futures(model, val.past @ rot.T, 6, seed=1, kinematics=turned)
    np.testing.assert_allclose(moved, sample_futures(model, val.past, 6, seed=1, kinematics=kin) @ rot.T, atol=1e-4)
