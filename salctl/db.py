"""The results database: runs, one row per task per epoch, learner statistics, artifacts.

The only module of salctl that imports SQLAlchemy (STYLE.md). The schema is
``results.schema.sql`` at the repository root; the models below create the same schema and
``tests/test_db.py`` proves that they agree.

One `ResultsDB` per process: workers started by a sweep each open their own. SQLite (a plain
path, the default) runs in WAL mode with a busy timeout, so many local workers share one file;
any other SQLAlchemy URL (PostgreSQL for a cluster) works through the same portable statements.

Every timestamp is UTC ISO-8601 text with microseconds (``2025-01-31T12:00:00.000000+00:00``),
taken from the clock of the process that writes it.
"""

from __future__ import annotations

import hashlib
import json
import math
import uuid
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from salctl.errors import SalctlError
from salctl.records import EpochRecord

__all__ = ["SCHEMA_VERSION", "STATUSES", "ResultsDB", "metadata"]

SCHEMA_VERSION = 1
"""Version stamped in ``schema_info``; a database with another version is refused."""

STATUSES = ("pending", "running", "completed", "failed")
"""Run states: created by a sweep or `salctl train`, claimed by a worker, then finished."""

BUSY_TIMEOUT_S = 30.0
"""How long an SQLite writer waits for another writer's lock before giving up."""

_APPLICATION = "salctl"
_SQLITE_MAGIC = b"SQLite format 3\x00"
# Engine execution option that makes SQLite open the transaction with BEGIN IMMEDIATE: a writer
# takes the write lock up front (waiting up to the busy timeout) instead of failing at once when
# another process committed between its first read and its first write.
_WRITE = "salctl_write"

# Column types spelled the same in SQLite and PostgreSQL DDL.
_TEXT = sa.Text()
_INT = sa.Integer()
_BIGINT = sa.BigInteger()
_DOUBLE = sa.DOUBLE_PRECISION()


class _Base(DeclarativeBase):
    pass


metadata = _Base.metadata
"""The schema as SQLAlchemy metadata (the same tables as ``results.schema.sql``)."""


class SchemaInfo(_Base):
    """Key/value stamp: ``application`` = salctl and ``schema_version``."""

    __tablename__ = "schema_info"
    __table_args__ = (sa.PrimaryKeyConstraint("name", name="pk_schema_info"),)

    name: Mapped[str] = mapped_column(_TEXT)
    value: Mapped[str] = mapped_column(_TEXT)


class Run(_Base):
    """One training run: its configuration, state and where its files are."""

    __tablename__ = "runs"
    __table_args__ = (
        sa.PrimaryKeyConstraint("run_id", name="pk_runs"),
        sa.CheckConstraint(
            "status IN ('pending', 'running', 'completed', 'failed')", name="ck_runs_status"
        ),
        sa.Index("ix_runs_config_hash", "config_hash"),
    )

    run_id: Mapped[str] = mapped_column(_TEXT)
    status: Mapped[str] = mapped_column(_TEXT)
    config_json: Mapped[str] = mapped_column(_TEXT)
    config_hash: Mapped[str] = mapped_column(_TEXT)
    arch: Mapped[str] = mapped_column(_TEXT)
    alignment: Mapped[str] = mapped_column(_TEXT)
    alignment_ids_json: Mapped[str] = mapped_column(_TEXT)
    ratio: Mapped[str] = mapped_column(_TEXT)
    seed: Mapped[int] = mapped_column(_INT)
    tasks_json: Mapped[str] = mapped_column(_TEXT)
    preset: Mapped[str] = mapped_column(_TEXT)
    epochs_planned: Mapped[int] = mapped_column(_INT)
    run_dir: Mapped[str] = mapped_column(_TEXT)
    device: Mapped[str] = mapped_column(_TEXT)
    versions_json: Mapped[str] = mapped_column(_TEXT)
    worker: Mapped[str | None] = mapped_column(_TEXT)
    error: Mapped[str | None] = mapped_column(_TEXT)
    created_at: Mapped[str] = mapped_column(_TEXT)
    started_at: Mapped[str | None] = mapped_column(_TEXT)
    finished_at: Mapped[str | None] = mapped_column(_TEXT)
    heartbeat_at: Mapped[str | None] = mapped_column(_TEXT)


