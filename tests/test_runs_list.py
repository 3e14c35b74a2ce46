"""`salctl runs list`: whole run ids and procedure labels at any terminal width, columns that
drop by priority, and the --status, --since and --limit filters."""

from __future__ import annotations

import json
import time
from datetime import UTC, datetime, timedelta

import pytest

from salctl.cli.runs import DROP_ORDER, LIST_COLUMNS, fit_columns, parse_since
from salctl.errors import SalctlError
from salctl.reports.names import run_label

PAIR = ("mw/reach-v3", "fk/microwave")
# (arch, alignment, ratio, tasks, seed) -> the label the run must get (several SAL alignments
# among the runs: SAL labels name theirs, as the reports' columns do).
RUNS = [
    (("sal", "manual", "50-50", PAIR, 0), "FK&MW(50/50) (MTA)"),
    (("sal", "manual", "high-fk", PAIR, 1), "High FK (MTA)"),
    (("pad-max", "manual", "50-50", PAIR, 0), "pad-max / MTA / 50-50"),
    (("single", "unique", "50-50", ("mw/reach-v3",), 0), "Single domain (mw)"),
    (("sal", "random-0", "high-mw", PAIR, 2), "High MW (random-0)"),
]


@pytest.fixture(scope="module")
def listed(tmp_path_factory):
    """A database of the `RUNS` (pending, one marked completed, one failed), their ids in
    creation order, and a time between the third and the fourth run's creation."""
    import dataclasses

    from salctl.db import ResultsDB
    from salctl.launch import create_run
    from salctl.presets import PRESETS, make_config
    from salctl.status import RunStatus

    tmp = tmp_path_factory.mktemp("runs")
    db = str(tmp / "r.db")
    ids, between = [], None
    with ResultsDB(db) as store:
        for i, ((arch, alignment, ratio, tasks, seed), _label) in enumerate(RUNS):
            cfg = dataclasses.replace(make_config(PRESETS["mini"], tasks=tasks), arch=arch,
                                      alignment=alignment, ratio=ratio, seed=seed)
            ids.append(create_run(store, cfg, tmp / "runs", "cpu"))
            time.sleep(0.01)
            if i == 2:
                between = datetime.now(UTC)
                time.sleep(0.01)
        store.finish_run(ids[0], RunStatus.COMPLETED)
        store.finish_run(ids[2], RunStatus.FAILED, error="boom")
    return db, ids, between


def _table(cli, monkeypatch, columns: int, *args: str):
    monkeypatch.setenv("COLUMNS", str(columns))
    res = cli("runs", "list", "--db", *args)
    assert res.code == 0, res.err
    return res.out


def _header(out: str) -> list[str]:
    line = next(ln for ln in out.splitlines() if "run_id" in ln)
    return [c.strip() for c in line.strip("┃│ ").replace("┃", "│").split("│") if c.strip()]


def test_at_80_columns_no_cell_is_cut_and_every_run_id_and_label_is_whole(cli, monkeypatch, listed):
    db, ids, _ = listed
    out = _table(cli, monkeypatch, 80, db)
    assert "…" not in out and "..." not in out
    assert all(len(ln) <= 80 for ln in out.splitlines())
    for run_id in ids:
        assert run_id in out
    for _, label in RUNS:
        assert label in out, label
    cols = _header(out)
    assert cols[:3] == ["run_id", "status", "label"]
    assert {"seed", "epochs", "success"} <= set(cols)
    assert "created" not in cols and "preset" not in cols  # dropped first
    assert "completed" in out and "failed" in out and "pending" in out


def test_a_wide_terminal_shows_every_column(cli, monkeypatch, listed):
    db, ids, _ = listed
    out = _table(cli, monkeypatch, 220, db)
    assert _header(out) == list(LIST_COLUMNS)
    assert "…" not in out and all(i in out for i in ids)


def test_a_very_narrow_terminal_lists_whole_lines(cli, monkeypatch, listed):
    db, ids, _ = listed
    out = _table(cli, monkeypatch, 40, db)
    assert "…" not in out
    for run_id, (_, label) in zip(ids, RUNS, strict=True):
        line = next(ln for ln in out.splitlines() if ln.startswith(run_id))
        assert label in line


