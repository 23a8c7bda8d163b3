"""``intentnav benchmark scene-options``: the scene model's options beside the paper's rule, on
``intentnav reproduce``'s test bag (or, with ``--split val``, its validation bag, where the
options' constants are chosen), its models and its built-in segmentation. Writes
``<results>/scene_options[_val].{json,md}``.

Options (each against the paper's rule on the same windows, seeds and proposals):
- ``path`` (``TraversabilityConfig.path_spacing``): each segment between waypoints checked too;
- ``memory`` (``scene.memory.GroundMemory``): waypoints outside the view scored from what the
  earlier frames of the bag saw there;
- ``occlusion`` (``TraversabilityConfig.occlusion``): waypoints behind the free-space boundary
  count as unseen, not blocked;
- ``prior`` (``scene.prior.TrackPrior``): where the training bags' rider went, combined with
  the segmentation (``prior_combine``);
- ``beta`` (``FusionConfig.beta``): soft acceptance with probability L^beta, the trade-off
  curve from beta = 0 (no scene: the proposals) through 1 (the paper's) to 2;
- ``all``: every option on, beta as chosen on the validation bag.
Windows are fused one by one in time order with per-window seeds shared by every option, so
the rows are paired (their paper row differs from Table 1's, whose draws are batched).
Per option: ADE/FDE of the random, mean and min_k selections, the acceptance rate, the
*violation rate* that only a simulator can measure (the share of accepted waypoints, and of
their segments checked every 0.25 m, on ground the simulated world calls not traversable),
min_k ADE on the windows whose true future leaves the camera's view, and how the option scores
the *true* futures: the share of true waypoints it scores 0, and of those the paper's rule
scores 0, the share it recovers (scores above 0).

Beside the table: how often the simulated rider passes behind something (true waypoints the
ground-truth labels show hidden behind a non-ground object), and a check of the free-space
boundary against the bag's depth images (the boundary's ground distance from the camera
geometry against the depth the simulator rendered at that pixel; depth is never an input).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.runner import one_thread, write_table
from intentnav.errors import ConfigError

PATH_SPACING = 0.25  # metres


@dataclass(frozen=True)
class Option:
    """What one row changes against the paper's rule."""

    path_spacing: float = 0.0
    beta: float = 1.0
    memory: bool = False
    occlusion: bool = False
    occlusion_margin: float = 0.5
    prior: str = ""  # "" (none) or TraversabilityConfig.prior_combine
    prior_floor: float = 0.2


# Chosen on the validation bag (`--split val`, see benchmarks/results/scene_options_val.md):
CHOSEN = Option(
    path_spacing=PATH_SPACING, memory=True, occlusion=True, occlusion_margin=0.5, prior="product", prior_floor=0.2
)


def options(split: str) -> dict[str, Option]:
    """Option name -> Option; "paper" is the paper's rule. The validation bag also gets the
    grids its constants are chosen from."""
    c = CHOSEN
    out = {
        "paper": Option(),
        "no scene (beta 0)": Option(beta=0.0),
        "beta 0.5": Option(beta=0.5),
        "beta 2": Option(beta=2.0),
        f"path {PATH_SPACING:g} m": Option(path_spacing=PATH_SPACING),
        "memory": Option(memory=True),
        f"occlusion {c.occlusion_margin:g} m": Option(occlusion=True, occlusion_margin=c.occlusion_margin),
        f"prior {c.prior} floor {c.prior_floor:g}": Option(prior=c.prior, prior_floor=c.prior_floor),
        "all": c,
        "all, beta 0.5": replace(c, beta=0.5),
    }
    if split == "val":
        for m in (0.25, 1.0):
            out[f"occlusion {m:g} m"] = Option(occlusion=True, occlusion_margin=m)
        for mode in ("fallback", "max", "product"):
            for floor in (0.05, 0.2, 0.5):
                out[f"prior {mode} floor {floor:g}"] = Option(prior=mode, prior_floor=floor)
        out["all, beta 2"] = replace(c, beta=2.0)
        out["all but prior"] = replace(c, prior="")
    return out


def training_prior(train: Any, floor: float) -> Any:
    """The prior of where the training bags' rider went: each training window's current
    position (windows are one step apart, so these are the drives' tracks), bag by bag."""
    from intentnav.scene.prior import PriorConfig, TrackPrior

    bags = train.extras["bag"]
    tracks = [train.past[bags == b, -1] for b in np.unique(bags)]
    return TrackPrior.from_tracks(tracks, PriorConfig(floor=floor))


