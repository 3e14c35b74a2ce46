"""Commands that only read open the results database read-only: a committed study's database
keeps its bytes (no WAL switch, no -wal or -shm left beside it), a mistyped --db creates
nothing, and the writers still open, convert and write as before."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
from pathlib import Path

import pytest
from mini_study import make_study

from salctl.db import ResultsDB
from salctl.errors import SalctlError


def _journal(db: Path, mode: str) -> None:
    conn = sqlite3.connect(db)
    assert conn.execute(f"PRAGMA journal_mode={mode}").fetchone()[0] == mode.lower()
    conn.close()


def _state(db: Path) -> tuple[str, list[str]]:
    """The file's sha256 and the names in its folder (so -wal, -shm or new files show)."""
    return (hashlib.sha256(db.read_bytes()).hexdigest(),
            sorted(p.name for p in db.parent.iterdir()))


@pytest.fixture(scope="module")
def committed(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A study database as one is committed: journal_mode=DELETE, nothing beside the file but
    the runs' directories."""
    root = tmp_path_factory.mktemp("study")
    db, ids = make_study(root)
    _journal(db, "DELETE")
    assert sorted(p.name for p in root.iterdir()) == ["results.db", "runs"]
    return db, ids


def _reads(db: Path, ids: dict[str, str], out: Path) -> list[tuple[tuple[str, ...], int, str]]:
    """Every command that only reads: (argv, exit code, a piece of what it prints)."""
    d, sal = str(db), ids["50-50"]
    return [
        (("report", "tables", "--db", d), 0, "table1"),
        (("report", "curves", "--db", d, "--out", str(out / "curves")), 0, "curves_all.png"),
        (("report", "compare", "--db", d), 0, ""),
        (("runs", "list", "--db", d), 0, sal),
        (("runs", "show", sal, "--db", d), 0, "latents-0002.npz"),
        (("runs", "show", sal, "--db", d, "--json"), 0, str(db.resolve().parent / "runs" / sal)),
        (("study", "status", "table1", "--db", d, "--seeds", "1"), 0, "5/5 runs completed"),
        (("study", "report", "table1", "--db", d, "--out", str(out / "study")), 0, ""),
        (("tsne", "--run", sal, "--db", d, "--out", str(out / "tsne"), "--perplexity", "2",
          "--max-iter", "250"), 0, "wrote"),
        # Reads, then stops: a completed run whose checkpoints are not there, a run whose tasks
        # share IDs.
        (("render", sal, "--db", d, "--out", str(out / "x.gif")), 2, "checkpoint"),
        (("alignment", "infer", "--run", sal, "--db", d, "--out", str(out / "a.yaml")), 2,
         "unique IDs"),
    ]


@pytest.mark.slow
def test_read_commands_leave_a_committed_database_byte_for_byte(cli, committed, tmp_path):
    db, ids = committed
    before = _state(db)
    for argv, code, shows in _reads(db, ids, tmp_path):
        res = cli(*argv)
        assert res.code == code, (argv, res.err)
        assert shows in res.out + res.err, (argv, res.out, res.err)
        assert _state(db) == before, f"salctl {' '.join(argv)} changed the database"
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    conn.close()


def test_a_wal_database_reads_with_and_without_its_wal_file(cli, tmp_path):
    db, ids = make_study(tmp_path)
    # Closed cleanly: WAL mode, no -wal. Read immutable: nothing appears beside it.
    assert not Path(f"{db}-wal").exists()
    before = _state(db)
    res = cli("runs", "list", "--db", str(db))
    assert res.code == 0 and ids["single-mw"] in res.out
    assert _state(db) == before
    # A writer holds it open and has written past the last checkpoint: the read sees its rows
    # through the -wal, and leaves the file itself as it was.
    writer = sqlite3.connect(db)
    writer.execute("PRAGMA wal_autocheckpoint=0")
    writer.execute("UPDATE runs SET error = 'still in the wal' WHERE run_id = ?", (ids["50-50"],))
    writer.commit()
    assert Path(f"{db}-wal").stat().st_size > 0
    main = hashlib.sha256(db.read_bytes()).hexdigest()
    res = cli("runs", "show", ids["50-50"], "--db", str(db))
    assert res.code == 0 and "still in the wal" in res.out
    assert hashlib.sha256(db.read_bytes()).hexdigest() == main
    writer.close()


@pytest.mark.parametrize("argv", [
    ("report", "tables"), ("report", "curves", "--out", "{out}"), ("report", "compare"),
    ("runs", "list"), ("runs", "show", "abc"), ("study", "status", "table1"),
    ("study", "report", "table1", "--out", "{out}"), ("tsne", "--run", "abc", "--out", "{out}"),
    ("render", "abc", "--out", "{out}/x.gif"),
    ("alignment", "infer", "--run", "abc", "--out", "{out}/a.yaml"),
], ids=" ".join)
def test_a_missing_database_is_one_line_and_creates_nothing(cli, tmp_path, argv):
    typo = tmp_path / "typo" / "sub" / "results.db"
    res = cli(*(a.format(out=tmp_path / "out") for a in argv), "--db", str(typo))
    assert res.code != 0
    assert res.err.count("\n") == 1 and str(typo) in res.err, res.err
    assert list(tmp_path.iterdir()) == [], "something was created"


def test_the_library_read_only_open_refuses_what_is_not_a_results_database(tmp_path):
    missing = tmp_path / "none" / "results.db"
    with pytest.raises(SalctlError, match=f"^no results database at {missing}$"):
        ResultsDB(str(missing), read_only=True)
    assert not (tmp_path / "none").exists()
    empty = tmp_path / "empty.db"
    empty.touch()
    with pytest.raises(SalctlError, match="an empty file"):
        ResultsDB(str(empty), read_only=True)
    assert empty.stat().st_size == 0
    other = tmp_path / "other.db"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE t (x)")
    conn.commit()
    conn.close()
    before = _state(other)
    with pytest.raises(SalctlError, match=f"^{other}: not a salctl results database$"):
        ResultsDB(str(other), read_only=True)
    assert _state(other) == before
    # A schema of no tables (an empty database created by a writer elsewhere) has nothing to read.
    bare = tmp_path / "bare.db"
    sqlite3.connect(bare).execute("PRAGMA user_version = 1").connection.close()
    with pytest.raises(SalctlError, match="an empty database"):
        ResultsDB(str(bare), read_only=True)


def test_a_read_only_database_refuses_writes_and_the_writers_still_convert(committed, tmp_path):
    src, ids = committed
    db = tmp_path / "results.db"
    shutil.copy(src, db)
    with ResultsDB(str(db), read_only=True) as store, pytest.raises(SalctlError, match="readonly"):
        store.finish_run(ids["50-50"], "failed", error="no")
    assert _state(db)[1] == ["results.db"]
    # A writer (train, sweep, worker, study run, runs resume) opens it as before: WAL, writable.
    with ResultsDB(str(db)) as store:
        store.set_alignment_ids(ids["50-50"], {"mw/drawer-close-v3": 0, "fk/slide-cabinet": 0})
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    with ResultsDB(str(db), read_only=True) as store:
        assert store.get_run(ids["50-50"])["alignment_ids"]["fk/slide-cabinet"] == 0
    # A writer still creates a new database, folders included.
    new = tmp_path / "a" / "b" / "results.db"
    ResultsDB(str(new)).close()
    with ResultsDB(str(new), read_only=True) as store:
        assert store.list_runs() == []


def test_postgres_reads_neither_create_the_schema_nor_write(fresh_postgres):
    import sqlalchemy as sa

    with pytest.raises(SalctlError, match="an empty database"):
        ResultsDB(fresh_postgres, read_only=True)
    engine = sa.create_engine(fresh_postgres)
    with engine.connect() as conn:
        assert sa.inspect(conn).get_table_names() == []
    engine.dispose()
    from test_db import _create

    with ResultsDB(fresh_postgres) as store:
        run_id = _create(store)
    with ResultsDB(fresh_postgres, read_only=True) as store:
        assert [r["run_id"] for r in store.list_runs()] == [run_id]
        with pytest.raises(SalctlError, match="read-only transaction"):
            store.finish_run(run_id, "completed")
    with ResultsDB(fresh_postgres) as store:
        assert store.get_run(run_id)["status"] == "pending"
