"""The results database on real SQLite files: schema, round trip, concurrency, refusals."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import sqlite3
import threading
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
import sqlalchemy as sa
from sqlalchemy.dialects import postgresql
from sqlalchemy.schema import CreateIndex, CreateTable

from salctl.config import RunConfig
from salctl.db import SCHEMA_VERSION, STATUSES, ResultsDB, RunStatus, metadata
from salctl.errors import SalctlError
from salctl.records import EpochRecord, TaskEpoch

SCHEMA_SQL = Path(__file__).resolve().parents[1] / "results.schema.sql"
TASKS = ("mw/reach-v3", "mw/push-v3", "fk/kettle")


def _config(seed: int = 0, **kw) -> RunConfig:
    return RunConfig(tasks=TASKS, seed=seed, **{"alignment": "manual", **kw})


def _record(epoch: int, tasks=TASKS, **stats) -> EpochRecord:
    return EpochRecord(
        epoch=epoch,
        env_steps=1000 * epoch * len(tasks),
        gradient_steps=500 * epoch,
        wall_time_s=1.5 * epoch,
        shares={"mw": 0.5, "fk": 0.5},
        tasks=tuple(
            TaskEpoch(
                task=t,
                successes=i + epoch,
                episodes=10,
                mean_return=100.0 * i + epoch,
                env_steps=1000 * epoch,
                samples_updated=3_000_000_000 + 427 * epoch + i,  # past 2^31 on purpose
            )
            for i, t in enumerate(tasks)
        ),
        stats={"actor_loss": -1.25 * epoch, "alpha/mean": 0.5, **stats},
    )


def _create(db: ResultsDB, seed: int = 0, run_id: str | None = None, **kw) -> str:
    return db.create_run(
        _config(seed, **kw),
        alignment_ids={t: i for i, t in enumerate(TASKS)},
        run_dir=f"runs/{seed}",
        device="cpu",
        versions={"salctl": "0.1.0", "torch": "2.13.0"},
        epochs_planned=3,
        run_id=run_id,
    )


def _snapshot(path: Path) -> tuple[bytes, int, list[str]]:
    return path.read_bytes(), path.stat().st_mtime_ns, sorted(p.name for p in path.parent.iterdir())


# -- schema ---------------------------------------------------------------------------------------


def _describe(path: Path) -> dict:
    engine = sa.create_engine(f"sqlite:///{path}")
    try:
        insp = sa.inspect(engine)
        out = {}
        with engine.connect() as conn:
            for t in insp.get_table_names():
                declared = conn.exec_driver_sql(f"PRAGMA table_info({t})").all()
                out[t] = {
                    # name, declared type, NOT NULL, default, position in the primary key
                    "declared": [(r[1], r[2], r[3], r[4], r[5]) for r in declared],
                    "columns": [
                        (c["name"], repr(c["type"]), c["nullable"], c["default"])
                        for c in insp.get_columns(t)
                    ],
                    "pk": insp.get_pk_constraint(t),
                    "fks": sorted(insp.get_foreign_keys(t), key=repr),
                    "indexes": sorted(insp.get_indexes(t), key=repr),
                    "uniques": sorted(insp.get_unique_constraints(t), key=repr),
                    "checks": sorted(
                        (c["name"], " ".join(c["sqltext"].split()))
                        for c in insp.get_check_constraints(t)
                    ),
                }
            out["schema_info rows"] = sorted(
                conn.exec_driver_sql("SELECT name, value FROM schema_info").all()
            )
        return out
    finally:
        engine.dispose()


def test_schema_sql_matches_models(tmp_path):
    from_sql = tmp_path / "from_sql.db"
    con = sqlite3.connect(from_sql)
    con.executescript(SCHEMA_SQL.read_text())
    con.close()
    from_models = tmp_path / "from_models.db"
    ResultsDB(str(from_models)).close()

    a, b = _describe(from_sql), _describe(from_models)
    assert set(a) == set(metadata.tables) | {"schema_info rows"}
    for table in a:
        assert a[table] == b[table], table
    assert ("schema_version", str(SCHEMA_VERSION)) in a["schema_info rows"]
    # Spot checks that the comparison looks at what matters.
    assert a["task_epochs"]["pk"]["constrained_columns"] == ["run_id", "epoch", "task"]
    assert ("samples_updated", "BIGINT", 1, None, 0) in a["task_epochs"]["declared"]
    assert a["task_epochs"]["fks"][0]["options"] == {"ondelete": "CASCADE"}
    assert a["runs"]["checks"] and a["runs"]["indexes"]

    # A database made from the .sql file is one salctl opens and writes.
    with ResultsDB(str(from_sql)) as db:
        run_id = _create(db)
        db.record_epoch(run_id, _record(1))
        assert db.last_epoch(run_id) == 1


def test_models_compile_for_postgresql():
    dialect = postgresql.dialect()
    for table in metadata.sorted_tables:
        ddl = str(CreateTable(table).compile(dialect=dialect))
        assert "AUTOINCREMENT" not in ddl and "SERIAL" not in ddl
        for index in table.indexes:
            str(CreateIndex(index).compile(dialect=dialect))


# -- round trip -----------------------------------------------------------------------------------


def test_round_trip(tmp_path):
    db_path = tmp_path / "sub" / "dir" / "results.db"
    cfg = _config(seed=7)
    with ResultsDB(str(db_path)) as db:
        run_id = _create(db, seed=7)
        assert len(run_id) == 12 and int(run_id, 16) >= 0
        run = db.get_run(run_id)
        assert run["status"] == "pending" and run["started_at"] is None and run["epochs_done"] == 0
        assert run["config"] == json.loads(cfg.to_json())
        assert run["config_hash"] == cfg.config_hash()
        assert (run["arch"], run["alignment"], run["ratio"], run["seed"], run["preset"]) == (
            "sal", "manual", "50-50", 7, "mini",
        )  # fmt: skip
        assert run["tasks"] == list(TASKS)
        assert run["alignment_ids"] == {"mw/reach-v3": 0, "mw/push-v3": 1, "fk/kettle": 2}
        assert run["versions"] == {"salctl": "0.1.0", "torch": "2.13.0"}
        assert (run["stored_run_dir"], run["device"], run["epochs_planned"]) == ("runs/7", "cpu", 3)
        assert run["run_dir"] == str(db_path.parent.resolve() / "runs" / "7")  # beside the file
        created = datetime.fromisoformat(run["created_at"])
        assert created.utcoffset() == timedelta(0)
        assert abs(datetime.now(UTC) - created) < timedelta(minutes=1)

        assert db.claim_run(run_id, "host:123")
        db.record_epoch(run_id, _record(1))
        db.record_epoch(run_id, _record(2, loss_nan=math.nan))
        db.add_artifact(run_id, 2, "checkpoint", "runs/7/ckpt/2.pt", {"bytes": 10})
        db.add_artifact(run_id, None, "latents", "runs/7/latents.npz", {})
        db.add_artifact(run_id, 2, "checkpoint", "runs/7/ckpt/2.pt", {"bytes": 11})  # replaces
        db.finish_run(run_id, "completed")

    # Reopen: everything came from the file.
    with ResultsDB(str(db_path)) as db:
        run = db.get_run(run_id)
        assert run["status"] == "completed" and run["worker"] == "host:123"
        assert run["error"] is None and run["epochs_done"] == 2 and run["last_epoch"] == 2
        assert run["started_at"] <= run["heartbeat_at"] <= run["finished_at"]
        epochs = db.run_epochs(run_id)
        assert [e["epoch"] for e in epochs] == [1, 2]
        e2 = epochs[1]
        assert math.isnan(e2["stats"].pop("loss_nan"))
        assert e2 == {
            "epoch": 2,
            "env_steps": 6000,
            "gradient_steps": 1000,
            "wall_time_s": 3.0,
            "shares": {"mw": 0.5, "fk": 0.5},
            "stats": {"actor_loss": -2.5, "alpha/mean": 0.5},
            "tasks": {
                "mw/reach-v3": {"successes": 2, "episodes": 10, "success_rate": 0.2,
                                "mean_return": 2.0, "env_steps": 2000,
                                "samples_updated": 3_000_000_854},
                "mw/push-v3": {"successes": 3, "episodes": 10, "success_rate": 0.3,
                               "mean_return": 102.0, "env_steps": 2000,
                               "samples_updated": 3_000_000_855},
                "fk/kettle": {"successes": 4, "episodes": 10, "success_rate": 0.4,
                              "mean_return": 202.0, "env_steps": 2000,
                              "samples_updated": 3_000_000_856},
            },
        }  # fmt: skip
        assert list(e2["tasks"]) == list(TASKS)  # run order, not alphabetical

        arts = db.artifacts(run_id)
        assert [(a["epoch"], a["kind"], a["stored_path"], a["meta"]) for a in arts] == [
            (None, "latents", "runs/7/latents.npz", {}),
            (2, "checkpoint", "runs/7/ckpt/2.pt", {"bytes": 11}),
        ]
        assert arts[0]["path"] == str(db_path.parent.resolve() / "runs/7/latents.npz")
        assert [a["kind"] for a in db.artifacts(run_id, kind="checkpoint")] == ["checkpoint"]

        [summary] = db.list_runs()
        assert summary["run_id"] == run_id and summary["epochs_done"] == 2
        assert summary["mean_success"] == pytest.approx(0.3)
        assert db.list_runs(arch="sal", seed=[7, 8], status="completed") == [summary]
        assert db.list_runs(ratio="high-fk") == [] and db.list_runs(run_ids=[]) == []
        assert db.find_runs_by_hash(cfg.config_hash()) == [summary]
        assert db.find_runs_by_hash(_config(seed=8).config_hash()) == []

        frame = db.task_epochs_frame()
        assert list(frame.columns) == [
            "run_id", "arch", "alignment", "ratio", "seed", "preset", "epoch", "env_steps",
            "gradient_steps", "task", "success_rate", "successes", "episodes", "mean_return",
            "task_env_steps", "samples_updated",
        ]  # fmt: skip
        assert len(frame) == 6
        row = frame[(frame.epoch == 2) & (frame.task == "fk/kettle")].iloc[0]
        assert (row.success_rate, row.successes, row.task_env_steps, row.samples_updated) == (
            0.4, 4, 2000, 3_000_000_856,
        )  # fmt: skip
        assert len(db.task_epochs_frame(run_ids=["nope"])) == 0


def test_dict_config_gives_same_hash(tmp_path):
    cfg = _config(seed=3)
    with ResultsDB(str(tmp_path / "r.db")) as db:
        a = _create(db, seed=3)
        b = db.create_run(
            json.loads(cfg.to_json()),
            alignment_ids={}, run_dir="x", device="cpu", versions={}, epochs_planned=1,
        )  # fmt: skip
        assert db.get_run(a)["config_hash"] == db.get_run(b)["config_hash"] == cfg.config_hash()
        assert [r["run_id"] for r in db.find_runs_by_hash(cfg.config_hash())] == [a, b]
        with pytest.raises(SalctlError, match="already exists"):
            _create(db, run_id=a)


def _counts(path: Path) -> tuple[int, int, int]:
    con = sqlite3.connect(path)
    try:
        return tuple(
            con.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
            for t in ("epochs", "task_epochs", "epoch_stats")
        )
    finally:
        con.close()


def test_duplicate_epoch_refused_and_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "r.db"
    with ResultsDB(str(path)) as db:
        run_id = _create(db)
        db.record_epoch(run_id, _record(1))
        before = _counts(path)
        assert before == (1, 3, 2)
        with pytest.raises(SalctlError, match="epoch 1 is already recorded"):
            db.record_epoch(run_id, _record(1, extra_stat=1.0))
        assert _counts(path) == before

        # The epoch row goes in first; a bad task row after it must take it back out.
        bad = _record(2, tasks=("mw/reach-v3", None))
        with pytest.raises(SalctlError, match="epoch 2 not written"):
            db.record_epoch(run_id, bad)
        assert _counts(path) == before
        assert db.last_epoch(run_id) == 1

        with pytest.raises(SalctlError, match="epoch 2 not written"):
            db.record_epoch(run_id, _record(2, tasks=("mw/reach-v3", "mw/reach-v3")))
        assert _counts(path) == before
        db.record_epoch(run_id, _record(2))
        assert db.last_epoch(run_id) == 2


def test_delete_epochs_after(tmp_path):
    path = tmp_path / "r.db"
    with ResultsDB(str(path)) as db:
        run_id, other = _create(db), _create(db, seed=1)
        for e in (1, 2, 3, 4):
            db.record_epoch(run_id, _record(e))
            db.add_artifact(run_id, e, "checkpoint", f"ckpt/{e}.pt", {})
        db.record_epoch(other, _record(1))
        assert db.delete_epochs_after(run_id, 2) == 2
        assert [e["epoch"] for e in db.run_epochs(run_id)] == [1, 2]
        assert [a["epoch"] for a in db.artifacts(run_id)] == [1, 2]
        assert _counts(path) == (3, 9, 6)
        assert db.delete_epochs_after(run_id, 2) == 0
        db.record_epoch(run_id, _record(3))  # the resumed run writes epoch 3 again
        assert db.last_epoch(run_id) == 3 and db.last_epoch(other) == 1
        assert db.delete_epochs_after(run_id, 0) == 3 and db.last_epoch(run_id) == 0


def test_epoch_walls_are_each_runs_epoch_times_in_order(tmp_path):
    with ResultsDB(str(tmp_path / "r.db")) as db:
        run_id, other, empty = _create(db), _create(db, seed=1), _create(db, seed=2)
        for e in (3, 1, 2):  # written out of order, read in epoch order
            db.record_epoch(run_id, _record(e))
        db.record_epoch(other, _record(1))
        assert db.epoch_walls([run_id, other, empty]) == {run_id: [1.5, 3.0, 4.5], other: [1.5]}
        assert db.epoch_walls([other]) == {other: [1.5]}


# -- claims ---------------------------------------------------------------------------------------


def test_concurrent_claims_have_one_winner(tmp_path):
    url = str(tmp_path / "r.db")
    with ResultsDB(url) as db:
        run_ids = [_create(db, seed=i) for i in range(30)]
    barrier = threading.Barrier(3)
    won: dict[str, list[str]] = {r: [] for r in run_ids}
    errors: list[BaseException] = []

    def claimer(name: str) -> None:
        try:
            with ResultsDB(url) as own:  # one engine per claimer, as separate workers have
                barrier.wait()
                for r in run_ids:
                    if own.claim_run(r, name, stale_after_s=3600):
                        won[r].append(name)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    assert all(len(w) == 1 for w in won.values()), won
    with ResultsDB(url) as db:
        assert {db.get_run(r)["worker"] for r in run_ids} <= {"w0", "w1", "w2"}
        assert all(db.get_run(r)["worker"] == won[r][0] for r in run_ids)


def _age_heartbeat(path: Path, run_id: str, seconds: float) -> None:
    old = (datetime.now(UTC) - timedelta(seconds=seconds)).isoformat(timespec="microseconds")
    con = sqlite3.connect(path)
    with con:
        con.execute("UPDATE runs SET heartbeat_at = ? WHERE run_id = ?", (old, run_id))
    con.close()


def test_stale_heartbeat_force_and_status_rules(tmp_path):
    path = tmp_path / "r.db"
    with ResultsDB(str(path)) as db:
        run_id = _create(db)
        assert db.claim_run(run_id, "a")
        first_start = db.get_run(run_id)["started_at"]
        assert not db.claim_run(run_id, "b")  # running, no staleness allowed
        assert not db.claim_run(run_id, "b", stale_after_s=600)  # fresh heartbeat
        _age_heartbeat(path, run_id, 900)
        assert not db.claim_run(run_id, "b", stale_after_s=1200)
        db.heartbeat(run_id)  # a live worker refreshes it
        assert not db.claim_run(run_id, "b", stale_after_s=600)
        _age_heartbeat(path, run_id, 900)
        assert db.claim_run(run_id, "b", stale_after_s=600)
        run = db.get_run(run_id)
        assert run["worker"] == "b" and run["started_at"] == first_start
        assert run["heartbeat_at"] > first_start

        assert db.claim_run(run_id, "c", force=True)  # fresh heartbeat, forced
        db.finish_run(run_id, "failed", error="RuntimeError: boom")
        run = db.get_run(run_id)
        assert (run["status"], run["error"]) == ("failed", "RuntimeError: boom")
        assert not db.claim_run(run_id, "d", stale_after_s=0)
        assert db.claim_run(run_id, "d", retry_failed=True)
        run = db.get_run(run_id)
        assert (run["status"], run["error"], run["finished_at"]) == ("running", None, None)

        db.finish_run(run_id, "completed")
        assert not db.claim_run(run_id, "e", force=True, retry_failed=True, stale_after_s=0)
        assert db.get_run(run_id)["status"] == "completed"
        with pytest.raises(SalctlError, match="completed or failed"):
            db.finish_run(run_id, "running")


def _runs_in_every_state(db: ResultsDB, path: Path) -> dict[str, str]:
    """One run per state (two running: fresh and stale heartbeat), keyed by a label."""
    ids = {label: _create(db, seed=i) for i, label in enumerate(
        ("pending", "fresh", "stale", "failed", "completed"))}  # fmt: skip
    for label in ("fresh", "stale", "failed", "completed"):
        assert db.claim_run(ids[label], "a")
    _age_heartbeat(path, ids["stale"], 900)
    db.finish_run(ids["failed"], RunStatus.FAILED, error="boom")
    db.finish_run(ids["completed"], RunStatus.COMPLETED)
    return ids


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({}, {"pending"}),
        ({"stale_after_s": 600}, {"pending", "stale"}),
        ({"stale_after_s": 600, "retry_failed": True}, {"pending", "stale", "failed"}),
        ({"retry_failed": True}, {"pending", "failed"}),
        ({"force": True}, {"pending", "fresh", "stale", "failed"}),
        ({"force": True, "stale_after_s": 0, "retry_failed": True},
         {"pending", "fresh", "stale", "failed"}),
    ],
)  # fmt: skip
def test_claimable_runs_are_the_runs_claim_run_takes(tmp_path, kwargs, expected):
    path = tmp_path / "r.db"
    with ResultsDB(str(path)) as db:
        ids = _runs_in_every_state(db, path)
        claimable = db.claimable_runs(**kwargs)
        assert claimable == [ids[k] for k in ids if k in expected]  # creation order
        assert db.claimable_runs([ids["pending"], ids["completed"]], **kwargs) == [ids["pending"]]
        assert db.claimable_runs([], **kwargs) == []
        won = {label for label, r in ids.items() if db.claim_run(r, "b", **kwargs)}
        assert won == expected


def test_statuses_are_stored_as_plain_strings(tmp_path):
    assert STATUSES == tuple(RunStatus) == ("pending", "running", "completed", "failed")
    path = tmp_path / "r.db"
    with ResultsDB(str(path)) as db:
        ids = _runs_in_every_state(db, path)
        assert db.list_runs(status=RunStatus.FAILED)[0]["run_id"] == ids["failed"]
    con = sqlite3.connect(path)
    stored = dict(con.execute("SELECT run_id, status FROM runs").fetchall())
    con.close()
    assert [stored[r] for r in ids.values()] == [
        "pending", "running", "running", "failed", "completed",
    ]  # fmt: skip
    with ResultsDB(str(path)) as db:
        assert {type(r["status"]) for r in db.list_runs()} == {str}


# -- four processes, one file ---------------------------------------------------------------------

N_PROCS, N_EPOCHS = 4, 15


def _writer(url: str, index: int, barrier) -> None:
    barrier.wait()  # all open the new file at once: one creates the schema, the others wait
    with ResultsDB(url) as db:
        run_id = _create(db, seed=index, run_id=f"run{index}")
        assert db.claim_run(run_id, f"proc{index}")
        barrier.wait()
        for e in range(1, N_EPOCHS + 1):
            db.record_epoch(run_id, _record(e))
            db.heartbeat(run_id)
        db.finish_run(run_id, "completed")


def test_four_processes_write_one_file(tmp_path):
    url = str(tmp_path / "shared.db")
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(N_PROCS)
    procs = [ctx.Process(target=_writer, args=(url, i, barrier)) for i in range(N_PROCS)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0] * N_PROCS
    with ResultsDB(url) as db:
        runs = db.list_runs()
        assert sorted(r["run_id"] for r in runs) == [f"run{i}" for i in range(N_PROCS)]
        for r in runs:
            assert r["status"] == "completed" and r["epochs_done"] == N_EPOCHS
            epochs = db.run_epochs(r["run_id"])
            assert [e["epoch"] for e in epochs] == list(range(1, N_EPOCHS + 1))
            assert all(list(e["tasks"]) == list(TASKS) and len(e["stats"]) == 2 for e in epochs)
    con = sqlite3.connect(url)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


# -- refusals -------------------------------------------------------------------------------------


@pytest.mark.parametrize("journal_mode", ["wal", "delete"])
def test_other_schema_version_refused_untouched(tmp_path, journal_mode):
    path = tmp_path / "old.db"
    ResultsDB(str(path)).close()
    con = sqlite3.connect(path)
    with con:
        con.execute("UPDATE schema_info SET value = '99' WHERE name = 'schema_version'")
    con.execute(f"PRAGMA journal_mode={journal_mode}")  # as another salctl may have left it
    con.close()
    before = _snapshot(path)
    with pytest.raises(SalctlError) as err:
        ResultsDB(str(path))
    assert str(err.value) == (
        f"{path}: results database has schema version 99; this salctl reads version "
        f"{SCHEMA_VERSION}"
    )
    assert _snapshot(path) == before


def test_foreign_database_refused_untouched(tmp_path):
    path = tmp_path / "other.db"
    con = sqlite3.connect(path)
    with con:
        con.execute("CREATE TABLE experiments (id INTEGER PRIMARY KEY)")
    con.close()
    before = _snapshot(path)
    with pytest.raises(SalctlError, match=r"other\.db: not a salctl results database$"):
        ResultsDB(str(path))
    assert _snapshot(path) == before


@pytest.mark.parametrize(
    "content", [b"run_id,status\nabc,done\n", b"SQLite format 3\x00" + b"\xff" * 200]
)
def test_garbage_file_refused_with_one_line(tmp_path, content):
    path = tmp_path / "notes.txt"
    path.write_bytes(content)
    before = _snapshot(path)
    with pytest.raises(SalctlError) as err:
        ResultsDB(str(path))
    message = str(err.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert _snapshot(path) == before


def test_directory_and_bad_url_refused(tmp_path):
    with pytest.raises(SalctlError, match="is a directory"):
        ResultsDB(str(tmp_path))
    with pytest.raises(SalctlError, match="not a database URL"):
        ResultsDB("no such://thing")


def test_unknown_run(tmp_path):
    with ResultsDB(str(tmp_path / "r.db")) as db:
        for call in (
            lambda: db.get_run("deadbeef"),
            lambda: db.run_epochs("deadbeef"),
            lambda: db.last_epoch("deadbeef"),
            lambda: db.claim_run("deadbeef", "w"),
            lambda: db.heartbeat("deadbeef"),
            lambda: db.finish_run("deadbeef", "completed"),
            lambda: db.record_epoch("deadbeef", _record(1)),
            lambda: db.delete_epochs_after("deadbeef", 0),
            lambda: db.add_artifact("deadbeef", 1, "checkpoint", "x", {}),
        ):
            with pytest.raises(SalctlError, match=r"no run 'deadbeef' in .*`salctl runs list`"):
                call()


def test_summaries_are_per_run_when_runs_have_different_epoch_counts(tmp_path):
    with ResultsDB(str(tmp_path / "r.db")) as db:
        long_run, short_run = _create(db, seed=1), _create(db, seed=2)
        for e in (1, 2, 3):
            db.record_epoch(long_run, _record(e))
        db.record_epoch(short_run, _record(1))
        rows = {r["run_id"]: r for r in db.list_runs()}
        # _record(e): task i has i + e successes of 10 episodes.
        assert rows[long_run]["last_epoch"] == 3 and rows[short_run]["last_epoch"] == 1
        assert rows[long_run]["mean_success"] == pytest.approx((3 + 4 + 5) / 30)
        assert rows[short_run]["mean_success"] == pytest.approx((1 + 2 + 3) / 30)
        assert db.get_run(short_run)["mean_success"] == pytest.approx(0.2)


def _hold_write_lock(path: Path, seconds: float) -> threading.Thread:
    """Another writer: a connection that holds SQLite's write lock for ``seconds``."""
    held = threading.Event()

    def hold() -> None:
        conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
        conn.execute("BEGIN IMMEDIATE")
        held.set()
        threading.Event().wait(seconds)
        conn.execute("ROLLBACK")
        conn.close()

    t = threading.Thread(target=hold, daemon=True)
    t.start()
    held.wait()
    return t


