"""``intentnav benchmark scene-options``: the scene model's options beside the paper's rule
(``evaluation.ablation``: what each option is and what is measured), on ``intentnav
reproduce``'s test bag (or, with ``--split val``, its validation bag, where the options'
constants are chosen), its flow or GAN models (seeds as given, means over them) and its
built-in segmentation. Writes ``<results>/scene_options[_val][_gan].{json,md}``.

Beside the table: how often the simulated rider passes behind something (true waypoints the
ground-truth labels show hidden behind a non-ground object that is not a structure), and a check of the free-space
boundary against the bag's depth images (the boundary's depth from the camera geometry
against the depth the simulator rendered at that pixel; depth is never an input).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks.runner import one_thread, write_table
from intentnav.errors import ConfigError
from intentnav.layout import ReproduceLayout, segment_free_rows

K = 20  # samples per window


def depth_check(bag: Path, windows: Any, scene: Any) -> dict[str, Any]:
    """The free-space boundary's depth from the camera geometry against the bag's rendered
    depth at the boundary pixel, over every column of every window's frame that has a
    boundary below the horizon. Depth (along the optical axis, metres) is only compared."""
    from rosbags.highlevel import AnyReader

    from intentnav.data.rosmsgs import Topics, decode_image, typestore
    from intentnav.geometry.camera import unproject_ground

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
        rows = scene.free_space[m]
        cols = np.flatnonzero(rows >= 0)
        _, z = unproject_ground(np.stack([cols, rows[cols] + 0.5], axis=1), cam.relative_to(cam.t[:2]))
        front = z > 0.1  # NaN (the ray misses the ground) compares False
        d_img = depths[j][rows[cols[front]].astype(int), cols[front]]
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
    jobs: int = 1,
) -> dict[str, Any]:
    """The table (see the module docstring); ``jobs`` processes share the seeds' options."""
    from intentnav.data.bags.cache import BagDataset
    from intentnav.evaluation import ablation
    from intentnav.metrics import scene_violations
    from intentnav.process import map_with_progress
    from intentnav.viz.figures import beta_figure

    out = Path(reproduce_out)
    stage = ReproduceLayout(out).stage_record("simulate")
    if not stage.is_file():
        raise ConfigError(f"{out}: no `intentnav reproduce` output (missing {stage})")
    if split not in ("val", "test"):
        raise ConfigError(f"scene-options runs on the val or the test bag, not {split!r}")
    one_thread()
    world = ablation.reproduce_world(out)
    ds = BagDataset(ReproduceLayout(out).cache)
    windows = ds.load(split)
    seg = Path(segmentation) if segmentation is not None else ReproduceLayout(out).stage("segment")
    scene = ds.scene_inputs(split, windows, seg / "builtin")
    oracle = ds.scene_inputs(split, windows, seg / "oracle")
    if scene.free_space is None or oracle.free_space is None:
        raise ConfigError(
            f"{seg}: no free-space rows ({segment_free_rows(seg, split).name}); re-run `intentnav segment` into it"
        )
    hidden = ablation.hidden_truth(windows, oracle, ablation.HIDDEN_MARGIN)
    bag = ReproduceLayout(out).bags / Path(ds.meta["splits"][split]["bags"][0]["bag"]).name  # the split's bag, here
    k = K
    table: dict[str, Any] = {
        "model": model,
        "split": split,
        "seeds": list(seeds),
        "k": k,
        "windows": len(windows),
        "out_of_view_windows": int(ablation.out_of_view(windows, scene).sum()),
        "hidden_truth": {"waypoints": float(hidden.mean()), "windows": float(hidden.any(1).mean())},
        "truth_violations": scene_violations(windows.future[:, None], windows.past[:, -1], world.blocked),
        "depth_check": depth_check(bag, windows, scene) if bag.exists() else {"available": False},
    }
    names = list(ablation.options(split, model))
    work = [
        (str(out), str(seg), split, model, seed, K, part, i == 0, ())
        for seed in seeds
        for i, part in enumerate(ablation.split_options(names, 2 if jobs > 1 else 1))
    ]
    total = sum(len(w[6]) for w in work)
    got = map_with_progress(
        ablation.run_reproduce_part, work, jobs, total, f"scene options on the {split} bag", "option"
    )
    rows: dict[str, list[dict[str, Any]]] = {}
    for seed in seeds:  # in the options' own order, seed by seed
        mine = {name: row for w, (part, _) in zip(work, got, strict=True) if w[4] == seed for name, row in part.items()}
        for name in names:
            rows.setdefault(name, []).append(mine[name])
    table["options"] = {name: ablation.summary(r) for name, r in rows.items()}
    name = "scene_options" + ("_val" if split == "val" else "") + ("" if model == "flow" else f"_{model}")
    beta_figure(
        ablation.beta_sweep(table["options"]),
        Path(results) / f"{name}_beta.png",
        f"soft acceptance on the {split} bag, {model}, means over seeds {', '.join(map(str, seeds))}",
    )
    lines = _markdown(table)
    figure = f"Soft acceptance's trade-off (the rows that change only beta): ![beta]({name}_beta.png)"
    write_table(results, name, table, "\n".join([*lines, figure, ""]))
    if split == "test" and model == "flow" and Path(results).resolve() == Path("benchmarks/results").resolve():
        from intentnav.io import replace_block

        head = (
            "Measured by `intentnav benchmark scene-options` on `reproduce`'s test bag (its flow models, means "
            f"over seeds {', '.join(map(str, seeds))}; k = {k}, per-agent min_k, changes against no scene; "
            "`benchmarks/results/scene_options.md`); not typed."
        )
        replace_block(
            Path("docs/scene-options.md"), "scene-options-results", head + "\n\n" + "\n".join(lines[4:]).strip()
        )
    print("\n".join(lines))
    return table


