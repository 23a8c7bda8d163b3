"""Arrays read back from disk (dataset caches, segment outputs, scene memories) as data only:
never unpickled, and their headers checked against the file's size before anything is
allocated, so a forged header (an absurd shape, a zip bomb) is refused with one line."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from intentnav.errors import DataError


def _header_bytes(fp: Any, where: str) -> int:
    """Read an .npy header from ``fp``; return the byte size of the array it announces."""
    try:
        version = np.lib.format.read_magic(fp)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = read(fp, max_header_size=10_000)
    except Exception as exc:  # noqa: BLE001 - a forged header can fail numpy's parser in many ways
        raise DataError(f"{where}: not a readable array ({exc.__class__.__name__})") from exc
    if dtype.hasobject:
        raise DataError(f"{where}: holds Python objects, not plain arrays; refusing it")
    n = 1
    for s in shape:
        n *= int(s)
    return n * dtype.itemsize


def load_npy(path: str | Path) -> np.ndarray:
    """An .npy file's array (no pickles; the header's size must fit the file)."""
    path = Path(path)
    if not path.is_file():  # a FIFO or device would block or never end
        raise DataError(f"{path}: missing, or not a regular file")
    try:
        size = path.stat().st_size
        with open(path, "rb") as fp:
            need = _header_bytes(fp, str(path))
            if need > size:
                raise DataError(f"{path}: its header announces {need} bytes but the file has {size}")
            fp.seek(0)
            return np.load(fp, allow_pickle=False)
    except OSError as exc:
        raise DataError(f"{path}: unreadable ({exc.strerror or exc})") from exc
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - likewise for the body
        raise DataError(f"{path}: not a readable array ({exc.__class__.__name__})") from exc


def load_npz(path: str | Path, compressed: bool = False, limit: int = 64 << 30) -> dict[str, np.ndarray]:
    """Every array of an .npz archive (no pickles). Uncompressed archives (``np.savez``) must
    have each member's header fit its stored size; compressed ones (``compressed``) are refused
    when they would expand beyond ``limit`` bytes."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: missing, or not a regular file")
    try:
        with zipfile.ZipFile(path) as z:
            total = 0
            for info in z.infolist():
                if info.compress_type != zipfile.ZIP_STORED and not compressed:
                    raise DataError(f"{path}: member {info.filename[:60]!r} is compressed, unlike intentnav's")
                total += info.file_size
                with z.open(info) as fp:
                    need = _header_bytes(fp, f"{path}:{info.filename[:60]}")
                if need > info.file_size:
                    raise DataError(f"{path}: member {info.filename[:60]!r} announces more bytes than it holds")
            if total > limit:
                raise DataError(f"{path}: expands to {total / 1e9:.1f} GB, beyond any archive intentnav writes")
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except DataError:
        raise
    except MemoryError:
        raise DataError(f"{path}: too large to read") from None
    except Exception as exc:  # noqa: BLE001 - zipfile and numpy raise many kinds on a forged file
        raise DataError(f"{path}: unreadable ({exc.__class__.__name__}); rebuild it") from exc
