"""Checks of what users pass in, done once at the public boundary (estimator, samplers,
configs, adapters): each either returns the value in its canonical form or raises the
project's own error with a one-line message saying what is wrong.

Limits: positions within ``MAX_COORDINATE`` metres of the world origin (UTM northings are
below 10^7 m); consecutive positions at most ``MAX_STEP`` metres apart (50 m/s at 0.5 s
steps: faster is not a person or a wheelchair); seeds in [0, 2^63).
"""

from __future__ import annotations

import dataclasses
import numbers
import typing
from typing import Any

import numpy as np

from intentnav.errors import ConfigError, DataError

MAX_COORDINATE = 1e7  # metres
MAX_STEP = 25.0  # metres between consecutive positions
MAX_SEED = 2**63 - 1


def seed(value: object, name: str = "seed") -> int:
    """A whole number in [0, 2^63) (bools and floats refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be a whole number, got {value!r}")
    if not 0 <= int(value) <= MAX_SEED:
        raise ConfigError(f"{name} must be in [0, 2^63), got {value}")
    return int(value)


def whole(value: object, name: str, low: int = 1, high: int | None = None) -> int:
    """A whole number in [low, high] (bools and floats refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be a whole number, got {value!r}")
    v = int(value)
    if v < low or (high is not None and v > high):
        raise ConfigError(f"{name} must be in [{low}, {'inf' if high is None else high}], got {v}")
    return v


def number(value: object, name: str, low: float = -np.inf, high: float = np.inf, open_low: bool = False) -> float:
    """A finite real number in [low, high] (or (low, high] with ``open_low``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(float(value)):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    if v < low or v > high or (open_low and v == low):
        raise ConfigError(f"{name} must be in {'(' if open_low else '['}{low:g}, {high:g}], got {v:g}")
    return v


def positions(past: object, shape: tuple[int | None, ...], name: str = "past") -> np.ndarray:
    """Float64 positions of ``shape`` (None: any length) whose last axis is (x, y) metres:
    finite, within MAX_COORDINATE of the origin, consecutive ones at most MAX_STEP apart
    (along the second-to-last axis)."""
    try:
        a = np.asarray(past, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be an array of numbers ({exc})") from exc
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape, strict=True)):
        want = " x ".join("n" if s is None else str(s) for s in shape)
        raise DataError(f"{name} must be ({want}) metres, got shape {a.shape}")
    if a.size == 0:
        raise DataError(f"{name} is empty")
    if not np.isfinite(a).all():
        raise DataError(f"{name} has non-finite positions")
    if np.abs(a).max() > MAX_COORDINATE:
        raise DataError(f"{name} has positions more than {MAX_COORDINATE:g} m from the origin")
    step = np.linalg.norm(np.diff(a, axis=-2), axis=-1) if a.shape[-2] > 1 else np.zeros(1)
    if step.max() > MAX_STEP:
        raise DataError(f"{name} has consecutive positions {step.max():.3g} m apart (more than {MAX_STEP:g} m)")
    return a


def traversability(maps: object, name: str = "traversability map") -> np.ndarray:
    """P(traversable) maps (..., H, W): float in [0, 1] (returned as float32), uint8 meaning
    P x 255 (returned as is; a uint8 map whose maximum is 1 is refused as ambiguous: 0/1
    probabilities or 1/255?), or bool (returned as float32)."""
    try:
        a = np.asarray(maps)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be an (H, W) array ({exc})") from exc
    if a.ndim < 2 or a.size == 0:
        raise DataError(f"{name} must be non-empty (..., H, W), got shape {a.shape}")
    if a.dtype == np.bool_:
        return a.astype(np.float32)
    if a.dtype == np.uint8:
        if a.size and int(a.max()) == 1:
            raise DataError(
                f"{name} is uint8 with maximum 1: ambiguous (uint8 means P x 255); pass bool or float in [0, 1]"
            )
        return a
    if not np.issubdtype(a.dtype, np.floating):
        raise DataError(f"{name} must be float in [0, 1], uint8 (P x 255) or bool, got {a.dtype}")
    if not np.isfinite(a).all() or a.min() < 0 or a.max() > 1:
        raise DataError(f"{name} must hold probabilities in [0, 1]")
    return a.astype(np.float32, copy=False)


_FIELDS: dict[type, tuple[dict[str, Any], dict[str, tuple[Any, ...]]]] = {}


def _fields(cls: type) -> tuple[dict[str, Any], dict[str, tuple[Any, ...]]]:
    """A config class's field defaults and its ``Literal`` fields' choices, once per class:
    resolving type hints costs half a millisecond, and configs are built per estimate."""
    if cls not in _FIELDS:
        defaults = {
            f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[operator]
            for f in dataclasses.fields(cls)
        }
        literals = {
            name: typing.get_args(hint)
            for name, hint in typing.get_type_hints(cls).items()
            if typing.get_origin(hint) is typing.Literal and name in defaults
        }
        _FIELDS[cls] = defaults, literals
    return _FIELDS[cls]


def in_ranges(cfg: object) -> None:
    """Check that bool, str and tuple fields hold those types, ``Literal`` fields one of their
    choices, and every field named in ``type(cfg).RANGES`` ({field: (low, high)}, inclusive;
    whole numbers where the field's default is an int, finite reals otherwise; tuples element
    by element), raising ConfigError naming the first field out of range."""
    defaults, literals = _fields(type(cfg))
    for name, default in defaults.items():  # flags, names, tuples and nested configs keep their type
        value = getattr(cfg, name)
        if dataclasses.is_dataclass(default) and not isinstance(value, type(default)):
            raise ConfigError(f"{name} must be a {type(default).__name__}, got {value!r}")
        for kind in (bool, str, tuple):
            if isinstance(default, kind) and not isinstance(value, kind):
                raise ConfigError(f"{name} must be a {kind.__name__}, got {value!r}")
        if (
            isinstance(default, tuple)
            and default
            and isinstance(default[0], str)
            and not all(isinstance(v, str) for v in value)
        ):
            raise ConfigError(f"{name} must be names, got {value!r}")
    for name, choices in literals.items():
        if getattr(cfg, name) not in choices:
            raise ConfigError(f"{name} must be one of {', '.join(map(str, choices))}, got {getattr(cfg, name)!r}")
    for name, (low, high) in getattr(type(cfg), "RANGES", {}).items():
        value, default = getattr(cfg, name), defaults[name]
        integral = isinstance(default[0] if isinstance(default, tuple) else default, int)
        for v in value if isinstance(value, tuple) else (value,):
            if integral:
                whole(v, name, int(low), None if high == np.inf else int(high))
            else:
                number(v, name, low, high)


def describe(low: float, high: float) -> str:
    """``[low, high]`` as the CLI's help shows it (``>= low`` without an upper bound)."""

    def fmt(x: float) -> str:
        return str(x) if isinstance(x, int) else f"{x:g}"  # a seed's bound 2**63 - 1 in full, not 9.2e+18

    return f">= {fmt(low)}" if high == np.inf else f"{fmt(low)} to {fmt(high)}"
