"""The generated inputs of ``benchmark fuzz``: one hypothesis strategy per input kind, the command
lines it tries (each with inputs that do not exist, so no long work can start) and bag bytes."""

from __future__ import annotations

from typing import Any

import numpy as np


# -- strategies ----------------------------------------------------------------------------
def strategies(parser: Any = None) -> dict[str, Any]:
    """Hypothesis strategies per input kind: tuples of arguments for the ``Cases`` method
    (``parser``: the command line's parser, for the ``cli`` kind)."""
    from hypothesis import strategies as st
    from hypothesis.extra import numpy as hnp

    floats = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True, width=64),
        st.floats(-1e8, 1e8),
        st.floats(-30, 30),
    )
    floats32 = st.floats(allow_nan=True, allow_infinity=True, width=32)
    seeds = st.one_of(st.integers(-5, 2**70), st.floats(-2, 2), st.booleans(), st.none())
    walk = hnp.arrays(np.float64, st.tuples(st.integers(0, 3), st.integers(0, 10), st.integers(1, 3)), elements=floats)
    base_walk = st.tuples(st.floats(-1e7, 1e7), st.floats(-1e7, 1e7)).map(
        lambda o: np.cumsum(np.random.default_rng(1).normal(0, 0.5, (1, 8, 2)), axis=1) + np.array(o)
    )
    pasts = st.one_of(walk, base_walk, base_walk.map(lambda a: a * 1e3))
    map_dtypes = st.sampled_from([np.float32, np.float64, np.uint8, np.bool_, np.int32, np.float16])
    maps: Any = st.one_of(
        map_dtypes.flatmap(lambda dt: hnp.arrays(dt, st.tuples(st.integers(0, 3), st.integers(0, 5)))),
        map_dtypes.flatmap(lambda dt: hnp.arrays(dt, (48, 64))),
        st.just(np.ones((48, 64), np.uint8)),
        st.lists(st.lists(st.floats(-1, 2), min_size=1, max_size=3), min_size=1, max_size=3),
    )
    kmat = st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-1e3, 1e3)).map(
        lambda v: np.array([[v[0], 0, v[2]], [0, v[1], v[2]], [0, 0, 1.0]])
    )
    field_values = st.one_of(
        st.integers(-(2**65), 2**65), st.floats(allow_nan=True), st.booleans(), st.text(max_size=3), st.none()
    )
    configs = st.sampled_from(["gan", "fusion", "traversability", "segtrain", "record", "camera", "build"]).flatmap(
        lambda name: st.tuples(st.just(name), st.dictionaries(st.sampled_from(_FIELDS[name]), field_values, max_size=3))
    )
    stamps = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 20), st.integers(0, 20))
    vec = st.one_of(
        hnp.arrays(np.float64, st.integers(0, 5), elements=floats), st.tuples(st.floats(-30, 30), st.floats(-30, 30))
    )
    frames = st.one_of(
        st.just(np.full((48, 64, 3), (244, 35, 232), np.uint8)),  # sidewalk everywhere, the camera's size
        hnp.arrays(st.sampled_from([np.uint8, np.float32]), st.tuples(st.integers(0, 50), st.integers(0, 65))),
    )
    event = st.one_of(
        st.tuples(st.just("pose"), stamps, vec, st.one_of(st.just((0.0, 0.0, 0.0, 1.0)), vec)),
        st.tuples(
            st.just("info"),
            st.one_of(kmat, hnp.arrays(np.float64, 9, elements=floats)),
            st.integers(-1, 70),
            st.integers(-1, 50),
        ),
        st.tuples(st.just("image"), stamps, frames),
        st.tuples(st.just("estimate")),
    )
    walk_seq = st.tuples(st.floats(0, 1), st.floats(0.1, 2.0)).map(
        lambda v: (
            [("info", np.array([[40.0, 0, 32], [0, 40, 24], [0, 0, 1]]), 64, 48)]
            + [("pose", v[0] + 0.05 * i, (v[1] * 0.05 * i, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)) for i in range(90)]
            + [("image", v[0] + 4.4, np.full((48, 64, 3), (244, 35, 232), np.uint8)), ("estimate",)]
        )
    )
    streams = st.one_of(
        st.lists(event, max_size=30), st.tuples(walk_seq, st.lists(event, max_size=10)).map(lambda t: t[0] + t[1])
    )
    trajs = st.one_of(
        hnp.arrays(np.float64, st.tuples(st.integers(0, 5), st.integers(0, 9), st.integers(1, 3)), elements=floats),
        hnp.arrays(np.float64, (6, 8, 2), elements=st.floats(-20, 20)),
    )
    return {
        "stream": st.tuples(streams),
        "safety": st.tuples(
            trajs,
            hnp.arrays(np.float64, st.tuples(st.integers(0, 7), st.integers(1, 3)), elements=floats),
            hnp.arrays(np.float64, st.tuples(st.integers(0, 4), st.integers(1, 3)), elements=floats),
            st.one_of(st.floats(allow_nan=True), hnp.arrays(np.float64, st.integers(0, 3), elements=floats)),
        ),
        "trajectory": st.tuples(pasts, seeds, st.one_of(st.integers(-3, 50), st.floats(-1, 5), st.just(10**9))),
        "camera": st.tuples(
            kmat,
            st.floats(-7, 7),
            st.floats(-2, 2),
            hnp.arrays(np.float64, 3, elements=floats),
            st.one_of(
                st.tuples(st.integers(-2, 500), st.integers(-2, 500)),
                st.tuples(st.one_of(st.floats(allow_nan=True), st.integers(-2, 10**9)), st.just(240)),
            ),
        ),
        "estimate": st.tuples(pasts.map(lambda a: a[0] if a.ndim == 3 and len(a) else a), maps, seeds),
        "image": st.tuples(
            st.one_of(
                st.sampled_from([np.uint8, np.float32, np.int16]).flatmap(
                    lambda dt: (
                        hnp.arrays(dt, st.tuples(st.integers(0, 6), st.integers(0, 6), st.integers(1, 5)))
                        | hnp.arrays(dt, st.tuples(st.integers(0, 6), st.integers(0, 6)))
                    )
                ),
                hnp.arrays(np.uint8, (48, 64, 3)),  # the camera's size: segmented and fused
            )
        ),
        "map": st.tuples(maps),
        "batch": st.tuples(
            st.one_of(pasts, base_walk.map(lambda a: np.concatenate([a, a + 0.1]))),
            st.one_of(
                maps,
                map_dtypes.flatmap(lambda dt: hnp.arrays(dt, st.tuples(st.integers(0, 3), st.just(48), st.just(64)))),
                st.just(np.full((2, 48, 64), 0.8, np.float32)),
            ),
            st.sampled_from(["list", "tuple", "short", "none", "array", "single"]),
            st.one_of(
                st.none(),
                hnp.arrays(
                    st.sampled_from([np.int64, np.float64, np.int8]), st.integers(0, 3), elements=st.integers(-2, 3)
                ),
            ),
            seeds,
        ),
        "segmenter_output": st.tuples(
            hnp.arrays(
                np.float32, st.tuples(st.integers(0, 20), st.integers(0, 4), st.integers(0, 4)), elements=floats32
            ),
            st.tuples(st.integers(0, 4), st.integers(0, 4)),
        ),
        "config": configs,
        "cli": cli_arguments(parser) if parser is not None else st.nothing(),
    }


