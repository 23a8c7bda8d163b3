"""Processes and signals: worker pools that never outlive their command, and SIGINT / SIGTERM
deferred to the end of a unit of work."""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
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


class StopRequest:
    """Set by ``deferred_interrupts`` when SIGINT or SIGTERM arrived: ``signum`` (None until)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None


@contextlib.contextmanager
def deferred_interrupts(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[StopRequest]:
    """Within the block, the first SIGINT or SIGTERM only sets the yielded request, so the
    caller can finish its current unit of work (a training step) and save before stopping;
    a second one interrupts at once (KeyboardInterrupt). Outside the main thread, where
    Python delivers no signals, the request is never set."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: object) -> None:
        if stop:
            raise KeyboardInterrupt
        stop.signum = signum

    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)
