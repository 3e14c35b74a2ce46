"""The worker pool's plumbing (salctl/workers.py): answers in turn, errors, early answers."""

from __future__ import annotations

import time

import pytest

from salctl.errors import SalctlError
from salctl.workers import WorkerPool, serve


def _echo_after(conn, delay: float) -> None:
    """A mock worker: answers ``("ok", arg)`` after ``delay`` seconds; ``boom`` is an error."""

    def handle(cmd, arg):
        time.sleep(delay)
        if cmd == "boom":
            raise RuntimeError("boom")
        return arg

    serve(conn, handle)


def _imported(conn) -> None:
    """A mock worker: which of the heavy modules its process had before its target ran."""
    import sys

    had = sorted(m for m in ("torch", "metaworld", "salctl.evaluation") if m in sys.modules)
    serve(conn, lambda cmd, arg: had)


@pytest.mark.slow
def test_workers_start_with_torch_and_the_simulators_already_imported():
    """Forked from a server that imported them once (salctl.workers.PRELOAD): a worker does not
    import them again (bench/pools.py measures what that saves)."""
    pool = WorkerPool(_imported, [(), ()], "mock")
    try:
        pool.replies()
        pool.send("which")
        assert pool.replies() == [["metaworld", "salctl.evaluation", "torch"]] * 2
    finally:
        pool.close()


def test_a_fast_workers_answer_waits_while_another_is_held_up():
    """The learner looks at the pool every half second while it waits for a slow worker; the
    fast one's ordinary reply, already in, is no failure and is kept for `replies`."""
    pool = WorkerPool(_echo_after, [(0.0,), (1.5,)], "mock")
    try:
        assert pool.replies() == [None, None]  # both ready (after the slow one's start)
        pool.send("step", 7)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # as `DecoupledCollector.take` does
            pool.check()
            time.sleep(0.1)
        assert pool.replies() == [7, 7]
        pool.send("step", 8)
        assert pool.replies() == [8, 8]  # nothing left over from the early answer
    finally:
        pool.close()


@pytest.mark.slow
def test_an_error_is_reported_by_check_in_one_line():
    pool = WorkerPool(_echo_after, [(0.0,), (0.0,)], "mock")
    pool.replies()
    pool.send("boom")
    time.sleep(0.5)
    with pytest.raises(SalctlError, match=r"^mock worker failed: RuntimeError: boom$"):
        pool.check()
    assert len(pool) == 0
