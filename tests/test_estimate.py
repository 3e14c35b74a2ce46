"""The dry run's estimate and the refusal of runs whose replay buffers cannot fit."""

from __future__ import annotations

import json
import re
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


@pytest.mark.slow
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


# ---------------------------------------------------------------- the calibration cache

def _fake_measure(monkeypatch) -> list:
    """Replace the calibration's measurement by fixed times; returns the list of the plans it
    was called for (one entry per measurement)."""
    import salctl.estimate as est

    calls: list = []

    def measure(plan, learner, budget_s):
        calls.append(plan)
        return {"domains": {d.name: {"vector_step_s": 0.002, "act_s": 0.001} for d in plan.domains},
                "update_s": 0.004}

    monkeypatch.setattr(est, "measure", measure)
    return calls


DRY = ("train", "--config", "mini", "--tasks", "mw/reach-v3,fk/microwave", "--dry-run",
       "--device", "cpu")


def test_a_second_dry_run_takes_its_times_from_the_cache(cli, tmp_path, monkeypatch):
    import os

    monkeypatch.setenv("COLUMNS", "1000")  # nothing folded
    calls = _fake_measure(monkeypatch)
    first = cli(*DRY, "--json")
    assert first.code == 0, first.err
    a = json.loads(first.out)
    assert len(calls) == 1 and a["calibration"]["source"] == "measured"
    path = Path(a["calibration"]["cache_file"])
    assert path.is_relative_to(os.environ["SALCTL_CACHE_DIR"])  # the test's own cache
    stored = json.loads(path.read_text())
    assert stored["load_1min"] == a["calibration"]["load_at_calibration"]
    assert stored["key"]["learner"]["arch"] == "sal"

    second = cli(*DRY, "--json")
    b = json.loads(second.out)
    assert len(calls) == 1  # nothing measured again
    assert b["calibration"]["source"] == "cache"
    assert b["calibration"]["measured_at"] == a["calibration"]["measured_at"]
    assert b["wall_time_s"] == a["wall_time_s"]
    # For people: where the times came from, and when and at what load they were measured.
    table = cli(*DRY)
    assert table.code == 0 and len(calls) == 1
    assert "from the calibration cache, measured" in table.out
    assert a["calibration"]["measured_at"][:10] in table.out

    again = cli(*DRY, "--json", "--recalibrate")
    assert again.code == 0, again.err
    assert len(calls) == 2 and json.loads(again.out)["calibration"]["source"] == "measured"


def test_no_calibrate_measures_nothing_and_prints_no_time(cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "1000")
    calls = _fake_measure(monkeypatch)
    res = cli(*DRY, "--json", "--no-calibrate")
    assert res.code == 0, res.err
    est = json.loads(res.out)
    assert not calls
    assert est["calibration"] is None and est["wall_time_s"] is None
    # The sizes are all there, the learner state (Adam moments included) without a step.
    assert est["actor_parameters"] > 0 and est["replay_bytes"] == 1000 * (336 + 540)
    assert est["learner_state_bytes"] > 4 * (est["actor_parameters"] + est["critic_parameters"])
    table = cli(*DRY, "--no-calibrate")
    assert table.code == 0 and not calls
    assert "not estimated (--no-calibrate)" in table.out
    assert "measured here" not in table.out and not re.search(r"\d min|\d h\b", table.out)


def test_calibration_flags_go_with_a_dry_run(cli, tmp_path):
    res = cli("train", "--config", "mini", "--no-calibrate", "--db", str(tmp_path / "r.db"))
    assert res.code == 2 and "--no-calibrate goes with --dry-run" in res.err
    assert not (tmp_path / "r.db").exists()
    res = cli(*DRY, "--recalibrate", "--no-calibrate")
    assert res.code == 2 and "pass one" in res.err


@pytest.mark.parametrize("damage", ["{not json", '{"format": 1}', "", "null"])
def test_a_damaged_cache_file_is_measured_again(cli, monkeypatch, damage):
    calls = _fake_measure(monkeypatch)
    a = json.loads(cli(*DRY, "--json").out)
    path = Path(a["calibration"]["cache_file"])
    path.write_text(damage)
    res = cli(*DRY, "--json")
    assert res.code == 0, res.err
    b = json.loads(res.out)
    assert len(calls) == 2 and b["calibration"]["source"] == "measured"
    assert json.loads(path.read_text())["times"]["update_s"] == 0.004  # written anew
    # Times of the wrong kind count as damage too.
    doc = json.loads(path.read_text())
    doc["times"]["update_s"] = "fast"
    path.write_text(json.dumps(doc))
    assert json.loads(cli(*DRY, "--json").out)["calibration"]["source"] == "measured"
    assert len(calls) == 3