def config_classes() -> dict[str, type]:
    """The configs a user builds, by short name."""
    from intentnav.data.bags.cache import BuildConfig
    from intentnav.fusion.rejection import FusionConfig
    from intentnav.model.config import GanConfig
    from intentnav.scene.training import SegTrainConfig
    from intentnav.scene.traversability import TraversabilityConfig
    from intentnav.sim.recorder import RecordConfig
    from intentnav.sim.renderer import CameraConfig

    return {
        "gan": GanConfig,
        "fusion": FusionConfig,
        "traversability": TraversabilityConfig,
        "segtrain": SegTrainConfig,
        "record": RecordConfig,
        "camera": CameraConfig,
        "build": BuildConfig,
    }


# Commands whose inputs never exist in the fuzz folder, so that none can start long work.
MISSING = {
    "train": ["--data", "missing", "--out", "run"],
    "evaluate": ["--checkpoint", "missing.pt"],
    "predict": ["--checkpoint", "missing.pt", "--out", "p.npz"],
    "quickstart": ["--data", "missing"],
    "segment": ["--data", "missing"],
    "segmenter train": ["--data", "missing"],
    "segmenter evaluate": ["--data", "missing"],
    "dataset build": ["missing.bag"],
    "benchmark inference": ["--checkpoint", "missing.pt"],
    "benchmark soak": ["--checkpoint", "missing.pt"],
    "benchmark online": ["--checkpoint", "missing.pt"],
    "replay": ["missing.bag", "--checkpoint", "missing.pt"],
    "ros2": ["--checkpoint", "missing.pt"],
}