def fuse_in_time_order(
    est: Any, windows: Any, scene: Any, seed: int, memory: Any, prior: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rejection sampling window by window in time order (window i seeded seed * 100003 + i,
    the same for every option: paired comparisons). With ``memory``, each window sees a
    GroundMemory of the frames of the windows before it. Returns samples (W, k, N, 2), each
    window's acceptance rate (W,) and the scene likelihood of each true waypoint (W, N)."""
    from intentnav.scene.traversability import waypoint_likelihood

    samples = np.zeros((len(windows), est.fusion.k, windows.pred_len, 2))
    acceptance = np.zeros(len(windows))
    truth = np.zeros((len(windows), windows.pred_len))
    free = scene.free_space if est.trav_cfg.occlusion else None
    for i in np.argsort(windows.extras["time"], kind="stable"):
        current = windows.past[i, -1]
        truth[i] = waypoint_likelihood(
            (windows.future[i] - current)[None, None],
            scene.cameras[i].relative_to(current)[None],
            scene.maps,
            scene.map_index[i : i + 1],
            est.trav_cfg,
            memory,
            current[None],
            free,
            prior,
        )[0, 0]
        res = est.estimate_batch(
            windows.past[i : i + 1],
            scene.maps,
            [scene.cameras[i]],
            scene.map_index[i : i + 1],
            seed=seed * 100_003 + int(i),
            memory=memory,
            free_space=free,
            prior=prior,
        )
        samples[i], acceptance[i] = res.samples[0], res.acceptance_rate[0]
        if memory is not None:
            memory.add(scene.map(i), scene.cameras[i], float(windows.extras["time"][i]))
    return samples, acceptance, truth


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


def _occluded_states(
    args: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], free: np.ndarray, margin: float
) -> np.ndarray:
    """(N,) bool: the true waypoints (``args``: offsets, homographies, maps, map index of one
    window, as waypoint_likelihood takes them) hidden behind a non-ground object by ``free``,
    the ground-truth labels' boundary."""
    from intentnav.scene.traversability import TraversabilityConfig, waypoint_likelihood

    # With outside_value 1 an occluded waypoint scores max(pixel, 1) = 1 and a visible
    # non-traversable one 0: the difference to the unaware rule marks the occluded ones.
    aware = TraversabilityConfig(occlusion=True, occlusion_margin=margin, outside_value=1.0)
    a = waypoint_likelihood(*args, cfg=aware, free_space=free)[0, 0]
    b = waypoint_likelihood(*args, cfg=TraversabilityConfig(outside_value=1.0))[0, 0]
    return np.asarray(a > b)


def depth_check(bag: Path, windows: Any, scene: Any) -> dict[str, Any]:
    """The free-space boundary's depth from the camera geometry against the bag's rendered
    depth at the boundary pixel, over every column of every window's frame that has a
    boundary below the horizon. Depth (along the optical axis, metres) is only compared."""
    from rosbags.highlevel import AnyReader

    from intentnav.data.rosmsgs import Topics, decode_image, typestore

    topics = Topics()
    stamps, depths = [], []
    with AnyReader([Path(bag)], default_typestore=typestore()) as reader:
        conns = [c for c in reader.connections if c.topic.startswith(topics.depth)]
        if not conns:
            return {"available": False}
        for conn, _, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            if conn.msgtype.endswith("CompressedImage"):  # compressedDepth: uint16 millimetres, 0 = none
                mm = decode_image(bytes(msg.data), str(msg.format)).astype(np.float64)
                depths.append(np.where(mm > 0, mm / 1000.0, np.nan))
            else:
                depths.append(decode_image(bytes(msg.data), f"raw:{msg.encoding}:{msg.height}:{msg.width}"))
    stamps_a = np.asarray(stamps)
    rel, used = [], 0
    seen: set[int] = set()
    for i in range(len(windows)):
        m = int(scene.map_index[i])
        if m in seen:
            continue
        seen.add(m)
        j = int(np.argmin(np.abs(stamps_a - windows.extras["time"][i])))
        if abs(stamps_a[j] - windows.extras["time"][i]) > 0.05:
            continue
        cam = scene.cameras[i]
        ref = cam.t[:2]
        g = cam.relative_to(ref)
        rows = scene.free_space[m]
        cols = np.flatnonzero(rows >= 0)
        h = np.linalg.inv(g) @ np.stack([cols, rows[cols] + 0.5, np.ones(len(cols))])
        ok = np.abs(h[2]) > 1e-12
        ground = h[:2, ok] / h[2, ok]
        z = g[2] @ np.vstack([ground, np.ones(ground.shape[1])])
        front = z > 0.1
        d_img = depths[j][rows[cols[ok][front]].astype(int), cols[ok][front]]
        good = np.isfinite(d_img) & (d_img > 0)
        rel.append((z[front][good] - d_img[good]) / d_img[good])
        used += 1
    r = np.concatenate(rel) if rel else np.zeros(0)
    return {
        "available": True,
        "frames": used,
        "columns": int(r.size),
        "median_abs_rel": float(np.median(np.abs(r))) if r.size else float("nan"),
        "within_10pct": float((np.abs(r) <= 0.1).mean()) if r.size else float("nan"),
    }


