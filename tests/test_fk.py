"""The ten Franka Kitchen tasks: success rules, dense rewards, API and determinism."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from salctl.envs.fk import TASK_TABLE, make_task_env, set_task_progress
from salctl.envs.registry import FK_TASKS
from salctl.errors import SalctlError

SEEDS = (0, 1)
EPISODE = 500  # the domain's episode length
MW_REWARDS = {"door-open", "sweep", "dial-turn", "push", "pick-place"}
ZERO = np.zeros(9, dtype=np.float32)

_ENVS: dict = {}


def env_for(task: str, seed: int, max_episode_steps: int = EPISODE):
    """One env per (task, seed), shared by the tests (building one takes about 0.4 s)."""
    key = (task, seed, max_episode_steps)
    if key not in _ENVS:
        _ENVS[key] = make_task_env(task, seed=seed, max_episode_steps=max_episode_steps)
    return _ENVS[key]


def load_state(env, qpos, qvel) -> None:
    import mujoco

    u = env.unwrapped
    u.data.qpos[:] = qpos
    u.data.qvel[:] = qvel
    mujoco.mj_forward(u.model, u.data)


def test_task_table_is_complete_and_in_registry_order():
    assert tuple(TASK_TABLE) == FK_TASKS
    for task, row in TASK_TABLE.items():
        assert row["reward"] in MW_REWARDS, task
        assert isinstance(row["success"], str) and len(row["success"]) > 10, task
        assert row["rule"] in {"distance", "progress"}, task
    # The burners and the light switch cannot use the 5 cm rule (see fk.py).
    progress = {t for t, r in TASK_TABLE.items() if r["rule"] == "progress"}
    assert progress == {
        "light-switch", "top-right-burner", "top-left-burner", "bottom-right-burner",
        "bottom-left-burner",
    }


def test_import_is_light_and_adroit_notice_is_silenced():
    code = (
        "import sys\n"
        "import salctl.envs.fk as fk\n"
        "heavy = [m for m in ('mujoco', 'gymnasium_robotics', 'metaworld', 'torch')"
        " if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "fk.make_task_env('microwave', 0, 10).reset()\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
    assert "Adroit" not in out.stderr, out.stderr


def test_unknown_task_is_refused():
    with pytest.raises(SalctlError, match="valid tasks: microwave"):
        make_task_env("oven", seed=0, max_episode_steps=10)


@pytest.fixture(scope="module")
def zero_action_episode():
    """(qpos, qvel) after every step of a full zero-action episode, per seed.

    Under zero actions the simulation does not depend on the task (the task only sets reward,
    success and the observation's goal), so one 500-step episode per seed serves all ten tasks;
    each task's own env replays its first steps to confirm that.
    """
    out = {}
    for seed in SEEDS:
        env = env_for("microwave", seed)
        env.reset(seed=seed)
        states = []
        for i in range(EPISODE):
            _, _, terminated, truncated, _ = env.step(ZERO)
            assert not terminated
            assert truncated == (i == EPISODE - 1)
            states.append((env.unwrapped.data.qpos.copy(), env.unwrapped.data.qvel.copy()))
        out[seed] = states
    return out


@pytest.mark.sim
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", FK_TASKS)
def test_no_success_over_a_zero_action_episode(task, seed, zero_action_episode):
    env = env_for(task, seed)
    _, info = env.reset(seed=seed)
    assert info["success"] == 0.0
    states = zero_action_episode[seed]
    own_steps = 40  # stepped through this env; the rest of the 500 is judged from the record
    for i in range(own_steps):
        _, _, _, _, info = env.step(ZERO)
        assert info["success"] == 0.0, (task, seed, i)
        np.testing.assert_array_equal(env.unwrapped.data.qpos, states[i][0])
    for i in range(own_steps, EPISODE):
        load_state(env, *states[i])
        _, info = env.unwrapped.evaluate_state()
        assert info["success"] == 0.0, (task, seed, i)
        assert info["progress"] < 0.1, (task, seed, i)


@pytest.mark.sim
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", FK_TASKS)
def test_success_at_goal_not_at_half_way(task, seed):
    env = env_for(task, seed)
    u = env.unwrapped
    _, info0 = env.reset(seed=seed)
    r0, e0 = u.evaluate_state()
    assert info0["success"] == e0["success"] == 0.0
    assert info0 == e0

    set_task_progress(env, 0.5)
    rh, eh = u.evaluate_state()
    assert eh["success"] == 0.0
    assert eh["progress"] == pytest.approx(0.5)
    _, _, _, _, info = env.step(ZERO)  # the state holds still for a step
    assert info["success"] == 0.0
    assert info["progress"] == pytest.approx(0.5, abs=0.02)

    env.reset(seed=seed)
    set_task_progress(env, 1.0)
    rg, eg = u.evaluate_state()
    assert eg["success"] == 1.0
    assert eg["obj_to_target"] < 1e-9
    _, reward, _, _, info = env.step(ZERO)
    assert info["success"] == 1.0
    assert reward == rg == 10.0

    # The dense reward: higher at the goal than at reset, and its in-place term (the part that
    # measures the task, before the success override) grows along the way.
    assert rg > r0
    assert e0["in_place_reward"] < eh["in_place_reward"] < eg["in_place_reward"]
    assert e0["obj_to_target"] > eh["obj_to_target"] > eg["obj_to_target"]


@pytest.mark.sim
def test_progress_rule_threshold():
    env = env_for("top-right-burner", 0)
    env.reset(seed=0)
    set_task_progress(env, 0.89)
    assert env.unwrapped.evaluate_state()[1]["success"] == 0.0
    set_task_progress(env, 0.91)
    assert env.unwrapped.evaluate_state()[1]["success"] == 1.0


@pytest.mark.sim
def test_distance_rule_threshold():
    env = env_for("microwave", 0)
    env.reset(seed=0)
    # The handle comes within 5 cm of its goal at 86.4% of the joint's way (measured).
    set_task_progress(env, 0.85)
    _, info = env.unwrapped.evaluate_state()
    assert info["success"] == 0.0 and info["obj_to_target"] > 0.05
    set_task_progress(env, 0.88)
    _, info = env.unwrapped.evaluate_state()
    assert info["success"] == 1.0 and info["obj_to_target"] <= 0.05


@pytest.mark.sim
def test_spaces_and_goal_in_observation():
    env = env_for("kettle", 0)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (62,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (9,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    assert obs.shape == (62,) and obs.dtype == np.float64
    np.testing.assert_array_equal(obs[-3:], [-0.23, 0.75, 1.62])
    # The kitchen's object qpos (with its small noise) sits at 18..38: the kettle at 32..34.
    np.testing.assert_allclose(obs[32:35], env.unwrapped.data.qpos[23:26], atol=1e-3)


@pytest.mark.sim
def test_same_seed_same_trajectory():
    actions = np.random.default_rng(7).uniform(-1, 1, (25, 9)).astype(np.float32)

    def rollout(env, seed=None):
        obs, _ = env.reset(seed=seed)
        out, rewards = [obs], []
        for a in actions:
            obs, r, _, _, _ = env.step(a)
            out.append(obs)
            rewards.append(r)
        return np.array(out), np.array(rewards)

    a = make_task_env("slide-cabinet", seed=3, max_episode_steps=EPISODE)
    b = make_task_env("slide-cabinet", seed=3, max_episode_steps=EPISODE)
    oa, ra = rollout(a)  # first reset without a seed uses the construction seed
    ob, rb = rollout(b)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)
    assert np.ptp(ra) > 0  # the reward really varies along the rollout
    # reset(seed=3) on a used env replays the same episode; another seed gives other noise.
    oc, rc = rollout(b, seed=3)
    np.testing.assert_array_equal(oa, oc)
    np.testing.assert_array_equal(ra, rc)
    od, _ = rollout(b, seed=4)
    assert not np.array_equal(oa, od)


@pytest.mark.sim
def test_observations_are_fresh_arrays():
    env = env_for("microwave", 0)
    o0, _ = env.reset(seed=0)
    keep = o0.copy()
    o1, *_ = env.step(ZERO)
    o2, *_ = env.step(ZERO)
    assert o0 is not o1 and o1 is not o2
    assert not np.shares_memory(o0, o1) and not np.shares_memory(o1, o2)
    o1[:] = 123.0
    np.testing.assert_array_equal(o0, keep)
    o3, *_ = env.step(ZERO)
    assert not np.any(o3 == 123.0)


@pytest.mark.sim
def test_truncation_exactly_at_max_episode_steps():
    env = env_for("light-switch", 0, max_episode_steps=7)
    for _ in range(2):  # and again after a reset
        env.reset(seed=0)
        flags = [env.step(ZERO)[2:4] for _ in range(7)]
        assert [t for t, _ in flags] == [False] * 7
        assert [t for _, t in flags] == [False] * 6 + [True]


@pytest.mark.sim
def test_registry_builds_fk_envs():
    from salctl.envs import make_env

    env = make_env("fk", "bottom-left-burner", seed=0)
    assert env.unwrapped.task == "bottom-left-burner"
    assert env.unwrapped.max_episode_steps == EPISODE
    env.close()


@pytest.mark.sim
@pytest.mark.parametrize("task", FK_TASKS)
def test_gymnasium_check_env(task):
    from gymnasium.utils.env_checker import check_env

    env = env_for(task, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # The only warnings left: the unbounded observation space, which the domain declares
        # on purpose (the kitchen's velocities have no bounds).
        warnings.filterwarnings(
            "ignore", message=r".*A Box observation space (minimum|maximum) value is -?infinity"
        )
        check_env(env)
