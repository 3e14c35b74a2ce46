"""Alignment inference against a known truth: two toy domains (tests/toy_pair.py) with different
observation and action sizes whose tasks have known counterparts; and the command's refusals."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import toy_pair
import yaml
from typer.testing import CliRunner

from salctl.cli import app
from salctl.config import NetConfig, RunConfig, SACConfig, TrainConfig
from salctl.db import ResultsDB
from salctl.errors import SalctlError
from salctl.launch import create_run, execute_run

runner = CliRunner()
KEYS = (*toy_pair.DOMAIN_A.task_keys(), *toy_pair.DOMAIN_B.task_keys())


@pytest.fixture(autouse=True)
def pair(monkeypatch):
    toy_pair.install(monkeypatch)
    # One thread: the toy's tiny passes wait on a second thread's barrier when anything else
    # is busy (salctl.evaluation).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def toy_config(alignment="unique", seed=0, **train) -> RunConfig:
    width = 64
    return RunConfig(
        arch="sal", alignment=alignment, ratio="50-50", tasks=KEYS, seed=seed, preset="mini",
        net=NetConfig(translation_hidden=(width,), latent_dim=width, trunk_hidden=(width, width),
                      head_hidden=(width,), critic_hidden=(width, width)),
        sac=SACConfig(batch_size=64, init_alpha=0.1),
        train=TrainConfig(**{
            "epochs": 5, "steps_per_epoch": 400, "warmup_steps": 200, "buffer_capacity": 20_000,
            "eval_episodes": 2, "max_episode_steps": toy_pair.MAX_STEPS, "latent_states": 8,
            **train,
        }),
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One short unique-ID run of the toy pair (both methods' data stored)."""
    mp = pytest.MonkeyPatch()
    toy_pair.install(mp)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("pair")
    db_path = str(tmp / "r.db")
    with ResultsDB(db_path) as db:
        run_id = create_run(db, toy_config(), tmp / "runs", "cpu")
        execute_run(db, run_id)
    yield db_path, run_id, tmp
    torch.set_num_threads(threads)
    mp.undo()


def infer(db_path, run_id, out, method, *extra):
    return runner.invoke(app, ["alignment", "infer", "--run", run_id, "--db", db_path,
                               "--method", method, "--out", str(out), "--json", *extra])


@pytest.mark.parametrize("method", ["transfer", "latent"])
def test_the_method_recovers_the_true_pairing(trained, method):
    """toya and toyb are one point-mass MDP in two coordinate systems (tests/toy_pair.py): 5-d
    observations and 3-d actions against 9-d mixed observations and rotated 2-d actions, task
    names shuffled. From 5 epochs with unique IDs the method pairs every task with its twin."""
    db_path, run_id, tmp = trained
    out = tmp / f"{method}.yaml"
    res = infer(db_path, run_id, out, method, "--threshold", "-10", "--plot", str(tmp / f"{method}.png"))
    assert res.exit_code == 0, res.output
    pairs = {tuple(p["tasks"]) for p in json.loads(res.output)["pairs"]}
    assert pairs == set(toy_pair.TRUE_KEYS.items())
    doc = yaml.safe_load(out.read_text())
    assert doc["inferred"]["method"] == method and doc["inferred"]["run"] == run_id
    assert len(doc["inferred"]["matrix"]) == len(KEYS)
    for a, b in toy_pair.TRUE_KEYS.items():
        assert doc["ids"][a] == doc["ids"][b]
    assert (tmp / f"{method}.png").stat().st_size > 10_000


def test_tag_affinity_is_measured_stored_and_changes_no_training(tmp_path):
    """TAG on the shared trunk is at chance on the toy pair (docs/alignment-inference.md), so no
    pairing is asserted: the measurement must leave the training untouched, survive a resume
    and give a file like the others."""
    from salctl.plan import plan_run
    from salctl.training import Trainer

    short = dict(epochs=2, steps_per_epoch=60, warmup_steps=30)
    plain, measured = [], []
    Trainer(plan_run(toy_config(**short), "cpu"), tmp_path / "a").run(on_epoch=plain.append)
    t = Trainer(plan_run(toy_config(affinity_every=10, **short), "cpu"), tmp_path / "b")
    t.run(on_epoch=measured.append, on_artifact=lambda *a: None)
    strip = [dataclasses.replace(r, wall_time_s=0.0) for r in plain]
    assert [dataclasses.replace(r, wall_time_s=0.0) for r in measured] == strip
    with np.load(tmp_path / "b" / "affinity-0002.npz") as f:
        count, total = f["count"], f["sum"]
    assert (count == len(range(0, t.learner.updates, 10))).all()  # every 10th of its steps
    assert np.isfinite(total).all() and np.abs(total).sum() > 0
    resumed = Trainer(plan_run(toy_config(affinity_every=10, **short), "cpu"), tmp_path / "b")
    resumed.resume()
    np.testing.assert_array_equal(resumed._affinity["count"], count)
    db_path = str(tmp_path / "r.db")
    with ResultsDB(db_path) as db:
        run_id = create_run(db, toy_config(affinity_every=10, **short), tmp_path / "runs", "cpu")
        execute_run(db, run_id)
    res = infer(db_path, run_id, tmp_path / "tag.yaml", "affinity", "--threshold", "-10")
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.output)["pairs"]) == 4