def run(
    results: Path,
    reproduce_out: Path,
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4),
    model: str = "flow",
    split: str = "test",
    segmentation: Path | None = None,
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
    if split not in ("val", "test"):
        raise ConfigError(f"scene-options runs on the val or the test bag, not {split!r}")
    one_thread()
    world = build_world(WorldConfig(**json.loads(stage.read_text())["inputs"]["record"]["world"]))
    ds = BagDataset(out / "dataset" / "cache")
    windows = ds.load(split)
    seg = Path(segmentation) if segmentation is not None else out / "segment"
    scene = ds.scene_inputs(split, windows, seg / "builtin")
    oracle = ds.scene_inputs(split, windows, seg / "oracle")
    if scene.free_space is None or oracle.free_space is None:
        raise ConfigError(f"{seg}: no free-space rows (free_{split}.npy); re-run `intentnav segment` into it")
    train = ds.load("train")
    outside = out_of_view(windows, scene.cameras)
    k = 20
    hidden = np.zeros((len(windows), windows.pred_len), dtype=bool)
    for i in range(len(windows)):
        cur = windows.past[i, -1]
        args = (
            (windows.future[i] - cur)[None, None],
            oracle.cameras[i].relative_to(cur)[None],
            oracle.maps,
            oracle.map_index[i : i + 1],
        )
        hidden[i] = _occluded_states(args, oracle.free_space, CHOSEN.occlusion_margin)
    meta = json.loads((out / "dataset" / "cache" / "meta.json").read_text())
    bag = out / "simulate" / "bags" / Path(meta["splits"][split]["bags"][0]["bag"]).name  # the split's bag, here
    table: dict[str, Any] = {
        "model": model,
        "split": split,
        "seeds": list(seeds),
        "k": k,
        "windows": len(windows),
        "out_of_view_windows": int(outside.sum()),
        "hidden_truth": {
            "waypoints": float(hidden.mean()),
            "windows": float(hidden.any(1).mean()),
        },
        "truth_violations": scene_violations(windows.future[:, None], windows.past[:, -1], world.blocked),
        "depth_check": depth_check(bag, windows, scene) if bag.exists() else {"available": False},
    }
    priors: dict[float, Any] = {}
    rows: dict[str, list[dict[str, Any]]] = {}
    paper_truth = None
    for seed in seeds:
        motion = load_model(out / model / f"seed{seed}" / "best.pt")
        for name, o in options(split).items():
            trav = TraversabilityConfig(
                blind_zone=scene.blind_zone,
                path_spacing=o.path_spacing,
                occlusion=o.occlusion,
                occlusion_margin=o.occlusion_margin,
                prior_combine=o.prior or "fallback",
            )
            est = IntentEstimator(motion, None, trav, FusionConfig(k=k, seed=seed, beta=o.beta))
            prior = None
            if o.prior:
                if o.prior_floor not in priors:
                    priors[o.prior_floor] = training_prior(train, o.prior_floor)
                prior = priors[o.prior_floor]
            samples, acceptance, truth = fuse_in_time_order(
                est, windows, scene, seed, GroundMemory() if o.memory else None, prior
            )
            if name == "paper":
                paper_truth = truth
            assert paper_truth is not None
            zero = paper_truth <= 0
            rep = evaluate(samples, windows)
            sub = evaluate(samples[outside], windows.subset(np.flatnonzero(outside))) if outside.any() else None
            rows.setdefault(name, []).append(
                {
                    "seed": seed,
                    "metrics": rep["metrics"],
                    "acceptance_rate": float(acceptance.mean()),
                    "violations": scene_violations(samples, windows.past[:, -1], world.blocked),
                    "out_of_view_min_k_ade": None if sub is None else sub["metrics"]["min_k_per_agent"]["ade"],
                    "truth_zero": float((truth <= 0).mean()),
                    "truth_recovered": float((truth[zero] > 0).mean()) if zero.any() else float("nan"),
                    "truth_hidden_recovered": float((truth[hidden & zero] > 0).mean())
                    if (hidden & zero).any()
                    else float("nan"),
                }
            )
            print(f"seed {seed} {name}: min_{k} ADE {rep['metrics']['min_k_per_agent']['ade']:.3f}", flush=True)
    table["truth_zero_paper"] = float((paper_truth <= 0).mean()) if paper_truth is not None else float("nan")
    table["options"] = {name: _summary(r) for name, r in rows.items()}
    lines = _markdown(table)
    write_table(results, "scene_options" + ("_val" if split == "val" else ""), table, "\n".join(lines))
    print("\n".join(lines))
    return table


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    def mean(get: Any) -> float:
        vals = [get(r) for r in runs if get(r) is not None and np.isfinite(get(r))]
        return float(np.mean(vals)) if vals else float("nan")

    out: dict[str, Any] = {"runs": runs}
    for proto in ("random", "mean", "min_k_per_agent"):
        for m in ("ade", "fde"):
            out[f"{proto}_{m}"] = mean(lambda r, p=proto, mm=m: r["metrics"][p][mm])
    for key in ("acceptance_rate", "out_of_view_min_k_ade", "truth_zero", "truth_recovered", "truth_hidden_recovered"):
        out[key] = mean(lambda r, kk=key: r[kk])
    out["violations_waypoints"] = mean(lambda r: r["violations"]["waypoints"])
    out["violations_segments"] = mean(lambda r: r["violations"]["segments"])
    return out


