"""Command-line interface: ``intentnav <command>`` or ``python -m intentnav <command>``.

Parsing and dispatch only: one module per group of commands (``train``, ``data``,
``segmentation``, ``reproduce``, ``online``, ``benchmark``), each with a ``register(sub)``
that adds its subcommands and the ``cmd_*`` functions they call; ``app`` builds the parser and
runs a command. Options of a frozen config dataclass are generated from its fields
(``fields.add_fields``: type, choices from ``Literal``, one-line help from the field's comment),
so a new field is a new flag with nothing to add here.

This module imports nothing heavy, so that Ctrl-C while the rest loads is one line too.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status (2: bad input, 130: interrupted)."""
    try:
        from intentnav.cli.app import main as run
    except KeyboardInterrupt:
        print("intentnav: interrupted", file=sys.stderr)
        return 130
    return run(argv)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command."""
    from intentnav.cli.app import build_parser as build

    return build()


def field_comments(cls: type) -> dict[str, Any]:
    """Each dataclass field's comment (see ``fields.field_comments``)."""
    from intentnav.cli.fields import field_comments as comments

    return comments(cls)


__all__ = ["build_parser", "field_comments", "main"]
