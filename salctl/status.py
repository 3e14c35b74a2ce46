"""The states of a run, the one list of them that salctl uses.

A run is created ``pending`` (by a sweep or `salctl train`), becomes ``running`` when a worker
claims it, and ends ``completed`` or ``failed``; a failed run, or a running one whose worker
stopped beating, can be claimed again (the rule is `salctl.db.claims.claimable`).

Imports nothing but the standard library, so the command line can use it without loading the
database layer. The members are strings: the database stores, and reads back, their values.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["RunStatus", "stopped_held"]


class RunStatus(StrEnum):
    """A run's state, as stored in ``runs.status``; a member equals its plain string value."""

    PENDING = "pending"
    """Created, not yet claimed by a worker."""
    RUNNING = "running"
    """Claimed by a worker, which refreshes the run's heartbeat while it trains."""
    COMPLETED = "completed"
    """Trained to its planned epochs; never claimed again."""
    FAILED = "failed"
    """Stopped by an error (``runs.error`` says which); its finished epochs stay."""


def stopped_held(status: str, epochs_done: int, epochs_planned: int) -> bool:
    """Whether a run completed before its planned last epoch: what ``train.stop_after_held``
    does once every task has held its threshold for that many evaluations in a row."""
    return status == RunStatus.COMPLETED and epochs_done < epochs_planned