def test_an_unwritable_cache_costs_only_the_reuse(cli, tmp_path, monkeypatch):
    monkeypatch.setenv("COLUMNS", "1000")
    calls = _fake_measure(monkeypatch)
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("SALCTL_CACHE_DIR", str(blocker / "cache"))  # below a file: no dir
    for n in (1, 2):
        res = cli(*DRY, "--json")
        assert res.code == 0, res.err
        cal = json.loads(res.out)["calibration"]
        assert cal["source"] == "measured" and cal["cache_file"] is None and len(calls) == n
    assert "not cached" in cli(*DRY).out


def test_the_cache_key_is_what_the_times_depend_on():
    import dataclasses

    from salctl import calibration

    base = make_config(PRESETS["mini"], tasks=("mw/reach-v3", "fk/microwave"))

    def path(cfg, device="cpu", threads=1):
        return calibration.path_of(calibration.key(plan_run(cfg, "cpu"), device, threads))

    same = {path(base), path(dataclasses.replace(base, seed=7)),
            path(dataclasses.replace(base, train=dataclasses.replace(base.train, epochs=9)))}
    assert len(same) == 1  # seed and schedule change no measured time
    changed = [
        dataclasses.replace(base, sac=dataclasses.replace(base.sac, batch_size=base.sac.batch_size * 2)),
        make_config(PRESETS["mini"], tasks=("mw/reach-v3", "fk/microwave"), arch="pad-heads"),
        dataclasses.replace(base, net=dataclasses.replace(base.net, latent_dim=base.net.latent_dim + 1)),
        make_config(PRESETS["mini"], tasks=("mw/reach-v3",)),
        dataclasses.replace(base, train=dataclasses.replace(base.train, vector="async")),
    ]
    paths = [path(c) for c in changed] + [path(base, threads=2)]
    assert len(set(paths)) == len(paths) and not set(paths) & same


@pytest.mark.parametrize("actor_update", ["per-domain", "joint"])
@pytest.mark.parametrize("arch", ["sal", "pad-heads", "pad-max", "trans-max", "single"])
def test_the_learner_state_is_computed_as_a_stepped_learner_holds_it(arch, actor_update):
    """`learner_state_bytes` counts the Adam moments without a step, and
    `salctl.sizes.learner_state_bytes` without a learner: the bytes a learner's state holds
    after gradient steps."""
    import dataclasses

    import numpy as np
    import torch

    from salctl import sizes
    from salctl.estimate import learner_state_bytes, random_batches
    from salctl.sac import MultiTaskSAC

    tasks = ("mw/reach-v3",) if arch == "single" else ("mw/reach-v3", "mw/push-v3", "fk/microwave")
    cfg = make_config(PRESETS["mini"], tasks=tasks, arch=arch)
    cfg = dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, actor_update=actor_update))
    plan = plan_run(cfg, "cpu")
    learner = MultiTaskSAC(plan.domains, plan.num_ids, cfg.arch, cfg.net, cfg.sac, "cpu", 0)
    computed = learner_state_bytes(learner)
    assert sizes.learner_state_bytes(plan.domains, plan.num_ids, cfg.arch, cfg.net,
                                     cfg.sac) == computed
    batches = random_batches(plan, np.random.default_rng(0))
    for _ in range(2):
        learner.update(batches)
    state = learner.state_dict()
    held = sum(v.numel() * v.element_size()
               for part in ("actor", "critics", "critic_targets") for v in state[part].values())
    held += sum(v.numel() * v.element_size()
                for opt in (*learner.actor_opts.values(), learner.critic_opt, learner.alpha_opt)
                for s in opt.state.values() for v in s.values() if torch.is_tensor(v))
    assert computed == held


_NO_TORCH = """
import json, sys
from salctl import calibration
from salctl.estimate import estimate
from salctl.plan import plan_run
from salctl.presets import PRESETS, make_config
from salctl.studies import estimate_study, get_scale, get_study

plan = plan_run(make_config(PRESETS["mini"]), "cpu")
sizes = estimate(plan, calibrate=False)
study = estimate_study(get_study("table1"), get_scale("cpu"), 3, 2, calibrate=False)
# A calibration in the cache (stored here: measuring would build the learner).
calibration.store(calibration.key(plan, "cpu", 1), {
    "domains": {d.name: {"vector_step_s": 0.002, "act_s": 0.001} for d in plan.domains},
    "update_s": 0.004}, None, 1.0)
cached = estimate(plan, threads=1)
print(json.dumps({"torch": sorted(m for m in sys.modules if m.split(".")[0] == "torch"),
                  "sizes": sizes, "study": study["gradient_steps"],
                  "source": cached["calibration"]["source"]}))
"""


