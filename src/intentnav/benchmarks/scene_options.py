"""``intentnav benchmark scene-options``: the scene model's options beside the paper's rule, on
``intentnav reproduce``'s test bag, its models and its built-in segmentation. Writes
``<results>/scene_options.{json,md}``.

Options (each against the paper's rule on the same windows, seeds and proposals):
- ``path`` (``TraversabilityConfig.path_spacing``): each segment between waypoints checked too;
- ``beta`` (``FusionConfig.beta``): soft acceptance with probability L^beta, the trade-off
  curve from beta = 0 (the proposals) through 1 (the paper's) to 2;
- ``memory`` (``scene.memory.GroundMemory``): waypoints outside the view scored from what the
  earlier frames of the bag saw there; and memory with the path check.
Windows are fused one by one in time order with per-window seeds shared by every option, so
the rows are paired (their paper row differs from Table 1's, whose draws are batched).
Per option: ADE/FDE of the random, mean and min_k selections, the acceptance rate, and the
*violation rate* that only a simulator can measure: the share of accepted waypoints, and of
their segments (checked every 0.25 m), on ground the simulated world says is not traversable
(inside an object or off the paved area); and min_k ADE on the windows whose true future leaves
the camera's view.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.runner import one_thread, write_table
from intentnav.errors import ConfigError

BETAS = (0.0, 0.5, 1.0, 2.0)
PATH_SPACING = 0.25  # metres


def options() -> dict[str, dict[str, Any]]:
    """Option name -> overrides of TraversabilityConfig (path_spacing), FusionConfig (beta)
    and ``memory`` (a GroundMemory of the earlier frames); "paper" is the paper's rule."""
    path = {"path_spacing": PATH_SPACING}
    out: dict[str, dict[str, Any]] = {"paper": {}, f"path {PATH_SPACING:g} m": path, "memory": {"memory": True}}
    for b in BETAS:
        if b != 1.0:
            out[f"beta {b:g}"] = {"beta": b}
    out[f"memory + path {PATH_SPACING:g} m"] = {"memory": True, **path}
    return out


def fuse_in_time_order(est: Any, windows: Any, scene: Any, seed: int, memory: Any) -> tuple[np.ndarray, np.ndarray]:
    """Rejection sampling window by window in time order (window i seeded seed * 100003 + i,
    the same for every option: paired comparisons). With ``memory``, each window sees a
    GroundMemory of the frames of the windows before it. Returns samples (W, k, N, 2) and
    each window's acceptance rate (W,)."""
    samples = np.zeros((len(windows), est.fusion.k, windows.pred_len, 2))
    acceptance = np.zeros(len(windows))
    for i in np.argsort(windows.extras["time"], kind="stable"):
        res = est.estimate_batch(
            windows.past[i : i + 1],
            scene.maps,
            [scene.cameras[i]],
            scene.map_index[i : i + 1],
            seed=seed * 100_003 + int(i),
            memory=memory,
        )
        samples[i], acceptance[i] = res.samples[0], res.acceptance_rate[0]
        if memory is not None:
            memory.add(scene.map(i), scene.cameras[i], float(windows.extras["time"][i]))
    return samples, acceptance


def out_of_view(windows: Any, cameras: Any) -> np.ndarray:
    """(W,) bool: the true future has a waypoint outside the camera's view (not at the foot,
    not in the blind zone below the image)."""
    res = []
    for i in range(len(windows)):
        cam = cameras[i]
        pix, _, vis = cam.project(windows.future[i])
        below = np.isfinite(pix).all(-1) & (pix[:, 1] >= cam.height - 0.5)
        near = np.linalg.norm(windows.future[i] - windows.past[i, -1], axis=-1) <= 0.5
        res.append(bool((~(vis | below | near)).any()))
    return np.array(res)