@pytest.mark.slow
def test_locked_past_busy_timeout_is_retried_then_fails_in_one_line(tmp_path):
    from salctl.db import DatabaseBusy
    from salctl.launch import patiently

    path = tmp_path / "r.db"
    with ResultsDB(path, busy_timeout_s=0.2) as db:
        run_id = _create(db)
        # Held three times the busy timeout: a plain write fails, as DatabaseBusy...
        holder = _hold_write_lock(path, 1.0)
        with pytest.raises(DatabaseBusy, match="database is locked"):
            db.record_epoch(run_id, _record(1))
        # ...and a patient one waits the lock out and writes the epoch once.
        notices = []
        patiently(lambda: db.record_epoch(run_id, _record(1)), "epoch 1", notices.append)
        holder.join()
        assert [e["epoch"] for e in db.run_epochs(run_id)] == [1]
        assert notices and "locked by another writer" in notices[0]
        # Past its patience it gives up in one line, having written nothing.
        holder = _hold_write_lock(path, 3.0)
        with pytest.raises(DatabaseBusy) as err:
            patiently(lambda: db.record_epoch(run_id, _record(2)), "epoch 2", notices.append,
                      patience_s=0.5)
        holder.join()
        assert "\n" not in str(err.value) and "still locked" in str(err.value)
        assert [e["epoch"] for e in db.run_epochs(run_id)] == [1]


