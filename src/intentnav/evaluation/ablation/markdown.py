"""The ablation's table as Markdown."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass


def table_markdown(rows: dict[str, dict[str, Any]], k: int, base: str = "no scene (beta 0)") -> list[str]:
    """The ablation table, one line per option (``rows``: option -> summary); changes of
    min_k against the ``base`` row."""
    b = rows[base]
    lines = [
        f"| option | random ADE / FDE | mean ADE / FDE | min_{k} ADE / FDE | min_{k} change ADE / FDE | acceptance "
        f"| violations waypoints / segments | out-of-view min_{k} ADE | truth scored 0 | recovered all / hidden |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, o in rows.items():
        ca = 100 * (o["min_k_per_agent_ade"] / b["min_k_per_agent_ade"] - 1)
        cf = 100 * (o["min_k_per_agent_fde"] / b["min_k_per_agent_fde"] - 1)
        viol = (
            f"{o['violations_waypoints']:.2%} / {o['violations_segments']:.2%}" if "violations_waypoints" in o else "-"
        )
        lines.append(
            f"| {name} | {o['random_ade']:.3f} / {o['random_fde']:.3f} | {o['mean_ade']:.3f} / {o['mean_fde']:.3f} "
            f"| {o['min_k_per_agent_ade']:.3f} / {o['min_k_per_agent_fde']:.3f} | {ca:+.1f} % / {cf:+.1f} % "
            f"| {o['acceptance_rate']:.3f} | {viol} | {o['out_of_view_min_k_ade']:.3f} | {o['truth_zero']:.2%} "
            f"| {o['truth_recovered']:.1%} / {o['truth_hidden_recovered']:.1%} |"
        )
    return lines
