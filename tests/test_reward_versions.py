"""The kitchen's reward is versioned: a run records the version it trains on, runs stored before
versions existed keep version 1, a config file may choose one, and reports never put runs of
different versions in one column."""

from __future__ import annotations

import json

import pytest

from salctl.config import RunConfig
from salctl.db import ResultsDB
from salctl.envs.fk import REWARD_VERSION, REWARD_VERSIONS
from salctl.errors import SalctlError
from salctl.presets import PRESETS, config_from_mapping
from tests.test_reports import _add_run


def test_a_new_run_records_the_current_versions_and_an_old_one_reads_as_version_1():
    cfg = PRESETS["mini"]
    assert cfg.reward_versions == {"fk": REWARD_VERSION}
    assert cfg.to_dict()["reward_versions"] == {"fk": REWARD_VERSION}
    stored_before = cfg.to_dict()
    del stored_before["reward_versions"]  # a run stored before versions existed
    old = RunConfig.from_dict(stored_before)
    assert old.reward_versions == {"fk": "1"}
    assert old.config_hash() != cfg.config_hash()
    assert RunConfig.from_dict(json.loads(cfg.to_json())) == cfg


def test_a_config_file_chooses_a_version_and_a_wrong_one_is_one_line():
    cfg = config_from_mapping({"preset": "cpu", "reward_versions": {"fk": 1}}, "k.yaml")
    assert cfg.reward_versions == {"fk": "1"}
    assert cfg.config_hash() != PRESETS["cpu"].config_hash()
    for value, message in [
        ({"fk": "99"}, "k.yaml: unknown fk reward version '99'; valid versions: "
                      + ", ".join(REWARD_VERSIONS)),
        ({"mw": "1"}, "k.yaml: unknown mw reward version '1'; valid versions: none"),
        ({"zz": "1"}, "k.yaml: reward_versions: unknown domain 'zz'"),
        ("2", "k.yaml: reward_versions must be a mapping of domain to version"),
    ]:
        with pytest.raises(SalctlError) as err:
            config_from_mapping({"reward_versions": value}, "k.yaml")
        assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.slow
def test_the_planned_run_builds_its_environments_on_its_version():
    from salctl.envs import make_env
    from salctl.evaluation import open_envs, task_units
    from salctl.plan import plan_run

    for version in REWARD_VERSIONS:
        cfg = config_from_mapping({"reward_versions": {"fk": version},
                                   "tasks": ["mw/reach-v3", "fk/slide-cabinet"]}, "test")
        plan = plan_run(cfg.with_defaults(), "cpu")
        by_name = {d.name: d for d in plan.domains}
        assert by_name["fk"].reward_version == version and by_name["mw"].reward_version is None
        envs = open_envs(plan.domains, task_units(plan.domains, 1), 0)
        try:
            got = {k: getattr(e.unwrapped, "reward_version", None) for k, e in envs.items()}
        finally:
            for e in envs.values():
                e.close()
        assert sorted(got.values(), key=str) == [version, None]
    env = make_env("fk", "slide-cabinet")
    assert env.unwrapped.reward_version == REWARD_VERSION
    env.close()


def test_reports_never_put_two_reward_versions_in_one_column(cli, tmp_path):
    path = str(tmp_path / "versions.db")
    mini = PRESETS["mini"].to_dict()
    old = {k: v for k, v in mini.items() if k != "reward_versions"}
    v1 = {**mini, "reward_versions": {"fk": "1"}}
    with ResultsDB(path) as store:
        for seed in (0, 1):
            _add_run(store, "single", "unique", "50-50", seed, 1.0, {"fk/microwave": [9, 9, 9]},
                     config=mini)
        _add_run(store, "single", "unique", "50-50", 0, 1.0, {"fk/microwave": [0, 0, 0]},
                 config=v1)
        _add_run(store, "single", "unique", "50-50", 0, 1.0, {"fk/microwave": [0, 0, 9]},
                 config=old)
    rows = json.loads(cli("report", "tables", "--db", path, "--format", "json").out)
    cells = [r for r in rows if r["table"] == "table5" and r["task"] == "fk/microwave"]
    assert len(cells) == 3
    assert sorted(c["seeds"] for c in cells) == [1, 1, 2]
    assert any("reward_versions.fk=1" in c["procedure"] for c in cells)