def _options(parser: Any, words: str) -> list[tuple[str, bool]]:
    """The options of a subcommand of ``parser``: (flag, takes a value)."""
    import argparse

    for w in words.split():
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None:  # a positional argument (benchmark's suite), not a subcommand
            break
        parser = sub.choices[w]
    out = []
    for a in parser._actions:
        if a.option_strings and a.dest not in ("help",):
            out.append((a.option_strings[-1], a.nargs != 0))
    return out


def cli_arguments(parser: Any) -> Any:
    """Strategy: (argv,) with a subcommand of ``MISSING``, its required missing inputs, and up
    to four of its options (read from ``parser``) with random values."""
    from hypothesis import strategies as st

    values = st.one_of(
        st.integers(-(2**65), 2**65).map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.sampled_from(["", "0", "-1", "1e400", "nan", "cuda", "x" * 300, "../..", "/proc/x", "1 2"]),
        st.text(max_size=8),
    )

    def build(words: str) -> Any:
        opts = _options(parser, words)
        chosen = st.lists(st.sampled_from(opts), max_size=4)
        return chosen.flatmap(
            lambda picked: st.tuples(*[values if takes else st.just(None) for _, takes in picked]).map(
                lambda vals: [
                    *words.split(),
                    *MISSING[words],
                    *[
                        x
                        for (flag, _), v in zip(picked, vals, strict=True)
                        for x in ((flag,) if v is None else (flag, v))
                    ],
                ]
            )
        )

    return st.sampled_from(sorted(MISSING)).flatmap(build).map(lambda argv: (argv,))


def _fields(name: str) -> list[str]:
    import dataclasses

    return [f.name for f in dataclasses.fields(config_classes()[name]) if not dataclasses.is_dataclass(f.default)]


class _LazyFields(dict[str, list[str]]):
    def __missing__(self, key: str) -> list[str]:
        self[key] = _fields(key)
        return self[key]


_FIELDS = _LazyFields()


def bag_bytes(valid: bytes) -> Any:
    """Strategy: a valid bag truncated at a random offset, with random bytes flipped, or junk."""
    from hypothesis import strategies as st

    n = len(valid)
    truncated = st.integers(0, n).map(lambda i: valid[:i])
    flipped = st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, 255)), min_size=1, max_size=8).map(
        lambda edits: bytes(_edit(valid, edits))
    )
    return st.one_of(truncated, flipped, st.binary(max_size=2000))


def _edit(data: bytes, edits: list[tuple[int, int]]) -> bytearray:
    b = bytearray(data)
    for i, v in edits:
        b[i] = v
    return b
