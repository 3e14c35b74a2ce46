"""The ten Franka Kitchen tasks: success rules, dense rewards, API and determinism."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import types
import warnings

import numpy as np
import pytest

from salctl.envs.fk import TASK_TABLE, TASKS, make_task_env, set_task_progress
from salctl.envs.registry import FK_TASKS
from salctl.errors import SalctlError

SEEDS = (0, 1)
EPISODE = 500  # the domain's episode length
MW_REWARDS = {"door-open", "sweep", "dial-turn", "push", "pick-place"}
ZERO = np.zeros(9, dtype=np.float32)
DOORS = ("microwave", "right-hinge-cabinet", "left-hinge-cabinet")
PASSED = (*DOORS, "slide-cabinet")

_ENVS: dict = {}


def hold(env) -> np.ndarray:
    """The action that keeps the robot where it is (`FrankaKitchenTask.hold_action`): zero
    velocity before version 7, the current pose from it."""
    return env.unwrapped.hold_action()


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
        assert row["rule"] in {"distance", "passed", "progress"}, task
    rules = {rule: {t for t, r in TASK_TABLE.items() if r["rule"] == rule}
             for rule in ("distance", "passed", "progress")}
    # The burners and the light switch cannot use the 5 cm rule (see fk.py); the doors and the
    # slide cabinet succeed from 5 cm before their goal onwards; the kettle is judged on its
    # position and tilt.
    assert rules["progress"] == {
        "light-switch", "top-right-burner", "top-left-burner", "bottom-right-burner",
        "bottom-left-burner",
    }
    assert rules["passed"] == set(DOORS) | {"slide-cabinet"}
    assert rules["distance"] == {"kettle"}
    assert "upright" in TASK_TABLE["kettle"]["success"]
    for task in rules["passed"]:
        # The success text gives the measured progress (checked against the model below).
        assert f"{TASK_TABLE[task]['success_progress']:.1%}" in TASK_TABLE[task]["success"]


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
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
    assert "Adroit" not in out.stderr, out.stderr


def test_unknown_task_is_refused():
    with pytest.raises(SalctlError, match="valid tasks: microwave"):
        make_task_env("oven", seed=0, max_episode_steps=10)


@pytest.fixture(scope="module")
def idle_episode():
    """(qpos, qvel) after every step of a full episode of idle actions (`hold`), per seed.

    Under them the simulation does not depend on the task (the task only sets reward, success
    and the observation's goal; the idle action only the robot's state), so one 500-step episode
    per seed serves all ten tasks; each task's own env replays its first steps to confirm that.
    """
    out = {}
    for seed in SEEDS:
        env = env_for("microwave", seed)
        env.reset(seed=seed)
        states = []
        for i in range(EPISODE):
            _, _, terminated, truncated, _ = env.step(hold(env))
            assert not terminated
            assert truncated == (i == EPISODE - 1)
            states.append((env.unwrapped.data.qpos.copy(), env.unwrapped.data.qvel.copy()))
        out[seed] = states
    return out


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", FK_TASKS)
def test_no_success_over_an_idle_episode(task, seed, idle_episode):
    env = env_for(task, seed)
    _, info = env.reset(seed=seed)
    assert info["success"] == 0.0
    states = idle_episode[seed]
    own_steps = 40  # stepped through this env; the rest of the 500 is judged from the record
    for i in range(own_steps):
        _, _, _, _, info = env.step(hold(env))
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
    _, _, _, _, info = env.step(hold(env))  # the state holds still for a step
    assert info["success"] == 0.0
    assert info["progress"] == pytest.approx(0.5, abs=0.02)

    env.reset(seed=seed)
    set_task_progress(env, 1.0)
    rg, eg = u.evaluate_state()
    assert eg["success"] == 1.0
    assert eg["obj_to_target"] < 1e-9
    _, reward, _, _, info = env.step(hold(env))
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


def _judge_qpos(env, q: float):
    """Put the task's joint at ``q`` (at rest) and judge that state."""
    u = env.unwrapped
    set_task_progress(env, (q - u._q0) / (u._qg - u._q0))
    return u.evaluate_state()


