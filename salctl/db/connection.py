"""Opening a results database: the engine for a path or URL, SQLite's settings for many local
writers, the schema check on open, and driver errors turned into one-line messages.

SQLite (a plain path, the default) runs in WAL mode with a busy timeout, and every write
transaction takes the write lock when it begins, so many local workers share one file; any
other SQLAlchemy URL (PostgreSQL for a cluster) works through the same portable statements.

Opened ``read_only`` (what the reports, ``runs list/show``, ``study status/report``, ``tsne``,
``render`` and ``alignment infer`` do), a database is never changed: an SQLite file is opened
through a read-only URI connection, its journal mode left as it is (a WAL file whose ``-wal``
is gone is opened ``immutable``, since a read-only connection would otherwise create ``-wal``
and ``-shm`` beside it), the schema is checked but never created, a missing file is an error
and nothing is created; a PostgreSQL database reads in read-only transactions. (A cleanly
closed WAL file has no writer; one that starts while an ``immutable`` read is under way is not
seen by it, and could only disturb it by checkpointing into the file mid-read.)
"""

from __future__ import annotations

import functools
import urllib.parse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Self

import sqlalchemy as sa

from salctl.db.schema import check_schema, create_schema
from salctl.db.schema import runs as _runs
from salctl.errors import SalctlError

BUSY_TIMEOUT_S = 30.0
"""How long an SQLite writer waits for another writer's lock before giving up: the default of
``busy_timeout_s`` (the command line passes `salctl.settings.Settings.busy_timeout_s`,
``$SALCTL_BUSY_TIMEOUT_S``)."""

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
    or URL; the queries and writes (`salctl.db.queries`, `salctl.db.store`) build on it.

    With ``read_only`` nothing is ever written or created (see the module docstring): a missing
    SQLite file or an empty database is a one-line `SalctlError`, and writes fail.
    ``busy_timeout_s``: how long an SQLite connection waits for another writer's lock.
    """

    def __init__(self, url: str, *, read_only: bool = False,
                 busy_timeout_s: float = BUSY_TIMEOUT_S) -> None:
        self._given = str(url)
        self._read_only = bool(read_only)
        self._busy_timeout_s = float(busy_timeout_s)
        self._sqlite_file: Path | None = None
        self._db_dir: Path | None = None
        self._root = self._make_engine(self._given)
        self._engine = self._root
        if self._read_only and self._root.dialect.name == "postgresql":
            self._engine = self._root.execution_options(postgresql_readonly=True)
        # Transactions begun on the writer take SQLite's write lock at once (see _WRITE).
        self._writer = self._engine.execution_options(**{_WRITE: True})
        try:
            with self._guard():
                self._open_read() if self._read_only else self._open()
        except BaseException:
            self._root.dispose()
            raise

    @property
    def url(self) -> str:
        """The database as given (a path), or its URL with any password hidden."""
        return self._display

    @property
    def read_only(self) -> bool:
        """Whether this connection only reads (see the class docstring)."""
        return self._read_only

    @property
    def db_dir(self) -> Path | None:
        """The absolute directory of the SQLite file, which relative run directories and
        artifact paths are relative to (`salctl.db.paths`); None for a database URL."""
        return self._db_dir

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
            self._db_dir = self._sqlite_file.resolve().parent
            if self._read_only:
                url = _read_only_url(self._sqlite_file)
        engine = sa.create_engine(
            url, connect_args={"timeout": self._busy_timeout_s, "check_same_thread": False}
        )
        sa.event.listen(engine, "connect",
                        functools.partial(_sqlite_on_connect, self._busy_timeout_s))
        sa.event.listen(engine, "begin", _sqlite_on_begin)
        return engine

    def _check_sqlite_file(self, path: Path) -> None:
        if path.is_dir():
            raise SalctlError(f"{self._display}: is a directory, not a database file")
        if self._read_only and not path.is_file():
            raise SalctlError(f"no results database at {self._display}")
        if self._read_only and path.stat().st_size == 0:
            raise SalctlError(f"{self._display}: an empty file, not a results database yet")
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

    def _open_read(self) -> None:
        # Checked, never created: an empty database (no tables) has nothing to read.
        if not self._validate():
            raise SalctlError(f"{self._display}: an empty database, no results in it yet")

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
        self._root.dispose()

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


def _read_only_url(path: Path) -> sa.URL:
    """A read-only URI connection to the SQLite file ``path``. A WAL-mode file (its header says
    so) without its ``-wal`` has nothing beyond the file itself: it is opened ``immutable``, as a
    read-only connection to it would create ``-wal`` and ``-shm``. With a ``-wal`` present (a
    writer has it open, or one stopped uncleanly) the ``-wal`` holds committed transactions and
    is read through ``-shm`` (created if missing, as SQLite needs it)."""
    path = path.resolve()
    with path.open("rb") as f:
        header = f.read(20)
    wal = len(header) == 20 and header[18] == 2 and header[19] == 2
    query = {"mode": "ro", "uri": "true"}
    if wal and not Path(f"{path}-wal").exists():
        query["immutable"] = "1"
    return sa.URL.create("sqlite", database="file:" + urllib.parse.quote(str(path)), query=query)


def _sqlite_on_connect(busy_timeout_s: float, dbapi_connection: Any, _record: Any) -> None:
    # Autocommit at the driver level, with transactions begun explicitly in _sqlite_on_begin
    # (SQLAlchemy's recipe for pysqlite): the driver's own implicit BEGIN would neither cover
    # DDL nor take the write lock up front.
    dbapi_connection.isolation_level = None
    cur = dbapi_connection.cursor()
    cur.execute(f"PRAGMA busy_timeout = {int(busy_timeout_s * 1000)}")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()


def _sqlite_on_begin(conn: sa.Connection) -> None:
    conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get(_WRITE) else "BEGIN")
