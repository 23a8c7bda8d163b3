"""``intentnav benchmark eth-ucy-scene``: the paper's Table 1 on each ETH/UCY test scene, with
the scene's walkable mask as the segmentation and its homography as the camera, for the
checkpoints of the ``eth-ucy`` pieces (trained first where missing); and the same with the
mask combined with a prior learned from where people walked (``scene.prior``, combined by
"max": ground people walked counts as walkable whatever the mask says). The prior is causal:
for each window, the training recordings filmed at the same place (``SAME_PLACE``; none for
eth and hotel) and every position of the test recording observed up to the window's present,
nothing after. Pieces in ``<results>/eth_ucy_scene/runs/``, merged into ``eth_ucy_scene.json``
and ``.md``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.benchmarks import eth_ucy, runner
from intentnav.data.eth_ucy import SCENES
from intentnav.metrics import PROTOCOLS

SUITE = "eth_ucy_scene"
SCENE_FOOT_RADIUS = 0.5  # metres
# Fixed before any test run, not tuned: masks miss where people do walk (shop doors), so the
# prior may only lift the mask ("max"), with PriorConfig's default floor.
PRIOR_COMBINE = "max"
# The options ablation's footprint: a walker's half-width, fixed before any test run (the bags'
# 0.35 m is the chair's).
FOOTPRINT = 0.25  # metres
# The options ablation fuses at most about this many test windows per scene: whole moments, evenly
# spaced (univ's 24 334 windows would take an hour a seed for its eight options).
OPTIONS_WINDOWS = 3000


def option_moments(windows: Any, limit: int = OPTIONS_WINDOWS) -> np.ndarray:
    """Indices of the windows the options ablation fuses: every moment's windows (extras
    ``file`` and ``time``) when there are at most ``limit``, else every s-th moment's in time
    order, s = ceil(windows / limit)."""
    _, moment = np.unique(np.stack([windows.extras["file"], windows.extras["time"]], 1), axis=0, return_inverse=True)
    stride = max(1, -(-len(windows) // limit))
    return np.flatnonzero(moment.ravel() % stride == 0)


def options() -> dict[str, Any]:
    """The scene options beside the paper's rule that apply to a fixed camera over a walkable
    mask (name -> ``ablation.Option``): soft acceptance, the path check, the footprint, the
    prior (as in the "mask + prior" column) and all three together (the path at
    ``ablation.ALL``'s spacing, beta 1). No ground memory (one view holds the whole scene) and
    no occlusion awareness (a mask has no occluders)."""
    import dataclasses

    from intentnav.evaluation.ablation import ALL, PATH_SPACING, Option
    from intentnav.scene.prior import PriorConfig

    floor = PriorConfig().floor
    prior = Option(prior=PRIOR_COMBINE, prior_floor=floor)
    return {
        "paper": Option(),
        "no scene (beta 0)": Option(beta=0.0),
        "beta 0.5": Option(beta=0.5),
        "beta 2": Option(beta=2.0),
        f"path {PATH_SPACING:g} m": Option(path_spacing=PATH_SPACING),
        f"footprint {FOOTPRINT:g} m": Option(footprint=FOOTPRINT),
        f"prior {PRIOR_COMBINE} floor {floor:g}": prior,
        "all": dataclasses.replace(prior, path_spacing=ALL.path_spacing, footprint=FOOTPRINT),
    }


def on_mask(scene: Any, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (..., 2) metres -> (inside, blocked), each (...) bool: whether a point's
    nearest pixel lies in the image, and whether the scene's walkable mask calls it blocked
    (False outside the image: unknown)."""
    cam, walkable = scene.cameras[0], scene.maps[0] > 0.5
    pts = np.asarray(points, dtype=np.float64)
    pix, _, vis = cam.project(pts.reshape(-1, 2))
    uv = np.floor(np.where(vis[:, None], pix, 0.0) + 0.5).astype(np.int64)
    inside = vis & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    blocked = np.zeros(len(uv), dtype=bool)
    blocked[inside] = ~walkable[uv[inside, 1], uv[inside, 0]]
    return inside.reshape(pts.shape[:-1]), blocked.reshape(pts.shape[:-1])


def option_rows(motion: Any, adapter: Any, test: Any, scene: Any, seed: int = 0) -> dict[str, Any]:
    """Every option of ``options()`` on the test windows of ``option_moments``, fused moment by
    moment with the same seeds (paired rows): ``ablation.option_row`` per option, the share of
    true waypoints and segments on blocked mask pixels, and how many windows' true future leaves
    the image. The causal prior still learns from every position observed before each moment."""
    import dataclasses

    from intentnav.estimator import IntentEstimator
    from intentnav.evaluation import ablation
    from intentnav.fusion.rejection import FusionConfig
    from intentnav.metrics import scene_violations

    keep = option_moments(test)
    test = test.subset(keep)
    scene = dataclasses.replace(scene, cameras=tuple(scene.cameras[i] for i in keep), map_index=scene.map_index[keep])
    outside = ablation.out_of_view(test, scene)

    def blocked(points: np.ndarray) -> np.ndarray:
        return on_mask(scene, points)[1]

    timed = adapter.timed_positions("test")
    rows: dict[str, Any] = {}
    for name, o in options().items():
        trav = dataclasses.replace(o.traversability(scene.blind_zone), foot_radius=SCENE_FOOT_RADIUS)
        est = IntentEstimator(motion, None, trav, FusionConfig(k=eth_ucy.PROTOCOL["k"], seed=seed, beta=o.beta))
        base = mask_prior(adapter, scene, o.prior_floor) if o.prior else None
        samples, acceptance = ablation.fuse_by_moment(est, test, scene, seed, base, timed)
        rows[name] = ablation.option_row(samples, acceptance, test, outside, blocked)
    return {
        "rows": rows,
        "windows": len(test),
        "out_of_view_windows": int(outside.sum()),
        "truth_violations": scene_violations(test.future[:, None], test.past[:, -1], blocked),
    }


def mask_prior(adapter: Any, scene: Any, floor: float) -> Any:
    """A TrackPrior over the scene mask's world extent, holding the same-place recordings."""
    from intentnav.geometry.camera import unproject_ground
    from intentnav.scene.prior import PriorConfig, TrackPrior

    cam = scene.cameras[0]
    corners = np.array([[0, 0], [cam.width, 0], [0, cam.height], [cam.width, cam.height]], float)
    world, _ = unproject_ground(corners, cam.ground_to_pixel)
    lo, hi = world.min(0), world.max(0)
    prior = TrackPrior((lo[0], lo[1], hi[0], hi[1]), PriorConfig(floor=floor))
    for track in adapter.place_tracks():
        prior.add(track)
    return prior


def prior_vs_mask(prior: Any, scene: Any, test: Any) -> dict[str, float]:
    """How the prior at the end of the test recording compares with the walkable mask: the
    share of the mask's walkable and blocked ground the prior rates above 0.5, and of the true
    test positions on blocked mask pixels, the share the prior rates above 0.5."""
    from intentnav.geometry.camera import unproject_ground

    cam = scene.cameras[0]
    mask = scene.maps[0] > 0.5
    v, u = np.mgrid[0 : cam.height : 4, 0 : cam.width : 4]
    world, _ = unproject_ground(np.stack([u.ravel() + 0.5, v.ravel() + 0.5], axis=1), cam.ground_to_pixel)
    p = prior.lookup(world) > 0.5
    m = mask[v.ravel(), u.ravel()]
    pts = np.concatenate([test.past.reshape(-1, 2), test.future.reshape(-1, 2)])
    inside, on = on_mask(scene, pts)
    blocked = on[inside]
    on_blocked = pts[on]
    return {
        "walkable_rated_walked": float(p[m].mean()) if m.any() else float("nan"),
        "blocked_rated_walked": float(p[~m].mean()) if (~m).any() else float("nan"),
        "truth_on_blocked": float(blocked.mean()) if blocked.size else float("nan"),
        "truth_on_blocked_rated_walked": float((prior.lookup(on_blocked) > 0.5).mean())
        if len(on_blocked)
        else float("nan"),
    }


def scene_one(job: runner.Job) -> dict[str, Any]:
    """Table 1 with and without the walkable mask for one (scene, seed) checkpoint."""
    import dataclasses

    from intentnav.data.eth_ucy import EthUcy
    from intentnav.estimator import IntentEstimator
    from intentnav.evaluation import ablation
    from intentnav.evaluation.experiments import (
        calibration,
        evaluate,
        evaluate_with_scene,
        scene_calibration,
        scene_estimator,
    )
    from intentnav.io import write_json
    from intentnav.model.training import load_model
    from intentnav.scene.prior import PriorConfig

    runner.one_thread()
    ckpt = eth_ucy.checkpoint_path(job)
    if not ckpt.exists():
        eth_ucy.run_one(job)
    adapter = EthUcy(job["data"], job["scene"], eth_ucy.PROTOCOL["obs_len"], eth_ucy.PROTOCOL["pred_len"])
    test = adapter.load("test")
    scene = adapter.scene_inputs("test", test)
    est = scene_estimator(load_model(ckpt), scene, k=eth_ucy.PROTOCOL["k"], foot_radius=SCENE_FOOT_RADIUS)
    w0 = time.perf_counter()
    report, _, _ = evaluate_with_scene(est, test, scene, seed=0)
    # The spread without and with the mask, on the same windows (1000 draws, 1000 accepted)
    report["no_scene"]["calibration"] = calibration(est.motion, test, 0)
    report["with_scene"]["calibration"] = scene_calibration(est, test, scene, 0)
    # The mask with the causal prior (its seeds per moment, so not paired draw for draw with
    # with_scene; both are paired with no_scene only through the model and the windows).
    floor = PriorConfig().floor
    base = mask_prior(adapter, scene, floor)
    timed = adapter.timed_positions("test")
    est_prior = IntentEstimator(
        est.motion,
        None,
        dataclasses.replace(est.trav_cfg, prior_combine=PRIOR_COMBINE),
        est.fusion,
    )
    samples, _ = ablation.fuse_by_moment(est_prior, test, scene, 0, base, timed)
    report["with_prior"] = evaluate(samples, test)
    report["change_pct_prior"] = {
        proto: {
            m: 100.0 * (report["with_prior"]["metrics"][proto][m] / report["no_scene"]["metrics"][proto][m] - 1.0)
            for m in ("ade", "fde")
        }
        for proto in PROTOCOLS
    }
    end = base.copy()
    for rows in timed:
        end.add(rows[:, 1:])
    report["prior"] = {"combine": PRIOR_COMBINE, "floor": floor, "place_tracks": len(adapter.place_tracks())}
    report["prior"].update(prior_vs_mask(end, scene, test))
    for part in ("no_scene", "with_scene", "with_prior"):
        report[part].pop("curve")
    report["options"] = option_rows(est.motion, adapter, test, scene)
    record = {
        "model": job["model"],
        "scene": job["scene"],
        "seed": job["seed"],
        "checkpoint": str(ckpt),
        "foot_radius": SCENE_FOOT_RADIUS,
        "wall_s": time.perf_counter() - w0,
        **report,
    }
    write_json(
        record, runner.piece_path(job["results"], SUITE, eth_ucy.piece_name(job["model"], job["scene"], job["seed"]))
    )
    return record


def run(pieces: eth_ucy.Pieces) -> dict[str, Any]:
    """Evaluate the missing pieces (training their checkpoints where missing), then merge."""
    return eth_ucy.run_suite(SUITE, scene_one, merge, pieces)


def merge(results: Path) -> dict[str, Any]:
    """Aggregate the pieces into eth_ucy_scene.json and .md. A (scene, model) whose pieces are
    not on disk keeps the replaced table's row, marked as carried (as ``eth_ucy.merge``)."""
    import json

    from intentnav.evaluation import ablation
    from intentnav.scene.prior import PriorConfig

    path = Path(results) / f"{SUITE}.json"
    previous = json.loads(path.read_text())["scenes"] if path.exists() else {}
    recorded = runner.by_scene(runner.load_pieces(Path(results) / SUITE / "runs"), SCENES)
    per_scene: dict[str, Any] = {}
    for scene in SCENES:
        all_rs = recorded.get(scene, [])
        if not all_rs and scene not in previous:
            continue
        per_scene[scene] = {}
        for model in eth_ucy.MODELS:
            rs = [r for r in all_rs if r.get("model", "gan") == model]
            if not rs:
                if model in previous.get(scene, {}):
                    per_scene[scene][model] = {**previous[scene][model], "carried": True}
                continue
            entry: dict[str, Any] = {"seeds": sorted(r["seed"] for r in rs)}
            prior = all("with_prior" in r for r in rs)
            parts = ("no_scene", "with_scene", "with_prior") if prior else ("no_scene", "with_scene")
            for proto in PROTOCOLS:
                entry[proto] = {
                    part: {m: runner.stats([r[part]["metrics"][proto][m] for r in rs]) for m in ("ade", "fde")}
                    for part in parts
                }
                entry[proto]["change_pct"] = {
                    m: runner.stats([r["change_pct"][proto][m] for r in rs]) for m in ("ade", "fde")
                }
                if prior:
                    entry[proto]["change_pct_prior"] = {
                        m: runner.stats([r["change_pct_prior"][proto][m] for r in rs]) for m in ("ade", "fde")
                    }
            if prior:
                entry["prior"] = rs[0]["prior"]
            for key in ("acceptance_rate_mean", "proposals_mean", "capped_windows"):
                entry[key] = runner.stats([r["fusion"][key] for r in rs])
            entry["windows"] = rs[0]["with_scene"]["windows"]
            if all("calibration" in r["with_scene"] for r in rs):  # pieces from before it have none
                entry["calibration"] = {
                    part: {
                        c: runner.stats([r[part]["calibration"][c] for r in rs]) for c in ("kde_nll", "backwards_share")
                    }
                    for part in ("no_scene", "with_scene")
                }
            if all("options" in r for r in rs):
                names = list(rs[0]["options"]["rows"])
                entry["options"] = {n: ablation.summary([r["options"]["rows"][n] for r in rs]) for n in names}
                entry["options_windows"] = rs[0]["options"]["windows"]
                entry["out_of_view_windows"] = rs[0]["options"]["out_of_view_windows"]
                entry["truth_violations"] = rs[0]["options"]["truth_violations"]
            per_scene[scene][model] = entry
    table = {"protocol": eth_ucy.PROTOCOL, "foot_radius": SCENE_FOOT_RADIUS, "scenes": per_scene}
    lines = [
        "# ETH/UCY: the paper's Table 1 with real walkable maps",
        "",
        "Without scene information P(X~|X) vs with it P(X~|X,I): rejection sampling with the "
        "scene's walkable mask (oracle.png) as the segmentation and its homography as the camera. "
        "8 → 12 steps at 0.4 s, k = 20, ADE/FDE in metres, mean ± std over seeds (change: mean "
        "of the per-seed changes). Generated by `intentnav benchmark eth-ucy-scene`.",
        "",
        "*Mask + prior*: the mask combined (max) with the causal prior of where people walked "
        f"(floor {PriorConfig().floor:g}, the default; floor and combination fixed before any test run, not "
        "tuned). Its draws are seeded per moment, so it is paired with the other two columns "
        "only through the model and the windows.",
        "",
        "| scene | model | selection | ADE no scene | ADE mask | change | ADE mask + prior | change "
        "| FDE no scene | FDE mask | change | FDE mask + prior | change | acceptance (mask) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(p_: dict[str, Any], part: str, change: str, m: str) -> str:
        if part not in p_:
            return "- | -"
        return f"{runner.fmt(p_[part][m])} | {p_[change][m]['mean']:+.1f}%"

    for scene, models in per_scene.items():
        for j, (model, e) in enumerate(models.items()):
            for i, proto in enumerate(PROTOCOLS):
                p_ = e[proto]
                acc = f"{e['acceptance_rate_mean']['mean']:.3f}" if i == 0 else ""
                label = eth_ucy.LABELS[model] + (" †" if e.get("carried") else "")
                lines.append(
                    f"| {scene if i == j == 0 else ''} | {label if i == 0 else ''} "
                    f"| {proto.replace('min_k', 'min_20')} | {runner.fmt(p_['no_scene']['ade'])} "
                    f"| {cell(p_, 'with_scene', 'change_pct', 'ade')} "
                    f"| {cell(p_, 'with_prior', 'change_pct_prior', 'ade')} "
                    f"| {runner.fmt(p_['no_scene']['fde'])} | {cell(p_, 'with_scene', 'change_pct', 'fde')} "
                    f"| {cell(p_, 'with_prior', 'change_pct_prior', 'fde')} | {acc} |"
                )
    priors = [(sc, e["prior"]) for sc, models in per_scene.items() for e in list(models.values())[:1] if "prior" in e]
    if priors:
        lines += [
            "",
            "The prior against the walkable mask, at the end of each test recording: the share of the mask's "
            "walkable and of its blocked ground that the prior rates above 0.5, the share of true test positions "
            "on blocked mask pixels, and of those, the share the prior rates above 0.5.",
            "",
            "| scene | same-place training tracks | mask walkable, prior > 0.5 | mask blocked, prior > 0.5 "
            "| truth on blocked mask | of those, prior > 0.5 |",
            "|---|---|---|---|---|---|",
        ]
        for sc, pr in priors:
            lines.append(
                f"| {sc} | {pr['place_tracks']} | {pr['walkable_rated_walked']:.1%} | {pr['blocked_rated_walked']:.1%} "
                f"| {pr['truth_on_blocked']:.1%} | {pr['truth_on_blocked_rated_walked']:.1%} |"
            )
    calibrated = [
        (sc, m, e["calibration"]) for sc, ms in per_scene.items() for m, e in ms.items() if "calibration" in e
    ]
    if calibrated:
        lines += [
            "",
            "Calibration without and with the mask: Trajectron++'s KDE negative log-likelihood of the truth "
            "(nats; from 1000 proposals, and from 1000 accepted samples, on the same 300 test windows) and the "
            "share of samples heading more than 90° away from the last observed heading.",
            "",
            "| scene | model | KDE NLL no scene | KDE NLL mask | > 90° no scene | > 90° mask |",
            "|---|---|---|---|---|---|",
        ]
        for sc, model, c in calibrated:
            a, b = c["no_scene"], c["with_scene"]
            lines.append(
                f"| {sc} | {eth_ucy.LABELS[model]} | {runner.fmt(a['kde_nll'])} | {runner.fmt(b['kde_nll'])} "
                f"| {100 * a['backwards_share']['mean']:.1f} % | {100 * b['backwards_share']['mean']:.1f} % |"
            )
    if any(e.get("carried") for models in per_scene.values() for e in models.values()):
        lines += [
            "",
            "† Carried from the table this one replaced: that row's piece records (`eth_ucy_scene/runs/`) were not "
            "on the machine that merged this one.",
        ]
    lines += options_markdown(per_scene)
    lines.append("")
    runner.write_table(results, SUITE, table, "\n".join(lines))
    return table


def options_markdown(per_scene: dict[str, Any]) -> list[str]:
    """The options ablation's table (scene -> model -> merged entry with ``options``) and, when
    every scene has it, each option's five-scene average."""
    from intentnav.evaluation.ablation import ALL, PATH_SPACING

    have = [(sc, model, e) for sc, models in per_scene.items() for model, e in models.items() if "options" in e]
    if not have:
        return []
    seeds = sorted({x for _, _, e in have for x in e["seeds"]})
    lines = [
        "",
        "## Scene options beside the paper's rule",
        "",
        f"The same test windows fused moment by moment, every option with the same seeds (paired rows; seeds "
        f"{', '.join(map(str, seeds))}, means over seeds): soft acceptance (beta), the path to each waypoint "
        f"checked every {PATH_SPACING:g} m, a footprint of {FOOTPRINT:g} m (a walker's half-width) around each "
        f"checked point, the causal prior of the mask + prior column, and all three (the path every "
        f"{ALL.path_spacing:g} m, beta 1); "
        "ground memory and occlusion awareness do not apply to a fixed camera over a mask. Constants fixed before "
        f"any test run. Scenes with more than {OPTIONS_WINDOWS} test windows are fused on every s-th moment "
        "(their windows fused are counted below the table). min_20 is per agent; its change is against no scene "
        "(beta 0). In *all* the path check's and the footprint's points read the mask combined with the prior, "
        "as the waypoints do. "
        "Violations: accepted waypoints / segments (every 0.25 m) on pixels the walkable mask calls blocked; "
        "out-of-view: min_20 ADE on the windows whose true future leaves the image.",
        "",
        "| scene | model | option | random ADE / FDE | mean ADE / FDE | min_20 ADE / FDE | min_20 change ADE / FDE "
        "| acceptance | violations waypoints / segments | out-of-view min_20 ADE |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def change(o: dict[str, Any], base: dict[str, Any], m: str) -> float:
        return 100.0 * (o[f"min_k_per_agent_{m}"] / base[f"min_k_per_agent_{m}"] - 1.0)

    for sc, model, e in have:
        base = e["options"]["no scene (beta 0)"]
        for j, (name, o) in enumerate(e["options"].items()):
            lines.append(
                f"| {sc if j == 0 else ''} | {eth_ucy.LABELS[model] if j == 0 else ''} | {name} "
                f"| {o['random_ade']:.3f} / {o['random_fde']:.3f} | {o['mean_ade']:.3f} / {o['mean_fde']:.3f} "
                f"| {o['min_k_per_agent_ade']:.3f} / {o['min_k_per_agent_fde']:.3f} "
                f"| {change(o, base, 'ade'):+.1f} % / {change(o, base, 'fde'):+.1f} % | {o['acceptance_rate']:.3f} "
                f"| {o['violations_waypoints']:.2%} / {o['violations_segments']:.2%} "
                f"| {o['out_of_view_min_k_ade']:.3f} |"
            )
    lines += [
        "",
        "True futures on blocked mask pixels (waypoints / segments), and windows whose true future leaves the image "
        "of the windows fused: "
        + "; ".join(
            f"{sc} {e['truth_violations']['waypoints']:.2%} / {e['truth_violations']['segments']:.2%}, "
            f"{e['out_of_view_windows']} of {e['options_windows']}"
            for sc, e in {sc: e for sc, _, e in have}.items()
        )
        + ".",
    ]
    models = sorted({model for _, model, _ in have}, key=list(eth_ucy.MODELS).index)
    complete = [m for m in models if sum(1 for _, model, _ in have if model == m) == len(SCENES)]
    if complete:
        lines += [
            "",
            "Five-scene averages of the changes against no scene (min_20 per agent) and of the violations:",
            "",
            "| model | option | min_20 change ADE / FDE | scenes improved (ADE) | violations waypoints |",
            "|---|---|---|---|---|",
        ]
        for m in complete:
            es = [e for _, model, e in have if model == m]
            for j, name in enumerate(es[0]["options"]):
                ca = [change(e["options"][name], e["options"]["no scene (beta 0)"], "ade") for e in es]
                cf = [change(e["options"][name], e["options"]["no scene (beta 0)"], "fde") for e in es]
                viol = np.mean([e["options"][name]["violations_waypoints"] for e in es])
                lines.append(
                    f"| {eth_ucy.LABELS[m] if j == 0 else ''} | {name} | {np.mean(ca):+.1f} % / {np.mean(cf):+.1f} % "
                    f"| {sum(c < 0 for c in ca)} of {len(ca)} | {viol:.2%} |"
                )
    return lines
