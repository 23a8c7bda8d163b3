"""Folder locks: a claimed folder is locked (``flock`` on ``.intentnav.lock``) for the life of
the command, so a second command writing it gets one line. Workers started through
``intentnav.process`` record their command's pid (``OWNER_ENV``) and share its locks; a new CLI
command clears it (``start_command``), so it never shares another command's lock."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from intentnav.errors import ConfigError
from intentnav.io.manifest import LOCK

OWNER_ENV = "INTENTNAV_COMMAND_PID"  # set in workers by intentnav.process: they share their command's locks
_HELD: dict[tuple[int, int], int] = {}  # (st_dev, st_ino) of a claimed folder -> lock fd


def alive(pid: int) -> bool:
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


def lock_folder(folder: Path, what: str) -> None:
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


def release_lock(folder: Path) -> None:
    with contextlib.suppress(OSError):
        st = folder.stat()
        fd = _HELD.pop((st.st_dev, st.st_ino), None)
        if fd is not None:
            os.close(fd)
