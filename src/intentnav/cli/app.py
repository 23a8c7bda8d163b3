"""The parser of every command, and ``main``: parse, check the output files, dispatch, and
turn the project's errors and interruptions into one line and an exit status."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from intentnav.cli.benchmark import register as register_benchmark
from intentnav.cli.data import register as register_data
from intentnav.cli.fields import Parser
from intentnav.cli.online import register as register_online
from intentnav.cli.reproduce import register as register_reproduce
from intentnav.cli.segmentation import register as register_segmentation
from intentnav.cli.train import register as register_train
from intentnav.errors import IntentNavError, Interrupted, one_line

# Commands whose --out is one file (the others' --out is a folder, checked by its owner).
FILE_OUT = ("predict", "prior", "carla-record")


def build_parser() -> argparse.ArgumentParser:
    from intentnav import __version__

    parser = Parser(prog="intentnav", description="Multi-modal, scene-compliant user intention estimation.")
    parser.add_argument("--version", action="version", version=f"intentnav {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for register in (register_train, register_data, register_reproduce, register_segmentation, register_online):
        register(sub)
    register_benchmark(sub, cli=(main, build_parser))
    return parser


def _check_file_outputs(args: argparse.Namespace) -> None:
    """Refuse an output file that could not be written, or that exists and was not written by
    intentnav (unless --force), before the work that would fill it."""
    from intentnav.io import require_output_file

    files = [getattr(args, name, None) for name in ("json", "video")]
    if args.command in FILE_OUT:
        files.append(args.out)
    for path in files:
        if path is not None:
            require_output_file(path, force=bool(getattr(args, "force", False)))


def main(argv: list[str] | None = None) -> int:
    held: list[Callable[[], None]] = []  # release_locks, once intentnav.io is imported
    try:
        from intentnav.io import release_locks, start_command

        held.append(release_locks)
        start_command()
        args = build_parser().parse_args(argv)
        _check_file_outputs(args)
        return int(args.func(args))
    except IntentNavError as exc:
        print(f"intentnav: error: {one_line(str(exc), 2000)}", file=sys.stderr)
        return 2
    except OSError as exc:  # the file system refused a path the user gave (too long, no access, ...)
        where = f"{one_line(str(exc.filename), 200)}: " if exc.filename else ""
        print(f"intentnav: error: {where}{exc.strerror or one_line(str(exc))}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(f"intentnav: interrupted: {exc}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("intentnav: interrupted", file=sys.stderr)
        return 130
    finally:
        for release in held:
            release()