def test_the_registry_and_the_kitchen_module_name_the_same_versions():
    """The registry lists the versions without importing the kitchen (it stays light); the two
    lists must not drift apart."""
    from salctl.envs import fk
    from salctl.envs.registry import DOMAINS

    assert DOMAINS["fk"].reward_versions == tuple(fk.REWARD_VERSIONS)
    assert DOMAINS["fk"].reward_version == fk.REWARD_VERSION
    assert set(fk.CHANGED_IN) <= set(fk.REWARD_VERSIONS)


def test_a_domain_trains_on_its_named_version_or_else_its_last():
    from salctl.envs.registry import Domain

    kw = dict(name="zz", title="Z", tasks=("a",), obs_dim=2, action_dim=1, goal_dim=0,
              module="zz")
    assert Domain(**kw, reward_versions=("1", "2")).reward_version == "2"
    assert Domain(**kw, reward_versions=("1", "2"), reward_version="1").reward_version == "1"
    with pytest.raises(SalctlError, match="reward_version '3' is not among"):
        Domain(**kw, reward_versions=("1", "2"), reward_version="3")
    # Versions are ordered as the domain lists them, not as numbers: a named one sorts too.
    named = Domain(**kw, reward_versions=("1", "2b", "10"))
    assert [named.version_rank(v) for v in ("1", "2b", "10", "3")] == [0, 1, 2, -1]


def _arm_after_reset(version: str, seed: int):
    from salctl.envs.fk import make_task_env

    env = make_task_env("slide-cabinet", 0, 500, reward_version=version)
    try:
        obs, info = env.reset(seed=seed)
        return env.unwrapped.data.qpos[:7].copy(), obs, info
    finally:
        env.close()


@pytest.mark.slow
def test_version_5_starts_the_arm_perturbed_within_its_ranges_and_seeded():
    from salctl.envs import fk

    q4, _, _ = _arm_after_reset("4", 0)
    assert (q4 == _arm_after_reset("4", 1)[0]).all()  # version 4: always the kitchen's pose
    q5a, obs, info = _arm_after_reset("5", 0)
    q5b, _, _ = _arm_after_reset("5", 1)
    assert (q5a == _arm_after_reset("5", 0)[0]).all()  # the same seed, the same start
    assert not (q5a == q5b).all()
    env = fk.make_task_env("slide-cabinet", 0, 500, reward_version="5")
    lo, hi = env.unwrapped.model.jnt_range[env.unwrapped._arm_joints].T
    env.close()
    for q in (q5a, q5b):
        assert (abs(q - q4) <= fk.ARM_RESET_NOISE + 1e-9).all()
        assert (q >= lo - 1e-9).all() and (q <= hi + 1e-9).all()
    # The observation reports the perturbed state (up to the kitchen's observation noise).
    assert abs(obs[:7] - q5a).max() < 0.01
    assert info["success"] == 0.0


def _drift(version: str, steps: int = 50) -> float:
    import numpy as np

    from salctl.envs.fk import make_task_env

    env = make_task_env("slide-cabinet", 0, 500, reward_version=version)
    try:
        env.reset(seed=0)
        q0 = env.unwrapped.data.qpos[:7].copy()
        for _ in range(steps):
            env.step(np.zeros(9, np.float32))
        return float(abs(env.unwrapped.data.qpos[:7] - q0).max())
    finally:
        env.close()


