"""The dry run's estimate and the refusal of runs whose replay buffers cannot fit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from salctl.errors import SalctlError
from salctl.plan import check_memory, machine_memory, plan_run
from salctl.presets import PRESETS, make_config


def test_replay_bytes_are_what_the_buffers_hold():
    from salctl.buffers import ReplayBuffer

    plan = plan_run(make_config(PRESETS["mini"]), "cpu")
    held = 0
    for d in plan.domains:
        b = ReplayBuffer(d.n_tasks, d.obs_dim, d.action_dim, plan.config.train.buffer_capacity, 0)
        held += sum(a.nbytes for a in (b.obs, b.next_obs, b.action, b.reward, b.terminated))
    assert plan.replay_bytes() == held
    # The paper preset: 1e6 transitions of each of ten Meta-World and ten kitchen tasks.
    paper = plan_run(make_config(PRESETS["paper"]), "cpu")
    assert paper.replay_bytes() == 10**6 * 10 * (336 + 540)


def test_oversized_replay_is_refused_unless_allowed(tmp_path):
    import dataclasses

    cfg = make_config(PRESETS["mini"])
    huge = dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, buffer_capacity=machine_memory() // 100 + 1))
    plan = plan_run(huge, "cpu")
    with pytest.raises(SalctlError, match="lower train.buffer_capacity or pass --allow-oversize"):
        check_memory(plan)
    check_memory(plan, allow_oversize=True)
    check_memory(plan_run(cfg, "cpu"))


def test_train_refuses_an_oversized_run_before_writing_anything(cli, tmp_path):
    from salctl.plan import machine_memory

    cfg = tmp_path / "big.yaml"
    cfg.write_text(f"preset: mini\ntrain: {{buffer_capacity: {machine_memory() // 100 + 1}}}\n")
    db = tmp_path / "r.db"
    res = cli("train", "--config", str(cfg), "--db", str(db))
    assert res.code == 2 and "--allow-oversize" in res.err and res.err.count("\n") == 1
    assert not db.exists()


@pytest.mark.sim
def test_dry_run_prints_the_estimate_and_writes_nothing(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = cli("train", "--config", "mini", "--tasks", "mw/reach-v3,fk/microwave", "--dry-run",
              "--json", "--db", str(tmp_path / "r.db"), "--device", "cpu")
    assert res.code == 0, res.err
    est = json.loads(res.out)
    assert est["tasks"] == 2 and [d["name"] for d in est["domains"]] == ["mw", "fk"]
    assert est["actor_parameters"] > 0 and est["critic_parameters"] > 0
    assert est["replay_bytes"] == 1000 * (336 + 540)
    assert est["gradient_steps"] == 31  # 2 x 20 vector steps, updates from the 10th on
    assert est["eval_episodes"] == 2 * 1 * 2
    c = est["calibration"]
    assert c["vector_step_s"] > 0 and c["update_s"] > 0
    w = est["wall_time_s"]
    assert w["total"] == pytest.approx(w["training"] + w["evaluation"])
    assert not (tmp_path / "r.db").exists() and not Path("runs").exists()
    table = cli("train", "--config", "mini", "--tasks", "mw/reach-v3", "--dry-run",
                "--db", str(tmp_path / "r.db"), "--device", "cpu")
    assert table.code == 0 and "estimated wall time" in table.out


@pytest.mark.sim
def test_the_estimate_overlaps_simulation_with_updates_in_the_parallel_collectors(monkeypatch):
    """With every calibrated call taking one second: inline training is serial; ``parallel``
    and ``decoupled`` share a step's simulation among the workers and overlap the update, and
    on one core they gain nothing."""
    import dataclasses
    import os

    import salctl.estimate as est

    monkeypatch.setattr(est, "_timed", lambda fn, budget_s, least=3: 1.0)
    base = make_config(PRESETS["mini"], tasks=("mw/reach-v3", "fk/microwave"))

    def training_s(collector: str, cores: int, workers: int = 0) -> float:
        monkeypatch.setattr(os, "cpu_count", lambda: cores)
        cfg = dataclasses.replace(base, train=dataclasses.replace(
            base.train, collector=collector, workers=workers))
        return est.estimate(plan_run(cfg, "cpu"), budget_s=0.0)["wall_time_s"]["training"]

    t = base.train
    steps = t.epochs * t.steps_per_epoch
    updating = steps - (t.warmup_steps - 1)
    # Two domains: a vector step is 2 s of simulation and 2 s of acting, an update 1 s.
    assert training_s("inline", 2) == steps * 4.0 + updating * t.updates_per_step * 1.0
    for collector in ("parallel", "decoupled"):
        assert training_s(collector, 1) == training_s("inline", 1)
        two = training_s(collector, 2)
        assert two == (steps - updating) * 2.0 + updating * max(2.0, t.updates_per_step * 1.0,
                                                                  (4.0 + t.updates_per_step) / 2)
        assert training_s(collector, 16, workers=1) == training_s("inline", 16) - updating * min(
            4.0, t.updates_per_step * 1.0)
