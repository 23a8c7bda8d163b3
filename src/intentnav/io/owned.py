"""Ownership by manifest: intentnav replaces or removes only the files it can prove it wrote.

Every folder intentnav writes into holds a manifest, ``.intentnav``: JSON naming each file the
commands wrote there (relative path, size, modification time, SHA-256) and each temporary still
being written (relative path, writer's process id). A folder a command may replace or empty is
*claimed* first (``claim_folder``): it must be new, empty, or hold nothing but what its manifest
names; a folder holding anything else is refused with one line naming the foreign files, before
any work. Removing (``remove_owned``, ``remove_file``) deletes only manifest files whose size and
time (or, when those changed, whose digest) still match; anything else stops it, untouched.

Nothing is ever recognised by its name alone: a marker that is not a manifest grants nothing,
and temporaries are removed only when a manifest names them and their writer has died. A claimed
folder is also locked (``flock`` on ``.intentnav.lock``) for the life of the command, so a second
command writing it gets one line; the command's own worker processes share its lock.

Units: sizes in bytes, times in nanoseconds since the epoch (``st_mtime_ns``). Paths are resolved
(symlinks and ``..`` followed) before anything is decided, so a symlinked ``--out`` is judged by
the folder it points to; symlinks *inside* a folder are never followed and are foreign.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from pathlib import Path

from intentnav.errors import ConfigError, OutputError
from intentnav.io.locks import alive, lock_folder, release_lock
from intentnav.io.manifest import (
    LOCK,
    MARKER,
    TMP_TAG,
    Index,
    Manifest,
    entry,
    is_special,
    nearest_manifest,
    read_manifest,
    updating,
)


def foreign_files(folder: str | Path) -> list[str]:
    """Files under ``folder`` (relative paths) that no manifest names as intentnav's, in the
    state it wrote them: the user's files, edited files, symlinks."""
    root = Path(folder).resolve()
    index = Index()
    out: list[str] = []
    if not root.is_dir():
        return out
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        for name in list(dirnames):
            if (here / name).is_symlink():
                out.append((here / name).relative_to(root).as_posix())
                dirnames.remove(name)
            elif index.in_temporary(here / name / "x"):
                dirnames.remove(name)  # a temporary folder: cleaned as a whole
        manifest_here = index.get(here) is not None
        for name in filenames:
            p = here / name
            if manifest_here and is_special(name):
                continue
            if not index.ours(p):
                out.append(p.relative_to(root).as_posix())
    return sorted(out)


def _describe(names: list[str], root: Path | None = None) -> str:
    """Up to three of ``names`` (relative to ``root``), saying which ones intentnav wrote but
    that were changed since."""
    more = f" and {len(names) - 3} more" if len(names) > 3 else ""
    text = ", ".join(names[:3]) + more
    if root is not None:
        index = Index()
        if any(index.owner(root / n) is not None for n in names):
            text += "; some were written by intentnav but changed since intentnav wrote them"
    return text


# -- locks -----------------------------------------------------------------------------------


def _clean_stale(folder: Path, man: Manifest) -> None:
    """Remove the temporaries ``man`` names whose writer has died, and its own stale temporary."""
    me = os.getpid()
    for rel, pid in list(man["temporaries"].items()):
        if pid != me and not alive(pid):
            _remove_path(folder / rel)
            del man["temporaries"][rel]
    for item in folder.iterdir():
        name = item.name
        if name.startswith(f"{MARKER}.tmp") and name[len(MARKER) + 4 :].isdigit():
            pid = int(name[len(MARKER) + 4 :])
            if pid != me and not alive(pid):
                item.unlink(missing_ok=True)


