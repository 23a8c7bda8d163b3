"""Training stopped by SIGINT, SIGTERM or SIGKILL at a random moment resumes bit-identically
(the small version of `intentnav benchmark faults`)."""

import pytest

from intentnav.benchmarks.faults import kill_and_resume


@pytest.mark.slow
@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM", "SIGKILL"])
def test_kill_and_resume_is_bit_identical(tmp_path_factory, name):
    work = tmp_path_factory.getbasetemp() / "faults"  # one reference run for the three signals
    result = kill_and_resume(work, name, points=1, seed=7)
    case = result["cases"][0]
    assert case["identical"], f"{name} after {case['delay_s']:.2f} s: {case['differ']} differ"


def test_non_finite_data_and_losses_stop_with_a_clear_error(tmp_path, monkeypatch):
    import numpy as np

    from intentnav.data.windows import WindowSet
    from intentnav.errors import DataError
    from intentnav.model.config import GanConfig
    from intentnav.model.training import Trainer, train_run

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
    real = Trainer._g_step
    calls = []

    def diverging(self):
        calls.append(1)
        adv, l2 = real(self)
        return (adv, float("nan")) if len(calls) >= 4 else (adv, l2)

    monkeypatch.setattr(Trainer, "_g_step", diverging)
    cfg = GanConfig(batch_size=16, k=2, steps=10, val_every=2)
    with pytest.raises(DataError, match=r"diverged at step 4: loss g_l2 is nan; .*last.pt holds step 2"):
        train_run(cfg, ws, ws, tmp_path / "b")