def test_refuses_a_run_without_unique_ids_or_without_the_data(tmp_path):
    db_path = str(tmp_path / "r.db")
    shared = {k: 0 if k.endswith(("left", "west")) else i for i, k in enumerate(KEYS)}
    cfg = toy_config(epochs=1, steps_per_epoch=20, warmup_steps=10)
    from salctl.plan import plan_run

    with ResultsDB(db_path) as db:
        aligned = create_run(db, plan_run(cfg, "cpu", shared), tmp_path / "runs")
        plain = create_run(db, cfg, tmp_path / "runs", "cpu")
        execute_run(db, plain)
    def refused(res) -> str:
        assert res.exit_code != 0 and isinstance(res.exception, SalctlError)
        msg = str(res.exception)
        assert "\n" not in msg  # one line
        return msg

    msg = refused(infer(db_path, aligned, tmp_path / "a.yaml", "latent"))
    assert "unique IDs" in msg and "share IDs" in msg
    assert "no stored affinity" in refused(infer(db_path, plain, tmp_path / "b.yaml", "affinity"))
    assert "unknown method" in refused(infer(db_path, plain, tmp_path / "c.yaml", "gradients"))
    assert not any((tmp_path / n).exists() for n in ("a.yaml", "b.yaml", "c.yaml"))


def test_auto_calibrates_records_the_alignment_and_resumes(tmp_path):
    db_path = str(tmp_path / "r.db")
    cfg = toy_config("auto", epochs=1, infer_epochs=3, infer_threshold=-10.0)
    with ResultsDB(db_path) as db:
        run_id = create_run(db, cfg, tmp_path / "runs", "cpu")
        row = db.get_run(run_id)
        assert len(set(row["alignment_ids"].values())) == len(KEYS)  # unique until inferred
        execute_run(db, run_id)
        row = db.get_run(run_id)
        ids = row["alignment_ids"]
        art = db.artifacts(run_id, "alignment")
        assert len(art) == 1 and art[0]["meta"]["method"] == "transfer"
        pairs = art[0]["meta"]["pairs"]
        assert {tuple(p) for p in pairs} == set(toy_pair.TRUE_KEYS.items())
        for a, b in pairs:
            assert ids[a] == ids[b]
        assert len(set(ids.values())) == len(KEYS) - 4
        with open(art[0]["path"]) as f:
            doc = yaml.safe_load(f)
        assert doc["inferred"]["method"] == "transfer" and len(doc["inferred"]["matrix"]) == 8
        run_dir = Path(row["run_dir"])
    # A resumed inference (the calibration's checkpoints are there) gives the same IDs.
    from salctl.infer.auto import calibrate

    again, _, _ = calibrate(cfg, "cpu", run_dir, run_id)
    assert again == ids
    res = runner.invoke(app, ["report", "tables", "--db", db_path, "--format", "json"])
    assert res.exit_code == 0, res.output
    assert "auto: transfer" in res.output


def test_auto_is_refused_where_it_cannot_mean_anything():
    from salctl.plan import plan_run

    one_domain = dataclasses.replace(toy_config("auto"), tasks=toy_pair.DOMAIN_A.task_keys())
    with pytest.raises(SalctlError, match="two domains"):
        plan_run(one_domain, "cpu")
    with pytest.raises(SalctlError, match="infer_method"):
        plan_run(toy_config("auto", infer_method="oracle"), "cpu")
    with pytest.raises(SalctlError, match="never has"):
        plan_run(dataclasses.replace(one_domain, arch="single"), "cpu")
