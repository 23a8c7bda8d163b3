"""The reproduction report: its tables (``tables``), its sections and figures (``sections``),
its HTML (``html``) and publishing it (``publish``)."""

from intentnav.report.html import markdown_to_html
from intentnav.report.publish import publish, update_readme
from intentnav.report.sections import run_table, write_report
from intentnav.report.tables import (
    README_BLOCK,
    README_END,
    README_START,
    headline_markdown,
    summarise,
    table1_markdown,
)

__all__ = [
    "README_BLOCK",
    "README_END",
    "README_START",
    "headline_markdown",
    "markdown_to_html",
    "publish",
    "run_table",
    "summarise",
    "table1_markdown",
    "update_readme",
    "write_report",
]
