"""The manifest, ``.intentnav``: JSON naming each file intentnav wrote in a folder (relative
path, size in bytes, ``st_mtime_ns``, SHA-256) and each temporary being written (relative path,
the writer's pid). A file is intentnav's while its size and time match its entry or, when the
time changed (a copy, a checkout), its digest does. Updates are serialised with ``flock`` on the
folder itself, so a command's worker processes can write one folder."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

MARKER = ".intentnav"  # the manifest of a folder intentnav writes into
LOCK = ".intentnav.lock"  # held (flock) by the command writing a claimed folder
TMP_TAG = ".intentnav-tmp-"  # temporaries: .<name>.intentnav-tmp-<pid>-<token>[suffix]
FORMAT = "intentnav-manifest"
VERSION = 1
MAX_MANIFEST_BYTES = 64 << 20

Manifest = dict[str, Any]


def _empty() -> Manifest:
    return {"format": FORMAT, "version": VERSION, "files": {}, "temporaries": {}}


def read_manifest(folder: Path) -> Manifest | None:
    """The manifest of ``folder``, or None when it has none or its marker is not one (an older
    intentnav's empty marker, a hand-made file, a corrupt one): such a marker grants nothing."""
    path = folder / MARKER
    try:
        if path.is_symlink() or not path.is_file() or path.stat().st_size > MAX_MANIFEST_BYTES:
            return None
        man = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(man, dict) or man.get("format") != FORMAT or man.get("version") != VERSION:
        return None
    files, temps = man.get("files"), man.get("temporaries")
    if not isinstance(files, dict) or not isinstance(temps, dict):
        return None
    for rel, e in files.items():
        if not _safe_rel(rel) or not (
            isinstance(e, list) and len(e) == 3 and all(isinstance(x, int) for x in e[:2]) and isinstance(e[2], str)
        ):
            return None
    for rel, pid in temps.items():  # only names of intentnav's temporary form, with their writer's pid
        if not (_safe_rel(rel) and isinstance(pid, int) and pid > 0 and f"{TMP_TAG}{pid}-" in rel.rsplit("/", 1)[-1]):
            return None
    return man


def _safe_rel(rel: Any) -> bool:
    """A relative path that stays inside its folder (a manifest cannot name ``../x``)."""
    if not isinstance(rel, str) or not rel or rel.startswith("/") or "\0" in rel:
        return False
    return all(part not in ("", ".", "..") for part in rel.split("/"))


def _write_manifest(folder: Path, man: Manifest) -> None:
    tmp = folder / f"{MARKER}.tmp{os.getpid()}"
    data = json.dumps(man, indent=1, sort_keys=True).encode()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, folder / MARKER)


@contextlib.contextmanager
def updating(folder: Path) -> Iterator[Manifest]:
    """The manifest of ``folder`` (a new one if it has none) under an exclusive lock on the
    folder itself, written back when the block ends: worker processes of one command update
    one manifest in turn."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        man = read_manifest(folder) or _empty()
        yield man
        _write_manifest(folder, man)
    finally:
        os.close(fd)  # releases the lock


def is_special(name: str) -> bool:
    """The manifest's own files: itself, the lock, and its writer's temporary."""
    return name in (MARKER, LOCK) or (name.startswith(f"{MARKER}.tmp") and name[len(MARKER) + 4 :].isdigit())


# -- file identity ---------------------------------------------------------------------------
def file_digest(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def entry(path: Path) -> list[Any]:
    st = path.stat()
    return [st.st_size, st.st_mtime_ns, file_digest(path)]


def matches(path: Path, entry: list[Any]) -> bool:
    """Whether the regular file at ``path`` is still the one recorded: same size, and the same
    time or (copied, checked out) the same digest."""
    try:
        st = path.lstat()
    except OSError:
        return False
    if not path.is_file() or path.is_symlink() or st.st_size != entry[0]:
        return False
    return st.st_mtime_ns == entry[1] or file_digest(path) == entry[2]


class Index:
    """Manifests read once per decision, by folder."""

    def __init__(self) -> None:
        self.cache: dict[Path, Manifest | None] = {}

    def get(self, folder: Path) -> Manifest | None:
        if folder not in self.cache:
            self.cache[folder] = read_manifest(folder)
        return self.cache[folder]

    def owner(self, path: Path) -> tuple[Path, str, Manifest] | None:
        """The nearest folder above ``path`` whose manifest names it: (folder, relative path,
        manifest)."""
        for folder in path.parents:
            man = self.get(folder)
            if man is not None:
                rel = path.relative_to(folder).as_posix()
                if rel in man["files"] or rel in man["temporaries"]:
                    return folder, rel, man
        return None

    def ours(self, path: Path) -> bool:
        """Whether the file (or temporary) at ``path`` is one intentnav wrote and still holds."""
        found = self.owner(path)
        if found is None:
            return False
        folder, rel, man = found
        if rel in man["temporaries"]:
            return True
        return matches(path, man["files"][rel])

    def in_temporary(self, path: Path) -> bool:
        """Whether ``path`` lies inside a temporary folder a manifest names."""
        for folder in path.parents:
            man = self.get(folder)
            if man is not None:
                for parent in path.relative_to(folder).parents:
                    if parent.as_posix() in man["temporaries"]:
                        return True
        return False


def nearest_manifest(folder: Path) -> Path | None:
    """The nearest folder at or above ``folder`` (resolved) that holds a manifest."""
    for f in (folder, *folder.parents):
        if read_manifest(f) is not None:
            return f
    return None
