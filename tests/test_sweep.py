"""Sweeps and workers on real mini runs: both backends, both databases, and the faults."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from salctl.db import ResultsDB

TASKS = "mw/reach-v3,fk/slide-cabinet"


def spec_file(tmp_path, name="spec.yaml", **values) -> str:
    import yaml

    p = tmp_path / name
    p.write_text(yaml.safe_dump({"config": "mini", "tasks": TASKS, **values}))
    return str(p)


def epochs_of(db: str, run_id: str) -> list[dict]:
    with ResultsDB(db) as store:
        return [{k: v for k, v in e.items() if k != "wall_time_s"} for e in store.run_epochs(run_id)]


def salctl(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "salctl", *args], capture_output=True, text=True, **kw)


def test_a_run_gone_from_the_database_during_the_sweep_is_one_line(cli, tmp_path, monkeypatch):
    """The database file replaced under a running sweep (by a checkout of a committed copy, say):
    the sweep names the runs it can no longer find, in one line, instead of a traceback."""
    import sqlite3

    from salctl import sweep as sw

    db = str(tmp_path / "r.db")

    def replaced(todo, db_path, **kw):  # what the workers saw: a file without the sweep's runs
        with sqlite3.connect(db_path) as conn:
            conn.execute("delete from runs")
        return []

    monkeypatch.setattr(sw, "run_local", replaced)
    res = cli("sweep", spec_file(tmp_path, seed=[0, 1]), "--db", db)
    assert res.code == 2, res.err
    last = res.err.strip().splitlines()[-1]
    assert last.startswith("salctl: error: 2 run(s) of this sweep are no longer in ")
    assert "replaced or edited while the sweep ran" in last and "Traceback" not in res.err


def test_bad_specs_fail_before_any_run(cli, tmp_path):
    db = str(tmp_path / "r.db")
    cases = [
        (spec_file(tmp_path, "a.yaml", colour="red"), "unknown key 'colour'; valid keys: config, arch"),
        (spec_file(tmp_path, "b.yaml", arch=["sal", "transformer"]), "arch=transformer"),
        (spec_file(tmp_path, "c.yaml", ratio="70-30"), "unknown ratio '70-30'"),
        (spec_file(tmp_path, "d.yaml", seed="zero"), "seed must be an integer"),
        (spec_file(tmp_path, "e.yaml", tasks="mw/reach-v3,fk/oven"), "unknown task 'oven'"),
    ]
    twice = tmp_path / "f.yaml"  # PyYAML kept the last of a key given twice
    twice.write_text("config: mini\nseed: [0, 1]\ntasks: mw/reach-v3\nseed: 2\n")
    cases.append((str(twice), "f.yaml: key 'seed' is given twice (lines 2 and 4)"))
    grid = tmp_path / "g.yaml"
    grid.write_text("config: mini\ngrids:\n  - {arch: sal, ratio: 50-50, arch: pad-max}\n")
    cases.append((str(grid), "g.yaml: key 'arch' is given twice (line 3)"))
    for path, message in cases:
        res = cli("sweep", path, "--db", db)
        assert res.code == 2 and message in res.err, (message, res.err)
        assert res.err.count("\n") == 1
    res = cli("sweep", path, "--db", db, "--backend", "slurm")
    assert res.code == 2 and "unknown backend 'slurm'" in res.err
    with ResultsDB(db) as store:
        assert store.list_runs() == []


@pytest.mark.slow
def test_local_sweep_runs_the_grid_once(cli, tmp_path):
    db = str(tmp_path / "r.db")
    spec = spec_file(tmp_path, seed=[0, 1])
    # A dry run first: both would be created; no database is made.
    res = cli("sweep", spec, "--db", db, "--dry-run")
    assert res.code == 0 and "2 run(s): 2 to create, 0 to start or resume, 0 complete" in res.err
    assert not (tmp_path / "r.db").exists()
    res = cli("sweep", spec, "--db", db, "--workers", "2", "--device", "cpu", "--json")
    assert res.code == 0, res.err
    out = json.loads(res.out)
    assert [o["status"] for o in out] == ["completed", "completed"]
    dry = cli("sweep", spec, "--db", db, "--dry-run", "--json")
    assert [r["would"] for r in json.loads(dry.out)] == ["completed", "completed"]
    assert all(o["exit_code"] == 0 and o["epochs_done"] == 2 for o in out)
    assert "2 runs (2 new), 2 to run on local" in res.err
    # Again: nothing new, nothing to run.
    res = cli("sweep", spec, "--db", db, "--json")
    assert res.code == 0 and "2 runs (0 new), 0 to run" in res.err
    listed = json.loads(cli("runs", "list", "--db", db, "--json").out)
    assert len(listed) == 2
    assert {"run_id", "status", "arch", "alignment", "ratio", "seed", "epochs_done"} <= set(listed[0])
    assert sorted(r["seed"] for r in listed) == [0, 1]


@pytest.mark.slow
def test_ray_sweep_runs_both_runs(tmp_path):
    pytest.importorskip("ray")
    db = str(tmp_path / "r.db")
    res = salctl("sweep", spec_file(tmp_path, ratio=["50-50", "high-fk"]), "--db", db,
                 "--backend", "ray", "--device", "cpu", "--json", timeout=400)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert [o["status"] for o in out] == ["completed", "completed"]
    assert all(o["exit_code"] == 0 for o in out)


@pytest.mark.slow
def test_postgres_sweep_and_worker(cli, tmp_path, fresh_postgres):
    res = cli("sweep", spec_file(tmp_path, seed=[0, 1]), "--db", fresh_postgres, "--workers", "2",
              "--device", "cpu", "--runs-dir", str(tmp_path / "runs"), "--json")
    assert res.code == 0, res.err
    out = json.loads(res.out)
    assert [o["status"] for o in out] == ["completed", "completed"]
    assert [e["epoch"] for e in epochs_of(fresh_postgres, out[0]["run_id"])] == [1, 2]


def _long_config(tmp_path) -> str:
    p = tmp_path / "long.yaml"
    p.write_text("preset: mini\ntrain: {epochs: 4, steps_per_epoch: 150, max_episode_steps: 50}\n")
    return str(p)


def _wait_for_epoch(db: str, run_id: str, epoch: int, proc, limit: float = 240) -> None:
    start = time.monotonic()
    while time.monotonic() - start < limit:
        with ResultsDB(db) as store:
            if store.last_epoch(run_id) >= epoch:
                return
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.2)
    raise AssertionError(f"no epoch {epoch} within {limit} s")


@pytest.mark.slow
def test_sigkilled_worker_is_resumed_to_the_same_metrics(cli, tmp_path):
    from salctl.envs.registry import parse_task_keys
    from salctl.launch import create_run
    from salctl.presets import load_config, make_config

    db = str(tmp_path / "r.db")
    cfg = _long_config(tmp_path)
    ref = json.loads(cli("train", "--config", cfg, "--tasks", TASKS, "--db", db, "--device", "cpu", "--json").out)
    with ResultsDB(db) as store:  # a second run of the same configuration
        run_id = create_run(store, make_config(load_config(cfg), tasks=parse_task_keys(TASKS)),
                            tmp_path / "runs", "cpu")
    proc = subprocess.Popen([sys.executable, "-m", "salctl", "worker", run_id, "--db", db, "--device", "cpu"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for_epoch(db, run_id, 1, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with ResultsDB(db) as store:
        row = store.get_run(run_id)
    assert row["status"] == "running" and 1 <= row["epochs_done"] < 4

    # Its heartbeat is fresh: a plain resume refuses, --force takes it at once.
    res = cli("runs", "resume", run_id, "--db", db)
    assert res.code == 2 and "wait for its heartbeat to go stale or pass --force" in res.err
    res = cli("runs", "resume", run_id, "--db", db, "--force", "--device", "cpu", "--json")
    assert res.code == 0, res.err
    assert json.loads(res.out)["final"] == ref["final"]
    got = epochs_of(db, run_id)
    assert [e["epoch"] for e in got] == [1, 2, 3, 4]  # no duplicate, no missing epoch
    assert got == epochs_of(db, ref["run_id"])


@pytest.mark.slow
def test_four_workers_share_one_sqlite_file(cli, tmp_path):
    db = str(tmp_path / "r.db")
    res = cli("sweep", spec_file(tmp_path, seed=[0, 1, 2, 3]), "--db", db, "--workers", "4",
              "--device", "cpu", "--json")
    assert res.code == 0, res.err
    out = json.loads(res.out)
    assert len(out) == 4
    for o in out:
        assert o["status"] == "completed"
        assert [e["epoch"] for e in epochs_of(db, o["run_id"])] == [1, 2]


def test_worker_threads_keep_the_users_setting(monkeypatch):
    from salctl.sweep import worker_threads

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert worker_threads(2) == "2"
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert worker_threads(2) == "1"  # a second sweep beside the first: the user's share


def test_a_ray_worker_starts_at_the_ordinary_priority():
    """Ray's workers run at niceness 15; the salctl worker it starts is put back at 0."""
    import os

    code = ("import os, salctl.sweep as s; os.nice(15); s.normal_priority(); "
            "print(os.getpriority(os.PRIO_PROCESS, 0))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    expected = "0" if os.geteuid() == 0 else "15"  # lowering needs the privilege to
    assert out.stdout.strip() == expected


def test_a_worker_whose_run_is_done_or_held_elsewhere_exits_taken_not_failed(cli, tmp_path):
    from salctl.launch import create_run
    from salctl.presets import PRESETS, make_config
    from salctl.status import RunStatus
    from salctl.sweep import WORKER_TAKEN

    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        held, done = (create_run(store, make_config(PRESETS["mini"], seed=s), tmp_path / "runs", "cpu")
                      for s in (0, 1))
        assert store.claim_run(held, "elsewhere:1")  # a live worker of another sweep
        assert store.claim_run(done, "elsewhere:2")
        store.finish_run(done, RunStatus.COMPLETED)
    res = cli("worker", held, "--db", db)
    assert res.code == WORKER_TAKEN and f"run {held} is running by elsewhere:1" in res.err
    res = cli("worker", done, "--db", db)
    assert res.code == WORKER_TAKEN and f"run {done} is already completed" in res.err
    with ResultsDB(db) as store:  # neither was touched
        assert store.get_run(held)["status"] == "running" and store.get_run(held)["worker"] == "elsewhere:1"
        assert store.get_run(done)["status"] == "completed"
