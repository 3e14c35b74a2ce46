"""A study travels: run directories and artifact paths are stored relative to the SQLite file's
folder, and stored paths from another machine are found beside the database
(`salctl.db.paths`)."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
from mini_study import make_study

from salctl.db import ResultsDB
from salctl.db.paths import resolve_path, resolve_run_dir, stored_path

REPO = Path(__file__).resolve().parents[1]


def _stored(db: Path, sql: str) -> list[tuple]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


@pytest.mark.slow
def test_a_copied_study_reports_and_draws_without_its_original(cli, tmp_path):
    db, ids = make_study(tmp_path / "a")
    sal = ids["50-50"]
    # What a run row stores: its directory and files relative to the database's folder.
    assert _stored(db, f"SELECT run_dir FROM runs WHERE run_id = '{sal}'") == [(f"runs/{sal}",)]
    assert sorted(_stored(db, f"SELECT path FROM artifacts WHERE run_id = '{sal}'")) == [
        (f"runs/{sal}/latents-0001.npz",), (f"runs/{sal}/latents-0002.npz",)]
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(tmp_path / "a")
    copy = tmp_path / "b" / "results.db"

    res = cli("report", "tables", "--db", str(copy), "--format", "json")
    assert res.code == 0, res.err
    assert {r["run_id"] for r in json.loads(res.out) if "run_id" in r} <= set(ids.values())
    res = cli("tsne", "--run", sal, "--db", str(copy), "--out", str(tmp_path / "fig"),
              "--perplexity", "2", "--max-iter", "250", "--json")
    assert res.code == 0, res.err
    meta = json.loads((tmp_path / "fig" / f"tsne-{sal}.json").read_text())
    home = (tmp_path / "b" / "runs" / sal).resolve()
    assert meta["latents"] == [str(home / "latents-0001.npz"), str(home / "latents-0002.npz")]
    with ResultsDB(str(copy), read_only=True) as store:
        assert store.get_run(sal)["run_dir"] == str(home)
        assert store.get_run(sal)["stored_run_dir"] == f"runs/{sal}"
    # Run from another working directory, the same files.
    res = cli("runs", "show", sal, "--db", str(copy), "--json")
    assert res.code == 0 and json.loads(res.out)["run_dir"] == str(home)
    assert [a["path"] for a in json.loads(res.out)["artifacts"]] == meta["latents"]


def _from_another_machine(db: Path, run_id: str, old_root: str) -> None:
    """Rewrite the run's stored paths as absolute paths of a checkout elsewhere (as the
    committed studies' databases hold)."""
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("UPDATE runs SET run_dir = ? || '/' || run_dir WHERE run_id = ?",
                     (old_root, run_id))
        conn.execute("UPDATE artifacts SET path = ? || '/' || path WHERE run_id = ?",
                     (old_root, run_id))
    conn.close()


def test_absolute_paths_of_another_machine_are_found_beside_the_database(cli, tmp_path):
    root = tmp_path / "study"
    db, ids = make_study(root)
    sal = ids["50-50"]
    _from_another_machine(db, sal, "/elsewhere/checkout/docs/studies/table1-cpu")
    home = (root / "runs" / sal).resolve()
    with ResultsDB(str(db), read_only=True) as store:
        run = store.get_run(sal)
        assert run["stored_run_dir"] == f"/elsewhere/checkout/docs/studies/table1-cpu/runs/{sal}"
        assert run["run_dir"] == str(home)  # <db dir>/runs/<run id>
        assert [a["path"] for a in store.artifacts(sal)] == [
            str(home / "latents-0001.npz"), str(home / "latents-0002.npz")]
    # A committed study keeps what it commits of a run in <db dir>/<run id>/.
    shutil.move(home, root / sal)
    with ResultsDB(str(db), read_only=True) as store:
        assert store.get_run(sal)["run_dir"] == str(root.resolve() / sal)
        assert store.artifacts(sal, "latents")[0]["path"] == str(root.resolve() / sal / "latents-0001.npz")
    res = cli("tsne", "--run", sal, "--db", str(db), "--out", str(tmp_path / "fig"),
              "--perplexity", "2", "--max-iter", "250")
    assert res.code == 0, res.err
    # Found nowhere: the stored path, which the message names.
    shutil.rmtree(root / sal)
    res = cli("tsne", "--run", sal, "--db", str(db), "--out", str(tmp_path / "fig"))
    assert res.code == 2 and res.err.count("\n") == 1
    assert f"/elsewhere/checkout/docs/studies/table1-cpu/runs/{sal}/latents-0001.npz" in res.err


