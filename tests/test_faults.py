"""Training stopped by SIGINT, SIGTERM or SIGKILL at a random moment resumes bit-identically
(the small version of `intentnav benchmark faults`)."""

import pytest

from intentnav.benchmarks.faults import kill_and_resume


@pytest.mark.slow
@pytest.mark.parametrize("model", ["gan", "segmenter"])
@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM", "SIGKILL"])
def test_kill_and_resume_is_bit_identical(tmp_path_factory, name, model):
    work = tmp_path_factory.getbasetemp() / "faults"  # one reference run per model
    result = kill_and_resume(work, name, points=1, seed=7, model=model)
    case = result["cases"][0]
    assert case["identical"], f"{name} after {case['delay_s']:.2f} s: {case['differ']} differ"


def test_non_finite_data_and_losses_stop_with_a_clear_error(tmp_path, monkeypatch):
    import numpy as np

    from intentnav.data.windows import WindowSet
    from intentnav.errors import DataError
    from intentnav.model.config import GanConfig
    from intentnav.model.training import GanTrainer, train_run

    rng = np.random.default_rng(0)
    w = np.cumsum(rng.normal(0, 1, (64, 16, 2)), axis=1)
    ws = WindowSet(w[:, :8], w[:, 8:], np.arange(64), 0.5, "walks")
    bad = w.copy()
    bad[3, 2] = np.nan
    with pytest.raises(DataError, match="walks: non-finite positions"):
        train_run(
            GanConfig(batch_size=16, k=2, steps=5),
            WindowSet(bad[:, :8], bad[:, 8:], np.arange(64), 0.5, "walks"),
            ws,
            tmp_path / "a",
        )
    real = GanTrainer._g_step
    calls = []

    def diverging(self):
        calls.append(1)
        adv, l2 = real(self)
        return (adv, float("nan")) if len(calls) >= 4 else (adv, l2)

    monkeypatch.setattr(GanTrainer, "_g_step", diverging)
    cfg = GanConfig(batch_size=16, k=2, steps=10, val_every=2)
    with pytest.raises(DataError, match=r"diverged at step 4: loss g_l2 is nan; .*last.pt holds step 2"):
        train_run(cfg, ws, ws, tmp_path / "b")


def test_a_flipped_byte_in_a_checkpoint_or_cache_is_refused(tmp_path):
    import numpy as np

    from intentnav.data.windows import WindowSet
    from intentnav.errors import CheckpointError, DataError
    from intentnav.model.config import GanConfig
    from intentnav.model.training import load_checkpoint, train_run

    rng = np.random.default_rng(0)
    w = np.cumsum(rng.normal(0, 1, (64, 16, 2)), axis=1)
    ws = WindowSet(w[:, :8], w[:, 8:], np.arange(64), 0.5, "walks")
    train_run(GanConfig(batch_size=16, k=2, steps=2, val_every=1), ws, ws, tmp_path / "run")
    last = tmp_path / "run" / "last.pt"
    assert load_checkpoint(last)["step"] == 2
    data = bytearray(last.read_bytes())
    data[len(data) // 2] ^= 0x01  # one bit of the weights' bytes: refused before it is unpickled
    last.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(last)

    from intentnav.data.bags.cache import BagDataset, BuildConfig, build_dataset
    from intentnav.sim.recorder import RecordConfig, record_bag
    from intentnav.sim.renderer import CameraConfig
    from intentnav.sim.world import WorldConfig

    world = WorldConfig(blocks_x=2, blocks_y=2, block_size=30.0, margin=10.0, seed=1)
    rec = RecordConfig(minutes=0.25, world=world, camera=CameraConfig(width=64, height=48))
    bags = [tmp_path / f"b{i}.bag" for i in range(3)]
    for i, b in enumerate(bags):
        record_bag(b, rec, i)
    build_dataset(bags, tmp_path / "cache", BuildConfig(obs_len=4, pred_len=4, split=(1, 1, 1)))
    npz = tmp_path / "cache" / "test.npz"
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))
    with pytest.raises(DataError, match="corrupt"):
        BagDataset(tmp_path / "cache").load("test")
    assert len(BagDataset(tmp_path / "cache").load("train")) > 0  # the other splits are fine
