"""Atomic file writes: every checkpoint, JSON, array, ONNX file, figure and cache goes through
here.

A file is written under a temporary name in its own folder (same file system, so the rename
is atomic), flushed to disk with fsync, then renamed over the target: a reader sees the old
file or the new one, never half of one, whatever interrupts the writer. The temporary is named
in the folder's manifest before it exists (``owned.temporary_for``), so an interrupted writer's
leftover is removed by the next write, and the finished file is named there after the rename:
a later command may replace it, and nothing else. A target that exists and was not written by
intentnav is refused before anything is written (OutputError).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from intentnav.errors import OutputError
from intentnav.io.owned import commit, discard, temporary_for


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix, so numpy and torch keep the name);
    on success it is synced and renamed to ``path``, on any exception removed."""
    path = Path(path)
    try:
        tmp = temporary_for(path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write there ({exc.strerror or exc})") from exc
    try:
        yield tmp
        if tmp.is_file():
            _fsync(tmp)
        commit(tmp, path)
    except OSError as exc:
        discard(tmp)
        raise OutputError(f"{path}: cannot write it ({exc.strerror or exc}); earlier outputs are intact") from exc
    except BaseException:
        discard(tmp)
        raise
    with contextlib.suppress(OSError):  # the rename itself reaches the disk with its folder
        _fsync(path.parent)


def write_bytes(data: bytes, path: str | Path) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(text: str, path: str | Path) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(obj: Any, path: str | Path) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return write_text(json.dumps(obj, indent=2, default=str) + "\n", path)


def copy_file(src: str | Path, dest: str | Path) -> Path:
    """Copy ``src``'s bytes to ``dest`` atomically (as a write of intentnav's)."""
    with atomic_path(dest) as tmp:
        shutil.copyfile(src, tmp)
    return Path(dest)


def replace_block(path: str | Path, name: str, content: str) -> None:
    """Replace the text between ``<!-- <name>:start -->`` and ``<!-- <name>:end -->`` in the
    document at ``path`` (appending the block when it is missing), atomically. The document is
    the user's (a README): only the block changes, and the file is not taken into a manifest."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    path = Path(path)
    text = path.read_text()
    block = f"{start}\n{content.strip()}\n{end}"
    if start in text and end in text:
        text = re.sub(re.escape(start) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    rewrite_in_place(text.encode(), path)


def rewrite_in_place(data: bytes, path: str | Path) -> None:
    """Atomically replace the bytes of a document the user named for editing (a README's
    block, a checkpoint being upgraded), keeping its mode; it is not taken into a manifest."""
    path = Path(path)
    fd, name_tmp = tempfile.mkstemp(prefix=f".{path.name}.intentnav-tmp-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        shutil.copymode(path, name_tmp)
        os.replace(name_tmp, path)
    except BaseException:
        Path(name_tmp).unlink(missing_ok=True)
        raise


def require_writable(path: str | Path) -> None:
    """Refuse (OutputError) before any work when the file ``path`` could not be written later:
    it is a folder, or its nearest existing ancestor is a file or refuses a new entry. Leaves
    nothing behind."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give a file name")
    probe = path.parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{path}: cannot write there ({probe} is a file)")
    try:  # a probe, removed at once: permissions alone miss read-only and virtual file systems
        os.rmdir(tempfile.mkdtemp(prefix=".intentnav-probe", dir=probe))
    except OSError as exc:
        raise OutputError(f"{path}: cannot write there ({probe}: {exc.strerror or exc})") from exc


def require_free(folder: str | Path, need: int, what: str) -> None:
    """Refuse (OutputError) before any work when ``folder``'s file system has less than
    ``need`` bytes free."""
    folder = Path(folder)
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if free < need:
        raise OutputError(f"{folder}: {free / 1e6:.1f} MB free, {what} needs about {need / 1e6:.1f} MB")


def require_output_file(path: str | Path, force: bool = False) -> None:
    """Refuse (OutputError) before any work a single output file (``--json``, ``predict --out``)
    that could not be written, or that exists and was not written by intentnav; ``force``
    allows replacing such a file (it is then taken into the manifest)."""
    from intentnav.io.owned import adopt, is_ours

    require_writable(path)
    p = Path(path)
    if p.is_symlink() or (p.exists() and not is_ours(p)):
        if not force or p.is_symlink():
            raise OutputError(
                f"{path}: exists and was not written by intentnav; pass --force to replace it, or choose another path"
            )
        adopt(p)
