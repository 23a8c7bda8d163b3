import importlib.util
from pathlib import Path

import numpy as np

from intentnav.data.statistics import constant_velocity
from intentnav.model.baselines import NoisyConstantVelocity
from intentnav.model.motion import sample_futures

SCRIPT = Path(__file__).parents[2] / "benchmarks" / "flow_temperature.py"


def _tempered() -> type:
    spec = importlib.util.spec_from_file_location("flow_temperature", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.Tempered


def test_a_temperature_scales_the_noise_and_nothing_else():
    """tau 1 is the model itself, tau 0 removes its noise (noisy CV becomes CV), and between
    them the spread around CV shrinks with tau."""
    tempered = _tempered()
    model = NoisyConstantVelocity(8, 8, angle_std_deg=20.0, log_speed_std=0.3)
    past = np.stack([np.linspace(-7.0, 0.0, 8), np.linspace(0.0, 3.5, 8)], -1)[None].repeat(3, 0)
    same = sample_futures(model, past, 50, seed=3)
    np.testing.assert_array_equal(sample_futures(tempered(model, 1.0), past, 50, seed=3), same)
    cv = constant_velocity(past, 8)[:, None]
    np.testing.assert_allclose(sample_futures(tempered(model, 0.0), past, 50, seed=3), np.repeat(cv, 50, 1))
    spread = [np.abs(sample_futures(tempered(model, t), past, 50, seed=3) - cv).mean() for t in (0.5, 1.0)]
    assert 0 < spread[0] < spread[1]
    assert tempered(model, 0.5).kind == "noisy_cv" and tempered(model, 0.5).pred_len == 8
