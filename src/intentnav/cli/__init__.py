"""Command-line interface: ``intentnav <command>`` or ``python -m intentnav <command>``.

Parsing and dispatch only: one module per group of commands (``train``, ``data``,
``segmentation``, ``reproduce``, ``online``, ``benchmark``), each with a ``register(sub)``
that adds its subcommands and the ``cmd_*`` functions they call. Options of a frozen config
dataclass are generated from its fields (``fields.add_fields``: type, choices from
``Literal``, one-line help from the field's comment), so a new field is a new flag with
nothing to add here.
"""

from intentnav.cli.app import build_parser, main
from intentnav.cli.fields import field_comments

__all__ = ["build_parser", "field_comments", "main"]
