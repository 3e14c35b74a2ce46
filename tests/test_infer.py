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
        run_id = create_run(db, toy_config(affinity_every=10), tmp / "runs", "cpu")
        execute_run(db, run_id)
    yield db_path, run_id, tmp
    torch.set_num_threads(threads)
    mp.undo()


def infer(db_path, run_id, out, method, *extra):
    return runner.invoke(app, ["alignment", "infer", "--run", run_id, "--db", db_path,
                               "--method", method, "--out", str(out), "--json", *extra])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["transfer", "latent", "affinity"])
def test_the_method_recovers_the_true_pairing(trained, method):
    """toya and toyb are one point-mass MDP in two coordinate systems (tests/toy_pair.py): 5-d
    observations and 3-d actions against 9-d mixed observations and rotated 2-d actions, task
    names shuffled. From 5 epochs with unique IDs the method pairs every task with its twin
    (``affinity``: TAG with the step on the action, the default space, over the last epoch)."""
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


@pytest.mark.slow
@pytest.mark.parametrize("space", ["action", "parameters"])
def test_tag_affinity_is_measured_stored_and_changes_no_training(tmp_path, space):
    """Either space's measurement leaves the training untouched, keeps the whole run's and each
    epoch's own sums, survives a resume and gives a file like the other methods'. (The
    parameter space is at chance on the toy pair, docs/alignment-inference.md: no pairing is
    asserted here.)"""
    from salctl.observers import run_observers
    from salctl.plan import plan_run
    from salctl.training import Trainer

    short = dict(epochs=2, steps_per_epoch=60, warmup_steps=30)
    measuring = dict(affinity_every=10, affinity_space=space, **short)
    plain, measured = [], []
    Trainer(plan_run(toy_config(**short), "cpu"), tmp_path / "a").run(on_epoch=plain.append)
    t = Trainer(plan_run(toy_config(**measuring), "cpu"), tmp_path / "b")
    t.run(on_epoch=measured.append, observers=run_observers())
    strip = [dataclasses.replace(r, wall_time_s=0.0) for r in plain]
    assert [dataclasses.replace(r, wall_time_s=0.0) for r in measured] == strip
    files = [np.load(tmp_path / "b" / f"affinity-000{e}.npz") for e in (1, 2)]
    first, last = ({k: f[k] for k in f.files} for f in files)
    assert str(last["space"]) == space
    doms = np.array([k.split("/")[0] for k in KEYS])
    within = doms[:, None] == doms[None, :]
    measures = within if space == "action" else np.ones_like(within)
    steps = len(range(0, t.learner.updates, 10))  # every 10th of its gradient steps
    assert (last["count"][measures] == steps).all() and (last["count"][~measures] == 0).all()
    assert np.isfinite(last["sum"]).all() and np.abs(last["sum"]).sum() > 0
    # Epoch 2's own sums are what it added to epoch 1's.
    np.testing.assert_array_equal(last["epoch_count"], last["count"] - first["count"])
    np.testing.assert_allclose(last["epoch_sum"], last["sum"] - first["sum"], atol=1e-12)
    assert 0 < last["epoch_count"].max() < steps
    resumed = Trainer(plan_run(toy_config(**measuring), "cpu"), tmp_path / "b")
    resumed.resume()
    np.testing.assert_array_equal(resumed.gradient_steps.affinity["count"], last["count"])
    db_path = str(tmp_path / "r.db")
    with ResultsDB(db_path) as db:
        run_id = create_run(db, toy_config(**measuring), tmp_path / "runs", "cpu")
        execute_run(db, run_id)
    for window in ("epoch", "run"):
        res = infer(db_path, run_id, tmp_path / "tag.yaml", "affinity", "--threshold", "-10",
                    "--window", window)
        assert res.exit_code == 0, res.output
        assert len(json.loads(res.output)["pairs"]) == 4
        inferred = yaml.safe_load((tmp_path / "tag.yaml").read_text())["inferred"]
        assert inferred["space"] == space and inferred["window"] == window