def run(
    results: Path, reproduce_out: Path, seeds: tuple[int, ...] = (0, 1, 2, 3, 4), model: str = "flow"
) -> dict[str, Any]:
    from intentnav.data.rosbag import BagDataset
    from intentnav.estimator import IntentEstimator
    from intentnav.evaluation.experiments import evaluate
    from intentnav.fusion.rejection import FusionConfig
    from intentnav.metrics import scene_violations
    from intentnav.model.training import load_model
    from intentnav.scene.memory import GroundMemory
    from intentnav.scene.traversability import TraversabilityConfig
    from intentnav.sim.world import WorldConfig, build_world

    out = Path(reproduce_out)
    stage = out / "simulate" / "stage.json"
    if not stage.is_file():
        raise ConfigError(f"{out}: no `intentnav reproduce` output (missing {stage})")
    one_thread()
    world = build_world(WorldConfig(**json.loads(stage.read_text())["inputs"]["record"]["world"]))
    ds = BagDataset(out / "dataset" / "cache")
    test = ds.load("test")
    scene = ds.scene_inputs("test", test, out / "segment" / "builtin")
    outside = out_of_view(test, scene.cameras)
    k = 20
    table: dict[str, Any] = {"model": model, "seeds": list(seeds), "k": k, "windows": len(test)}
    table["out_of_view_windows"] = int(outside.sum())
    table["truth_violations"] = scene_violations(test.future[:, None], test.past[:, -1], world.blocked)
    rows: dict[str, list[dict[str, Any]]] = {}
    for seed in seeds:
        motion = load_model(out / model / f"seed{seed}" / "best.pt")
        for name, over in options().items():
            trav = TraversabilityConfig(blind_zone=scene.blind_zone, path_spacing=over.get("path_spacing", 0.0))
            fusion = dataclasses.replace(FusionConfig(k=k, seed=seed), beta=over.get("beta", 1.0))
            est = IntentEstimator(motion, None, trav, fusion)
            samples, acceptance = fuse_in_time_order(
                est, test, scene, seed, GroundMemory() if over.get("memory") else None
            )
            rep = evaluate(samples, test)
            sub = evaluate(samples[outside], test.subset(np.flatnonzero(outside))) if outside.any() else None
            viol = scene_violations(samples, test.past[:, -1], world.blocked)
            rows.setdefault(name, []).append(
                {
                    "seed": seed,
                    "metrics": rep["metrics"],
                    "acceptance_rate": float(acceptance.mean()),
                    "violations": viol,
                    "out_of_view_min_k_ade": None if sub is None else sub["metrics"]["min_k_per_agent"]["ade"],
                }
            )
    table["options"] = {name: _summary(r) for name, r in rows.items()}
    lines = _markdown(table)
    write_table(results, "scene_options", table, "\n".join(lines))
    print("\n".join(lines))
    return table


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    def mean(get: Any) -> float:
        vals = [get(r) for r in runs if get(r) is not None]
        return float(np.mean(vals)) if vals else float("nan")

    out: dict[str, Any] = {"runs": runs}
    for proto in ("random", "mean", "min_k_per_agent"):
        for m in ("ade", "fde"):
            out[f"{proto}_{m}"] = mean(lambda r, p=proto, mm=m: r["metrics"][p][mm])
    out["acceptance_rate"] = mean(lambda r: r["acceptance_rate"])
    out["violations_waypoints"] = mean(lambda r: r["violations"]["waypoints"])
    out["violations_segments"] = mean(lambda r: r["violations"]["segments"])
    out["out_of_view_min_k_ade"] = mean(lambda r: r["out_of_view_min_k_ade"])
    return out


def _markdown(t: dict[str, Any]) -> list[str]:
    k = t["k"]
    tv = t["truth_violations"]
    lines = [
        "# Scene options beside the paper's rule",
        "",
        f"`intentnav reproduce`'s test bag ({t['windows']} windows, {t['out_of_view_windows']} whose true future "
        f"leaves the camera's view), its {t['model']} models (seeds {', '.join(map(str, t['seeds']))}; means over "
        f"seeds), the built-in segmentation, k = {k}. Violations: accepted waypoints / segments (every "
        f"{PATH_SPACING:g} m) on ground the simulated world calls not traversable (the ground truth itself: "
        f"{tv['waypoints']:.2%} / {tv['segments']:.2%}). Generated by `intentnav benchmark scene-options`.",
        "",
        f"| option | random ADE / FDE | mean ADE / FDE | min_{k} ADE / FDE | acceptance | violations waypoints "
        f"/ segments | out-of-view min_{k} ADE |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, o in t["options"].items():
        lines.append(
            f"| {name} | {o['random_ade']:.3f} / {o['random_fde']:.3f} | {o['mean_ade']:.3f} / {o['mean_fde']:.3f} "
            f"| {o['min_k_per_agent_ade']:.3f} / {o['min_k_per_agent_fde']:.3f} | {o['acceptance_rate']:.3f} "
            f"| {o['violations_waypoints']:.2%} / {o['violations_segments']:.2%} | {o['out_of_view_min_k_ade']:.3f} |"
        )
    lines.append("")
    return lines
