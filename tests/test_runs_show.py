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


def test_runs_of_one_seed_have_labels_that_tell_them_apart(cli, twenty):
    db, short, long = twenty
    with ResultsDB(db) as store:  # a seed's single-domain runs: one per domain
        mw = _add_run(store, "single", "unique", "50-50", 0, 1.0, {t: [1, 2, 3] for t in TASKS[:10]})
        fk = _add_run(store, "single", "unique", "50-50", 0, 1.0, {t: [1, 2, 3] for t in TASKS[10:]})
        two = _add_run(store, "sal", "manual", "50-50", 0, 0.5, {TASKS[0]: [1, 2, 3], TASKS[10]: [1, 2, 3]})
    labels = {r["run_id"]: r["label"] for r in json.loads(cli("runs", "list", "--db", db, "--json").out)}
    assert labels[mw] == "Single domain (mw)" and labels[fk] == "Single domain (fk)"
    assert labels[short] == "FK&MW(50/50) (20 tasks)" and labels[two] == "FK&MW(50/50) (2 tasks)"
    assert labels[long] == "High FK"
    res = cli("runs", "list", "--db", db)
    assert "Single domain (mw)" in res.out and "Single domain (fk)" in res.out


def test_a_unique_prefix_names_a_run_wherever_a_run_id_is_taken(cli, tmp_path, twenty):
    db, short, long = twenty
    prefix = next(short[:n] for n in range(1, 13) if not long.startswith(short[:n]))
    shown = json.loads(cli("runs", "show", prefix, "--db", db, "--json").out)
    assert shown["run_id"] == short
    res = cli("runs", "resume", prefix, "--db", db)  # the whole id in the answer: it was found
    assert res.code == 2 and f"run {short} is already completed" in res.err
    res = cli("train", "--resume", prefix, "--db", db)
    assert res.code == 2 and f"run {short} is already completed" in res.err
    res = cli("worker", prefix, "--db", db)
    assert f"run {short} is already completed" in res.err
    res = cli("tsne", "--run", prefix, "--db", db, "--out", str(tmp_path / "t"))
    assert res.code == 2 and f"run {short} has no stored latents" in res.err


@pytest.mark.parametrize("command", [
    ("runs", "show", "{}"), ("runs", "resume", "{}"), ("train", "--resume", "{}"),
    ("tsne", "--run", "{}"), ("render", "{}", "--out", "x.gif"), ("worker", "{}"),
    ("alignment", "infer", "--run", "{}", "--out", "x.yaml"),
])
def test_an_ambiguous_prefix_or_an_unknown_id_is_one_line(cli, tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        ids = [_add_run(store, "sal", "manual", "50-50", s, 0.5, {TASKS[0]: [1, 2, 3]}) for s in range(40)]
    first = max("0123456789abcdef", key=lambda c: sum(i.startswith(c) for i in ids))
    shared = [i for i in ids if i.startswith(first)]
    assert len(shared) > 1  # 40 ids of 16 first digits: some share one
    res = cli(*(a.format(first) for a in command), "--db", db)
    assert res.code == 2 and res.err.count("\n") == 1
    assert f"run id prefix {first!r} matches {len(shared)} runs" in res.err
    assert all(i in res.err for i in shared[:8])
    res = cli(*(a.format("nope") for a in command), "--db", db)
    assert res.code == 2 and res.err.count("\n") == 1 and "no run 'nope'" in res.err
