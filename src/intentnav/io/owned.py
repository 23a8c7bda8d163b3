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
import errno
import fcntl
import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from intentnav.errors import ConfigError, OutputError

MARKER = ".intentnav"  # the manifest of a folder intentnav writes into
LOCK = ".intentnav.lock"  # held (flock) by the command writing a claimed folder
TMP_TAG = ".intentnav-tmp-"  # temporaries: .<name>.intentnav-tmp-<pid>-<token>[suffix]
OWNER_ENV = "INTENTNAV_COMMAND_PID"  # set in workers by intentnav.process: they share their command's locks
FORMAT = "intentnav-manifest"
VERSION = 1
MAX_MANIFEST_BYTES = 64 << 20

Manifest = dict[str, Any]
_HELD: dict[tuple[int, int], int] = {}  # (st_dev, st_ino) of a claimed folder -> lock fd


# -- the manifest file -----------------------------------------------------------------------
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
def _updating(folder: Path) -> Iterator[Manifest]:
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


def _special(name: str) -> bool:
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


def _entry(path: Path) -> list[Any]:
    st = path.stat()
    return [st.st_size, st.st_mtime_ns, file_digest(path)]


def _matches(path: Path, entry: list[Any]) -> bool:
    """Whether the regular file at ``path`` is still the one recorded: same size, and the same
    time or (copied, checked out) the same digest."""
    try:
        st = path.lstat()
    except OSError:
        return False
    if not path.is_file() or path.is_symlink() or st.st_size != entry[0]:
        return False
    return st.st_mtime_ns == entry[1] or file_digest(path) == entry[2]


class _Index:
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
        return _matches(path, man["files"][rel])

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


def foreign_files(folder: str | Path) -> list[str]:
    """Files under ``folder`` (relative paths) that no manifest names as intentnav's, in the
    state it wrote them: the user's files, edited files, symlinks."""
    root = Path(folder).resolve()
    index = _Index()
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
            if manifest_here and _special(name):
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
        index = _Index()
        if any(index.owner(root / n) is not None for n in names):
            text += "; some were written by intentnav but changed since intentnav wrote them"
    return text


# -- locks -----------------------------------------------------------------------------------
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return pid > 0
    return True


def _ancestors() -> Iterator[int]:
    """This process and its parents (Linux ``/proc``; elsewhere the parent only)."""
    pid = os.getpid()
    yield pid
    for _ in range(64):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            pid = int(stat.rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            yield os.getppid()
            return
        if pid <= 1:
            return
        yield pid


def command_id() -> int:
    """The process id of the command this process works for: its own, or the one recorded
    by the command that started it (``OWNER_ENV``), when that command is an ancestor."""
    try:
        owner = int(os.environ.get(OWNER_ENV, ""))
    except ValueError:
        return os.getpid()
    return owner if owner in set(_ancestors()) else os.getpid()


def start_command() -> None:
    """Make this process a command of its own (the CLI calls it first), even when a worker of
    another command started it: it shares no lock with that command."""
    os.environ.pop(OWNER_ENV, None)


def _lock(folder: Path, what: str) -> None:
    st = folder.stat()
    key = (st.st_dev, st.st_ino)
    if key in _HELD:
        return
    fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            os.close(fd)
            raise
        try:
            holder = int(os.pread(fd, 32, 0).decode() or "0")
        except ValueError:
            holder = 0
        os.close(fd)
        if holder == command_id():
            return  # a worker of the command that holds it
        raise ConfigError(
            f"{folder}: another intentnav command (pid {holder}) is writing this {what} folder; "
            "wait for it to finish or choose another --out"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(command_id()).encode(), 0)
    _HELD[key] = fd


def release_locks() -> None:
    """Release every folder lock this process holds (the CLI does at the end of a command)."""
    for fd in _HELD.values():
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


def _release(folder: Path) -> None:
    with contextlib.suppress(OSError):
        st = folder.stat()
        fd = _HELD.pop((st.st_dev, st.st_ino), None)
        if fd is not None:
            os.close(fd)


# -- claiming, recording, removing -------------------------------------------------------------
def _clean_stale(folder: Path, man: Manifest) -> None:
    """Remove the temporaries ``man`` names whose writer has died, and its own stale temporary."""
    me = os.getpid()
    for rel, pid in list(man["temporaries"].items()):
        if pid != me and not _alive(pid):
            _remove_path(folder / rel)
            del man["temporaries"][rel]
    for entry in folder.iterdir():
        name = entry.name
        if name.startswith(f"{MARKER}.tmp") and name[len(MARKER) + 4 :].isdigit():
            pid = int(name[len(MARKER) + 4 :])
            if pid != me and not _alive(pid):
                entry.unlink(missing_ok=True)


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
        _lock(real, what)
        with _updating(real) as man:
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
    with _updating(home) as man:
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
                    man["files"][q.relative_to(home).as_posix()] = _entry(q)
    elif p.is_file():
        man["files"][p.relative_to(home).as_posix()] = _entry(p)


def _forget_under(p: Path) -> None:
    """Drop the entries of ``p`` (a file, or everything under a folder) from the manifests of
    the folders above it."""
    for folder in p.parents:
        if read_manifest(folder) is None:
            continue
        rel = p.relative_to(folder).as_posix()
        with _updating(folder) as man:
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
    return _Index().ours(Path(path).resolve())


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
            _lock(Path(dirpath), what)  # refuses a folder another command is writing
    for dirpath, dirnames, filenames in os.walk(real, topdown=False):
        here = Path(dirpath)
        for name in filenames:
            (here / name).unlink()
        for name in dirnames:
            _remove_path(here / name)  # emptied already, or a temporary folder
        _release(here)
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
    with _updating(home) as man:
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
    with _updating(home) as man:
        man["temporaries"].pop(tmp.relative_to(home).as_posix(), None)
        if not (p.is_dir() and read_manifest(p) is not None):
            _record_into(home, man, p)


def discard(tmp: Path) -> None:
    """Remove a temporary and its manifest entry."""
    _remove_path(tmp)
    home = nearest_manifest(tmp.parent)
    if home is not None:
        with _updating(home) as man:
            man["temporaries"].pop(tmp.relative_to(home).as_posix(), None)


def refuse_inputs_inside(inputs: list[Path], output: Path) -> None:
    """Refuse when an input lies inside ``output`` (or is it): replacing the output would
    delete it."""
    out = Path(output).resolve()
    for p in inputs:
        q = Path(p).resolve()
        if q == out or out in q.parents:
            raise ConfigError(f"{p} is inside the output folder {output}; write the output elsewhere")
