"""Meta-World MT10 through make_env: the real simulator (its scripted policies solve every task
in tests/test_scripted.py)."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from salctl.envs import DOMAINS, make_env

MW_TASKS = DOMAINS["mw"].tasks
pytestmark = pytest.mark.sim


@pytest.mark.parametrize("task", MW_TASKS)
# Meta-World declares unbounded object features; the checker's note on that is expected.
@pytest.mark.filterwarnings("ignore:.*A Box observation space m.* value is .*infinity")
def test_passes_gymnasium_checker(task):
    env = make_env("mw", task, seed=1)
    check_env(env, skip_render_check=True)
    # The declared space holds the goal (upstream declares [0, 0] goal bounds).
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert np.any(obs[36:] != 0)


@pytest.mark.slow
def test_same_seed_same_trajectory_and_goal_variation():
    def rollout(seed):
        env = make_env("mw", "push-v3", seed=seed, max_episode_steps=30)
        rng = np.random.default_rng(0)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(30):
            obs, r, _, truncated, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            out.append(np.append(obs, r))
        assert truncated
        return np.concatenate(out)

    a, b, c = rollout(3), rollout(3), rollout(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_episodes_draw_different_goals_and_truncate_at_the_limit():
    env = make_env("mw", "reach-v3", seed=0, max_episode_steps=5)
    goals = set()
    for _ in range(6):
        obs, _ = env.reset()
        goals.add(tuple(np.round(obs[36:], 6)))
        for k in range(5):
            _, _, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
            assert not terminated
            assert truncated == (k == 4)
    assert len(goals) > 1


def test_evaluation_goals_cycle_through_the_tasks_fifty_goals():
    env = make_env("mw", "reach-v3", seed=0, max_episode_steps=5)
    goals = [tuple(np.round(env.reset(seed=9, options={"goal_index": k})[0][36:], 6))
             for k in range(51)]
    assert len(set(goals[:50])) == 50  # every goal once in 50 episodes
    assert goals[50] == goals[0]  # then again in the same order
    again = tuple(np.round(env.reset(seed=1, options={"goal_index": 7})[0][36:], 6))
    assert again == goals[7]  # the index, not the seed, picks the goal


@pytest.mark.slow
def test_the_goal_cache_gives_metaworlds_own_goals_and_survives_a_damaged_file(tmp_path, monkeypatch):
    import pickle

    import metaworld

    from salctl.envs import mw

    mt10 = metaworld.MT10(seed=7)
    fresh = mt10.train_tasks
    built = mw._benchmark(7, tmp_path)
    path = mw.goal_cache_file(7, tmp_path)
    assert built.train_tasks == fresh and path.exists()
    assert list(built.train_classes) == list(mt10.train_classes)

    calls = []

    class Counted:  # metaworld.MT10 that counts its builds and gives the goals built above
        def __init__(self, seed=None):
            calls.append(seed)
            self.train_tasks = fresh

    mw._benchmark.cache_clear()
    monkeypatch.setattr(metaworld, "MT10", Counted)
    assert mw._benchmark(7, tmp_path).train_tasks == fresh and calls == []  # read, not built
    for damage in (path.read_bytes()[:1000], b"", b"not a pickle"):
        path.write_bytes(damage)
        mw._benchmark.cache_clear()
        assert mw._benchmark(7, tmp_path).train_tasks == fresh
        assert path.read_bytes() == pickle.dumps(fresh)  # written whole again
    assert calls == [7, 7, 7]
    assert not list(tmp_path.glob(".*.tmp"))  # no write leaves a partial file behind
    blocked = tmp_path / "a-file"  # a cache folder that cannot be made: built, not kept
    blocked.write_text("")
    mw._benchmark.cache_clear()
    assert mw._benchmark(7, blocked / "cache").train_tasks == fresh and calls == [7, 7, 7, 7]
    assert mw.goal_cache_file(8, tmp_path) != path  # each seed's goals have their own file
    mw._benchmark.cache_clear()
