"""`salctl runs show`: one row per task with its whole key at 80 columns, and run ids given by
a unique prefix wherever a command takes one."""

from __future__ import annotations

import json

import pytest

from salctl.db import ResultsDB
from salctl.envs.registry import DOMAINS
from tests.test_reports import _add_run

TASKS = [f"{d}/{t}" for d in ("mw", "fk") for t in DOMAINS[d].tasks]


@pytest.fixture
def twenty(tmp_path):
    """A database with one 20-task run of 3 epochs and one of 12; their ids."""
    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        short = _add_run(store, "sal", "manual", "50-50", 0, 0.5,
                         {t: [i % 10, (i + 3) % 10, 9] for i, t in enumerate(TASKS)})
        long = _add_run(store, "sal", "manual", "high-fk", 0, 0.5,
                        {t: [e % 11 for e in range(12)] for t in TASKS}, epochs=12)
    return db, short, long


def test_a_twenty_task_run_is_readable_at_80_columns(cli, monkeypatch, twenty):
    db, short, long = twenty
    monkeypatch.setenv("COLUMNS", "80")
    for run_id, epochs in ((short, 3), (long, 12)):
        res = cli("runs", "show", run_id, "--db", db)
        assert res.code == 0, res.err
        lines = res.out.splitlines()
        assert max(map(len, lines)) <= 80, "\n".join(line for line in lines if len(line) > 80)
        rows = [line for line in lines if line.startswith("│ ") and "/" in line.split("│")[1]]
        # One row per task, each task's whole key, drawer-open and drawer-close apart.
        assert [line.split("│")[1].strip() for line in rows] == TASKS
        assert "…" not in res.out
        assert f"e{epochs}" in res.out  # the last epoch is always shown
    # --json stays whole: every epoch, every task.
    run = json.loads(cli("runs", "show", long, "--db", db, "--json").out)
    assert len(run["epochs"]) == 12 and all(set(e["tasks"]) == set(TASKS) for e in run["epochs"])


def test_shown_epochs_spread_from_the_first_to_the_last():
    from salctl.cli.runs import shown_epochs

    assert shown_epochs(3, 5) == [0, 1, 2]
    assert shown_epochs(12, 4) == [0, 4, 7, 11]
    assert shown_epochs(12, 1) == [11]