def _range_end(env) -> float:
    """The end of the task joint's range in the direction of its goal."""
    u = env.unwrapped
    lo, hi = u.model.jnt_range[u._jid]
    return float(hi if u._qg > u._q0 else lo)


@pytest.mark.sim
@pytest.mark.parametrize("task", PASSED)
def test_passed_rule_threshold_is_where_the_point_comes_within_5_cm(task):
    env = env_for(task, 0)
    u = env.unwrapped
    env.reset(seed=0)
    p = u.success_progress
    # The measured value that the success text gives.
    assert p == pytest.approx(TASKS[task].success_progress, abs=5e-4)
    # The judged point approaches its goal monotonically up to it, so the threshold is where
    # it first comes within 5 cm.
    dists = []
    for f in np.linspace(0.0, 1.0, 41):
        set_task_progress(env, f)
        dists.append(u.evaluate_state()[1]["obj_to_target"])
    assert np.all(np.diff(dists) < 0)
    set_task_progress(env, p)
    assert u.evaluate_state()[1]["obj_to_target"] <= 0.05
    set_task_progress(env, p - 1e-6)
    _, info = u.evaluate_state()
    assert info["obj_to_target"] > 0.05 and info["success"] == 0.0
    set_task_progress(env, p - 1e-3)  # just below the threshold
    assert u.evaluate_state()[1]["success"] == 0.0
    set_task_progress(env, p + 1e-9)
    assert u.evaluate_state()[1]["success"] == 1.0


@pytest.mark.sim
def test_distance_rule_threshold():
    # Changed with the "passed" rule: the microwave succeeds from 86.3% of the way (where its
    # handle comes within 5 cm of its goal) on, and keeps succeeding past its goal.
    env = env_for("microwave", 0)
    env.reset(seed=0)
    set_task_progress(env, 0.85)
    _, info = env.unwrapped.evaluate_state()
    assert info["success"] == 0.0 and info["obj_to_target"] > 0.05
    set_task_progress(env, 0.88)
    _, info = env.unwrapped.evaluate_state()
    assert info["success"] == 1.0 and info["obj_to_target"] <= 0.05
    set_task_progress(env, 1.3)  # past the goal, more than 5 cm beyond it
    _, info = env.unwrapped.evaluate_state()
    assert info["success"] == 1.0 and info["obj_to_target"] > 0.05


@pytest.mark.sim
def test_slide_cabinet_at_its_end_stop_is_success():
    env = env_for("slide-cabinet", 0)
    u = env.unwrapped
    assert tuple(u.model.jnt_range[u._jid]) == pytest.approx((0.0, 0.44))
    for q in (0.43, 0.44):
        env.reset(seed=0)
        reward, info = _judge_qpos(env, q)
        assert info["obj_to_target"] > 0.05  # a two-sided 5 cm rule would fail it
        assert info["success"] == 1.0 and reward == 10.0, q
        _, reward, _, _, info = env.step(hold(env))  # and it holds for a step
        assert info["success"] == 1.0 and reward == 10.0, q
        assert u.data.qpos[u._qadr] == pytest.approx(q, abs=0.005)
    env.reset(seed=0)
    _, info = _judge_qpos(env, 0.3195)  # just below the threshold (0.32: 5 cm before 0.37)
    assert info["success"] == 0.0


@pytest.mark.sim
@pytest.mark.parametrize("task", DOORS)
def test_door_at_its_range_end_is_success(task):
    env = env_for(task, 0)
    env.reset(seed=0)
    reward, info = _judge_qpos(env, _range_end(env))
    assert info["success"] == 1.0 and reward == 10.0
    assert info["progress"] > 1.0
    _, reward, _, _, info = env.step(hold(env))
    assert info["success"] == 1.0 and reward == 10.0


# Meta-World's object radius for each ported reward's pads (sweep-v3 0.02, push-v3 and
# pick-place-v3 0.015); door-open and dial-turn do not look at the pads.
_OBJ_RADIUS = {"door-open": 0.015, "sweep": 0.02, "dial-turn": 0.015, "push": 0.015,
               "pick-place": 0.015}