class Epoch(_Base):
    """One finished epoch of a run; counters are cumulative at its end."""

    __tablename__ = "epochs"
    __table_args__ = (
        sa.PrimaryKeyConstraint("run_id", "epoch", name="pk_epochs"),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.run_id"], name="fk_epochs_runs", ondelete="CASCADE"
        ),
    )

    run_id: Mapped[str] = mapped_column(_TEXT)
    epoch: Mapped[int] = mapped_column(_INT)
    env_steps: Mapped[int] = mapped_column(_BIGINT)
    gradient_steps: Mapped[int] = mapped_column(_BIGINT)
    wall_time_s: Mapped[float] = mapped_column(_DOUBLE)
    shares_json: Mapped[str] = mapped_column(_TEXT)
    created_at: Mapped[str] = mapped_column(_TEXT)


class TaskEpochRow(_Base):
    """One task's evaluation and cumulative counters at the end of one epoch."""

    __tablename__ = "task_epochs"
    __table_args__ = (
        sa.PrimaryKeyConstraint("run_id", "epoch", "task", name="pk_task_epochs"),
        sa.ForeignKeyConstraint(
            ["run_id", "epoch"],
            ["epochs.run_id", "epochs.epoch"],
            name="fk_task_epochs_epochs",
            ondelete="CASCADE",
        ),
        sa.Index("ix_task_epochs_task", "task"),
    )

    run_id: Mapped[str] = mapped_column(_TEXT)
    epoch: Mapped[int] = mapped_column(_INT)
    task: Mapped[str] = mapped_column(_TEXT)
    successes: Mapped[int] = mapped_column(_INT)
    episodes: Mapped[int] = mapped_column(_INT)
    success_rate: Mapped[float] = mapped_column(_DOUBLE)
    mean_return: Mapped[float | None] = mapped_column(_DOUBLE)  # NULL = NaN
    env_steps: Mapped[int] = mapped_column(_BIGINT)
    samples_updated: Mapped[int] = mapped_column(_BIGINT)


class EpochStat(_Base):
    """One learner statistic (mean over the epoch's updates) of one epoch."""

    __tablename__ = "epoch_stats"
    __table_args__ = (
        sa.PrimaryKeyConstraint("run_id", "epoch", "name", name="pk_epoch_stats"),
        sa.ForeignKeyConstraint(
            ["run_id", "epoch"],
            ["epochs.run_id", "epochs.epoch"],
            name="fk_epoch_stats_epochs",
            ondelete="CASCADE",
        ),
    )

    run_id: Mapped[str] = mapped_column(_TEXT)
    epoch: Mapped[int] = mapped_column(_INT)
    name: Mapped[str] = mapped_column(_TEXT)
    value: Mapped[float | None] = mapped_column(_DOUBLE)  # NULL = NaN


class Artifact(_Base):
    """A file a run wrote (checkpoint, latents, plot); one row per (run, kind, path)."""

    __tablename__ = "artifacts"
    __table_args__ = (
        sa.PrimaryKeyConstraint("run_id", "kind", "path", name="pk_artifacts"),
        sa.ForeignKeyConstraint(
            ["run_id"], ["runs.run_id"], name="fk_artifacts_runs", ondelete="CASCADE"
        ),
    )

    run_id: Mapped[str] = mapped_column(_TEXT)
    kind: Mapped[str] = mapped_column(_TEXT)
    path: Mapped[str] = mapped_column(_TEXT)
    epoch: Mapped[int | None] = mapped_column(_INT)
    meta_json: Mapped[str] = mapped_column(_TEXT)
    created_at: Mapped[str] = mapped_column(_TEXT)


_runs = Run.__table__
_epochs = Epoch.__table__
_tasks = TaskEpochRow.__table__
_stats = EpochStat.__table__
_artifacts = Artifact.__table__
_info = SchemaInfo.__table__

