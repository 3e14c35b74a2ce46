"""The run store: `ResultsDB`, and every write a run's life makes to the results database.

A sweep or `salctl train` creates a run (pending); a worker claims it (running) under the claim
rule of `salctl.db.claims`, beats its heartbeat, writes each finished epoch and the files it
saved, and finishes it completed or failed. Resuming a run first deletes the epochs written after
the checkpoint it resumes from. The reads are in `salctl.db.queries`, opening and the SQLite
settings in `salctl.db.connection`.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Mapping
from typing import Any

import sqlalchemy as sa

from salctl.config import config_dict_hash
from salctl.db.claims import claimable
from salctl.db.connection import one_line
from salctl.db.paths import stored_path
from salctl.db.queries import RunQueries
from salctl.db.schema import artifacts as _artifacts
from salctl.db.schema import epoch_stats as _stats
from salctl.db.schema import epochs as _epochs
from salctl.db.schema import now_timestamp, store_float
from salctl.db.schema import runs as _runs
from salctl.db.schema import task_epochs as _tasks
from salctl.errors import SalctlError
from salctl.records import EpochRecord
from salctl.status import RunStatus

__all__ = ["ResultsDB", "new_run_id"]


def new_run_id() -> str:
    """A fresh run id: 12 random hex digits (also the name of the run's directory)."""
    return uuid.uuid4().hex[:12]


class ResultsDB(RunQueries):
    """A salctl results database, opened (and created when new or empty) from a path or URL.

    ``url`` is a filesystem path (an SQLite file, parent directories created) or any SQLAlchemy
    URL (``sqlite:///results.db``, ``postgresql+psycopg://user@host/db``). A database stamped with
    another schema version, one that holds other tables, or a file that is not a database is
    refused with a `SalctlError` and left untouched. Usable as a context manager. One per
    process: workers started by a sweep each open their own. ``read_only=True`` (every command
    that only reads) changes nothing and creates nothing: a missing file or an empty database
    is an error, and the writes below fail (`salctl.db.connection`).

    The writes are below; the reads come from `RunQueries`, opening from `Connection`.
    """

    # -- runs ----------------------------------------------------------------------------------

    def create_run(
        self,
        config: Any,
        *,
        alignment_ids: Mapping[str, int],
        run_dir: str,
        device: str,
        versions: Mapping[str, str],
        epochs_planned: int,
        run_id: str | None = None,
        if_absent: bool = False,
    ) -> str:
        """Add a pending run and return its id (12 random hex digits unless ``run_id`` is given).
        With ``if_absent``, a run of the same configuration already in the database is returned
        instead, checked under the write lock, so that two sweeps started at once on one
        database create each run once.

        ``config`` is a `RunConfig` or its ``to_dict()``; arch, alignment, ratio, seed, tasks and
        preset are copied into their own columns, and the config is stored as sorted-key JSON with
        its hash (`salctl.config.config_dict_hash`, which ``RunConfig.config_hash()`` is).
        ``alignment_ids`` maps each task key to its task ID, ``versions`` each package to its
        version. ``run_dir`` is stored relative to the SQLite file's directory when it lies
        below it, else as given (`salctl.db.paths.stored_path`); `get_run` resolves it.
        """
        if hasattr(config, "to_dict"):
            config = config.to_dict()
        if not isinstance(config, Mapping):
            raise SalctlError(
                f"run config must be a RunConfig or a mapping, not {type(config).__name__}"
            )
        missing = [
            k for k in ("arch", "alignment", "ratio", "seed", "tasks", "preset") if k not in config
        ]
        if missing:
            raise SalctlError(f"run config lacks {', '.join(missing)}")
        config_json = json.dumps(dict(config), sort_keys=True)
        run_id = new_run_id() if run_id is None else str(run_id)
        if not run_id:
            raise SalctlError("run id must not be empty")
        row = {
            "run_id": run_id,
            "status": RunStatus.PENDING.value,
            "config_json": config_json,
            "config_hash": config_dict_hash(dict(config)),
            "arch": str(config["arch"]),
            "alignment": str(config["alignment"]),
            "alignment_ids_json": json.dumps({str(k): int(v) for k, v in alignment_ids.items()}),
            "ratio": str(config["ratio"]),
            "seed": int(config["seed"]),
            "tasks_json": json.dumps([str(t) for t in config["tasks"]]),
            "preset": str(config["preset"]),
            "epochs_planned": int(epochs_planned),
            "run_dir": stored_path(self.db_dir, run_dir),
            "device": str(device),
            "versions_json": json.dumps(
                {str(k): str(v) for k, v in versions.items()}, sort_keys=True
            ),
            "created_at": now_timestamp(),
        }
        with self._guard():
            try:
                with self._writer.begin() as conn:
                    if if_absent:
                        if conn.dialect.name == "postgresql":  # SQLite: BEGIN IMMEDIATE did it
                            conn.execute(sa.text("LOCK TABLE runs IN SHARE ROW EXCLUSIVE MODE"))
                        found = conn.execute(
                            sa.select(_runs.c.run_id)
                            .where(_runs.c.config_hash == row["config_hash"])
                            .order_by(_runs.c.created_at, _runs.c.run_id)
                        ).first()
                        if found is not None:
                            return found[0]
                    conn.execute(sa.insert(_runs), row)
            except sa.exc.IntegrityError as e:
                raise SalctlError(f"run {run_id!r} already exists in {self._display}") from e
        return run_id

    def claim_run(
        self,
        run_id: str,
        worker: str,
        *,
        stale_after_s: float | None = None,
        force: bool = False,
        retry_failed: bool = False,
    ) -> bool:
        """Make ``worker`` the one process running ``run_id``; True if this call won it.

        One conditional UPDATE, so of any number of concurrent claimers at most one wins. Which
        runs are claimable (pending ones, stale or forced running ones, failed ones on retry,
        never completed ones) is `salctl.db.claims.claimable`, which `claimable_runs` asks too.
        Winning sets status running, the worker, started_at (first claim only) and the
        heartbeat, and clears finished_at and error. Raises `SalctlError` for an unknown run.
        """
        now = now_timestamp()
        stmt = (
            sa.update(_runs)
            .where(
                _runs.c.run_id == run_id,
                claimable(stale_after_s=stale_after_s, force=force, retry_failed=retry_failed),
            )
            .values(
                status=RunStatus.RUNNING.value,
                worker=str(worker),
                started_at=sa.func.coalesce(_runs.c.started_at, now),
                heartbeat_at=now,
                finished_at=None,
                error=None,
            )
        )
        with self._guard(), self._writer.begin() as conn:
            if conn.execute(stmt).rowcount == 1:
                return True
            self._require_run(conn, run_id)
            return False

    def heartbeat(self, run_id: str) -> None:
        """Set the run's heartbeat to now (a worker calls it at least once per epoch)."""
        self._touch(run_id, heartbeat_at=now_timestamp())

    def finish_run(self, run_id: str, status: str, error: str | None = None) -> None:
        """End a run: ``status`` is ``completed`` or ``failed`` (then ``error`` says why)."""
        if status not in (RunStatus.COMPLETED, RunStatus.FAILED):
            raise SalctlError(f"a run finishes completed or failed, not {str(status)!r}")
        now = now_timestamp()
        self._touch(
            run_id, status=RunStatus(status).value, error=error, finished_at=now, heartbeat_at=now
        )

    def set_alignment_ids(self, run_id: str, ids: dict[str, int]) -> None:
        """Record the IDs a run trains with once they are inferred (``--alignment auto``)."""
        self._touch(run_id, alignment_ids_json=json.dumps(dict(ids), sort_keys=True))

    def _touch(self, run_id: str, **values: Any) -> None:
        stmt = sa.update(_runs).where(_runs.c.run_id == run_id).values(**values)
        with self._guard(), self._writer.begin() as conn:
            if conn.execute(stmt).rowcount != 1:
                raise self._unknown(run_id)

    # -- epochs --------------------------------------------------------------------------------

    def record_epoch(self, run_id: str, rec: EpochRecord) -> None:
        """Write one finished epoch (its row, one row per task, one per stat) in one
        transaction, and refresh the run's heartbeat. An epoch already written is refused."""
        epoch = int(rec.epoch)
        now = now_timestamp()
        epoch_row = {
            "run_id": run_id,
            "epoch": epoch,
            "env_steps": int(rec.env_steps),
            "gradient_steps": int(rec.gradient_steps),
            "wall_time_s": float(rec.wall_time_s),
            "shares_json": json.dumps({str(k): float(v) for k, v in rec.shares.items()}),
            "created_at": now,
        }
        task_rows = [
            {
                "run_id": run_id,
                "epoch": epoch,
                "task": t.task,
                "successes": int(t.successes),
                "episodes": int(t.episodes),
                "success_rate": float(t.success_rate),
                "mean_return": store_float(t.mean_return),
                "env_steps": int(t.env_steps),
                "samples_updated": int(t.samples_updated),
            }
            for t in rec.tasks
        ]
        stat_rows = [
            {"run_id": run_id, "epoch": epoch, "name": str(k), "value": store_float(v)}
            for k, v in rec.stats.items()
        ]
        with self._guard():
            try:
                with self._writer.begin() as conn:
                    self._require_run(conn, run_id)
                    exists = conn.execute(
                        sa.select(_epochs.c.epoch).where(
                            _epochs.c.run_id == run_id, _epochs.c.epoch == epoch
                        )
                    ).first()
                    if exists is not None:
                        raise SalctlError(f"run {run_id}: epoch {epoch} is already recorded")
                    conn.execute(sa.insert(_epochs), epoch_row)
                    if task_rows:
                        conn.execute(sa.insert(_tasks), task_rows)
                    if stat_rows:
                        conn.execute(sa.insert(_stats), stat_rows)
                    conn.execute(
                        sa.update(_runs).where(_runs.c.run_id == run_id).values(heartbeat_at=now)
                    )
            except sa.exc.IntegrityError as e:
                raise SalctlError(
                    f"run {run_id}: epoch {epoch} not written ({one_line(e.orig)})"
                ) from e

    def delete_epochs_after(self, run_id: str, epoch: int) -> int:
        """Remove the epochs after ``epoch`` (with their task and stat rows, and the artifact
        rows of those epochs) in one transaction, before resuming from that epoch's checkpoint.
        Returns how many epochs were removed. Files on disk are not touched."""
        epoch = int(epoch)
        with self._guard(), self._writer.begin() as conn:
            self._require_run(conn, run_id)
            for table in (_tasks, _stats, _artifacts):
                conn.execute(
                    sa.delete(table).where(table.c.run_id == run_id, table.c.epoch > epoch)
                )
            result = conn.execute(
                sa.delete(_epochs).where(_epochs.c.run_id == run_id, _epochs.c.epoch > epoch)
            )
            return int(result.rowcount)

    # -- artifacts -----------------------------------------------------------------------------

    def add_artifact(
        self,
        run_id: str,
        epoch: int | None,
        kind: str,
        path: str,
        meta: Mapping[str, Any] | None = None,
    ) -> None:
        """Record a file the run wrote (``kind`` e.g. checkpoint, latents); ``epoch`` None for a
        run-level file. Adding the same (run, kind, path) again replaces its epoch and meta. The
        path is stored as a run directory is (`salctl.db.paths.stored_path`)."""
        row = {
            "run_id": run_id,
            "kind": str(kind),
            "path": stored_path(self.db_dir, path),
            "epoch": None if epoch is None else int(epoch),
            "meta_json": json.dumps(dict(meta or {}), sort_keys=True),
            "created_at": now_timestamp(),
        }
        same = sa.and_(
            _artifacts.c.run_id == run_id,
            _artifacts.c.kind == row["kind"],
            _artifacts.c.path == row["path"],
        )
        with self._guard(), self._writer.begin() as conn:
            self._require_run(conn, run_id)
            conn.execute(sa.delete(_artifacts).where(same))
            conn.execute(sa.insert(_artifacts), row)