def test_the_resolver_rules(tmp_path):
    db_dir = tmp_path.resolve() / "study"
    (db_dir / "runs" / "abc").mkdir(parents=True)
    (db_dir / "runs" / "abc" / "latents-0001.npz").touch()
    elsewhere = tmp_path / "scratch" / "abc"
    elsewhere.mkdir(parents=True)
    # Stored: below the database's folder relative, anywhere else absolute, URLs as given.
    assert stored_path(db_dir, db_dir / "runs" / "abc") == "runs/abc"
    assert stored_path(db_dir, str(elsewhere)) == str(elsewhere)
    assert stored_path(db_dir.parent, str(elsewhere)) == "scratch/abc"
    assert stored_path(None, db_dir / "runs" / "abc") == str(db_dir / "runs" / "abc")
    assert stored_path(db_dir, "runs/abc") == "runs/abc"
    # Read: relative against the database's folder; absolute and there as is; else beside it.
    assert resolve_run_dir(db_dir, "runs/abc") == db_dir / "runs" / "abc"
    assert resolve_run_dir(db_dir, str(elsewhere)) == elsewhere
    assert resolve_run_dir(db_dir, "/gone/runs/abc") == db_dir / "runs" / "abc"
    assert resolve_run_dir(db_dir, "/gone/renamed", "abc") == db_dir / "runs" / "abc"
    assert resolve_run_dir(db_dir, "/gone/xyz", "xyz") == Path("/gone/xyz")
    assert resolve_run_dir(None, "/gone/runs/abc") == Path("/gone/runs/abc")
    assert resolve_path(db_dir, "/gone/runs/abc", "/gone/runs/abc/latents-0001.npz") == (
        db_dir / "runs" / "abc" / "latents-0001.npz")
    assert resolve_path(db_dir, "runs/abc", "/gone/other/latents-0001.npz", "abc") == (
        db_dir / "runs" / "abc" / "latents-0001.npz")
    assert resolve_path(db_dir, "/gone/runs/abc", "/gone/runs/abc/x.npz") == Path("/gone/runs/abc/x.npz")


def test_a_run_dir_outside_the_database_folder_stays_absolute(tmp_path):
    from test_db import _config

    db = tmp_path / "db" / "results.db"
    outside = (tmp_path / "scratch" / "runs" / "r1").resolve()
    with ResultsDB(str(db)) as store:
        run_id = store.create_run(_config(0), alignment_ids={}, run_dir=str(outside),
                                  device="cpu", versions={}, epochs_planned=1)
        store.add_artifact(run_id, 1, "latents", str(outside / "latents-0001.npz"))
        assert store.get_run(run_id)["run_dir"] == str(outside)
    assert _stored(db, "SELECT run_dir FROM runs") == [(str(outside),)]
    assert _stored(db, "SELECT path FROM artifacts") == [(str(outside / "latents-0001.npz"),)]


@pytest.mark.slow
def test_postgres_stores_absolute_run_dirs(fresh_postgres, tmp_path):
    from test_db import _config

    with ResultsDB(fresh_postgres) as store:
        assert store.db_dir is None
        run_id = store.create_run(_config(0), alignment_ids={}, run_dir=str(tmp_path / "r"),
                                  device="cpu", versions={}, epochs_planned=1)
        run = store.get_run(run_id)
        assert run["stored_run_dir"] == run["run_dir"] == str(tmp_path / "r")


def test_render_of_a_completed_run_without_its_checkpoints_does_not_advise_resuming(cli, tmp_path):
    db, ids = make_study(tmp_path / "s")
    res = cli("render", ids["single-mw"], "--db", str(db), "--out", str(tmp_path / "x.gif"))
    assert res.code == 2 and res.err.count("\n") == 1
    home = (tmp_path / "s" / "runs" / ids["single-mw"]).resolve()
    assert f"run {ids['single-mw']} is completed but its checkpoints are not in {home}" in res.err
    assert "resume" not in res.err


def test_the_committed_table1_study_finds_its_t_sne_latents_from_a_copy(tmp_path):
    study = REPO / "docs" / "studies" / "table1-cpu"
    if not (study / "5106a69a69c4").is_dir():
        pytest.skip("the committed table1-cpu study is not in this checkout")
    shutil.copy(study / "results.db", tmp_path / "results.db")
    shutil.copytree(study / "5106a69a69c4", tmp_path / "5106a69a69c4")
    with ResultsDB(str(tmp_path / "results.db"), read_only=True) as store:
        got = [Path(a["path"]) for a in store.artifacts("5106a69a69c4", "latents")]
    assert got == [tmp_path.resolve() / "5106a69a69c4" / f"latents-000{e}.npz" for e in (1, 8)]
    assert all(p.is_file() for p in got)


@pytest.mark.slow
@pytest.mark.sim
def test_the_committed_kitchen_learner_renders_from_a_copy(cli, tmp_path):
    """The kitchen study commits its slide-cabinet learner's last checkpoint: a copy of the
    study's database and that run folder films the policy, nothing else needed."""
    study = REPO / "docs" / "studies" / "kitchen"
    run = "62ffcffcc28d"
    if not (study / "runs" / run / "checkpoint-0008.pt").is_file():
        pytest.skip("the committed kitchen checkpoint is not in this checkout")
    conn = sqlite3.connect(f"file:{study / 'results.db'}?mode=ro", uri=True)
    conn.execute(f"VACUUM INTO '{tmp_path / 'results.db'}'")  # a consistent copy, even mid-study
    conn.close()
    (tmp_path / "runs").mkdir()
    shutil.copytree(study / "runs" / run, tmp_path / "runs" / run,
                    ignore=shutil.ignore_patterns("replay", "checkpoint-0007.*", "latents-*"))
    res = cli("render", run, "--db", str(tmp_path / "results.db"), "--steps", "4",
              "--out", str(tmp_path / "clip.gif"))
    assert res.code == 0, res.err
    assert (tmp_path / "clip.gif").stat().st_size > 0 and "epoch 8" in res.err + res.out