def test_version_6_holds_the_arm_where_a_zero_action_leaves_it():
    """The kitchen's servos have no gravity compensation: under a zero action the arm sags
    (0.6 rad in 50 steps from reset); version 6 holds it."""
    assert _drift("5") > 0.3
    assert _drift("6") < 0.02


@pytest.mark.slow
def test_the_solver_solves_the_slide_cabinet_on_every_version():
    from salctl.envs.fk import make_task_env
    from salctl.envs.scripted import run_episode, scripted_policy

    for version in REWARD_VERSIONS:
        env = make_task_env("slide-cabinet", 0, 500, reward_version=version)
        policy = scripted_policy("fk", "slide-cabinet", version)
        try:
            assert run_episode(env, policy.get_action, 1).first_success is not None, version
        finally:
            env.close()


def test_version_7_takes_a_target_pose_and_holds_the_arm_there():
    """From version 7 an action is a pose: each joint's range mapped to [-1, 1]; a constant
    action brings the arm to it and keeps it there (before, a constant velocity ran every joint
    into a limit)."""
    import numpy as np

    from salctl.envs.fk import make_task_env

    env = make_task_env("slide-cabinet", 0, 500, reward_version="7")
    try:
        u = env.unwrapped
        lo, hi = u.model.jnt_range[u._arm_joints].T
        for value in (0.3, -0.1):
            env.reset(seed=0)
            for _ in range(60):
                env.step(np.full(9, value, np.float32))
            want = (lo + hi) / 2 + value * (hi - lo) / 2
            assert abs(u.data.qpos[:7] - want).max() < 0.01, value
            q = u.data.qpos[:7].copy()
            for _ in range(20):
                env.step(np.full(9, value, np.float32))
            assert abs(u.data.qpos[:7] - q).max() < 0.005
        # The kitchen bounds the commanded position of joint 6 to [0, 3.8] inside its joint
        # range [-1.66, 2.11]: below about -0.12 its action is a dead zone (docs/domains.md).
        env.reset(seed=0)
        for _ in range(60):
            env.step(np.full(9, -0.5, np.float32))
        assert u.data.qpos[5] == pytest.approx(0.0, abs=0.02)
        assert abs(np.delete(u.data.qpos[:7] - (lo + hi) / 2 + 0.5 * (hi - lo) / 2, 5)).max() < 0.01
    finally:
        env.close()
    v4 = make_task_env("slide-cabinet", 0, 500, reward_version="4")
    try:
        v4.reset(seed=0)
        for _ in range(60):
            v4.step(np.full(9, 0.3, np.float32))
        # a velocity of 0.3 for 60 steps runs joints into their limits
        u = v4.unwrapped
        lo, hi = u.model.jnt_range[u._arm_joints].T
        assert (np.isclose(u.data.qpos[:7], hi, atol=0.02)).sum() >= 2
    finally:
        v4.close()


def test_a_versioned_plugin_domain_changes_no_paper_run_and_is_recorded_where_trained(
        monkeypatch):
    from salctl.envs.registry import DOMAINS, Domain

    paper = PRESETS["mini"]
    before = paper.config_hash()
    zz = Domain(name="zz", title="Z", tasks=("a",), obs_dim=2, action_dim=1, goal_dim=0,
                module="zz", short="ZZ", table="tablez", reward_versions=("1", "2"))
    monkeypatch.setitem(DOMAINS, "zz", zz)
    again = RunConfig(**{**{k: getattr(paper, k) for k in ("arch", "ratio", "tasks", "seed",
                                                           "preset", "net", "sac", "train")}})
    assert again.reward_versions == {"fk": REWARD_VERSION}
    assert again.config_hash() == before
    trained = RunConfig(tasks=("mw/reach-v3", "zz/a"))
    assert trained.reward_versions == {"fk": REWARD_VERSION, "zz": "2"}
    stored = trained.to_dict()
    del stored["reward_versions"]
    assert RunConfig.from_dict(stored).reward_versions == {"fk": "1", "zz": "1"}
