"""How far a point predictor of the past alone gets on the wheelchair's validation bag, against
constant velocity: a bound for the flow's mean-of-samples target (DEVELOPERS.md).

    python benchmarks/point_bound.py <reproduce out>/dataset/cache mse 30000
    python benchmarks/point_bound.py <reproduce out>/dataset/cache ade 60000
    python benchmarks/point_bound.py <reproduce out>/dataset/cache mse 10000 --kinematics

A 3-layer MLP (width 256) in the flow's canonical frame, trained with flip and time reversal,
Adam with a one-cycle schedule, seed 0, one thread. ``mse`` (squared error) estimates the
conditional mean, which a calibrated sampler's mean of samples estimates too; ``ade`` (Euclidean
distance) estimates the spatial median. ``--kinematics`` adds the chair's odometry kinematics
(as ``FlowConfig.kinematics`` reads them) to the inputs and turns time reversal off. Prints one
JSON line: ADE / FDE (metres) and the ratio to constant velocity's ADE on the validation bag.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from intentnav.data.factory import make_adapter
from intentnav.data.statistics import constant_velocity
from intentnav.data.windows import WindowSet
from intentnav.model.flow import canonical_rotation, kinematics_canonical, to_canonical


def canonical(
    d: WindowSet, reverse: bool, kinematics: bool
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, np.ndarray, np.ndarray]:
    """Canonical past and future (float32), canonical kinematics ((W, 0) without them),
    rotations and origins of the windows (and, with ``reverse``, of their time reversals)."""
    full = np.concatenate([d.past, d.future], 1)
    if reverse:
        full = np.concatenate([full, full[:, ::-1]])
    past, fut = full[:, : d.obs_len], full[:, d.obs_len :]
    rot = canonical_rotation(past)
    as_t = lambda x: torch.tensor(to_canonical(x, past[:, -1], rot), dtype=torch.float32)  # noqa: E731
    kin = torch.zeros(len(past), 0)
    if kinematics:
        assert d.kinematics is not None, "this cache has no kinematics"
        kin = torch.tensor(kinematics_canonical(d.kinematics, rot), dtype=torch.float32)
    return as_t(past), as_t(fut), kin, rot, past[:, -1]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("cache", type=Path)
    p.add_argument("loss", choices=("mse", "ade"))
    p.add_argument("steps", type=int)
    p.add_argument("--kinematics", action="store_true", help="add the odometry kinematics (time reversal off)")
    a = p.parse_args()
    torch.set_num_threads(1)
    adapter = make_adapter("bags", a.cache)
    train, val = adapter.load("train"), adapter.load("val")
    past, fut, kin, _, _ = canonical(train, reverse=not a.kinematics, kinematics=a.kinematics)
    vpast, _, vkin, vrot, vorigin = canonical(val, reverse=False, kinematics=a.kinematics)
    # the flow's units: cos and sin as they are, rate and speed by their training RMS
    kscale = torch.cat([torch.ones(2), kin[:, 2:].pow(2).mean(0).sqrt().clamp_min(1e-3)])[: kin.shape[1]]
    mirror = torch.tensor([1.0, -1.0, -1.0, 1.0])[: kin.shape[1]]  # the flip: sine and rate change sign
    m, n = train.obs_len, train.pred_len
    scale = float(fut.pow(2).mean().sqrt())
    torch.manual_seed(0)
    h = 256
    net = torch.nn.Sequential(
        torch.nn.Linear(2 * m + kin.shape[1], h), torch.nn.SiLU(), torch.nn.Linear(h, h), torch.nn.SiLU(),
        torch.nn.Linear(h, h), torch.nn.SiLU(), torch.nn.Linear(h, 2 * n),
    )  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, 1e-3, total_steps=a.steps)
    gen = torch.Generator().manual_seed(0)
    for _ in range(a.steps):
        idx = torch.randint(len(past), (256,), generator=gen)
        sign = torch.where(torch.rand(256, generator=gen) < 0.5, -1.0, 1.0)
        flip = torch.stack([torch.ones_like(sign), sign], -1)[:, None]
        x, y = past[idx] * flip, fut[idx] * flip
        k = torch.where(sign[:, None] < 0, kin[idx] * mirror, kin[idx]) / kscale
        err = (net(torch.cat([(x / scale).reshape(256, -1), k], 1)).reshape(256, n, 2) * scale - y).pow(2).sum(-1)
        loss = err.mean() if a.loss == "mse" else (err + 1e-6).sqrt().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        inputs = torch.cat([(vpast / scale).reshape(len(vpast), -1), vkin / kscale], 1)
        out = (net(inputs).reshape(len(vpast), n, 2) * scale).double().numpy()
    pred = np.einsum("bji,btj->bti", vrot, out) + vorigin[:, None]
    e = np.linalg.norm(pred - val.future, axis=-1)
    cv = np.linalg.norm(constant_velocity(val.past, n) - val.future, axis=-1)
    print(
        json.dumps(
            {
                "loss": a.loss,
                "steps": a.steps,
                "kinematics": a.kinematics,
                "ade": round(float(e.mean()), 3),
                "fde": round(float(e[:, -1].mean()), 3),
                "cv_ade": round(float(cv.mean()), 3),
                "ratio_to_cv": round(float(e.mean() / cv.mean()), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
