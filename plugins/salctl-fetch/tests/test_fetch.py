"""The Fetch plugin: it registers through salctl's entry point, its environments are
gymnasium-robotics' own in salctl's form, and its scripted solvers solve them.

Run with the plugin installed (from the repository root):

    pip install -e plugins/salctl-fetch
    python -m pytest -q -p no:cacheprovider plugins/salctl-fetch/tests
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib import metadata

import gymnasium as gym
import numpy as np
import pytest
from salctl.envs import make_env, scripted_policy
from salctl.envs.registry import DOMAINS, PLUGIN_GROUP
from salctl.envs.scripted import run_episode
from salctl.errors import SalctlError

import salctl_fetch
from salctl_fetch.env import OBS, OBS_DIM, REACH_PARTS, TASKS, UPSTREAM, _fetch_classes

SLIDE_RATE = 0.75
"""The share of seeds 0-19 the slide solver must solve: the rate the README documents (76% of
seeds 0-99, 80% of seeds 0-19), rounded down."""


@pytest.fixture(autouse=True)
def installed():
    if "fetch" not in DOMAINS:
        pytest.fail("salctl-fetch is not installed: pip install -e plugins/salctl-fetch")


def raw_env(task: str) -> gym.Env:
    """gymnasium-robotics' registered environment of ``task`` (``Fetch...Dense-v4``)."""
    _fetch_classes()  # imports gymnasium-robotics, which registers its environments
    return gym.make(UPSTREAM[task][2], disable_env_checker=True)


def unflatten(obs: np.ndarray, task: str) -> dict[str, np.ndarray]:
    """The raw observation dict that our 31-d observation holds (reach: its 10 entries)."""
    body = np.concatenate([obs[OBS[p]] for p in REACH_PARTS]) if task == "reach" else obs[:25]
    return {"observation": body, "achieved_goal": obs[OBS["achieved_goal"]],
            "desired_goal": obs[OBS["desired_goal"]]}


def assert_same(ours: np.ndarray, raw: dict[str, np.ndarray], task: str) -> None:
    mine = unflatten(ours, task)
    for key in ("observation", "achieved_goal", "desired_goal"):
        np.testing.assert_array_equal(mine[key], raw[key], err_msg=key)


# ---- registration ------------------------------------------------------------------------------


def test_the_domain_registers_through_the_salctl_entry_point():
    eps = [ep for ep in metadata.entry_points(group=PLUGIN_GROUP) if ep.name == "fetch"]
    assert [ep.value for ep in eps] == ["salctl_fetch:DOMAIN"]
    d = DOMAINS["fetch"]
    assert d is salctl_fetch.DOMAIN
    assert d.tasks == TASKS == ("reach", "push", "slide", "pick-and-place")
    assert (d.obs_dim, d.action_dim, d.goal_dim, d.max_episode_steps) == (31, 4, 3, 50)
    assert d.module == "salctl_fetch" and d.load() is salctl_fetch
    assert set(salctl_fetch.TASK_TABLE) == set(d.tasks)
    assert all(row["reward"] and row["success"] and row["proof"]
               for row in salctl_fetch.TASK_TABLE.values())


@pytest.mark.parametrize("first", ["salctl_fetch", "salctl.envs"])
def test_the_domain_registers_once_and_quietly_whichever_is_imported_first(first, tmp_path):
    """salctl loads the entry point when its registry is first read, so the package registers
    once, with no warning, whether it or salctl is imported first."""
    code = (f"import {first}\n"
            "import salctl_fetch\n"
            "from salctl.envs.registry import DOMAINS\n"
            "assert DOMAINS['fetch'] is salctl_fetch.DOMAIN, list(DOMAINS)\n"
            "print(','.join(DOMAINS))\n")
    done = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["mw,fk,fetch"] and done.stderr == ""


