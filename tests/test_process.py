import math
import os

import pytest

from intentnav.errors import IntentNavError
from intentnav.process import map_isolated


def _pid(_: int) -> int:
    return os.getpid()


def test_map_isolated_runs_every_job_in_its_own_process():
    assert sorted(map_isolated(math.sqrt, [4.0, 9.0, 16.0], 2)) == [2.0, 3.0, 4.0]
    pids = list(map_isolated(_pid, [0, 1, 2], 1))
    assert len(set(pids)) == 3 and os.getpid() not in pids


def test_map_isolated_raises_a_workers_exception_and_reports_a_dead_worker():
    with pytest.raises(ValueError, match="math domain error"):
        list(map_isolated(math.sqrt, [-1.0], 1))
    with pytest.raises(IntentNavError, match="exit code 3"):
        list(map_isolated(os._exit, [3], 1))