_CLOSE = np.zeros(9)
_CLOSE[7:] = -1.0  # both fingers closing at full speed: Meta-World's gripper effort +1


def _ideal_gripper(env):
    """tcp at the reach site, pads around it along the grasp axis at the object radius."""
    u = env.unwrapped
    d = u.data
    tcp = d.site_xpos[u._reach].copy()
    axis = u._gripper(d)[3].copy()
    r = _OBJ_RADIUS[u.definition.reward]
    return tcp, tcp + r * axis, tcp - r * axis, axis


def _dense(env, g, action):
    """The task's reward function (before the success override) for gripper ``g``."""
    u = env.unwrapped
    d = u.data
    point = u._point(d)
    return u._reward_fn(d, g, point, float(np.linalg.norm(point - u.goal_pos)), action)[0]


def _random_gripper(env, rng):
    u = env.unwrapped
    near = u.data.site_xpos[u._reach]
    tcp = near + rng.normal(scale=rng.choice([0.003, 0.03, 0.3]), size=3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    half = rng.uniform(0.0, 0.06)
    jitter = rng.normal(scale=0.005, size=(2, 3))
    action = rng.uniform(-1.2, 1.2, size=9)
    return (tcp, tcp + half * axis + jitter[0], tcp - half * axis + jitter[1], axis), action


@pytest.mark.sim
@pytest.mark.parametrize("task", FK_TASKS)
def test_reward_reaches_its_maximum_only_with_success(task):
    """Below the success point even an ideal gripper earns less than 10, and its reward grows
    along the way; from the success point on the task is solved and pays 10."""
    env = env_for(task, 0)
    u = env.unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(11)
    p = u.success_progress
    below = [*np.linspace(0.0, p, 24, endpoint=False), p - 1e-4]
    ideal = []
    for i, f in enumerate(below):
        set_task_progress(env, f)
        _, info = u.evaluate_state()
        assert info["success"] == 0.0, f
        r = _dense(env, _ideal_gripper(env), _CLOSE)
        assert r < 10.0, (f, r)
        ideal.append(r)
        if i % 4 == 0 or i == len(below) - 1:
            for _ in range(30):
                g, action = _random_gripper(env, rng)
                assert _dense(env, g, action) < 10.0, f
    # The ideal gripper's reward leads to success: it never falls as the task progresses.
    assert np.all(np.diff(ideal) >= -1e-12), np.round(ideal, 4)
    assert ideal[-1] > ideal[0]
    if u._free:
        after = np.linspace(p + 1e-9, 1.0, 6)  # the kettle, along its path to the goal
    else:
        end = (_range_end(env) - u._q0) / (u._qg - u._q0)
        after = np.linspace(p + 1e-9, end, 6)
    for f in after:
        set_task_progress(env, f)
        reward, info = u.evaluate_state(_CLOSE)
        assert info["success"] == 1.0 and reward == 10.0, f


@pytest.mark.sim
def test_door_open_term_saturates_at_the_success_point():
    # The case that was wrong: hand at the microwave handle, fingers closing, door 85% open
    # (past 76% where Meta-World's unscaled "opened" term saturates, before success at 86.3%).
    env = env_for("microwave", 0)
    u = env.unwrapped
    env.reset(seed=0)
    set_task_progress(env, 0.85)
    d = u.data
    point = u._point(d)
    reward, grab, opened = u._reward_fn(d, _ideal_gripper(env), point,
                                        float(np.linalg.norm(point - u.goal_pos)), _CLOSE)
    assert u.evaluate_state()[1]["success"] == 0.0
    assert grab == 1.0 and opened < 1.0 and reward < 10.0
    set_task_progress(env, u.success_progress)
    assert _dense(env, _ideal_gripper(env), _CLOSE) == pytest.approx(10.0, abs=1e-12)


def _tilt_kettle(env, degrees: float, axis=(1.0, 0.0, 0.0)) -> None:
    """Turn the kettle by ``degrees`` about the world ``axis`` (its position kept), at rest."""
    import mujoco

    u = env.unwrapped
    a = u._qadr
    turn = np.zeros(4)
    mujoco.mju_axisAngle2Quat(turn, np.asarray(axis, dtype=np.float64), math.radians(degrees))
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, turn, u.data.qpos[a + 3:a + 7].copy())
    u.data.qpos[a + 3:a + 7] = quat
    u.data.qvel[u._vadr:u._vadr + 6] = 0.0
    mujoco.mj_forward(u.model, u.data)