def test_salctl_envs_lists_the_fetch_tasks(tmp_path):
    done = subprocess.run([sys.executable, "-m", "salctl", "envs", "--json"], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = [r for r in json.loads(done.stdout) if r["domain"] == "fetch"]
    assert [(r["key"], r["obs_dim"], r["action_dim"], r["max_episode_steps"]) for r in rows] == [
        (f"fetch/{t}", 31, 4, 50) for t in TASKS
    ]
    assert {r["domain"] for r in json.loads(done.stdout)} == {"mw", "fk", "fetch"}
    assert "Adroit" not in done.stderr  # gymnasium-robotics' notice is held back


# ---- the environments --------------------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_observations_are_the_raw_dict_in_the_documented_order(task):
    """Our reset and steps give gymnasium-robotics' own observations, reward and success,
    flattened as OBS_LAYOUT says, for the same seed and actions."""
    env, raw = make_env("fetch", task, seed=3), raw_env(task)
    assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert DOMAINS["fetch"].obs_dim == OBS_DIM and env.action_space.shape == (4,)
    assert raw.observation_space["observation"].shape == ((10,) if task == "reach" else (25,))
    obs, info = env.reset(seed=3)
    raw_obs, _ = raw.reset(seed=3)
    assert obs.shape == (31,) and obs.dtype == np.float64
    assert_same(obs, raw_obs, task)
    # The last goal_dim entries are the goal.
    np.testing.assert_array_equal(obs[-DOMAINS["fetch"].goal_dim:], env.unwrapped.goal)
    if task == "reach":  # no object: its entries are zero
        for part in ("object_pos", "object_rel_pos", "object_rot", "object_velp", "object_velr"):
            assert not obs[OBS[part]].any(), part
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        raw_obs, raw_reward, _, _, raw_info = raw.step(a)
        assert_same(obs, raw_obs, task)
        assert reward == float(raw_reward) and isinstance(reward, float)
        assert info["success"] == float(raw_info["is_success"])
        assert not terminated and not truncated
    env.close()
    raw.close()


@pytest.mark.parametrize("task", ["reach", "push"])
def test_success_is_gymnasium_robotics_is_success_on_every_step(task):
    """Driven by the solver, success goes from 0 to 1; on every step and at reset it is
    ``float(is_success)`` of the raw environment stepped with the same actions."""
    env, raw = make_env("fetch", task, seed=0), raw_env(task)
    policy = scripted_policy("fetch", task)
    obs, info = env.reset(seed=1)
    raw_obs, _ = raw.reset(seed=1)
    at_reset = float(raw.unwrapped._is_success(raw_obs["achieved_goal"], raw_obs["desired_goal"]))
    assert info["success"] == at_reset == 0.0
    seen = []
    for _ in range(50):
        a = policy.get_action(obs)
        obs, _, _, _, info = env.step(a)
        _, _, _, _, raw_info = raw.step(a)
        assert info["success"] == float(raw_info["is_success"])
        assert info["success"] in (0.0, 1.0) and isinstance(info["success"], float)
        seen.append(info["success"])
    assert seen[0] == 0.0 and seen[-1] == 1.0
    env.close()
    raw.close()


def test_the_same_seed_gives_the_same_episode_and_the_construction_seed_seeds_reset():
    env, other = make_env("fetch", "pick-and-place", seed=5), make_env("fetch", "pick-and-place",
                                                                       seed=5)
    first, _ = env.reset()  # no seed: the construction seed
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(other.reset()[0], first)
    different, _ = env.reset(seed=6)
    assert not np.array_equal(different[OBS["desired_goal"]], first[OBS["desired_goal"]])
    actions = np.random.default_rng(1).uniform(-1, 1, (20, 4)).astype(np.float32)
    runs = []
    for e in (env, other):
        e.reset(seed=7)
        runs.append([e.step(a)[0] for a in actions])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    env.close()
    other.close()


def test_episodes_truncate_at_the_limit_and_never_terminate():
    env = make_env("fetch", "slide", seed=0)
    env.reset(seed=0)
    flags = [env.step(np.zeros(4, np.float32))[2:4] for _ in range(50)]
    assert not any(t for t, _ in flags)
    assert [tr for _, tr in flags] == [False] * 49 + [True]
    short = make_env("fetch", "reach", seed=0, max_episode_steps=7)
    short.reset(seed=0)
    assert [short.step(np.zeros(4, np.float32))[3] for _ in range(7)] == [False] * 6 + [True]
    short.reset(seed=1)  # a reset starts the count again
    assert not short.step(np.zeros(4, np.float32))[3]
    env.close()
    short.close()


def test_the_goal_marker_is_at_the_goal_for_a_renderer_that_reads_the_model():
    import mujoco

    env = make_env("fetch", "push", seed=0)
    model, data = env.unwrapped.model, env.unwrapped.data
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "target0")
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_allclose(data.site_xpos[site], obs[OBS["desired_goal"]], atol=1e-12)
        env.step(np.zeros(4, np.float32))
        np.testing.assert_allclose(data.site_xpos[site], obs[OBS["desired_goal"]], atol=1e-12)
    env.close()


