"""Hostile bytes: pickles whose loading would run code (creating a sentinel file), archives laid
out as ``torch.save``'s, zip bombs, absurd sizes in archive and array headers, nested data, and
mutations of valid files. ``hostile.py`` hands them to every loader."""

from __future__ import annotations

import hashlib
import io
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np


# -- payloads ------------------------------------------------------------------------------
def open_payload(target: Path) -> bytes:
    """A protocol-2 pickle whose loading calls ``builtins.open(target, "w")``."""
    p = str(target).encode()
    return b"\x80\x02cbuiltins\nopen\nX" + struct.pack("<I", len(p)) + p + b"X\x01\x00\x00\x00w\x86R."


def system_payload(target: Path) -> bytes:
    """A protocol-0 pickle whose loading runs ``touch target`` through ``os.system``."""
    return b"cposix\nsystem\n(S'touch " + str(target).encode() + b"'\ntR."


class Opens:
    """An object whose unpickling creates ``target`` (to place inside real checkpoints)."""

    def __init__(self, target: Path) -> None:
        self.target = str(target)

    def __reduce__(self) -> tuple[Any, tuple[str, str]]:
        return (open, (self.target, "w"))


def framed(payload: bytes) -> bytes:
    """``payload`` behind a checkpoint header with its digest computed right: what an attacker
    who read ``intentnav.io.checkpoint`` would write."""
    from intentnav.io.checkpoint import MAGIC

    return MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload


def torch_zip(entries: dict[str, bytes], compression: int = zipfile.ZIP_STORED) -> bytes:
    """A zip archive laid out as ``torch.save``'s (``archive/data.pkl`` and friends)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return buf.getvalue()


def archive(pkl: bytes) -> bytes:
    return torch_zip({"archive/data.pkl": pkl, "archive/byteorder": b"little", "archive/version": b"3\n"})


def zip_bomb(expanded: int = 1 << 31) -> bytes:
    """A torch-like archive whose one entry deflates to ``expanded`` zero bytes (declared)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("archive/data.pkl", b"\0" * (1 << 20))
    data = bytearray(buf.getvalue())
    # Declare the expanded size in the local and central headers (the bomb's claim).
    for sig, off in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        i = data.find(sig)
        if i >= 0:
            data[i + off : i + off + 4] = struct.pack("<I", min(expanded, 2**32 - 1))
    return bytes(data)


def absurd_sizes(valid_zip: bytes) -> bytes:
    """A valid archive whose central directory claims 4 GB entries."""
    data = bytearray(valid_zip)
    i = data.find(b"PK\x01\x02")
    while i >= 0:
        data[i + 20 : i + 28] = struct.pack("<II", 2**32 - 1, 2**32 - 1)
        i = data.find(b"PK\x01\x02", i + 4)
    return bytes(data)


def deep_pickle(depth: int) -> bytes:
    """A pickle of lists nested ``depth`` deep."""
    return b"\x80\x02" + b"]" * depth + b"a" * (depth - 1) + b"."


def npy_header(shape: tuple[int, ...], dtype: str = "<f8", body: bytes = b"") -> bytes:
    """An .npy file announcing ``shape`` with ``body`` (usually far too short) after it."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + body


def object_npy(target: Path) -> bytes:
    """An .npy of dtype object whose pickled body would create ``target``."""
    return npy_header((1,), "|O", open_payload(target))


def deep_json(depth: int) -> str:
    return "[" * depth + "]" * depth


def mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    b = bytearray(data if cut is None else data[: cut % (len(data) + 1)])
    for i, v in edits:
        if b:
            b[i % len(b)] = v
    return bytes(b)


def checkpoint_files(valid: bytes, payloads: list[bytes]) -> Any:
    """Strategy: bytes of a hostile or broken checkpoint-like file (``valid``: a real one)."""
    from hypothesis import strategies as st

    from intentnav.io.checkpoint import MAGIC

    payload = valid[len(MAGIC) + 65 :] if valid.startswith(MAGIC) else valid
    edits = st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 255)), max_size=8)
    cuts = st.one_of(st.none(), st.integers(0, 2**31))
    mutated = st.tuples(edits, cuts).map(lambda e: mutate(payload, e[0], e[1]))
    return st.one_of(
        st.sampled_from(payloads),
        st.sampled_from(payloads).map(framed),
        mutated.map(framed),  # reaches the parser: the digest matches
        st.tuples(edits, cuts).map(lambda e: mutate(valid, e[0], e[1])),  # the digest catches it
        st.just(framed(zip_bomb())),
        st.just(framed(absurd_sizes(payload))),
        st.integers(1, 200_000).map(lambda d: framed(archive(deep_pickle(d)))),
        st.binary(max_size=3000),
        st.binary(max_size=3000).map(framed),
    )


def npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()