_JSON_COLUMNS = {
    "config_json": "config",
    "alignment_ids_json": "alignment_ids",
    "tasks_json": "tasks",
    "versions_json": "versions",
}
_SUMMARY_COLUMNS = (
    "run_id", "status", "arch", "alignment", "ratio", "seed", "preset", "config_hash",
    "epochs_planned", "created_at", "started_at", "finished_at", "heartbeat_at", "worker", "error",
)  # fmt: skip
_TASK_FIELDS = ("successes", "episodes", "success_rate", "mean_return", "env_steps",
                "samples_updated")  # fmt: skip


def _utc(t: datetime) -> str:
    return t.astimezone(UTC).isoformat(timespec="microseconds")


def _now() -> str:
    return _utc(datetime.now(UTC))


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _store_float(x: float | None) -> float | None:
    x = None if x is None else float(x)
    return None if x is None or math.isnan(x) else x


def _load_float(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _match(column: sa.ColumnElement, value: Any) -> sa.ColumnElement[bool] | None:
    if value is None:
        return None
    if isinstance(value, (str, int)):
        return column == value
    return column.in_(list(value))


class ResultsDB:
    """A salctl results database, opened (and created when new or empty) from a path or URL.

    ``url`` is a filesystem path (an SQLite file, parent directories created) or any SQLAlchemy
    URL (``sqlite:///results.db``, ``postgresql+psycopg://user@host/db``). A database stamped with
    another schema version, one that holds other tables, or a file that is not a database is
    refused with a `SalctlError` and left untouched. Usable as a context manager.
    """

    def __init__(self, url: str) -> None:
        self._given = str(url)
        self._sqlite_file: Path | None = None
        self._engine = self._make_engine(self._given)
        self._writer = self._engine.execution_options(**{_WRITE: True})
        try:
            with self._guard():
                self._open()
        except BaseException:
            self._engine.dispose()
            raise

    # -- opening -------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The database as given (a path), or its URL with any password hidden."""
        return self._display

    def _make_engine(self, given: str) -> sa.Engine:
        if "://" in given:
            try:
                url = sa.make_url(given)
            except sa.exc.ArgumentError as e:
                raise SalctlError(f"{given}: not a database URL ({_one_line(e)})") from e
            self._display = url.render_as_string(hide_password=True)
        else:
            url = sa.URL.create("sqlite", database=str(Path(given).expanduser()))
            self._display = given
        if url.get_backend_name() != "sqlite":
            try:
                return sa.create_engine(url, pool_pre_ping=True)
            except (ImportError, sa.exc.NoSuchModuleError) as e:
                raise SalctlError(
                    f"{self._display}: cannot load its driver ({_one_line(e)})"
                ) from e
        if url.database and url.database != ":memory:" and not url.database.startswith("file:"):
            self._sqlite_file = Path(url.database)
            self._check_sqlite_file(self._sqlite_file)
        engine = sa.create_engine(
            url, connect_args={"timeout": BUSY_TIMEOUT_S, "check_same_thread": False}
        )
        sa.event.listen(engine, "connect", _sqlite_on_connect)
        sa.event.listen(engine, "begin", _sqlite_on_begin)
        return engine

    def _check_sqlite_file(self, path: Path) -> None:
        if path.is_dir():
            raise SalctlError(f"{self._display}: is a directory, not a database file")
        if path.is_file() and path.stat().st_size > 0:
            with path.open("rb") as f:
                head = f.read(len(_SQLITE_MAGIC))
            if head != _SQLITE_MAGIC:
                raise SalctlError(
                    f"{self._display}: not a database (the file holds something else)"
                )
        else:
            path.parent.mkdir(parents=True, exist_ok=True)

    def _open(self) -> None:
        # Validate read-only first, so a refused database is never written to (not even the
        # WAL switch, which rewrites the file header).
        if self._validate():
            self._set_wal()
            return
        self._set_wal()
        try:
            with self._writer.begin() as conn:
                # Checked again under the write lock: several workers may open a new file at once.
                if not sa.inspect(conn).get_table_names():
                    metadata.create_all(conn)
                    conn.execute(
                        sa.insert(_info),
                        [
                            {"name": "application", "value": _APPLICATION},
                            {"name": "schema_version", "value": str(SCHEMA_VERSION)},
                        ],
                    )
                    return
        except sa.exc.DBAPIError:
            # Another process created the schema first (possible without SQLite's write lock).
            if not self._validate():
                raise
            return
        if not self._validate():
            raise SalctlError(f"{self._display}: results database is empty after creation")

    def _validate(self) -> bool:
        """True for a complete database of this schema version, False for an empty one."""
        with self._engine.connect() as conn:
            tables = set(sa.inspect(conn).get_table_names())
            if not tables:
                return False
            if _info.name not in tables:
                raise SalctlError(f"{self._display}: not a salctl results database")
            try:
                stamp = dict(conn.execute(sa.select(_info.c.name, _info.c.value)).all())
            except sa.exc.DBAPIError as e:
                raise SalctlError(f"{self._display}: not a salctl results database") from e
        if stamp.get("application") != _APPLICATION:
            raise SalctlError(f"{self._display}: not a salctl results database")
        version = stamp.get("schema_version")
        if version != str(SCHEMA_VERSION):
            raise SalctlError(
                f"{self._display}: results database has schema version {version}; "
                f"this salctl reads version {SCHEMA_VERSION}"
            )
        missing = sorted(set(metadata.tables) - tables)
        if missing:
            raise SalctlError(
                f"{self._display}: results database lacks tables {', '.join(missing)}"
            )
        return True

    def _set_wal(self) -> None:
        if self._sqlite_file is None:
            return
        # journal_mode cannot change inside a transaction: use the driver connection directly
        # (autocommit, see _sqlite_on_connect). The mode is stored in the file and persists.
        raw = self._engine.raw_connection()
        try:
            cur = raw.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.fetchall()
            cur.close()
        finally:
            raw.close()

    @contextmanager
    def _guard(self) -> Iterator[None]:
        """Turn driver errors (locked, unreachable, corrupt) into one-line `SalctlError`s."""
        try:
            yield
        except sa.exc.DBAPIError as e:
            raise SalctlError(f"{self._display}: {_one_line(e.orig)}") from e

    def close(self) -> None:
        """Release the connections."""
        self._engine.dispose()

    def __enter__(self) -> ResultsDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ResultsDB({self._display!r})"

    # -- runs ----------------------------------------------------------------------------------

    def _unknown(self, run_id: str) -> SalctlError:
        return SalctlError(
            f"no run {run_id!r} in {self._display}; `salctl runs list` lists the runs"
        )

    def _require_run(self, conn: sa.Connection, run_id: str) -> None:
        found = conn.execute(sa.select(_runs.c.run_id).where(_runs.c.run_id == run_id)).first()
        if found is None:
            raise self._unknown(run_id)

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
    ) -> str:
        """Add a pending run and return its id (12 random hex digits unless ``run_id`` is given).

        ``config`` is a `RunConfig` or its ``to_dict()``; arch, alignment, ratio, seed, tasks and
        preset are copied into their own columns, and the config is stored as sorted-key JSON with
        its hash (the same hash as ``RunConfig.config_hash()``). ``alignment_ids`` maps each task
        key to its task ID, ``versions`` each package to its version.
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
        run_id = uuid.uuid4().hex[:12] if run_id is None else str(run_id)
        if not run_id:
            raise SalctlError("run id must not be empty")
        row = {
            "run_id": run_id,
            "status": "pending",
            "config_json": config_json,
            "config_hash": hashlib.sha256(config_json.encode()).hexdigest()[:16],
            "arch": str(config["arch"]),
            "alignment": str(config["alignment"]),
            "alignment_ids_json": json.dumps({str(k): int(v) for k, v in alignment_ids.items()}),
            "ratio": str(config["ratio"]),
            "seed": int(config["seed"]),
            "tasks_json": json.dumps([str(t) for t in config["tasks"]]),
            "preset": str(config["preset"]),
            "epochs_planned": int(epochs_planned),
            "run_dir": str(run_dir),
            "device": str(device),
            "versions_json": json.dumps(
                {str(k): str(v) for k, v in versions.items()}, sort_keys=True
            ),
            "created_at": _now(),
        }
        with self._guard():
            try:
                with self._writer.begin() as conn:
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

        One conditional UPDATE, so of any number of concurrent claimers at most one wins. A
        pending run is always claimable; a running one only when its heartbeat is older than
        ``stale_after_s`` seconds (its worker presumably died) or with ``force``; a failed one
        with ``retry_failed`` or ``force``; a completed one never. Winning sets status running,
        the worker, started_at (first claim only) and the heartbeat, and clears finished_at and
        error. Raises `SalctlError` for an unknown run.
        """
        claimable = [_runs.c.status == "pending"]
        if force:
            claimable.append(_runs.c.status == "running")
        elif stale_after_s is not None:
            cutoff = _utc(datetime.now(UTC) - timedelta(seconds=float(stale_after_s)))
            claimable.append(
                sa.and_(
                    _runs.c.status == "running",
                    sa.or_(_runs.c.heartbeat_at.is_(None), _runs.c.heartbeat_at < cutoff),
                )
            )
        if force or retry_failed:
            claimable.append(_runs.c.status == "failed")
        now = _now()
        stmt = (
            sa.update(_runs)
            .where(_runs.c.run_id == run_id, sa.or_(*claimable))
            .values(
                status="running",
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
        self._touch(run_id, heartbeat_at=_now())

    def finish_run(self, run_id: str, status: str, error: str | None = None) -> None:
        """End a run: ``status`` is ``completed`` or ``failed`` (then ``error`` says why)."""
        if status not in ("completed", "failed"):
            raise SalctlError(f"a run finishes completed or failed, not {status!r}")
        now = _now()
        self._touch(run_id, status=status, error=error, finished_at=now, heartbeat_at=now)

    def _touch(self, run_id: str, **values: Any) -> None:
        stmt = sa.update(_runs).where(_runs.c.run_id == run_id).values(**values)
        with self._guard(), self._writer.begin() as conn:
            if conn.execute(stmt).rowcount != 1:
                raise self._unknown(run_id)

    def _summary_select(self) -> sa.Select:
        done = (
            sa.select(sa.func.count()).where(_epochs.c.run_id == _runs.c.run_id).scalar_subquery()
        )
        # Correlated to the outer run explicitly: nested inside `success`, auto-correlation
        # would take the max epoch over every run's rows.
        last = (
            sa.select(sa.func.max(_epochs.c.epoch))
            .where(_epochs.c.run_id == _runs.c.run_id)
            .correlate(_runs)
            .scalar_subquery()
        )
        success = (
            sa.select(sa.func.avg(_tasks.c.success_rate))
            .where(_tasks.c.run_id == _runs.c.run_id, _tasks.c.epoch == last)
            .correlate(_runs)
            .scalar_subquery()
        )
        return sa.select(
            _runs,
            done.label("epochs_done"),
            sa.func.coalesce(last, 0).label("last_epoch"),
            success.label("mean_success"),
        )

    def get_run(self, run_id: str) -> dict[str, Any]:
        """Every column of the run, JSON columns decoded (``config``, ``alignment_ids``,
        ``tasks``, ``versions``), plus ``epochs_done``, ``last_epoch`` and ``mean_success``
        (mean success rate over tasks at the last epoch, None before the first)."""
        stmt = self._summary_select().where(_runs.c.run_id == run_id)
        with self._guard(), self._engine.connect() as conn:
            row = conn.execute(stmt).mappings().first()
        if row is None:
            raise self._unknown(run_id)
        out = {}
        for key, value in row.items():
            if key in _JSON_COLUMNS:
                out[_JSON_COLUMNS[key]] = json.loads(value)
            else:
                out[key] = value
        return out

    def list_runs(
        self,
        *,
        arch: str | Iterable[str] | None = None,
        alignment: str | Iterable[str] | None = None,
        ratio: str | Iterable[str] | None = None,
        seed: int | Iterable[int] | None = None,
        preset: str | Iterable[str] | None = None,
        status: str | Iterable[str] | None = None,
        run_ids: Iterable[str] | None = None,
    ) -> list[dict[str, Any]]:
        """Run summaries in creation order, optionally filtered (each filter a value or a list).

        Each has run_id, status, arch, alignment, ratio, seed, preset, config_hash,
        epochs_planned, epochs_done, last_epoch, mean_success, created_at, started_at,
        finished_at, heartbeat_at, worker and error.
        """
        if isinstance(run_ids, str):
            run_ids = [run_ids]
        filters = [
            _match(_runs.c.arch, arch),
            _match(_runs.c.alignment, alignment),
            _match(_runs.c.ratio, ratio),
            _match(_runs.c.seed, seed),
            _match(_runs.c.preset, preset),
            _match(_runs.c.status, status),
            _match(_runs.c.run_id, run_ids),
        ]
        return self._summaries([f for f in filters if f is not None])

    def find_runs_by_hash(self, config_hash: str) -> list[dict[str, Any]]:
        """Summaries (as `list_runs`) of the runs whose config has this hash, oldest first."""
        return self._summaries([_runs.c.config_hash == config_hash])

    def _summaries(self, where: list[sa.ColumnElement[bool]]) -> list[dict[str, Any]]:
        stmt = self._summary_select().where(*where).order_by(_runs.c.created_at, _runs.c.run_id)
        keys = (*_SUMMARY_COLUMNS, "epochs_done", "last_epoch", "mean_success")
        with self._guard(), self._engine.connect() as conn:
            rows = conn.execute(stmt).mappings().all()
        return [{k: row[k] for k in keys} for row in rows]

    # -- epochs --------------------------------------------------------------------------------

    def record_epoch(self, run_id: str, rec: EpochRecord) -> None:
        """Write one finished epoch (its row, one row per task, one per stat) in one
        transaction, and refresh the run's heartbeat. An epoch already written is refused."""
        epoch = int(rec.epoch)
        now = _now()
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
                "mean_return": _store_float(t.mean_return),
                "env_steps": int(t.env_steps),
                "samples_updated": int(t.samples_updated),
            }
            for t in rec.tasks
        ]
        stat_rows = [
            {"run_id": run_id, "epoch": epoch, "name": str(k), "value": _store_float(v)}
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
                    f"run {run_id}: epoch {epoch} not written ({_one_line(e.orig)})"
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

    def last_epoch(self, run_id: str) -> int:
        """The highest epoch written for the run, 0 when none."""
        with self._guard(), self._engine.connect() as conn:
            self._require_run(conn, run_id)
            last = conn.execute(
                sa.select(sa.func.max(_epochs.c.epoch)).where(_epochs.c.run_id == run_id)
            ).scalar()
        return int(last or 0)

    def run_epochs(self, run_id: str) -> list[dict[str, Any]]:
        """Every epoch of the run in order: ``{"epoch", "env_steps", "gradient_steps",
        "wall_time_s", "shares": {domain: share}, "stats": {name: value}, "tasks": {TASK_KEY:
        {"successes", "episodes", "success_rate", "mean_return", "env_steps",
        "samples_updated"}}}``; tasks in the run's task order. NaN was stored as NULL and comes
        back as NaN."""
        with self._guard(), self._engine.connect() as conn:
            tasks_json = conn.execute(
                sa.select(_runs.c.tasks_json).where(_runs.c.run_id == run_id)
            ).scalar()
            if tasks_json is None:
                raise self._unknown(run_id)
            epochs = (
                conn.execute(
                    sa.select(_epochs).where(_epochs.c.run_id == run_id).order_by(_epochs.c.epoch)
                )
                .mappings()
                .all()
            )
            task_rows = (
                conn.execute(
                    sa.select(_tasks)
                    .where(_tasks.c.run_id == run_id)
                    .order_by(_tasks.c.epoch, _tasks.c.task)
                )
                .mappings()
                .all()
            )
            stat_rows = (
                conn.execute(
                    sa.select(_stats)
                    .where(_stats.c.run_id == run_id)
                    .order_by(_stats.c.epoch, _stats.c.name)
                )
                .mappings()
                .all()
            )
        order = {task: i for i, task in enumerate(json.loads(tasks_json))}
        out = {
            e["epoch"]: {
                "epoch": e["epoch"],
                "env_steps": e["env_steps"],
                "gradient_steps": e["gradient_steps"],
                "wall_time_s": e["wall_time_s"],
                "shares": json.loads(e["shares_json"]),
                "stats": {},
                "tasks": {},
            }
            for e in epochs
        }
        for s in stat_rows:
            out[s["epoch"]]["stats"][s["name"]] = _load_float(s["value"])
        for t in sorted(
            task_rows, key=lambda r: (r["epoch"], order.get(r["task"], len(order)), r["task"])
        ):
            fields = {k: t[k] for k in _TASK_FIELDS}
            fields["mean_return"] = _load_float(fields["mean_return"])
            out[t["epoch"]]["tasks"][t["task"]] = fields
        return list(out.values())

    def task_epochs_frame(self, run_ids: Iterable[str] | None = None) -> Any:
        """A long-form pandas DataFrame, one row per (run, epoch, task), for reports.

        Columns: run_id, arch, alignment, ratio, seed, preset, epoch, env_steps, gradient_steps
        (cumulative over the run), task, success_rate, successes, episodes, mean_return (NaN
        where not finite), task_env_steps and samples_updated (cumulative for the task).
        """
        import pandas as pd

        stmt = (
            sa.select(
                _runs.c.run_id,
                _runs.c.arch,
                _runs.c.alignment,
                _runs.c.ratio,
                _runs.c.seed,
                _runs.c.preset,
                _epochs.c.epoch,
                _epochs.c.env_steps,
                _epochs.c.gradient_steps,
                _tasks.c.task,
                _tasks.c.success_rate,
                _tasks.c.successes,
                _tasks.c.episodes,
                _tasks.c.mean_return,
                _tasks.c.env_steps.label("task_env_steps"),
                _tasks.c.samples_updated,
            )  # fmt: skip
            .select_from(
                _tasks.join(
                    _epochs,
                    sa.and_(_epochs.c.run_id == _tasks.c.run_id, _epochs.c.epoch == _tasks.c.epoch),
                ).join(_runs, _runs.c.run_id == _tasks.c.run_id)
            )
            .order_by(_runs.c.run_id, _epochs.c.epoch, _tasks.c.task)
        )
        if run_ids is not None:
            stmt = stmt.where(
                _runs.c.run_id.in_([run_ids] if isinstance(run_ids, str) else list(run_ids))
            )
        with self._guard(), self._engine.connect() as conn:
            result = conn.execute(stmt)
            columns = list(result.keys())
            rows = result.all()
        frame = pd.DataFrame(rows, columns=columns)
        frame["mean_return"] = frame["mean_return"].astype(float)
        return frame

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
        run-level file. Adding the same (run, kind, path) again replaces its epoch and meta."""
        row = {
            "run_id": run_id,
            "kind": str(kind),
            "path": str(path),
            "epoch": None if epoch is None else int(epoch),
            "meta_json": json.dumps(dict(meta or {}), sort_keys=True),
            "created_at": _now(),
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

    def artifacts(self, run_id: str, kind: str | None = None) -> list[dict[str, Any]]:
        """The run's artifacts (optionally of one kind) as ``{"run_id", "epoch", "kind", "path",
        "meta", "created_at"}``, run-level ones first, then by epoch and time."""
        stmt = sa.select(_artifacts).where(_artifacts.c.run_id == run_id)
        if kind is not None:
            stmt = stmt.where(_artifacts.c.kind == kind)
        stmt = stmt.order_by(
            _artifacts.c.epoch.is_not(None),
            _artifacts.c.epoch,
            _artifacts.c.created_at,
            _artifacts.c.path,
        )
        with self._guard(), self._engine.connect() as conn:
            self._require_run(conn, run_id)
            rows = conn.execute(stmt).mappings().all()
        return [
            {
                "run_id": r["run_id"],
                "epoch": r["epoch"],
                "kind": r["kind"],
                "path": r["path"],
                "meta": json.loads(r["meta_json"]),
                "created_at": r["created_at"],
            }
            for r in rows
        ]


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    # Autocommit at the driver level, with transactions begun explicitly in _sqlite_on_begin
    # (SQLAlchemy's recipe for pysqlite): the driver's own implicit BEGIN would neither cover
    # DDL nor take the write lock up front.
    dbapi_connection.isolation_level = None
    cur = dbapi_connection.cursor()
    cur.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()


def _sqlite_on_begin(conn: sa.Connection) -> None:
    conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get(_WRITE) else "BEGIN")
