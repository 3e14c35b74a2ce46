"""Every task is proven solvable the way Meta-World proves itself: a scripted solver, acting
through the public environment only, succeeds from the reset state within one episode."""

from __future__ import annotations

import numpy as np
import pytest

from salctl.envs import DOMAINS, make_env
from salctl.envs.fk import UNREACHABLE
from salctl.envs.scripted import Episode, KitchenSolver, reach_gap, run_episode, scripted_policy
from salctl.errors import SalctlError

SEEDS = (0, 1)
FK_SOLVABLE = [t for t in DOMAINS["fk"].tasks if t not in UNREACHABLE]

_POLICIES: dict = {}
_ENVS: dict = {}


def policy_for(domain: str, task: str):
    """One solver per task, shared by the tests (planning a kitchen solver takes about 1 s)."""
    if (domain, task) not in _POLICIES:
        _POLICIES[domain, task] = scripted_policy(domain, task)
    return _POLICIES[domain, task]


def env_for(domain: str, task: str):
    if (domain, task) not in _ENVS:
        _ENVS[domain, task] = make_env(domain, task, seed=0)
    return _ENVS[domain, task]


def test_unknown_domain_or_task_is_one_line_naming_the_valid_ones():
    with pytest.raises(SalctlError, match="valid domains: mw, fk") as e:
        scripted_policy("dm", "reach-v3")
    assert "\n" not in str(e.value)
    with pytest.raises(SalctlError, match="valid tasks: microwave, right-hinge-cabinet"):
        scripted_policy("fk", "oven")
    with pytest.raises(SalctlError, match="valid tasks: reach-v3"):
        scripted_policy("mw", "microwave")


@pytest.mark.sim
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", DOMAINS["mw"].tasks)
@pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high")  # metaworld's own policies
def test_meta_world_scripted_policy_solves(task, seed):
    env = env_for("mw", task)
    ep = run_episode(env, policy_for("mw", task).get_action, seed)
    assert ep.first_success is not None, f"mw/{task} seed {seed}: no success in {ep.steps} steps"


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.parametrize("task", FK_SOLVABLE)
def test_kitchen_solver_solves_from_reset_and_beats_zero_and_random_actions(task):
    env = env_for("fk", task)
    policy = policy_for("fk", task)
    assert isinstance(policy, KitchenSolver)
    solved: list[Episode] = [run_episode(env, policy.get_action, seed) for seed in SEEDS]
    for seed, ep in zip(SEEDS, solved, strict=True):
        assert ep.steps == 500
        assert ep.first_success is not None, f"fk/{task} seed {seed}: no success"
        assert ep.final_success, f"fk/{task} seed {seed}: success lost by the episode's end"
    # The reward leads to success: the solve earns more than doing nothing or acting at random.
    zero = run_episode(env, lambda _o: np.zeros(9, np.float32), SEEDS[0])
    rng = np.random.default_rng(0)
    rand = run_episode(env, lambda _o: rng.uniform(-1, 1, 9).astype(np.float32), SEEDS[0])
    assert zero.first_success is None and rand.first_success is None
    assert solved[0].episode_return > zero.episode_return
    assert solved[0].episode_return > rand.episode_return


@pytest.mark.sim
def test_kitchen_solver_reads_only_the_observation():
    """Acting never touches the environment's simulator and depends on the observation alone."""
    env = make_env("fk", "slide-cabinet", seed=3)
    policy = policy_for("fk", "slide-cabinet")
    data = env.unwrapped.data
    obs, _ = env.reset(seed=3)
    for _ in range(60):
        before = (data.qpos.copy(), data.qvel.copy(), data.ctrl.copy(), data.time)
        action = policy.get_action(obs.copy())
        after = (data.qpos, data.qvel, data.ctrl, data.time)
        for b, a in zip(before, after, strict=True):
            np.testing.assert_array_equal(b, a)
        np.testing.assert_array_equal(action, policy.get_action(obs.copy()))  # stateless
        assert action.shape == (9,) and action.dtype == np.float32
        assert np.all(np.abs(action) <= 1.0)
        obs, *_ = env.step(action)
    # A fresh solver acts the same on the same observation.
    np.testing.assert_array_equal(KitchenSolver("slide-cabinet").get_action(obs),
                                  policy.get_action(obs))


@pytest.mark.slow
@pytest.mark.sim
def test_unreachable_task_is_refused_with_its_reason():
    with pytest.raises(SalctlError, match="beyond the arm's reach") as e:
        scripted_policy("fk", "left-hinge-cabinet")
    assert "\n" not in str(e.value) and "hinge_site1" in str(e.value)


@pytest.mark.slow
@pytest.mark.sim
def test_left_hinge_door_is_beyond_reach_where_it_counts_and_the_right_one_is_not():
    """Why the left hinge door has no solver: at its success opening and beyond, no posture of
    the arm brings the end effector within 20 cm of the handle (the finger pads reach 5 cm past
    it), while the right door's handle is reachable all along its path."""
    from salctl.envs.fk import TASKS

    assert set(UNREACHABLE) == {"left-hinge-cabinet"}
    threshold = TASKS["left-hinge-cabinet"].success_progress
    assert reach_gap("left-hinge-cabinet", 0.0, seeds=8) > 0.05
    assert reach_gap("left-hinge-cabinet", threshold, seeds=8) > 0.2
    assert reach_gap("left-hinge-cabinet", 1.0, seeds=8) > 0.2
    right = TASKS["right-hinge-cabinet"].success_progress
    assert reach_gap("right-hinge-cabinet", right, seeds=8) < 1e-3