def _remove_path(p: Path) -> None:
    """Delete a file or a temporary folder, never following a symlink."""
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def claim_folder(folder: str | Path, what: str = "output") -> Path:
    """Make ``folder`` one intentnav may replace or empty: create it, or accept it when it holds
    nothing but files its manifests name (stale temporaries are removed first); lock it for
    this command. Refuses (ConfigError, one line naming the foreign files) otherwise, before
    anything is written. Returns ``folder``."""
    given = Path(folder)
    real = given.resolve()
    if real.exists() and not real.is_dir():
        raise ConfigError(f"{given}: {what} folder is a file")
    try:
        if real.is_dir() and read_manifest(real) is None and any(real.iterdir()):
            hint = (
                f" (its {MARKER} is not a manifest: an older intentnav's marker or not intentnav's)"
                if (real / MARKER).exists()
                else ""
            )
            names = _describe(sorted(p.name for p in real.iterdir()))
            raise ConfigError(
                f"{given}: {what} folder holds files intentnav did not write ({names}){hint}; "
                "they are left alone: choose a new or empty folder"
            )
        foreign = foreign_files(real)
        if foreign:  # checked before anything is written, the lock included
            raise ConfigError(
                f"{given}: {what} folder holds files intentnav did not write ({_describe(foreign, real)}); "
                "they are left alone: remove them or choose another folder"
            )
        real.mkdir(parents=True, exist_ok=True)
        lock_folder(real, what)
        with updating(real) as man:
            _clean_stale(real, man)
    except OSError as exc:
        raise ConfigError(f"{given}: cannot write there ({exc.strerror or exc})") from exc
    return given


def is_owned(folder: str | Path) -> bool:
    """Whether ``folder`` is a folder intentnav may replace: it holds a manifest and nothing
    else but what manifests name."""
    real = Path(folder).resolve()
    return real.is_dir() and read_manifest(real) is not None and not foreign_files(real)


def record(path: str | Path) -> None:
    """Name the file, or every file under the folder, at ``path`` in the nearest manifest at or
    above its parent (creating one in its parent when there is none): for outputs written by
    other libraries (bags, copies). Folders with a manifest of their own keep theirs."""
    p = Path(path).resolve()
    home = nearest_manifest(p.parent) or p.parent
    with updating(home) as man:
        _record_into(home, man, p)


