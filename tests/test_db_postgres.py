"""The results database on a real PostgreSQL server (started by the `postgres_url` fixture)."""

from __future__ import annotations

import threading

import pytest
import sqlalchemy as sa
from test_db import TASKS, _create, _record

from salctl.db import SCHEMA_VERSION, ResultsDB, RunStatus
from salctl.errors import SalctlError


def test_round_trip_and_resume_cleanup(fresh_postgres):
    with ResultsDB(fresh_postgres) as db:
        run_id = _create(db, seed=3)
        assert db.claim_run(run_id, "w1")
        for e in (1, 2, 3):
            db.record_epoch(run_id, _record(e))
        with pytest.raises(SalctlError, match="epoch 2"):
            db.record_epoch(run_id, _record(2))
        epochs = db.run_epochs(run_id)
        assert [e["epoch"] for e in epochs] == [1, 2, 3]
        assert epochs[2]["tasks"]["fk/kettle"]["samples_updated"] == 3_000_000_000 + 427 * 3 + 2
        assert epochs[0]["stats"]["actor_loss"] == -1.25
        assert db.delete_epochs_after(run_id, 1) == 2
        assert db.last_epoch(run_id) == 1
        db.finish_run(run_id, "failed", error="boom")
        row = db.get_run(run_id)
        assert (row["status"], row["error"], row["epochs_done"]) == ("failed", "boom", 1)
        assert db.get_run(run_id)["tasks"] == list(TASKS)
        assert [r["run_id"] for r in db.list_runs(status="failed")] == [run_id]
        assert [r["run_id"] for r in db.list_runs(status=RunStatus.FAILED)] == [run_id]


def test_claimable_runs_are_the_runs_claim_run_takes(fresh_postgres):
    with ResultsDB(fresh_postgres) as db:
        pending, fresh, failed, completed = (_create(db, seed=i) for i in range(4))
        for r in (fresh, failed, completed):
            assert db.claim_run(r, "a")
        db.finish_run(failed, RunStatus.FAILED, error="boom")
        db.finish_run(completed, RunStatus.COMPLETED)
        assert db.claimable_runs(stale_after_s=600) == [pending]
        assert db.claimable_runs(stale_after_s=0, retry_failed=True) == [pending, fresh, failed]
        assert db.claimable_runs([completed, failed], force=True) == [failed]
        won = [r for r in (pending, fresh, failed, completed) if db.claim_run(r, "b", stale_after_s=0)]
        assert won == [pending, fresh]


def test_concurrent_claims_have_one_winner(fresh_postgres):
    with ResultsDB(fresh_postgres) as db:
        run_ids = [_create(db, seed=i) for i in range(20)]
    won: dict[str, list[str]] = {r: [] for r in run_ids}
    barrier = threading.Barrier(3)

    def claimer(name):
        with ResultsDB(fresh_postgres) as own:
            barrier.wait()
            for r in run_ids:
                if own.claim_run(r, name, stale_after_s=3600):
                    won[r].append(name)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert all(len(w) == 1 for w in won.values()), won


def test_other_schema_version_refused(fresh_postgres):
    ResultsDB(fresh_postgres).close()
    engine = sa.create_engine(fresh_postgres)
    with engine.begin() as conn:
        conn.execute(sa.text("UPDATE schema_info SET value = '99' WHERE name = 'schema_version'"))
    engine.dispose()
    with pytest.raises(SalctlError) as err:
        ResultsDB(fresh_postgres)
    assert f"results database has schema version 99; this salctl reads version {SCHEMA_VERSION}" in str(err.value)
    assert "\n" not in str(err.value)