def test_the_action_space_affinity_is_the_lookahead_on_each_tasks_critic():
    """With critics that value an action by its distance to a task's target, a step towards
    task 0's target helps a task with the same target as much as task 0 itself, hurts one with
    the opposite target, and domains are never compared."""
    from types import SimpleNamespace

    from salctl.affinity import action_affinity
    from salctl.buffers import Batch

    targets = {"p": torch.tensor([[0.5, 0.0], [0.5, 0.0], [-0.5, 0.0]]),
               "q": torch.tensor([[0.0, 0.3], [0.0, -0.3]])}

    class Critic(torch.nn.Module):
        """Twin Q of task k: minus the squared distance of the action to target k (two equal
        nets; the observation and one-hot are ignored)."""

        def __init__(self, name):
            super().__init__()
            self.c = targets[name]

        def forward(self, x, task):
            q = -((x[:, -2:] - self.c[task]) ** 2).sum(1) - 1.0
            return torch.stack([q, q + 0.5])

    def batch(n, obs_dim):
        return Batch(obs=np.zeros((n, obs_dim), np.float32), action=np.zeros((n, 2), np.float32),
                     reward=np.zeros(n, np.float32), next_obs=np.zeros((n, obs_dim), np.float32),
                     terminated=np.zeros(n, np.float32), task_idx=np.zeros(n, np.int64))

    learner = SimpleNamespace(
        domains={"p": SimpleNamespace(n_tasks=3), "q": SimpleNamespace(n_tasks=2)},
        task_keys=("p/a", "p/b", "p/c", "q/a", "q/b"), offsets={"p": 0, "q": 3},
        device=torch.device("cpu"), critics={"p": Critic("p"), "q": Critic("q")},
        actor=SimpleNamespace(one_hot=lambda name, tk: torch.zeros(len(tk), 5)))
    z = action_affinity(learner, {"p": batch(6, 4), "q": batch(4, 3)}, lr=0.1)
    assert np.isnan(z[:3, 3:]).all() and np.isnan(z[3:, :3]).all()
    # L_k(a=0) = 1 + |c_k|^2; the step on L_0 moves a to 0.1 * 2 * c_0 = (0.1, 0).
    assert z[0, 0] == pytest.approx((1.25 - (1 + 0.4**2)) / 1.25, rel=1e-5)
    assert z[0, 1] == pytest.approx(z[0, 0], rel=1e-6)
    assert z[0, 2] == pytest.approx((1.25 - (1 + 0.6**2)) / 1.25, rel=1e-5) and z[0, 2] < 0
    assert z[3, 4] < 0 < z[3, 3]
    assert not np.isnan(z[3:, 3:]).any()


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
    msg = refused(infer(db_path, plain, tmp_path / "d.yaml", "latent", "--window", "last"))
    assert "unknown affinity window 'last'" in msg
    assert not any((tmp_path / n).exists() for n in ("a.yaml", "b.yaml", "c.yaml", "d.yaml"))


@pytest.mark.slow
@pytest.mark.parametrize("method, calibration", [("transfer", 3), ("affinity", 5)])
def test_auto_calibrates_records_the_alignment_and_resumes(tmp_path, method, calibration):
    """(TAG needs more calibration than transfer: after 3 epochs its critics tell the toy's
    tasks apart on 1 seed of 3, bench/align_toy.py --epochs 3.)"""
    db_path = str(tmp_path / "r.db")
    cfg = toy_config("auto", epochs=1, infer_epochs=calibration, infer_threshold=-10.0,
                     infer_method=method)
    with ResultsDB(db_path) as db:
        run_id = create_run(db, cfg, tmp_path / "runs", "cpu")
        row = db.get_run(run_id)
        assert len(set(row["alignment_ids"].values())) == len(KEYS)  # unique until inferred
        execute_run(db, run_id)
        row = db.get_run(run_id)
        ids = row["alignment_ids"]
        art = db.artifacts(run_id, "alignment")
        assert len(art) == 1 and art[0]["meta"]["method"] == method
        pairs = art[0]["meta"]["pairs"]
        assert {tuple(p) for p in pairs} == set(toy_pair.TRUE_KEYS.items())
        for a, b in pairs:
            assert ids[a] == ids[b]
        assert len(set(ids.values())) == len(KEYS) - 4
        with open(art[0]["path"]) as f:
            doc = yaml.safe_load(f)
        assert doc["inferred"]["method"] == method and len(doc["inferred"]["matrix"]) == 8
        run_dir = Path(row["run_dir"])
    # A resumed inference (the calibration's checkpoints are there) gives the same IDs.
    from salctl.infer.auto import calibrate

    again, _, _ = calibrate(cfg, "cpu", run_dir, run_id)
    assert again == ids
    res = runner.invoke(app, ["report", "tables", "--db", db_path, "--format", "json"])
    assert res.exit_code == 0, res.output
    assert f"auto: {method}" in res.output


def test_auto_is_refused_where_it_cannot_mean_anything():
    from salctl.plan import plan_run

    one_domain = dataclasses.replace(toy_config("auto"), tasks=toy_pair.DOMAIN_A.task_keys())
    with pytest.raises(SalctlError, match="two domains"):
        plan_run(one_domain, "cpu")
    with pytest.raises(SalctlError, match="infer_method"):
        plan_run(toy_config("auto", infer_method="oracle"), "cpu")
    with pytest.raises(SalctlError, match="never has"):
        plan_run(dataclasses.replace(one_domain, arch="single"), "cpu")
