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
from multiprocessing.connection import Connection, wait
from multiprocessing.pool import Pool
from typing import Any, cast

from intentnav.errors import IntentNavError

_PR_SET_PDEATHSIG = 1
LOG_INTERVAL = 30.0  # seconds between a progress bar's redraws in a file


def rss_mb() -> float:
    """This process's resident memory, MB (Linux /proc)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


# The command a worker works for (its folder locks are the worker's too); read by intentnav.io.
COMMAND_ENV = "INTENTNAV_COMMAND_PID"


def die_with_parent(parent: int) -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux prctl), and exit at
    once if the parent is already gone; elsewhere nothing. Records the command this worker
    works for (``COMMAND_ENV``: the parent, or the parent's own command)."""
    os.environ[COMMAND_ENV] = os.environ.get(COMMAND_ENV) or str(parent)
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
) -> Pool:
    """A spawn-context pool whose workers die with this process (even on SIGKILL)."""
    ctx = mp.get_context("spawn")
    return ctx.Pool(
        max(1, processes),
        initializer=_init,
        initargs=(os.getpid(), initializer, initargs),
    )


def _isolated(conn: Any, parent: int, worker: Callable[[Any], Any], job: Any, counter: Any) -> None:
    die_with_parent(parent)
    _set_counter(counter)
    try:
        out: tuple[str, Any] = ("ok", worker(job))
        report_fraction(1.0)
    except BaseException as err:  # noqa: BLE001 - handed to the parent, which raises it
        out = ("error", err)
    conn.send(out)
    conn.close()


def map_isolated(
    worker: Callable[[Any], Any],
    jobs: list[Any],
    processes: int,
    progress: Callable[[float, float], None] | None = None,
) -> Iterator[Any]:
    """``worker(job)`` for every job, each in a fresh spawned process (so its peak memory is its
    own) that dies with this one, ``processes`` at a time; yields the results in completion
    order and raises a worker's exception as its own. (A ``Pool`` with ``maxtasksperchild``
    was seen to hang in ``join`` after its last task.) ``progress``, if given, is called about
    twice a second and after each result with the jobs done so far, fractions included (a
    worker tells its share with ``report_fraction``, and a finished job counts 1), and the part
    of that which resumed jobs had done before this call."""
    ctx = mp.get_context("spawn")
    counter = ctx.Array("d", 2) if progress is not None else None
    pending = list(reversed(jobs))
    running: dict[Connection, Any] = {}  # the receiving end of each worker's pipe -> its process
    try:
        while pending or running:
            while pending and len(running) < max(1, processes):
                recv, send = ctx.Pipe(duplex=False)
                args = (send, os.getpid(), worker, pending.pop(), counter)
                proc = ctx.Process(target=_isolated, args=args, daemon=True)
                proc.start()
                send.close()
                running[recv] = proc
            ready_now = wait(list(running), timeout=0.5 if progress is not None else None)
            if progress is not None and counter is not None:
                progress(counter[0], counter[1])
            for ready in ready_now:
                conn = cast(Connection, ready)
                proc = running.pop(conn)
                try:
                    status, value = conn.recv()
                except EOFError:
                    proc.join()
                    raise IntentNavError(f"a worker process died (exit code {proc.exitcode})") from None
                finally:
                    conn.close()
                proc.join()
                if status == "error":
                    raise cast(BaseException, value)
                yield value
    finally:
        for proc in running.values():
            proc.kill()
            proc.join()


# In a worker of map_with_progress or map_isolated: the shared [work done, of which done before
# this command] (a resumed run's share must not count in the rate the ETA is taken from).
_counter: Any = None


def _set_counter(counter: Any) -> None:
    global _counter  # noqa: PLW0603 - the worker's handle on the shared progress counter
    _counter = counter


def report_progress(n: float = 1, resumed: bool = False) -> None:
    """In a worker of ``map_with_progress``: ``n`` more units done, or found done already when
    ``resumed`` (elsewhere: nothing)."""
    if _counter is not None:
        with _counter.get_lock():
            _counter[0] += n
            if resumed:
                _counter[1] += n


def progress_bar(total: float, desc: str, unit: str = "it", **kwargs: Any) -> Any:
    """The one tqdm bar of intentnav: its ETA is the mean rate since the start (tqdm's default
    smoothing over the last few updates swings with every job that starts or ends), and it
    redraws on every update (tqdm's default waits for a step as large as the largest so far,
    which after a resumed job's jump can be hours). Written to a file rather than a terminal
    (a nohup log, CI), it redraws every LOG_INTERVAL seconds: a ten-hour run at tqdm's 0.1 s
    would leave megabytes of bars."""
    import sys

    from tqdm import tqdm

    file = kwargs.pop("file", sys.stderr)
    if not (hasattr(file, "isatty") and file.isatty()):
        kwargs.setdefault("mininterval", LOG_INTERVAL)
    return tqdm(total=total, desc=desc, unit=unit, smoothing=0, miniters=0, file=file, **kwargs)


def show_progress(bar: Any, done: float, resumed: float) -> None:
    """Move a ``progress_bar`` to ``done``; its rate, and so its ETA, leaves out the
    ``resumed`` part, which took no time in this command. Sums of fractions may overshoot the
    total by a rounding error, which tqdm would warn about: ``done`` stops at the total."""
    bar.initial = resumed
    bar.update(min(done, bar.total) - bar.n)


_fraction = 0.0  # in a worker of map_isolated: the share of its one job reported so far


def report_fraction(done: float, resumed: bool = False) -> None:
    """In a worker of ``map_isolated`` with progress: its job is ``done`` (0 to 1) finished,
    found so already when ``resumed`` (elsewhere: nothing)."""
    global _fraction  # noqa: PLW0603 - one job per process, so one share per process
    if _counter is not None:
        done = min(max(done, _fraction), 1.0)
        report_progress(done - _fraction, resumed)
        _fraction = done


def map_with_progress(
    worker: Callable[[Any], Any], jobs: list[Any], processes: int, total: float, desc: str, unit: str
) -> list[Any]:
    """``worker`` over ``jobs`` in a ``worker_pool``, with one progress bar (and its ETA,
    measured from the work done so far) fed by ``report_progress`` calls in the workers."""
    counter = mp.get_context("spawn").Array("d", 2)
    with (
        worker_pool(min(processes, len(jobs)), initializer=_set_counter, initargs=(counter,)) as pool,
        progress_bar(round(total), desc, unit) as bar,
    ):
        result = pool.map_async(worker, jobs, chunksize=1)
        while not result.ready():
            result.wait(0.5)
            show_progress(bar, round(counter[0]), counter[1])  # whole units: 12/30, not 12.0/30
        out = result.get()
        show_progress(bar, round(counter[0]), counter[1])
    return list(out)


def training_bar(total: int, desc: str, initial: int = 0) -> tuple[Any, Callable[[int, dict[str, float]], None]]:
    """A step progress bar and the ``progress(step, values)`` callback that shows the
    latest running values (losses, validation metrics) beside it."""
    bar = progress_bar(total, desc, "step", initial=initial)
    shown: dict[str, float] = {}

    def progress(step: int, values: dict[str, float]) -> None:
        shown.update(values)
        bar.update(1)
        if step % 20 == 0 or any(k.startswith("val_") for k in values):
            bar.set_postfix({k: f"{v:.3f}" for k, v in shown.items()}, refresh=False)

    return bar, progress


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
