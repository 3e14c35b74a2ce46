"""Opening a results database: the engine for a path or URL, SQLite's settings for many local
writers, the schema check on open, and driver errors turned into one-line messages.

SQLite (a plain path, the default) runs in WAL mode with a busy timeout, and every write
transaction takes the write lock when it begins, so many local workers share one file; any
other SQLAlchemy URL (PostgreSQL for a cluster) works through the same portable statements.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Self

import sqlalchemy as sa

from salctl.db.schema import check_schema, create_schema
from salctl.db.schema import runs as _runs
from salctl.errors import SalctlError

BUSY_TIMEOUT_S = 30.0
"""How long an SQLite writer waits for another writer's lock before giving up
(``$SALCTL_BUSY_TIMEOUT_S`` overrides it)."""


def busy_timeout_s() -> float:
    return float(os.environ.get("SALCTL_BUSY_TIMEOUT_S", BUSY_TIMEOUT_S))

_SQLITE_MAGIC = b"SQLite format 3\x00"
# Engine execution option that makes SQLite open the transaction with BEGIN IMMEDIATE: a writer
# takes the write lock up front (waiting up to the busy timeout) instead of failing at once when
# another process committed between its first read and its first write.
_WRITE = "salctl_write"


class DatabaseBusy(SalctlError):
    """Another writer held the database's lock past the busy timeout (nothing was written)."""


_BUSY = ("database is locked", "database is busy", "database table is locked",
         "lock timeout", "could not obtain lock", "deadlock detected")


def is_busy(exc: BaseException) -> bool:
    """Whether a driver error says another writer holds the lock (SQLite, PostgreSQL)."""
    text = str(exc).lower()
    return any(k in text for k in _BUSY)


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (driver messages span several)."""
    return " ".join(str(exc).split()) or type(exc).__name__


class Connection:
    """The engine of one results database, opened (and created when new or empty) from a path
    or URL; the queries and writes (`salctl.db.queries`, `salctl.db.store`) build on it."""

    def __init__(self, url: str) -> None:
        self._given = str(url)
        self._sqlite_file: Path | None = None
        self._engine = self._make_engine(self._given)
        # Transactions begun on the writer take SQLite's write lock at once (see _WRITE).
        self._writer = self._engine.execution_options(**{_WRITE: True})
        try:
            with self._guard():
                self._open()
        except BaseException:
            self._engine.dispose()
            raise

    @property
    def url(self) -> str:
        """The database as given (a path), or its URL with any password hidden."""
        return self._display

    def _make_engine(self, given: str) -> sa.Engine:
        if "://" in given:
            try:
                url = sa.make_url(given)
            except sa.exc.ArgumentError as e:
                raise SalctlError(f"{given}: not a database URL ({one_line(e)})") from e
            self._display = url.render_as_string(hide_password=True)
        else:
            url = sa.URL.create("sqlite", database=str(Path(given).expanduser()))
            self._display = given
        if url.get_backend_name() != "sqlite":
            try:
                return sa.create_engine(url, pool_pre_ping=True)
            except (ImportError, sa.exc.NoSuchModuleError) as e:
                raise SalctlError(f"{self._display}: cannot load its driver ({one_line(e)})") from e
        if url.database and url.database != ":memory:" and not url.database.startswith("file:"):
            self._sqlite_file = Path(url.database)
            self._check_sqlite_file(self._sqlite_file)
        engine = sa.create_engine(
            url, connect_args={"timeout": busy_timeout_s(), "check_same_thread": False}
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
                    create_schema(conn)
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
            return check_schema(conn, self._display)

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
            kind = DatabaseBusy if is_busy(e.orig) else SalctlError
            raise kind(f"{self._display}: {one_line(e.orig)}") from e

    def close(self) -> None:
        """Release the connections."""
        self._engine.dispose()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._display!r})"

    # -- shared by the queries and the writes --------------------------------------------------

    def _unknown(self, run_id: str) -> SalctlError:
        return SalctlError(
            f"no run {run_id!r} in {self._display}; `salctl runs list` lists the runs"
        )

    def _require_run(self, conn: sa.Connection, run_id: str) -> None:
        found = conn.execute(sa.select(_runs.c.run_id).where(_runs.c.run_id == run_id)).first()
        if found is None:
            raise self._unknown(run_id)


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    # Autocommit at the driver level, with transactions begun explicitly in _sqlite_on_begin
    # (SQLAlchemy's recipe for pysqlite): the driver's own implicit BEGIN would neither cover
    # DDL nor take the write lock up front.
    dbapi_connection.isolation_level = None
    cur = dbapi_connection.cursor()
    cur.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s() * 1000)}")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()


def _sqlite_on_begin(conn: sa.Connection) -> None:
    conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get(_WRITE) else "BEGIN")