@pytest.mark.sim
def test_kettle_must_be_upright():
    env = env_for("kettle", 0)
    u = env.unwrapped
    env.reset(seed=0)
    set_task_progress(env, 1.0)
    reward, upright = u.evaluate_state()
    assert upright["success"] == 1.0 and reward == 10.0

    # At its goal position but tilted 45 degrees about a horizontal axis: not solved.
    _tilt_kettle(env, 45.0)
    reward, info = u.evaluate_state()
    assert info["obj_to_target"] < 1e-9
    assert info["success"] == 0.0 and reward < 10.0
    assert info["tilt_deg"] == pytest.approx(45.0, abs=1.0)
    # One idle step rights it only partly (measured: 45 -> about 35 degrees) and
    # leaves it within 5 cm of its goal, so only the tilt keeps it from success.
    _, reward, _, _, info = env.step(hold(env))
    assert info["obj_to_target"] <= 0.05
    assert info["success"] == 0.0 and reward < 10.0
    assert 25.0 < info["tilt_deg"] < 40.0

    # A small tilt still counts as upright.
    env.reset(seed=0)
    set_task_progress(env, 1.0)
    _tilt_kettle(env, 15.0)
    _, info = u.evaluate_state()
    assert info["tilt_deg"] < 20.0 and info["success"] == 1.0
    assert upright["tilt_deg"] < 1.0  # upright as it stands at reset (0.9 degrees)


@pytest.mark.sim
def test_goals_lie_in_joint_ranges_and_match_gymnasium_robotics():
    envs = {t: env_for(t, 0).unwrapped for t in FK_TASKS}  # imports gymnasium_robotics
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
        OBS_ELEMENT_GOALS,
        OBS_ELEMENT_INDICES,
    )

    def kitchen_goal(qpos: int):
        """gymnasium-robotics' goal for the joint at ``qpos``, or None."""
        for element, idx in OBS_ELEMENT_INDICES.items():
            hit = np.flatnonzero(idx == qpos)
            if hit.size:
                return element, float(OBS_ELEMENT_GOALS[element][hit[0]])
        return None, None

    for task, t in TASKS.items():
        u = envs[task]
        if u._free:  # the kettle: its position is the first 3 of its 7 goal entries
            assert [int(i) for i in OBS_ELEMENT_INDICES["kettle"][:3]] == [t.qpos + i
                                                                           for i in range(3)]
            np.testing.assert_array_equal(t.goal, OBS_ELEMENT_GOALS["kettle"][:3])
            continue
        lo, hi = u.model.jnt_range[u._jid]
        assert u.model.jnt_limited[u._jid] and lo <= t.goal <= hi, task
        assert u._qadr == t.qpos, task
        element, goal = kitchen_goal(t.qpos)
        if task == "left-hinge-cabinet":
            # gymnasium-robotics keeps this door shut; ours opens it to the mirror image of
            # the right door's goal.
            assert element == "hinge cabinet" and goal == 0.0
            assert t.goal == -kitchen_goal(TASKS["right-hinge-cabinet"].qpos)[1]
        elif task in ("top-right-burner", "bottom-right-burner"):
            # No gymnasium-robotics goal: the goal of the left-hand burner of the same row.
            assert element is None
            row = "top-left-burner" if task.startswith("top") else "bottom-left-burner"
            assert t.goal == kitchen_goal(TASKS[row].qpos)[1]
        else:
            assert goal == t.goal, (task, element)
    assert kitchen_goal(11)[0] == "bottom burner" and kitchen_goal(15)[0] == "top burner"
    assert TASKS["bottom-left-burner"].qpos == 11 and TASKS["top-left-burner"].qpos == 15