def _markdown(t: dict[str, Any]) -> list[str]:
    from intentnav.evaluation import ablation

    k = t["k"]
    tv, hid, dc = t["truth_violations"], t["hidden_truth"], t["depth_check"]
    paper = t["options"]["paper"]
    val = t["split"] == "val"
    lines = [
        "# Scene options beside the paper's rule" + (" (validation bag)" if val else ""),
        "",
        f"`intentnav reproduce`'s {'validation' if val else 'test'} bag ({t['windows']} windows, "
        f"{t['out_of_view_windows']} whose true future leaves the camera's view), its {t['model']} models (seeds "
        f"{', '.join(map(str, t['seeds']))}; means over seeds), the built-in segmentation, k = {k}, windows fused "
        f"one by one in time order (paired rows). Violations: accepted waypoints / segments (every "
        f"{ablation.PATH_SPACING:g} m) on ground the simulated world calls not traversable (the ground truth "
        f"itself: {tv['waypoints']:.2%} / {tv['segments']:.2%}). Truth scored 0: the share of true waypoints the "
        f"option scores 0 (the paper's rule: {paper['truth_zero']:.2%}); recovered: of those the paper's rule "
        "scores 0, the share scored above 0 (all / those hidden behind an occluder). min_k is per agent; its "
        "change is against no scene (beta 0). Generated by `intentnav benchmark scene-options"
        + (" --split val" if val else "")
        + "`.",
        "",
        f"The rider passes behind something (true waypoints the ground-truth labels show hidden behind a non-ground "
        f"object that is not a structure, more than {ablation.HIDDEN_MARGIN:g} m beyond the occluder's "
        f"foot): {hid['waypoints']:.2%} of true waypoints, in {hid['windows']:.1%} of windows.",
    ]
    combination, grid_centre = ablation.COMBINATIONS[t["model"]], ablation.GRID_CENTRES[t["model"]]
    lines.append(f"*all*: {combination.describe()}.")
    if val:
        centre = "*all*" if grid_centre == combination else f"*centre* ({grid_centre.describe()})"
        lines[-1] += (
            f' The rows "centre, ..." and "centre but ..." move one constant at a time from the grid\'s centre, '
            f'{centre}, and *all* is the best of them by the rule "no selection (random, mean, min_k) worse than the '
            "paper's rule, then the best min_k\"."
        )
    if dc.get("available"):
        lines.append(
            f"Free-space boundary against the bag's depth images: over {dc['columns']} columns of {dc['frames']} "
            f"frames, the geometric depth of the occluder's foot is within 10 % of the rendered depth in "
            f"{dc['within_10pct']:.1%} (median |error| {dc['median_abs_rel']:.1%})."
        )
    return [*lines, "", *ablation.table_markdown(t["options"], k), ""]
