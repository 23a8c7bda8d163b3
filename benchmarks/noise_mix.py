"""Joint min_20 on the ETH/UCY *validation* splits with per-agent and per-window noise.

    python benchmarks/noise_mix.py --runs /work/runs12 [--data ../shared/data/eth_ucy]

For each leave-one-out scene: its seed-0 flow checkpoint (``<runs>/flow/<scene>_s0/best.pt``,
from ``intentnav benchmark eth-ucy``) and noisy constant velocity fitted on the same validation
split, sampled once with every agent drawing its own noise and once with the agents of a
window sharing it. Used to choose ``noise_mix`` (DEVELOPERS.md); writes
``benchmarks/results/noise_mix_val.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from intentnav.data.eth_ucy import DEFAULT_ROOT, SCENES, EthUcy
from intentnav.io import write_text
from intentnav.metrics import evaluate_samples
from intentnav.model.baselines import NoisyConstantVelocity, fit_noisy_cv
from intentnav.model.motion import MotionModel, sample_futures
from intentnav.model.training import load_model


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--runs", type=Path, required=True)
    p.add_argument("--data", default=str(DEFAULT_ROOT))
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/noise_mix_val.md"))
    a = p.parse_args()
    torch.set_num_threads(1)
    lines = [
        "# Noise mixing on the ETH/UCY validation splits",
        "",
        "Joint min_20 ADE / FDE (Social-GAN's protocol) in metres on each leave-one-out training's "
        "validation split (never the test scene), seed-0 flow, noise seed 0. Written by "
        "`python benchmarks/noise_mix.py --runs <runs>`; not typed.",
        "",
        "| held-out scene | model | per-agent noise | per-window noise | change of ADE |",
        "|---|---|---|---|---|",
    ]
    for scene in SCENES:
        val = EthUcy(a.data, scene, 8, 12).load("val")
        flow = load_model(a.runs / "flow" / f"{scene}_s0" / "best.pt")
        ncv = fit_noisy_cv(val, 20, 0)
        for name, make in (
            ("flow", lambda mix, m=flow: _with_mix(m, mix)),
            ("noisy CV", lambda mix, m=ncv: NoisyConstantVelocity(8, 12, m.angle_std_deg, m.log_speed_std, mix)),
        ):
            cells = []
            for mix in ("agent", "window"):
                s = sample_futures(make(mix), val.past, 20, seed=0, group=val.group)
                cells.append(evaluate_samples(s, val.future, val.group)["min_k_joint_window"])
            change = 100 * (cells[1]["ade"] / cells[0]["ade"] - 1)
            pair = [f"{c['ade']:.3f} / {c['fde']:.3f}" for c in cells]
            lines.append(f"| {scene} | {name} | {pair[0]} | {pair[1]} | {change:+.1f} % |")
            print(lines[-1], flush=True)
    write_text("\n".join(lines) + "\n", a.out)


def _with_mix(model: MotionModel, mix: str) -> MotionModel:
    model.cfg = model.cfg.replace(noise_mix=mix)  # type: ignore[attr-defined]
    return model


if __name__ == "__main__":
    main()
