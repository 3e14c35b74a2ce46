"""The claim rule: which runs a worker may take, as one SQL condition.

`ResultsDB.claim_run` puts it in the conditional UPDATE that takes a run (so of any number of
concurrent claimers at most one wins), and `ResultsDB.claimable_runs` in the SELECT a sweep uses
to choose which runs to start: both ask the database the same question, never Python.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import sqlalchemy as sa

from salctl.db.schema import runs as _runs
from salctl.db.schema import timestamp
from salctl.status import RunStatus

__all__ = ["claimable"]


def claimable(
    *, stale_after_s: float | None = None, force: bool = False, retry_failed: bool = False
) -> sa.ColumnElement[bool]:
    """The condition on a ``runs`` row that a worker may claim it now.

    A pending run always; a running one when its heartbeat is older than ``stale_after_s``
    seconds or missing (its worker presumably died), or with ``force``; a failed one with
    ``retry_failed`` or ``force``; a completed one never. Heartbeats are compared as stored text,
    which orders as time (see `salctl.db.schema`).
    """
    status, beat = _runs.c.status, _runs.c.heartbeat_at
    allowed = [status == RunStatus.PENDING.value]
    if force:
        allowed.append(status == RunStatus.RUNNING.value)
    elif stale_after_s is not None:
        cutoff = timestamp(datetime.now(UTC) - timedelta(seconds=float(stale_after_s)))
        allowed.append(
            sa.and_(status == RunStatus.RUNNING.value, sa.or_(beat.is_(None), beat < cutoff))
        )
    if force or retry_failed:
        allowed.append(status == RunStatus.FAILED.value)
    return sa.or_(*allowed)
