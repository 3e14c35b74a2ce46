"""A few worker processes talking to the parent through pipes: the plumbing the parallel
collector (`salctl.envs.collector`) and the parallel evaluator (`salctl.evaluation`) share.

Workers start in the ``forkserver`` context (a forked child would inherit the parent's torch
threads). The fork server imports torch, the simulators and the worker modules once (`context`),
so a worker forked from it starts in a fraction of a second instead of importing them again. Each worker's target takes its end of the pipe first; it answers every command with
``("ok", value)`` or ``("error", text)`` and ends on ``("close", None)``. A worker that dies
reads as an error naming its exit code; any error closes the pool and raises one
`SalctlError` line.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import traceback
from collections.abc import Callable, Sequence

from salctl.errors import SalctlError

PRELOAD = ("__main__", "torch", "mujoco", "metaworld", "salctl.decoupled", "salctl.envs.collector",
           "salctl.envs.mw", "salctl.evaluation")
"""What the fork server imports before it forks a worker: the main module, as `multiprocessing`
does by default, then torch, the simulators and the worker modules (one that fails to import is
skipped, and the worker imports what it needs itself)."""


def context():
    """The ``forkserver`` context every worker process of salctl starts in, its server importing
    `PRELOAD` first (the setting only applies to a fork server not yet started)."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    return ctx


def _error(e: BaseException) -> tuple[str, str]:
    return "error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"


def serve(conn, handle: Callable) -> None:
    """A worker's side: say ready, then answer every command with ``handle(cmd, arg)``'s value
    (an exception reported to the parent, which raises it there) until ``close``."""
    conn.send(("ready", None))
    while True:
        cmd, arg = conn.recv()
        if cmd == "close":
            return
        try:
            conn.send(("ok", handle(cmd, arg)))
        except Exception as e:
            conn.send(_error(e))


def report_failure(conn, e: BaseException) -> None:
    """Tell the parent a worker could not start (it may already be gone)."""
    with contextlib.suppress(Exception):
        conn.send(_error(e))


def _named(comm: str, target: Callable, *args) -> None:
    """Run ``target(*args)`` in a process named ``comm`` (what ``ps`` and ``top`` show, where
    the system lets a process name itself)."""
    with contextlib.suppress(OSError), open("/proc/self/comm", "w") as f:
        f.write(comm[:15])
    target(*args)


class WorkerPool:
    """``len(args)`` processes running ``target(conn, *args[i])``; ``what`` names them in errors
    and in the process table (``sal-<what>``)."""

    def __init__(self, target: Callable, args: Sequence[tuple], what: str):
        self.what = what
        ctx = context()
        self._conns, self._procs = [], []
        self._early: dict[int, tuple[str, object]] = {}
        """Answers `check` read before `replies` asked for them, by worker index."""
        for a in args:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_named, args=(f"sal-{what}", target, child, *a), daemon=True)
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)

    def __len__(self) -> int:
        return len(self._procs)

    def send(self, cmd: str, arg=None) -> None:
        """The same command to every worker."""
        for conn in self._conns:
            conn.send((cmd, arg))

    def _read(self, conn, proc) -> tuple[str, object]:
        try:
            return conn.recv()
        except EOFError:
            return "error", f"{self.what} worker {proc.pid} died (exit {proc.exitcode})"

    def fail(self, msg: str):
        """Close the pool and raise one line about ``msg``."""
        self.close()
        raise SalctlError(f"{self.what} worker failed: {msg.splitlines()[0]}")

    def replies(self) -> list:
        """Every worker's answer, in order; an error (or a dead worker) closes the pool and
        raises."""
        answers = [self._early.pop(i) if i in self._early else self._read(c, p)
                   for i, (c, p) in enumerate(zip(self._conns, self._procs, strict=True))]
        errors = [msg for status, msg in answers if status == "error"]
        if errors:
            self.fail(errors[0])
        return [msg for _, msg in answers]

    def check(self) -> None:
        """Raise as `replies` would if a worker has died or reported an error, without waiting
        for the workers that are still busy. A worker that has already answered (it finished
        its part while another is held up) keeps its answer for `replies`."""
        for i, (conn, proc) in enumerate(zip(self._conns, self._procs, strict=True)):
            if i in self._early:
                continue
            if conn.poll() or not proc.is_alive():
                status, msg = self._read(conn, proc)
                if status == "error":
                    self.fail(msg)
                self._early[i] = (status, msg)

    def pid(self, i: int) -> int | None:
        """Process id of worker ``i``."""
        return self._procs[i].pid

    def close(self) -> None:
        for conn in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):  # a worker already gone
                conn.send(("close", None))
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
        self._conns, self._procs = [], []
        self._early = {}
