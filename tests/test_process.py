import io
import math
import os
import time
import warnings

import pytest

from intentnav.errors import IntentNavError, Interrupted
from intentnav.process import map_isolated, progress_bar, report_fraction, show_progress


def _pid(_: int) -> int:
    return os.getpid()


def _halfway(seconds: float) -> float:
    report_fraction(0.25, resumed=True)  # a resumed job: a quarter was done before
    report_fraction(0.5)
    report_fraction(0.25)  # never backwards
    time.sleep(seconds)
    return seconds


def test_map_isolated_reports_fractions_of_jobs_and_a_whole_one_when_it_ends():
    seen: list[tuple[float, float]] = []
    done = []
    for out in map_isolated(_halfway, [1.5, 1.5], 2, progress=lambda n, r: seen.append((n, r))):
        done.append(out)
        assert seen[-1][0] >= len(done)  # a job's result comes after its whole share
    work = [n for n, _ in seen]
    assert work == sorted(work) and work[-1] == 2.0
    assert any(0.5 <= v < 2.0 for v in work)  # the halves, seen while the jobs slept
    assert seen[-1][1] == 0.5  # the resumed quarters, kept apart for the ETA
    report_fraction(0.5)  # outside a worker: nothing


def test_show_progress_leaves_resumed_work_out_of_the_rate():
    out = io.StringIO()
    with progress_bar(10, "work", file=out, mininterval=0) as bar:
        show_progress(bar, 4.0, 4.0)  # all found done: the rate counts none of it
        assert bar.n == 4.0 and bar.n - bar.initial == 0
        for done in (4.1, 4.2, 4.3):  # steps far below the first jump still redraw the bar
            show_progress(bar, done, 4.0)
            assert f"{done:.1f}/10" in out.getvalue()
        assert bar.n - bar.initial == pytest.approx(0.3)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # tqdm's "clamping frac" would fail here
            show_progress(bar, 0.1 + 0.2 + 9.7 + 1e-12, 4.0)  # fractions summed past the total
        assert bar.n == 10


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_redraws_a_log_file_rarely_and_a_terminal_often():
    log, terminal = io.StringIO(), _Terminal()
    for file in (log, terminal):
        with progress_bar(50, "work", file=file) as bar:
            for _ in range(50):
                bar.update(1)
                time.sleep(0.005)
    assert log.getvalue().count("/50") == 2  # drawn at the start and closed at the end only
    assert terminal.getvalue().count("/50") > 2
    assert "50/50" in log.getvalue()


def test_map_isolated_runs_every_job_in_its_own_process():
    assert sorted(map_isolated(math.sqrt, [4.0, 9.0, 16.0], 2)) == [2.0, 3.0, 4.0]
    pids = list(map_isolated(_pid, [0, 1, 2], 1))
    assert len(set(pids)) == 3 and os.getpid() not in pids


def test_map_isolated_raises_a_workers_exception_and_reports_a_dead_worker():
    with pytest.raises(ValueError, match="math domain error"):
        list(map_isolated(math.sqrt, [-1.0], 1))
    with pytest.raises(IntentNavError, match="exit code 3"):
        list(map_isolated(os._exit, [3], 1))


def _stopped(_: int) -> None:
    raise Interrupted(2, "stopped after step 3; saved last.pt")


def test_map_isolated_hands_an_interrupted_worker_on_as_interrupted():
    with pytest.raises(Interrupted, match="stopped after step 3") as err:
        list(map_isolated(_stopped, [0], 1))
    assert err.value.signum == 2