def test_columns_drop_in_priority_order():
    rows = [{c: c for c in LIST_COLUMNS}]
    full = sum(len(c) + 3 for c in LIST_COLUMNS) + 1
    assert fit_columns(rows, full) == list(LIST_COLUMNS)
    kept = fit_columns(rows, full - 1)
    assert kept == [c for c in LIST_COLUMNS if c != DROP_ORDER[0]]
    always = [c for c in LIST_COLUMNS if c not in DROP_ORDER]
    assert fit_columns(rows, sum(len(c) + 3 for c in always) + 1) == always
    assert fit_columns(rows, 20) is None


def test_limit_keeps_the_newest_runs(cli, monkeypatch, listed):
    db, ids, _ = listed
    got = json.loads(cli("runs", "list", "--db", db, "--limit", "2", "--json").out)
    assert [r["run_id"] for r in got] == ids[-2:]
    out = _table(cli, monkeypatch, 80, db, "--limit", "1")
    assert ids[-1] in out and ids[0] not in out


def test_since_takes_a_duration_or_a_time(cli, monkeypatch, listed):
    db, ids, between = listed
    got = json.loads(cli("runs", "list", "--db", db, "--since", "2h", "--json").out)
    assert [r["run_id"] for r in got] == ids
    got = json.loads(cli("runs", "list", "--db", db, "--since", between.isoformat(), "--json").out)
    assert [r["run_id"] for r in got] == ids[3:]
    future = (datetime.now() + timedelta(days=2)).strftime("%Y-%m-%d")
    assert json.loads(cli("runs", "list", "--db", db, "--since", future, "--json").out) == []
    assert "no runs in" in _table(cli, monkeypatch, 80, db, "--since", future)
    res = cli("runs", "list", "--db", db, "--since", "yesterday")
    assert res.code == 2 and "--since 'yesterday' must be a duration" in res.err


def test_parse_since():
    now = datetime(2024, 5, 10, 12, 0, tzinfo=UTC)
    assert parse_since("2h", now) == now - timedelta(hours=2)
    assert parse_since("3d", now) == now - timedelta(days=3)
    assert parse_since("30m", now) == now - timedelta(minutes=30)
    assert parse_since("1w", now) == now - timedelta(weeks=1)
    assert parse_since("2024-05-01T12:00+00:00") == datetime(2024, 5, 1, 12, tzinfo=UTC)
    local = parse_since("2024-05-01")
    assert local.tzinfo is not None and local == datetime(2024, 5, 1).astimezone()
    for bad in ("2x", "soon", ""):
        with pytest.raises(SalctlError, match="must be a duration"):
            parse_since(bad)


def test_status_filters_and_an_unknown_status_is_one_line(cli, listed):
    db, ids, _ = listed
    got = json.loads(cli("runs", "list", "--db", db, "--status", "failed", "--json").out)
    assert [r["run_id"] for r in got] == [ids[2]]
    res = cli("runs", "list", "--db", db, "--status", "done")
    assert res.code == 2 and "unknown status 'done'" in res.err and "\n" not in res.err.strip()


def test_json_keeps_its_keys_and_adds_the_label_and_tasks(cli, listed):
    db, ids, _ = listed
    got = json.loads(cli("runs", "list", "--db", db, "--json").out)
    old = {"run_id", "status", "arch", "alignment", "ratio", "seed", "preset", "config_hash",
           "epochs_planned", "epochs_done", "last_epoch", "mean_success", "created_at",
           "started_at", "finished_at", "heartbeat_at", "worker", "error"}
    for r, (_, label) in zip(got, RUNS, strict=True):
        assert old <= set(r) and r["label"] == label
    assert got[3]["tasks"] == ["mw/reach-v3"] and got[0]["tasks"] == list(PAIR)


def test_labels_name_the_alignment_only_where_runs_differ_in_it():
    run = {"arch": "sal", "alignment": "manual", "ratio": "50-50", "tasks": list(PAIR),
           "config": {"alignment": "manual"}}
    assert run_label(run) == "FK&MW(50/50)"
    assert run_label(run, show_alignment=True) == "FK&MW(50/50) (MTA)"
    auto = {**run, "alignment": "auto", "config": {"alignment": "auto",
                                                   "train": {"infer_method": "latent"}}}
    assert run_label(auto) == "FK&MW(50/50) (auto: latent)"
