"""Options generated from frozen config dataclasses: each field becomes a flag, with its type,
``Literal`` choices, valid range and the one-line comment beside it as help."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import inspect
import io
import math
import tokenize
import types
import typing
from collections.abc import Callable
from typing import Any

from intentnav.checks import describe


@functools.cache
def field_comments(cls: type) -> dict[str, str]:
    """Each field's comment in the class source: the one after it on its line, else the
    comment lines right above it."""
    source = inspect.getsource(cls)
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    lines = source.splitlines()
    out: dict[str, str] = {}
    for no, line in enumerate(lines, start=1):
        name = line.strip().split(":", 1)[0]
        if not line.startswith("    ") or line.startswith("     ") or not name.isidentifier() or ":" not in line:
            continue
        if no in comments and not line.strip().startswith("#"):
            out[name] = comments[no]
            continue
        above: list[str] = []
        j = no - 1
        while j in comments and lines[j - 1].strip().startswith("#"):
            above.insert(0, comments[j])
            j -= 1
        if above:
            out[name] = " ".join(above)
    return out


def _flag(name: str, rename: Callable[[str], str] | None) -> str:
    return "--" + (rename(name) if rename else name).replace("_", "-")


def add_fields(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    skip: tuple[str, ...] = (),
    rename: Callable[[str], str] | None = None,
    defaults: dict[str, Any] | None = None,
) -> None:
    """One option per field of the dataclass ``cls`` (nested dataclasses and ``skip`` left
    out). Options default to None, meaning the config's own default (shown in the help);
    ``defaults`` overrides what the help shows for a command with other defaults."""
    hints = typing.get_type_hints(cls)
    helps = field_comments(cls)
    ranges = getattr(cls, "RANGES", {})
    for f in dataclasses.fields(cls):
        if f.name in skip or dataclasses.is_dataclass(hints[f.name]):
            continue
        tp = hints[f.name]
        args = typing.get_args(tp)
        if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
            tp = next(a for a in args if a is not type(None))
            args = typing.get_args(tp)
        default = (defaults or {}).get(f.name, f.default)
        valid = f"; {describe(*ranges[f.name])}" if f.name in ranges else ""
        text = f"{helps.get(f.name, f.name.replace('_', ' '))} (default {default}{valid})"
        kw: dict[str, Any] = {"default": None, "help": text, "dest": f.name}
        origin = typing.get_origin(tp)
        if tp is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif origin is typing.Literal:
            kw.update(choices=list(args), type=type(args[0]))
        elif origin is tuple:
            kw.update(type=args[0], nargs="+" if args[-1] is Ellipsis else len(args))
        else:
            kw["type"] = tp
        parser.add_argument(_flag(f.name, rename), **kw)


def config_from(args: argparse.Namespace, cls: type, base: Any = None, **fixed: Any) -> Any:
    """``cls`` built from the options that were given; the rest keep their defaults, or
    ``base``'s values when given (a preset)."""
    given = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(cls)
        if f.name not in fixed and getattr(args, f.name, None) is not None
    }
    given = {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}
    return base.replace(**given, **fixed) if base is not None else cls(**given, **fixed)


def ranged(kind: type, low: float, high: float = math.inf) -> Callable[[str], Any]:
    """An argparse type: a ``kind`` (int or float) in [low, high], refused before any work."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'a whole number' if kind is int else 'a number'}"
            ) from None
        if not low <= value <= high or (kind is float and not math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"{text} is outside {describe(low, high)}")
        return value

    parse.__name__ = kind.__name__
    return parse


SEED = ranged(int, 0, 2**63 - 1)


class Parser(argparse.ArgumentParser):
    """Errors in one line (the usage stays in --help)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"intentnav: error: {self.prog}: {message}\n")