def test_a_plan_without_calibration_or_from_the_cache_imports_no_torch(tmp_path):
    """Sizes are computed, not built: ``estimate(calibrate=False)``, a study plan without
    times and a dry run whose times are in the cache load no torch, in a fresh interpreter."""
    import os
    import subprocess
    import sys

    from salctl import sizes

    env = dict(os.environ, SALCTL_CACHE_DIR=str(tmp_path / "cache"))
    res = subprocess.run([sys.executable, "-c", _NO_TORCH], capture_output=True, text=True,
                         env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    assert got["torch"] == [] and got["source"] == "cache" and got["study"] > 0
    plan = plan_run(make_config(PRESETS["mini"]), "cpu")
    cfg = plan.config
    assert got["sizes"]["actor_parameters"] == sizes.actor_parameters(
        plan.domains, plan.num_ids, cfg.arch, cfg.net) > 0


@pytest.mark.parametrize("version, gpu", [
    ("cuda: Optional[str] = None\nhip: Optional[str] = None\n", False),
    ("cuda = None\nhip = None\n", False),
    ("cuda: Optional[str] = '12.4'\nhip: Optional[str] = None\n", True),
    ("cuda = None\nhip = '6.2.4'\n", True),
    ("cuda = None\n", True),  # says nothing of ROCm: torch is asked
    ("not python (", True),
    (None, True),  # no version.py
])
def test_a_torch_built_without_gpu_support_is_not_imported_to_say_so(tmp_path, monkeypatch,
                                                                      version, gpu):
    import importlib.machinery
    import importlib.util

    from salctl import plan

    pkg = tmp_path / "torch"
    pkg.mkdir()
    if version is not None:
        (pkg / "version.py").write_text(version)
    spec = importlib.machinery.ModuleSpec("torch", None, is_package=True)
    spec.submodule_search_locations = [str(pkg)]
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: spec)
    assert plan._torch_build_has_gpu() is gpu


def test_a_study_plan_reuses_the_cache_and_plans_without_times(cli, tmp_path, monkeypatch):
    monkeypatch.setenv("COLUMNS", "1000")
    calls = _fake_measure(monkeypatch)
    res = cli("study", "plan", "table1", "--scale", "mini", "--json")
    assert res.code == 0, res.err
    first = json.loads(res.out)
    n = len(first["procedures"])
    assert len(calls) == n and first["calibration"] == {
        "cached": 0, "measured": n, "oldest": first["calibration"]["oldest"],
        "newest": first["calibration"]["newest"]}
    assert all(p["calibration"]["source"] == "measured" for p in first["procedures"])
    res = cli("study", "plan", "table1", "--scale", "mini", "--json")
    second = json.loads(res.out)
    assert len(calls) == n and second["calibration"]["cached"] == n
    assert second["wall_time_s"] == first["wall_time_s"]
    table = cli("study", "plan", "table1", "--scale", "mini")
    assert table.code == 0 and len(calls) == n
    assert f"times from the calibration cache for all {n} procedures" in table.out
    res = cli("study", "plan", "table1", "--scale", "mini", "--recalibrate", "--json")
    assert res.code == 0 and len(calls) == 2 * n

    spec = tmp_path / "spec.yaml"
    res = cli("study", "plan", "table1", "--scale", "mini", "--no-calibrate", "--out", str(spec))
    assert res.code == 0, res.err
    assert len(calls) == 2 * n
    assert "times not estimated (--no-calibrate)" in res.out and "┃ per run" not in res.out
    assert not re.search(r"\d min|\d h\b", res.out)  # no time anywhere
    assert f"wrote {spec}" in res.out
    from salctl.studies import get_scale, get_study, spec_yaml

    assert spec.read_text() == spec_yaml(get_study("table1"), get_scale("mini"), first["seeds"])
    res = cli("study", "plan", "table1", "--scale", "mini", "--no-calibrate", "--json")
    plain = json.loads(res.out)
    assert plain["wall_time_s"] is None and plain["run_time_s"] is None
    assert [p["gradient_steps"] for p in plain["procedures"]] == [
        p["gradient_steps"] for p in first["procedures"]]
    assert all(p["calibration"] is None for p in plain["procedures"])
