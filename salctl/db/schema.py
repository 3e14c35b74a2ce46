"""The schema of the results database: its tables as SQLAlchemy models, its version stamp, and
the conventions of the values stored in it.

``results.schema.sql`` at the repository root is the same schema as plain DDL;
``tests/test_db.py`` proves that the models below create exactly it. A database is stamped in
``schema_info`` with ``application`` = salctl and ``schema_version``; `check_schema` refuses one
with another version (or not salctl's at all) before anything writes to it.

Stored values (the conventions listed in ``results.schema.sql``): timestamps are UTC ISO-8601
text with microseconds (``2025-01-31T12:00:00.000000+00:00``, fixed width, so text order is time
order), taken from the clock of the process that writes them; NaN is stored as NULL, as SQLite
cannot store NaN.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import sqlalchemy as sa
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from salctl.errors import SalctlError
from salctl.status import RunStatus

__all__ = [
    "SCHEMA_VERSION",
    "STATUSES",
    "Artifact",
    "Epoch",
    "EpochStat",
    "Run",
    "SchemaInfo",
    "TaskEpochRow",
    "check_schema",
    "create_schema",
    "metadata",
]

SCHEMA_VERSION = 1
"""Version stamped in ``schema_info``; a database with another version is refused."""

STATUSES = tuple(s.value for s in RunStatus)
"""The run states `RunStatus` defines, as the plain strings ``runs.status`` holds."""
_STATUS_LIST = ", ".join(f"'{s}'" for s in STATUSES)

APPLICATION = "salctl"
"""The ``application`` stamp in ``schema_info``: a database without it is not salctl's."""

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
        # status IN ('pending', 'running', 'completed', 'failed'), spelled out from RunStatus.
        sa.CheckConstraint(f"status IN ({_STATUS_LIST})", name="ck_runs_status"),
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


runs = Run.__table__
epochs = Epoch.__table__
task_epochs = TaskEpochRow.__table__
epoch_stats = EpochStat.__table__
artifacts = Artifact.__table__
schema_info = SchemaInfo.__table__


# -- creating and checking a database -------------------------------------------------------------


def create_schema(conn: sa.Connection) -> None:
    """Create every table in an empty database and stamp it with this schema version."""
    metadata.create_all(conn)
    conn.execute(
        sa.insert(schema_info),
        [
            {"name": "application", "value": APPLICATION},
            {"name": "schema_version", "value": str(SCHEMA_VERSION)},
        ],
    )


def check_schema(conn: sa.Connection, name: str) -> bool:
    """True for a complete salctl database of this schema version, False for an empty one.

    Anything else is refused with a `SalctlError` that starts with ``name`` (the database as
    the user gave it): other tables and no stamp, another application's stamp, another schema
    version, or tables missing. Only reads.
    """
    tables = set(sa.inspect(conn).get_table_names())
    if not tables:
        return False
    if schema_info.name not in tables:
        raise SalctlError(f"{name}: not a salctl results database")
    try:
        stamp = dict(conn.execute(sa.select(schema_info.c.name, schema_info.c.value)).all())
    except sa.exc.DBAPIError as e:
        raise SalctlError(f"{name}: not a salctl results database") from e
    if stamp.get("application") != APPLICATION:
        raise SalctlError(f"{name}: not a salctl results database")
    version = stamp.get("schema_version")
    if version != str(SCHEMA_VERSION):
        raise SalctlError(
            f"{name}: results database has schema version {version}; "
            f"this salctl reads version {SCHEMA_VERSION}"
        )
    missing = sorted(set(metadata.tables) - tables)
    if missing:
        raise SalctlError(f"{name}: results database lacks tables {', '.join(missing)}")
    return True


# -- stored values --------------------------------------------------------------------------------


def timestamp(t: datetime) -> str:
    """A time as stored: UTC ISO-8601 text with microseconds."""
    return t.astimezone(UTC).isoformat(timespec="microseconds")


def now_timestamp() -> str:
    """This process's clock, as stored."""
    return timestamp(datetime.now(UTC))


def store_float(x: float | None) -> float | None:
    """A float as stored: NaN (and None) become NULL."""
    x = None if x is None else float(x)
    return None if x is None or math.isnan(x) else x


def load_float(x: float | None) -> float:
    """A stored float read back: NULL becomes NaN."""
    return math.nan if x is None else float(x)
