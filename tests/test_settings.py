"""The environment's settings (salctl/settings.py): read once, at the command line, checked in
one line, handed down to what uses them, and the one that changes a run's records (its replay
copies) stored with the run."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import toy_domain

import salctl.decoupled  # imported before any variable below is set: nothing is read at import
from salctl.db import ResultsDB
from salctl.envs.registry import DOMAINS
from salctl.errors import SalctlError
from salctl.settings import VARIABLES, Settings

ROOT = Path(__file__).resolve().parents[1]
TOY = "toy/left,toy/right,toy/up"


@pytest.fixture
def no_settings(monkeypatch):
    """An environment without any of salctl's variables (the developer's own are not ours)."""
    for name in VARIABLES:
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_from_env_round_trips_and_defaults_when_unset(no_settings):
    assert Settings.from_env({}) == Settings()
    assert Settings.from_env(os.environ) == Settings()
    assert Settings().to_env() == {}
    given = {"SALCTL_DB": "postgresql+psycopg://u@h/db", "SALCTL_STALL_S": "1.5",
             "SALCTL_REPLAY_COPIES": "2", "SALCTL_DB_PATIENCE_S": "0",
             "SALCTL_BUSY_TIMEOUT_S": "0.2", "MUJOCO_GL": " EGL ", "SALCTL_CACHE_DIR": "~/c"}
    s = Settings.from_env(given)
    assert s == Settings(db="postgresql+psycopg://u@h/db", stall_s=1.5, replay_copies=2,
                         db_patience_s=0.0, busy_timeout_s=0.2, mujoco_gl="egl", cache_dir="~/c")
    assert set(s.to_env()) == set(VARIABLES)
    assert Settings.from_env(s.to_env()) == s
    assert Settings.from_json(s.to_json()) == s
    for one in (Settings(stall_s=1e-3), Settings(replay_copies=2), Settings(mujoco_gl="osmesa"),
                Settings(busy_timeout_s=1 / 3)):
        assert Settings.from_env(one.to_env()) == one
        assert len(one.to_env()) == 1  # only what differs from the default travels
    # Unset and empty are the default; other variables are not looked at.
    assert Settings.from_env({"SALCTL_STALL_S": "  ", "SALCTL_OTHER": "x"}) == Settings()


@pytest.mark.parametrize("name, value, takes", [
    ("SALCTL_STALL_S", "soon", "a number of seconds above 0 (default 600)"),
    ("SALCTL_STALL_S", "0", "a number of seconds above 0 (default 600)"),
    ("SALCTL_REPLAY_COPIES", "3", "1 or 2 (default 1)"),
    ("SALCTL_DB_PATIENCE_S", "-1", "a number of seconds, 0 or more (default 600)"),
    ("SALCTL_BUSY_TIMEOUT_S", "nan", "a number of seconds from 0 to 2147483 (default 30)"),
    ("MUJOCO_GL", "directx", "one of MuJoCo's backends egl, osmesa, glfw, glx, wgl, cgl, or "
                             "disable (unset by default)"),
])
def test_a_bad_value_is_one_line_and_exit_2_whatever_the_command(cli, no_settings, name, value,
                                                                  takes):
    no_settings.setenv(name, value)
    for args in (("envs", "--json"), ("runs", "list", "--db", "nowhere.db")):
        res = cli(*args)
        assert res.code == 2
        assert res.out == ""
        assert res.err == f"salctl: error: {name} is {value!r}; it takes {takes}\n"
    with pytest.raises(SalctlError, match=f"^{name} is "):
        Settings.from_env({name: value})


def test_the_console_entry_refuses_a_bad_value_in_one_line(no_settings):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SALCTL_REPLAY_COPIES": "two"}
    done = subprocess.run([sys.executable, "-m", "salctl", "envs"], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr == "salctl: error: SALCTL_REPLAY_COPIES is 'two'; it takes 1 or 2 (default 1)\n"
    assert done.stdout == ""


def test_a_setting_built_directly_is_checked_too():
    with pytest.raises(SalctlError, match=r"^Settings\.replay_copies is '3'; it takes 1 or 2"):
        Settings(replay_copies=3)
    with pytest.raises(SalctlError, match=r"^Settings\.stall_s is '-1\.0'"):
        Settings(stall_s=-1.0)
    with pytest.raises(SalctlError, match="^--settings: unknown variable SALCTL_NOPE"):
        Settings.from_json('{"SALCTL_NOPE": "1"}')


def test_salctl_db_is_the_default_of_every_db_option(cli, no_settings, tmp_path):
    db = tmp_path / "elsewhere.db"
    ResultsDB(str(db)).close()
    no_settings.setenv("SALCTL_DB", str(db))
    res = cli("runs", "list", "--json")
    assert res.code == 0, res.err
    assert json.loads(res.out) == []
    # --db wins over the variable.
    res = cli("runs", "list", "--db", str(tmp_path / "missing.db"))
    assert res.code == 2 and "missing.db" in res.err


STALL_CONFIG = """\
preset: mini
tasks: [mw/reach-v3, mw/push-v3]
train: {epochs: 1, steps_per_epoch: 30, max_episode_steps: 7, collector: decoupled, workers: 2}
"""


@pytest.mark.slow
@pytest.mark.sim
def test_salctl_stall_s_set_after_import_takes_effect_for_a_run_started_afterwards(
    cli, no_settings, tmp_path
):
    """$SALCTL_STALL_S was read when salctl.decoupled was imported, so setting it later did
    nothing: the stalled worker below was waited for (600 s). Read by the command line, it
    fails the run after 1 s, by name."""
    assert "SALCTL_STALL_S" not in os.environ and salctl.decoupled.STALL_S == 600.0
    no_settings.setenv("SALCTL_STALL_S", "1")
    Collector = salctl.decoupled.DecoupledCollector
    start, stopped, wake = Collector.start, [], []

    def start_and_stop_worker_0(self, *a, **k):
        start(self, *a, **k)
        if not stopped:  # the first epoch: worker 0 hangs (alive, stopped)
            pid = self._pool.pid(0)
            os.kill(pid, signal.SIGSTOP)
            stopped.append(pid)
            # Woken after 30 s whatever happens, so a run that waits on does not wait forever.
            wake.append(threading.Timer(30.0, os.kill, (pid, signal.SIGCONT)))
            wake[0].start()

    no_settings.setattr(Collector, "start", start_and_stop_worker_0)
    path = tmp_path / "stall.yaml"
    path.write_text(STALL_CONFIG)
    try:
        res = cli("train", "--config", str(path), "--db", str(tmp_path / "r.db"), "--device", "cpu")
    finally:
        for t in wake:
            t.cancel()
    assert stopped, res.err
    assert res.code == 2, res.err
    last = res.err.strip().splitlines()[-1]
    assert re.fullmatch(rf"salctl: error: collector worker failed: collector worker 0 \(pid "
                        rf"{stopped[0]}\) handed in no transition of step \d+ for 1 s", last), last


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(DOMAINS, "toy", toy_domain.DOMAIN)


def test_replay_copies_are_recorded_with_the_run_and_shown_by_runs_show(cli, no_settings, toy,
                                                                         tmp_path):
    no_settings.setenv("SALCTL_REPLAY_COPIES", "2")
    db = str(tmp_path / "r.db")
    res = cli("train", "--config", "mini", "--tasks", TOY, "--alignment", "unique", "--db", db,
              "--device", "cpu", "--json")
    assert res.code == 0, res.err
    run_id = json.loads(res.out)["run_id"]
    with ResultsDB(db, read_only=True) as store:
        run = store.get_run(run_id)
    assert run["versions"]["replay_copies"] == "2"
    run_dir = Path(run["run_dir"])
    chunks = sorted(p.name for p in (run_dir / "replay").iterdir())
    assert chunks and sorted(p.name for p in (run_dir / "replay-copy").iterdir()) == chunks

    no_settings.delenv("SALCTL_REPLAY_COPIES")  # shown as recorded, whatever the reader's setting
    shown = cli("runs", "show", run_id, "--db", db)
    assert shown.code == 0, shown.err
    assert "replay copies: 2 (each chunk also under replay-copy/)" in shown.out
    assert json.loads(cli("runs", "show", run_id, "--db", db, "--json").out)["replay_copies"] == 2
    # A run of the default records it too; one stored before runs recorded it says so.
    res = cli("train", "--config", "mini", "--tasks", TOY, "--alignment", "unique", "--seed", "1",
              "--db", db, "--device", "cpu", "--json")
    other = json.loads(res.out)["run_id"]
    assert "replay copies: 1\n" in cli("runs", "show", other, "--db", db).out
    import sqlite3

    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE runs SET versions_json = '{}' WHERE run_id = ?", (other,))
    conn.close()
    assert "replay copies: not recorded" in cli("runs", "show", other, "--db", db).out
    assert json.loads(cli("runs", "show", other, "--db", db, "--json").out)["replay_copies"] is None


def test_a_run_writes_the_replay_copies_it_was_created_with_and_keeps_its_hash(toy, tmp_path):
    from salctl.launch import create_run, execute_run
    from salctl.presets import PRESETS, make_config

    cfg = make_config(PRESETS["mini"], tasks=tuple(TOY.split(",")), alignment="unique", epochs=1)
    with ResultsDB(str(tmp_path / "r.db")) as db:
        two = create_run(db, cfg, tmp_path / "runs", "cpu", settings=Settings(replay_copies=2))
        # The copies are no part of the configuration: the same config is the same run.
        assert create_run(db, cfg, tmp_path / "runs", "cpu", if_absent=True) == two
        assert db.get_run(two)["config_hash"] == cfg.config_hash()
        notices: list[str] = []
        execute_run(db, two, settings=Settings(), on_notice=notices.append)  # a default resumer
        assert (tmp_path / "runs" / two / "replay-copy").is_dir()
        assert any("writes the 2 replay copies recorded at its creation" in n for n in notices)

        one = create_run(db, make_config(cfg, seed=1), tmp_path / "runs", "cpu")
        execute_run(db, one, settings=Settings(replay_copies=2))
        assert not (tmp_path / "runs" / one / "replay-copy").exists()
        assert (tmp_path / "runs" / one / "replay").is_dir()


def test_a_sweeps_workers_get_its_settings_on_their_command_line(cli, no_settings, tmp_path,
                                                                 monkeypatch):
    from salctl import launch
    from salctl import sweep as sw

    s = Settings(stall_s=7.0, busy_timeout_s=2.0)
    argv = sw.worker_argv("r1", "r.db", "cpu", 60.0, settings=s)
    assert argv[argv.index("--settings") + 1] == s.to_json()
    assert "--settings" not in sw.worker_argv("r1", "r.db", "cpu", 60.0)

    seen = []

    def execute(db, run_id, **kw):
        seen.append(kw["settings"])
        return {"run_id": run_id, "status": "completed", "final": {}}

    monkeypatch.setattr(launch, "execute_run", execute)
    db = str(tmp_path / "r.db")
    with ResultsDB(db) as store:
        store.create_run({"arch": "sal", "alignment": "manual", "ratio": "50-50", "seed": 0,
                          "tasks": ["mw/reach-v3"], "preset": "mini"}, alignment_ids={},
                         run_dir="x", device="cpu", versions={}, epochs_planned=1, run_id="r1")
    no_settings.setenv("SALCTL_STALL_S", "3")  # the worker's own environment: not what it uses
    res = cli("worker", "r1", "--db", db, "--settings", s.to_json())
    assert res.code == 0, res.err
    assert seen == [s]
    assert cli("worker", "r1", "--db", db).code == 0
    assert seen[-1] == Settings(stall_s=3.0)
    bad = cli("worker", "r1", "--db", db, "--settings", "{oops")
    assert bad.code == 2 and bad.err.startswith("salctl: error: --settings is not JSON")


def test_the_readme_lists_every_setting():
    readme = (ROOT / "README.md").read_text()
    rows = [line for line in readme.splitlines() if line.startswith("| `")]
    listed = {re.match(r"\| `([A-Z_]+)`", line)[1] for line in rows if re.match(r"\| `[A-Z_]+`", line)}
    assert set(VARIABLES) <= listed


def test_the_calibration_cache_is_the_directory_given_not_the_environments(no_settings,
                                                                          tmp_path):
    """$SALCTL_CACHE_DIR reaches the dry run through the command line (tests/test_estimate.py
    runs it); a library call takes the directory it is given, else the default."""
    from salctl import calibration

    no_settings.setenv("SALCTL_CACHE_DIR", str(tmp_path / "env"))
    k = {"machine": "m"}
    assert calibration.path_of(k, tmp_path / "given").parent == tmp_path / "given" / "calibration"
    assert calibration.path_of(k).parent == calibration.default_cache_dir() / "calibration"
    assert not calibration.path_of(k).is_relative_to(tmp_path / "env")
    assert calibration.cache_dir("~/c") == Path.home() / "c"
    assert Settings.from_env({"SALCTL_CACHE_DIR": str(tmp_path)}).cache_dir == str(tmp_path)


def test_the_renderer_uses_the_backend_it_is_given_and_hands_it_to_mujoco(no_settings):
    from salctl.render import headless_gl

    no_settings.delitem(sys.modules, "mujoco", raising=False)  # as before MuJoCo is imported
    never = lambda b: pytest.fail(f"probed {b} though a backend was given")  # noqa: E731
    assert headless_gl(never, backend="osmesa") == "osmesa"
    assert os.environ["MUJOCO_GL"] == "osmesa"  # where MuJoCo and the worker processes read it