def _markdown(t: dict[str, Any]) -> list[str]:
    k = t["k"]
    tv, hid, dc = t["truth_violations"], t["hidden_truth"], t["depth_check"]
    base = t["options"]["no scene (beta 0)"]
    bag = "validation" if t["split"] == "val" else "test"
    lines = [
        "# Scene options beside the paper's rule" + (" (validation bag)" if t["split"] == "val" else ""),
        "",
        f"`intentnav reproduce`'s {bag} bag ({t['windows']} windows, {t['out_of_view_windows']} whose true future "
        f"leaves the camera's view), its {t['model']} models (seeds {', '.join(map(str, t['seeds']))}; means over "
        f"seeds), the built-in segmentation, k = {k}, windows fused one by one in time order (paired rows). "
        f"Violations: accepted waypoints / segments (every {PATH_SPACING:g} m) on ground the simulated world calls "
        f"not traversable (the ground truth itself: {tv['waypoints']:.2%} / {tv['segments']:.2%}). Truth scored 0: "
        f"the share of true waypoints the option scores 0 (the paper's rule: {t['truth_zero_paper']:.2%}); "
        "recovered: of those the paper's rule scores 0, the share scored above 0 (all / those hidden behind an "
        "occluder). Changes are against no scene (beta 0). Generated by `intentnav benchmark scene-options"
        + (" --split val" if t["split"] == "val" else "")
        + "`.",
        "",
        f"The rider passes behind something (true waypoints hidden behind a non-ground object by the ground-truth "
        f"labels, beyond the occluder's foot by more than {CHOSEN.occlusion_margin:g} m): {hid['waypoints']:.2%} of "
        f"true waypoints, in {hid['windows']:.1%} of windows.",
    ]
    if dc.get("available"):
        lines.append(
            f"Free-space boundary against the bag's depth images: over {dc['columns']} columns of {dc['frames']} "
            f"frames, the geometric depth of the occluder's foot is within 10 % of the rendered depth in "
            f"{dc['within_10pct']:.1%} (median |error| {dc['median_abs_rel']:.1%})."
        )
    lines += [
        "",
        f"| option | random ADE / FDE | mean ADE / FDE | min_{k} ADE / FDE | min_{k} change ADE / FDE | acceptance "
        f"| violations waypoints / segments | out-of-view min_{k} ADE | truth scored 0 | recovered all / hidden |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, o in t["options"].items():
        ca = 100 * (o["min_k_per_agent_ade"] / base["min_k_per_agent_ade"] - 1)
        cf = 100 * (o["min_k_per_agent_fde"] / base["min_k_per_agent_fde"] - 1)
        lines.append(
            f"| {name} | {o['random_ade']:.3f} / {o['random_fde']:.3f} | {o['mean_ade']:.3f} / {o['mean_fde']:.3f} "
            f"| {o['min_k_per_agent_ade']:.3f} / {o['min_k_per_agent_fde']:.3f} | {ca:+.1f} % / {cf:+.1f} % "
            f"| {o['acceptance_rate']:.3f} | {o['violations_waypoints']:.2%} / {o['violations_segments']:.2%} "
            f"| {o['out_of_view_min_k_ade']:.3f} | {o['truth_zero']:.2%} "
            f"| {o['truth_recovered']:.1%} / {o['truth_hidden_recovered']:.1%} |"
        )
    lines.append("")
    return lines