# ---- the ported caging and grasp terms against metaworld's own functions --------------
# In a frame where the grasp axis u is world y, "along u" is Meta-World's y and "across u" its
# x-z plane, so every term must agree with metaworld's on the same inputs.
_U = np.array([0.0, 1.0, 0.0])


def _caging_cases(n: int, seed: int):
    """Random reset and current states, from far away to a closed grasp around the object."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        obj_init = rng.uniform(-0.2, 0.2, 3) + np.array([0.0, 0.6, 0.1])
        # Meta-World's hand starts well away from the object (its x-z margins are positive).
        init_tcp = obj_init + rng.choice([-1.0, 1.0], 3) * rng.uniform(0.05, 0.3, 3)
        init_lpad = init_tcp + np.array([0.0, rng.uniform(0.02, 0.05), 0.0])
        init_rpad = init_tcp - np.array([0.0, rng.uniform(0.02, 0.05), 0.0])
        obj = obj_init + rng.normal(scale=rng.choice([0.0, 0.01, 0.1]), size=3)
        tcp = obj + rng.normal(scale=rng.choice([0.001, 0.01, 0.1]), size=3)
        half = rng.uniform(0.0, 0.08)
        lpad = tcp + np.array([0.0, half, 0.0]) + rng.normal(scale=0.003, size=3)
        rpad = tcp - np.array([0.0, half, 0.0]) + rng.normal(scale=0.003, size=3)
        effort = rng.uniform(-1.5, 1.5)
        yield dict(obj_init=obj_init, init_tcp=init_tcp, init_lpad=init_lpad,
                   init_rpad=init_rpad, obj=obj, tcp=tcp, lpad=lpad, rpad=rpad, effort=effort)


def _pair(c):
    """metaworld's ``self`` (the attributes its functions read) and our env with the same
    reset constants, for case ``c``; plus the two actions (Meta-World's 4-d, our 9-d)."""
    pads = {"leftpad": c["lpad"], "rightpad": c["rpad"]}
    mw = types.SimpleNamespace(
        tcp_center=c["tcp"], get_body_com=pads.__getitem__, obj_init_pos=c["obj_init"],
        init_tcp=c["init_tcp"], init_left_pad=c["init_lpad"], init_right_pad=c["init_rpad"])
    ours = copy.copy(env_for("slide-cabinet", 0).unwrapped)
    ours._init_reach = c["obj_init"]
    ours._init_tcp = c["init_tcp"]
    ours._init_lpad = c["init_lpad"]
    ours._init_rpad = c["init_rpad"]
    ours._xz_margin0 = float(np.linalg.norm((c["obj_init"] - c["init_tcp"])[[0, 2]]))
    a4 = np.array([0.0, 0.0, 0.0, c["effort"]])
    a9 = np.zeros(9)
    a9[7:] = -c["effort"]  # our close effort is minus the fingers' mean velocity
    return mw, ours, a4, a9


def _check_spread(values) -> None:
    """The random cases cover the terms' whole range, the grasped branch included."""
    values = np.asarray(values)
    assert values.min() < 0.05 and values.max() > 0.9 and np.mean(values > 0.5) > 0.05


@pytest.mark.parametrize("high_density", [False, True])
def test_caging_base_matches_metaworld(high_density):
    """Reward version 1 is Meta-World's push caging term exactly."""
    from metaworld.sawyer_xyz_env import SawyerXYZEnv

    rng = np.random.default_rng(5)
    got = []
    for c in _caging_cases(1500, 1 + high_density):
        mw, ours, a4, a9 = _pair(c)
        ours.reward_version = "1"
        radius, pad_thresh, xz_thresh = (rng.uniform(0.01, 0.03), rng.uniform(0.03, 0.07),
                                         rng.uniform(0.003, 0.01))
        want = SawyerXYZEnv._gripper_caging_reward(
            mw, a4, c["obj"], obj_radius=radius, pad_success_thresh=pad_thresh,
            object_reach_radius=0.01, xz_thresh=xz_thresh, high_density=high_density)
        have = ours._caging_base(None, _U, c["lpad"], c["rpad"], c["tcp"], c["obj"], a9,
                                 obj_radius=radius, pad_success_thresh=pad_thresh,
                                 xz_thresh=xz_thresh, high_density=high_density)
        assert have == pytest.approx(want, abs=1e-12, rel=0), c
        got.append(have)
    _check_spread(got)


@pytest.mark.parametrize("high_density", [False, True])
def test_caging_base_version_2_takes_the_pad_margins_from_the_reset_pads(high_density):
    """Version 2 is Meta-World's term wherever the pads are where they were at reset (there
    Meta-World's margin, from the current pads, is the same number), and differs elsewhere."""
    from metaworld.sawyer_xyz_env import SawyerXYZEnv

    differ = 0
    for c in _caging_cases(600, 7 + high_density):
        kw = dict(obj_radius=0.015, pad_success_thresh=0.05, xz_thresh=0.005,
                  high_density=high_density)
        at_reset = dict(c, init_lpad=c["lpad"], init_rpad=c["rpad"])
        mw, ours, a4, a9 = _pair(at_reset)
        ours.reward_version = "2"
        want = SawyerXYZEnv._gripper_caging_reward(mw, a4, c["obj"], object_reach_radius=0.01,
                                                   **kw)
        have = ours._caging_base(None, _U, c["lpad"], c["rpad"], c["tcp"], c["obj"], a9, **kw)
        assert have == pytest.approx(want, abs=1e-12, rel=0), c
        mw, ours, a4, a9 = _pair(c)
        ours.reward_version = "2"
        v2 = ours._caging_base(None, _U, c["lpad"], c["rpad"], c["tcp"], c["obj"], a9, **kw)
        ours.reward_version = "1"
        v1 = ours._caging_base(None, _U, c["lpad"], c["rpad"], c["tcp"], c["obj"], a9, **kw)
        differ += abs(v2 - v1) > 1e-6
    assert differ >= 10  # where the pads start within 5 cm along y, the two agree


def test_sweep_and_pick_place_grasp_terms_match_metaworld():
    from metaworld.envs.sawyer_pick_place_v3 import SawyerPickPlaceEnvV3
    from metaworld.envs.sawyer_sweep_v3 import SawyerSweepEnvV3

    sweep, pick = [], []
    for c in _caging_cases(1500, 3):
        mw, ours, a4, a9 = _pair(c)
        want = SawyerSweepEnvV3._gripper_caging_reward(mw, a4, c["obj"], obj_radius=0.02)
        have = ours._sweep_grasp(_U, c["lpad"], c["rpad"], c["tcp"], c["obj"])
        assert have == pytest.approx(want, abs=1e-12, rel=0), c
        sweep.append(have)
        want = SawyerPickPlaceEnvV3._gripper_caging_reward(mw, a4, c["obj"])
        have = ours._pick_place_grasp(_U, c["lpad"], c["rpad"], c["tcp"], c["obj"], a9)
        assert have == pytest.approx(want, abs=1e-12, rel=0), c
        pick.append(have)
    _check_spread(sweep)
    _check_spread(pick)


def test_dial_turn_terms_match_metaworld():
    """dial-turn-v3's reach, in-place and reward, with our knob site as its push position.

    By design ours measures the in-place margin from the pointer tip's initial distance to its
    goal and Meta-World from its push position's; the test gives both the same number.
    """
    from metaworld.envs.sawyer_dial_turn_v3 import SawyerDialTurnEnvV3

    push_offset = np.array([0.05, 0.02, 0.09])  # dial-turn-v3's push point beside its dial
    rng = np.random.default_rng(9)
    reaches, rewards = [], []
    for c in _caging_cases(1500, 4):
        mw, ours, a4, a9 = _pair(c)
        target = c["obj_init"] + rng.normal(scale=0.05, size=3)
        radius = rng.uniform(0.003, 0.07)
        push_init = c["obj_init"] + push_offset
        pointer = c["obj"]
        mw._get_pos_objects = lambda p=pointer: p.copy()
        mw._target_pos = target
        mw.TARGET_RADIUS = radius
        mw.dial_push_position = push_init
        mw.reward_function_version = "v2"
        # The push position is the object plus the offset, as Meta-World computes it, and its
        # tcp sits near it (the cases put the tcp near the object).
        knob = pointer + push_offset
        mw.tcp_center = ours_tcp = knob + (c["tcp"] - c["obj"])
        reward, _, _, _, reach, in_place = SawyerDialTurnEnvV3.compute_reward(mw, a4, None)
        ours._init_reach = push_init
        ours._init_to_goal = float(np.linalg.norm(push_init - target))
        ours._radius = radius
        to_goal = float(np.linalg.norm(pointer - target))
        have = ours._dial_turn_terms(ours_tcp, knob, to_goal, a9)
        np.testing.assert_allclose(have, (reward, reach, in_place), rtol=0, atol=1e-12)
        reaches.append(have[1])
        rewards.append(have[0])
    _check_spread(reaches)
    assert max(rewards) > 5.0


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


@pytest.mark.parametrize("task", ["slide-cabinet", "light-switch"])
def test_version_3_caging_does_not_turn_with_the_hand(task):
    """Versions 1 and 2 measure the caging terms along the fingers' current axis, so turning the
    hand alone changes the reward; version 3 measures along the axis at reset."""
    import math

    rewards = {}
    for version in ("2", "3"):
        env = make_task_env(task, seed=0, max_episode_steps=EPISODE, reward_version=version)
        fk = env.unwrapped
        env.reset(seed=0)
        base = fk._gripper  # the class's method, bound: the hand as it is

        def turned(d, angle, base=base):
            tcp, lpad, rpad, u = base(d)
            w = np.cross(u, [0.0, 0.0, 1.0])
            w /= np.linalg.norm(w)
            return tcp, lpad, rpad, math.cos(angle) * u + math.sin(angle) * w

        got = []
        for angle in (0.0, 0.6, 1.2):
            fk._gripper = lambda d, a=angle: turned(d, a)
            got.append(fk.evaluate_state(np.zeros(9))[1]["grasp_reward"])
        rewards[version] = got
        env.close()
    assert max(rewards["2"]) - min(rewards["2"]) > 1e-3
    assert rewards["3"] == pytest.approx([rewards["3"][0]] * 3, abs=1e-12)


@pytest.mark.parametrize("task", ["slide-cabinet", "light-switch"])
def test_version_4_grasp_term_pays_the_hands_distance_to_its_object(task):
    """Version 4 averages version 3's grasp term with reach-v3's term, tolerance(|tcp - object|,
    (0, 0.05), margin = that distance at the model's reset state): about 0.1 at reset (0.1 at the
    margin's edge, 5 cm beyond it), 1 within 5 cm, rising between."""
    from salctl.envs.fk import _tol

    envs = {v: make_task_env(task, seed=0, max_episode_steps=EPISODE, reward_version=v)
            for v in ("3", "4")}
    got = {v: [] for v in envs}
    reach = []
    for v, env in envs.items():
        fk = env.unwrapped
        env.reset(seed=0)
        base = fk._gripper
        obj = fk.data.site_xpos[fk._reach].copy()
        tcp0 = base(fk.data)[0].copy()
        margin = fk._reach_margin0
        assert margin == pytest.approx(float(np.linalg.norm(obj - tcp0)), abs=0.01)
        for f in (0.0, 0.3, 0.6, 0.95):
            shift = f * (obj - tcp0)
            fk._gripper = lambda d, s=shift, b=base: tuple(x + s for x in b(d)[:3]) + (b(d)[3],)
            reward, info = fk.evaluate_state(np.zeros(9))
            assert reward < 10.0 and not info["success"]
            got[v].append(info["grasp_reward"])
            if v == "4":
                reach.append(_tol(np.linalg.norm(obj - (tcp0 + shift)), 0.0, 0.05, margin))
        env.close()
    assert 0.1 < reach[0] < 0.12 and reach[-1] == pytest.approx(1.0)
    assert reach == sorted(reach) and len(set(reach)) == len(reach)
    assert got["4"] == pytest.approx([(g + r) / 2 for g, r in zip(got["3"], reach, strict=True)],
                                      abs=1e-12)
