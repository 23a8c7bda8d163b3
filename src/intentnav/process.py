"""Worker processes that never outlive the command that started them."""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable
from multiprocessing.pool import Pool
from typing import Any

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux prctl), and exit at
    once if the parent is already gone; elsewhere nothing."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:
        os._exit(1)


def _init(parent: int, initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    die_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def worker_pool(
    processes: int,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
    maxtasksperchild: int | None = None,
) -> Pool:
    """A spawn-context pool whose workers die with this process (even on SIGKILL)."""
    ctx = mp.get_context("spawn")
    return ctx.Pool(
        max(1, processes),
        initializer=_init,
        initargs=(os.getpid(), initializer, initargs),
        maxtasksperchild=maxtasksperchild,
    )