def test_the_view_is_a_salctl_camera_that_films_the_domain(tmp_path):
    from salctl.render import View

    assert isinstance(salctl_fetch.VIEW, View) and salctl_fetch.VIEW.camera is None
    out = tmp_path / "push.gif"
    done = subprocess.run(
        [sys.executable, "-m", "salctl", "render", "--scripted", "fetch/push", "--steps", "2",
         "--size", "64x48", "--out", str(out)],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
        env={k: v for k, v in os.environ.items() if k != "MUJOCO_GL"},
    )
    if "no way to render headless" in done.stderr:
        pytest.skip(done.stderr.strip().splitlines()[-1])
    assert done.returncode == 0, done.stderr
    assert out.stat().st_size > 0


def test_an_unknown_fetch_task_is_one_line():
    for build in (lambda: make_env("fetch", "pick"), lambda: scripted_policy("fetch", "pick")):
        with pytest.raises(SalctlError) as e:
            build()
        assert "\n" not in str(e.value)
        assert str(e.value) == ("unknown task 'pick' in domain 'fetch'; valid tasks: reach, "
                                "push, slide, pick-and-place")
    for build in (lambda: salctl_fetch.make_task_env("pick", 0, 50),
                  lambda: salctl_fetch.scripted_policy("pick")):
        with pytest.raises(SalctlError, match=r"^unknown Fetch task 'pick'; valid tasks: reach, "
                                              r"push, slide, pick-and-place$"):
            build()


# ---- the scripted solvers ----------------------------------------------------------------------


@pytest.mark.parametrize("task", ["reach", "push", "pick-and-place"])
def test_the_solver_solves_its_task_from_reset_and_holds_it(task):
    env = make_env("fetch", task, seed=0)
    policy = scripted_policy("fetch", task)
    for seed in range(5):
        ep = run_episode(env, policy.get_action, seed)
        assert ep.first_success is not None, f"seed {seed}"
        assert ep.final_success, f"seed {seed}"
        assert ep.steps == 50
    env.close()


def test_the_slide_solver_solves_at_least_the_documented_share_of_seeds():
    env = make_env("fetch", "slide", seed=0)
    policy = scripted_policy("fetch", "slide")
    solved = [run_episode(env, policy.get_action, seed).first_success is not None
              for seed in range(20)]
    assert sum(solved) >= SLIDE_RATE * 20, f"solved seeds: {np.flatnonzero(solved).tolist()}"
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_solvers_act_on_the_observation_alone(task):
    """An action depends on the observation only: the same from a fresh solver as from one
    that has run an episode, float32 in [-1, 1], the observation left as it was."""
    env = make_env("fetch", task, seed=0)
    used = scripted_policy("fetch", task)
    run_episode(env, used.get_action, 0)
    obs, _ = env.reset(seed=4)
    for _ in range(15):
        before = obs.copy()
        a = used.get_action(obs)
        np.testing.assert_array_equal(obs, before)
        assert a.dtype == np.float32 and a.shape == (4,) and np.all(np.abs(a) <= 1.0)
        np.testing.assert_array_equal(a, scripted_policy("fetch", task).get_action(obs))
        obs = env.step(a)[0]
    env.close()