def _record_into(home: Path, man: Manifest, p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        for dirpath, dirnames, filenames in os.walk(p):
            here = Path(dirpath)
            if here != home and read_manifest(here) is not None:
                dirnames.clear()  # owned on its own
                continue
            for name in filenames:
                q = here / name
                if not q.is_symlink():
                    man["files"][q.relative_to(home).as_posix()] = entry(q)
    elif p.is_file():
        man["files"][p.relative_to(home).as_posix()] = entry(p)


def _forget_under(p: Path) -> None:
    """Drop the entries of ``p`` (a file, or everything under a folder) from the manifests of
    the folders above it."""
    for folder in p.parents:
        if read_manifest(folder) is None:
            continue
        rel = p.relative_to(folder).as_posix()
        with updating(folder) as man:
            for table in (man["files"], man["temporaries"]):
                for key in [k for k in table if k == rel or k.startswith(rel + "/")]:
                    del table[key]


def adopt(path: str | Path) -> None:
    """Record an existing file as replaceable: what ``--force`` does for a single output file
    the user allows intentnav to overwrite."""
    p = Path(path).resolve()
    if p.is_file() and not p.is_symlink():
        record(p)


def is_ours(path: str | Path) -> bool:
    """Whether the file at ``path`` is one intentnav wrote and still holds unchanged."""
    return Index().ours(Path(path).resolve())


def remove_file(path: str | Path) -> None:
    """Delete a file intentnav wrote (and drop it from its manifest); refuse (OutputError) a
    file it did not write or that was changed since."""
    p = Path(path).resolve()
    if not p.exists() and not p.is_symlink():
        _forget_under(p)
        return
    if not is_ours(p):
        raise OutputError(f"{path}: was not written by intentnav (or was changed since); refusing to delete it")
    p.unlink()
    _forget_under(p)


def remove_owned(folder: str | Path, what: str = "output") -> None:
    """Delete ``folder`` when everything in it is intentnav's (see ``foreign_files``); refuse
    (ConfigError naming the foreign files) before deleting anything otherwise. Folders held
    by another running command are refused too."""
    given = Path(folder)
    real = given.resolve()
    if not real.exists():
        return
    if not real.is_dir():
        raise ConfigError(f"{given}: {what} folder is a file; refusing to replace it")
    foreign = foreign_files(real)
    if foreign:
        raise ConfigError(
            f"{given}: holds files intentnav did not write ({_describe(foreign, real)}); refusing to replace it"
        )
    for dirpath, _, _names in os.walk(real):
        if read_manifest(Path(dirpath)) is not None and (Path(dirpath) / LOCK).exists():
            lock_folder(Path(dirpath), what)  # refuses a folder another command is writing
    for dirpath, dirnames, filenames in os.walk(real, topdown=False):
        here = Path(dirpath)
        for name in filenames:
            (here / name).unlink()
        for name in dirnames:
            _remove_path(here / name)  # emptied already, or a temporary folder
        release_lock(here)
    real.rmdir()
    _forget_under(real)


# -- temporaries -------------------------------------------------------------------------------
def temporary_for(path: str | Path) -> Path:
    """A new temporary name beside ``path`` for a file or folder written and then renamed into
    place (``commit``), named in the manifest before it exists so that an interrupted writer's
    leftover is cleaned. Refuses (OutputError) when ``path`` exists and is not intentnav's."""
    p = Path(path).resolve()
    parent = p.parent
    parent.mkdir(parents=True, exist_ok=True)
    _require_replaceable(p, path)
    stem = p.stem.lstrip(".") or p.name.lstrip(".")  # the suffix stays: numpy and torch keep the name
    tmp = parent / f".{stem}{TMP_TAG}{os.getpid()}-{secrets.token_hex(4)}{p.suffix if p.stem.lstrip('.') else ''}"
    home = nearest_manifest(parent) or parent
    with updating(home) as man:
        _clean_stale(home, man)
        man["temporaries"][tmp.relative_to(home).as_posix()] = os.getpid()
    return tmp


def _require_replaceable(p: Path, given: str | Path) -> None:
    if p.is_symlink() or (p.exists() and not p.is_dir() and not is_ours(p)):
        raise OutputError(
            f"{given}: exists and was not written by intentnav (or was changed since); "
            "it is left alone: remove it or choose another path"
        )
    if p.is_dir() and foreign_files(p):
        raise OutputError(
            f"{given}: holds files intentnav did not write ({_describe(foreign_files(p))}); "
            "they are left alone: choose another path"
        )


def commit(tmp: Path, path: str | Path) -> None:
    """Rename the temporary ``tmp`` onto ``path`` (replacing an earlier output of intentnav's)
    and name what it holds in the manifest."""
    p = Path(path).resolve()
    if p.is_dir() and not p.is_symlink():
        remove_owned(p)
    else:
        _require_replaceable(p, path)
    os.replace(tmp, p)
    home = nearest_manifest(p.parent) or p.parent
    with updating(home) as man:
        man["temporaries"].pop(tmp.relative_to(home).as_posix(), None)
        if not (p.is_dir() and read_manifest(p) is not None):
            _record_into(home, man, p)


def discard(tmp: Path) -> None:
    """Remove a temporary and its manifest entry."""
    _remove_path(tmp)
    home = nearest_manifest(tmp.parent)
    if home is not None:
        with updating(home) as man:
            man["temporaries"].pop(tmp.relative_to(home).as_posix(), None)


def refuse_inputs_inside(inputs: list[Path], output: Path) -> None:
    """Refuse when an input lies inside ``output`` (or is it): replacing the output would
    delete it."""
    out = Path(output).resolve()
    for p in inputs:
        q = Path(p).resolve()
        if q == out or out in q.parents:
            raise ConfigError(f"{p} is inside the output folder {output}; write the output elsewhere")
