"""Table 1 and the headline table of a reproduce run's results, with the rerun intervals."""

from __future__ import annotations

from typing import Any

import numpy as np

# The paper's Table 1 (Katuwandeniya et al.), CARLA wheelchair data: (no scene, scene).
PAPER_TABLE = {
    "random": {"ade": (1.8844, 1.6094), "fde": (4.0259, 3.3507)},
    "mean": {"ade": (1.6020, 1.3617), "fde": (3.3489, 2.7988)},
    "min_k": {"ade": (0.5406, 0.5079), "fde": (0.7416, 0.6700)},
}
SELECTIONS = (("random", "random"), ("mean", "mean"), ("min_k", "min_k_per_agent"))
README_BLOCK = "reproduce-results"
README_START, README_END = f"<!-- {README_BLOCK}:start -->", f"<!-- {README_BLOCK}:end -->"


# Two-sided 95 % Student t quantiles by degrees of freedom (1.96 beyond the table).
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}


def interval(values: np.ndarray) -> list[float]:
    """[mean, half-width] of the 95 % prediction interval for the mean of as many seeds
    rerun elsewhere: t(n-1) x s x sqrt(2/n). Runs are bit-identical only on one machine; on
    another, training drifts like a fresh draw of seeds, so a rerun's mean is a new sample of
    the same distribution (one seed: no interval, half-width NaN)."""
    n = len(values)
    if n < 2:
        return [float(np.mean(values)), float("nan")]
    half = T95.get(n - 1, 1.96) * float(np.std(values, ddof=1)) * float(np.sqrt(2.0 / n))
    return [float(np.mean(values)), half]


def _violations(summary: dict[str, Any], truth: dict[str, float] | None) -> str:
    """The sentence on a Table 1's violation rates (empty for results without them)."""
    v = summary["violations"]
    if len(v) < 2 or truth is None:
        return ""
    return (
        f" Waypoints on ground the simulated world calls not traversable: {v['no_scene']:.2%} of the "
        f"scene-free samples, {v['with_scene']:.2%} of the accepted ones (the true futures: "
        f"{truth['waypoints']:.2%})."
    )


def summarise(model: dict[str, Any], source: str = "builtin") -> dict[str, Any]:
    """Mean and 95 % interval (``interval``) over seeds of Table 1 (per-agent protocols) for
    one model's results (``results["models"][name]``) and one scene source."""
    seeds = list(model["seeds"].values())
    table: dict[str, Any] = {}
    for name, proto in SELECTIONS:
        row: dict[str, Any] = {}
        for m in ("ade", "fde"):
            a = np.array([s[source]["no_scene"]["metrics"][proto][m] for s in seeds])
            b = np.array([s[source]["with_scene"]["metrics"][proto][m] for s in seeds])
            row[m] = {
                "no_scene": interval(a),
                "scene": interval(b),
                "change_pct": interval(100 * (b / a - 1)),
            }
        table[name] = row
    acc = [s[source]["fusion"]["acceptance_rate_mean"] for s in seeds]
    props = [s[source]["fusion"]["proposals_mean"] for s in seeds]
    capped = [s[source]["fusion"]["capped_windows"] for s in seeds]
    calib = [s["calibration"] for s in seeds if "calibration" in s]
    # the scene-compliant samples' calibration (reproduce scores the built-in source's; older results have none)
    calib_scene = [s[source]["with_scene"]["calibration"] for s in seeds if "calibration" in s[source]["with_scene"]]
    # results from before the violations were measured have none
    violations = {
        key: float(np.mean([s[source][key]["violations"]["waypoints"] for s in seeds]))
        for key in ("no_scene", "with_scene")
        if all("violations" in s[source][key] for s in seeds)
    }

    def spread(values: list[float | None]) -> list[float] | None:
        kept = [v for v in values if v is not None]
        return interval(np.array(kept)) if kept else None

    return {
        "table": table,
        "acceptance_rate": float(np.mean(acc)),
        "proposals": float(np.mean(props)),
        "capped_windows": float(np.mean(capped)),
        "violations": violations,
        "seeds": len(seeds),
        "calibration": {
            part: {
                "kde_nll": spread([c["kde_nll"] for c in cs]),
                "backwards_share": spread([c["backwards_share"] for c in cs]),
            }
            for part, cs in (("no_scene", calib), ("scene", calib_scene))
        },
    }


def _pm(v: list[float], pct: bool = False) -> str:
    unit = "%" if pct else ""
    sign = "+" if pct else ""
    digits = 1 if pct else 3
    if not np.isfinite(v[1]):
        return f"{v[0]:{sign}.{digits}f}{unit}"
    return f"{v[0]:{sign}.{digits}f}{unit} ± {v[1]:.{digits}f}{unit}"


NAMES = {
    "gan": "the paper's GAN",
    "flow": "intentnav's flow",
    "noisy_cv": "noisy constant velocity",
    "cv": "constant velocity (k = 1)",
}


def table1_markdown(results: dict[str, Any], model: str = "gan") -> str:
    """Table 1 for one proposal: ours (built-in segmenter), the oracle ablation and the
    paper's numbers."""
    m_res = results["models"][model]
    ours, oracle = summarise(m_res, "builtin"), summarise(m_res, "oracle")
    lines = [
        "| | selection | no scene P(X̃\\|X) | scene P(X̃\\|X,I) | improvement | oracle-segmentation "
        "improvement | paper: no scene | paper: scene | paper: improvement |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in ("ade", "fde"):
        for i, (name, _) in enumerate(SELECTIONS):
            r, o = ours["table"][name][m], oracle["table"][name][m]
            pa, pb = PAPER_TABLE[name][m]
            label = {"min_k": f"min_{results['k']}"}.get(name, name)
            lines.append(
                f"| {m.upper() + ' (m)' if i == 0 else ''} | {label} | {_pm(r['no_scene'])} | {_pm(r['scene'])} "
                f"| {_pm(r['change_pct'], True)} | {o['change_pct'][0]:+.1f}% | {pa:.3f} | {pb:.3f} "
                f"| {100 * (pb / pa - 1):+.1f}% |"
            )
    return "\n".join(lines)


def headline_markdown(results: dict[str, Any]) -> str:
    """Every proposal side by side on the test bag (built-in segmenter): ADE / FDE per
    selection without and with scene information, and the calibration of the proposals."""
    lines = [
        f"| proposal | seeds | scene | random ADE / FDE (m) | mean ADE / FDE (m) | min_{results['k']} ADE / FDE (m) "
        "| KDE NLL (nats) | samples > 90° off heading |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in NAMES:
        if name not in results["models"]:
            continue
        s = summarise(results["models"][name], "builtin")
        for part, label in (("no_scene", "no"), ("scene", "yes")):
            cells = " | ".join(
                f"{_pm(s['table'][sel]['ade'][part])} / {_pm(s['table'][sel]['fde'][part])}" for sel, _ in SELECTIONS
            )
            c = s["calibration"][part]
            first = part == "no_scene"
            # a deterministic model has no density; with scene, results from before it was measured
            nll = _pm(c["kde_nll"]) if c["kde_nll"] is not None else ("–" if first else "")
            back = "" if c["backwards_share"] is None else f"{100 * c['backwards_share'][0]:.1f} %"
            lines.append(
                f"| {NAMES[name] if first else ''} | {s['seeds'] if first else ''} | {label} | {cells} "
                f"| {nll} | {back} |"
            )
    return "\n".join(lines)
