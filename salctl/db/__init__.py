"""The results database: runs, one row per task per epoch, learner statistics, artifacts.

The only package of salctl that imports SQLAlchemy, so that ``import salctl`` and the command
line's help stay fast; everything else imports `ResultsDB` from here. Where each concern lives:

- `salctl.db.schema`: the tables (SQLAlchemy models of ``results.schema.sql``), the schema
  version and the refusal of a database of another one, how timestamps and NaN are stored.
- `salctl.db.connection`: opening a path or URL (read-only for the commands that only read),
  SQLite's settings for many local writers, driver errors as one-line messages.
- `salctl.db.paths`: run directories and artifact paths as stored (relative to the SQLite
  file's folder when below it) and as found on this machine.
- `salctl.db.claims`: the claim rule, which runs a worker may take.
- `salctl.db.store`: `ResultsDB` and the writes of a run's life (create, claim, heartbeat,
  epochs, artifacts, finish, resume clean-up), and `new_run_id`.
- `salctl.db.queries`: the reads behind the reports and ``salctl runs list/show``.

Run states are `salctl.status.RunStatus` (re-exported here), stored as their string values.
"""

from __future__ import annotations

from salctl.db.connection import DatabaseBusy
from salctl.db.schema import SCHEMA_VERSION, STATUSES, metadata
from salctl.db.store import ResultsDB, new_run_id
from salctl.status import RunStatus

__all__ = ["SCHEMA_VERSION", "DatabaseBusy", "STATUSES", "ResultsDB", "RunStatus", "metadata", "new_run_id"]
