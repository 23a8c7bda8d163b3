"""Atomic file writes and owned folders: every checkpoint, JSON, array, ONNX file and cache
goes through here.

A file is written under a temporary name in its own folder (same file system, so the rename
is atomic), flushed to disk with fsync, then renamed over the target: a reader sees the old
file or the new one, never half of one, whatever interrupts the writer. Temporary names carry
the writer's process id (``.<name>.tmp<pid>...``); the next write of the same target removes
those whose process is gone (an interrupted run's leftovers).

Folders that intentnav may later replace or empty (dataset caches, run folders, reproduce
outputs, published reports) hold a marker file, ``.intentnav``. A folder is only ever removed
or overwritten when it holds that marker (or is empty): nothing of the user's is deleted.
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

from intentnav.errors import ConfigError, OutputError

MARKER = ".intentnav"  # a file in every folder intentnav owns (may replace or empty)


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
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path.parent, f".{path.stem}.tmp")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write there ({exc.strerror or exc})") from exc
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write it ({exc.strerror or exc}); earlier outputs are intact") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    with contextlib.suppress(OSError):  # the rename itself reaches the disk with its folder
        _fsync(path.parent)


def write_text(text: str, path: str | Path) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(obj: Any, path: str | Path) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return write_text(json.dumps(obj, indent=2, default=str) + "\n", path)


def temporary_name(path: Path) -> Path:
    """A temporary sibling of ``path`` for a whole folder or bag written then renamed; the
    stale ones of earlier, interrupted writers are removed first."""
    remove_stale_temporaries(path.parent, f".{path.name}.tmp")
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(folder: Path, prefix: str) -> list[Path]:
    """Remove ``<folder>/<prefix><pid>...`` entries whose writing process no longer runs."""
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    pattern = re.compile(re.escape(prefix) + r"(\d+)")
    for entry in folder.iterdir():
        m = pattern.match(entry.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def is_owned(folder: Path, legacy: tuple[str, ...] = ()) -> bool:
    """Whether ``folder`` holds intentnav's marker, or (``legacy``: relative paths) every file
    an intentnav version before the marker left there."""
    folder = Path(folder)
    return (folder / MARKER).is_file() or (bool(legacy) and all((folder / p).exists() for p in legacy))


def claim_folder(folder: str | Path, what: str = "output", legacy: tuple[str, ...] = ()) -> Path:
    """Make ``folder`` one of intentnav's: create it with the marker, or accept it when it is
    empty or already ours (see ``is_owned``); refuse a folder holding anything else
    (ConfigError naming it)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: {what} folder is a file")
    if folder.is_dir() and not is_owned(folder, legacy) and any(folder.iterdir()):
        raise ConfigError(
            f"{folder}: {what} folder exists and was not written by intentnav (no {MARKER} in it); "
            "choose a new or empty folder"
        )
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / MARKER).touch()
    except OSError as exc:
        raise ConfigError(f"{folder}: cannot write there ({exc.strerror or exc})") from exc
    return folder


def remove_owned(folder: str | Path, legacy: tuple[str, ...] = ()) -> None:
    """Delete ``folder`` if intentnav owns it (see ``is_owned``) or it is empty; refuse otherwise."""
    folder = Path(folder)
    if not folder.exists():
        return
    if folder.is_dir() and (is_owned(folder, legacy) or not any(folder.iterdir())):
        shutil.rmtree(folder)
        return
    raise ConfigError(f"{folder}: not written by intentnav (no {MARKER} in it); refusing to replace it")


def refuse_inputs_inside(inputs: list[Path], output: Path) -> None:
    """Refuse when an input lies inside ``output`` (or is it): replacing the output would
    delete it."""
    out = Path(output).resolve()
    for p in inputs:
        q = Path(p).resolve()
        if q == out or out in q.parents:
            raise ConfigError(f"{p} is inside the output folder {output}; write the output elsewhere")


def replace_block(path: str | Path, name: str, content: str) -> None:
    """Replace the text between ``<!-- <name>:start -->`` and ``<!-- <name>:end -->`` in the
    file at ``path`` (appending the block when it is missing), atomically."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = Path(path).read_text()
    block = f"{start}\n{content.strip()}\n{end}"
    if start in text and end in text:
        text = re.sub(re.escape(start) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    write_text(text, path)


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