def test_a_run_claimed_while_another_writer_holds_the_lock_waits_for_it(tmp_path, monkeypatch):
    """The claim is a write like an epoch's: a lock held past the busy timeout when a worker
    starts is waited out, not a failed run."""
    from salctl import launch, training

    class Claimed(Exception):
        pass

    def stop(*_a, **_k):  # the trainer is built only once the run is claimed
        raise Claimed("claimed")

    monkeypatch.setattr(training, "Trainer", stop)
    path = tmp_path / "r.db"
    with ResultsDB(path, busy_timeout_s=0.2) as db:
        run_id = _create(db)
        holder = _hold_write_lock(path, 1.0)
        notices: list[str] = []
        with pytest.raises(Claimed):
            launch.execute_run(db, run_id, on_notice=notices.append)
        holder.join()
        assert any(n.startswith(f"run {run_id}: its claim: the database is locked") for n in notices), notices
        assert db.get_run(run_id)["error"] == "Claimed: claimed"  # it got past the claim


def test_create_if_absent_returns_the_run_of_the_same_config(tmp_path):
    with ResultsDB(tmp_path / "r.db") as db:
        first = _create(db, seed=3)
        kw = dict(alignment_ids={t: i for i, t in enumerate(TASKS)}, run_dir="runs/x",
                  device="cpu", versions={}, epochs_planned=3)
        assert db.create_run(_config(3), if_absent=True, **kw) == first
        other = db.create_run(_config(4), if_absent=True, run_id="other", **kw)
        assert other == "other"
        assert len(db.list_runs()) == 2
