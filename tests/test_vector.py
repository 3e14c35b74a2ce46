"""The vector form of a domain's tasks agrees with single envs and keeps final observations."""

import numpy as np
import pytest

from salctl.envs import make_env
from salctl.envs.vector import TaskVectorEnv
from salctl.errors import SalctlError

pytestmark = pytest.mark.sim


def _compare(domain, tasks, mode, steps=7, limit=4):
    vec = TaskVectorEnv(domain, tasks, seed=5, max_episode_steps=limit, mode=mode)
    singles = [make_env(domain, t, seed=5, max_episode_steps=limit) for t in tasks]
    try:
        obs = vec.reset(seed=5)
        ref = np.stack([s.reset(seed=5)[0] for s in singles])
        np.testing.assert_array_equal(obs, ref)
        rng = np.random.default_rng(1)
        dim = vec.single_action_space.shape[0]
        ended = 0
        for _ in range(steps):
            act = rng.uniform(-1, 1, (len(tasks), dim)).astype(np.float32)
            st = vec.step(act)
            outs = [s.step(act[i]) for i, s in enumerate(singles)]
            np.testing.assert_array_equal(st.next_obs, np.stack([o[0] for o in outs]))
            np.testing.assert_array_equal(st.reward, [o[1] for o in outs])
            np.testing.assert_array_equal(st.truncated, [o[3] for o in outs])
            np.testing.assert_array_equal(st.success, [o[4]["success"] for o in outs])
            for i, s in enumerate(singles):
                if outs[i][3]:
                    ended += 1
                    # The step's obs is the new episode's first one, not the lost final one.
                    assert not np.array_equal(st.obs[i], st.next_obs[i])
                    np.testing.assert_array_equal(st.obs[i], s.reset()[0])
        assert ended == len(tasks)
    finally:
        vec.close()


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_mw_vector_matches_single_envs(mode):
    _compare("mw", ["reach-v3", "push-v3"], mode)


@pytest.mark.slow
def test_fk_vector_matches_single_envs():
    _compare("fk", ["microwave", "kettle"], "sync")


def test_bad_mode_and_task_are_refused():
    with pytest.raises(SalctlError, match="unknown vector mode 'threads'"):
        TaskVectorEnv("mw", ["reach-v3"], mode="threads")
    with pytest.raises(SalctlError, match="unknown task 'reach'"):
        TaskVectorEnv("mw", ["reach"])


@pytest.mark.slow
@pytest.mark.sim
def test_parallel_collector_steps_as_the_vector_envs_do():
    """The workers' steps, through shared memory, equal `TaskVectorEnv`'s for the same actions,
    across autoresets, tasks of both domains split over two processes."""
    from salctl.envs.collector import ParallelCollector
    from salctl.envs.registry import DOMAINS

    tasks = {"mw": ["reach-v3", "push-v3", "door-open-v3"], "fk": ["microwave", "kettle"]}
    dims = {d: (DOMAINS[d].obs_dim, DOMAINS[d].action_dim) for d in tasks}
    seeds = {"mw": 11, "fk": 12}
    collector = ParallelCollector(tasks, dims, seed=3, workers=2,
                                  episode_steps={d: 7 for d in tasks})
    vec = {d: TaskVectorEnv(d, tasks[d], 3, 7) for d in tasks}
    try:
        a = collector.reset(seeds)
        for d in tasks:
            np.testing.assert_array_equal(a[d], vec[d].reset(seed=seeds[d]))
        rng = np.random.default_rng(0)
        ended = 0
        for _ in range(16):
            acts = {d: rng.uniform(-1, 1, (len(tasks[d]), dims[d][1])).astype(np.float32)
                    for d in tasks}
            collector.step_async(acts)
            got = collector.step_wait()
            for d in tasks:
                want = vec[d].step(acts[d])
                for f in ("obs", "next_obs", "reward", "terminated", "truncated", "success"):
                    np.testing.assert_array_equal(getattr(got[d], f), getattr(want, f), f)
                ended += int(want.truncated.sum())
        assert ended == 2 * 5  # every task truncated twice: the autoreset path is compared
    finally:
        collector.close()
        for v in vec.values():
            v.close()


def test_tasks_are_dealt_so_that_the_slowest_worker_is_as_fast_as_it_can_be():
    """Every task goes to exactly one worker; with the kitchen's steps five times Meta-World's,
    16 workers for ten tasks of each leave no worker more than one kitchen task's work (a deal
    in turn gives four of them a kitchen and a Meta-World task), and two split it evenly."""
    from salctl.envs.collector import deal_tasks

    cost = {0: 1.0, 1: 5.0}
    for workers, slowest in ((16, 5.0), (2, 30.0), (3, 20.0), (1, 60.0)):
        shares = deal_tasks(["mw", "fk"], [10, 10], workers)
        assert len(shares) == workers
        dealt = [p for s in shares for p in s]
        assert sorted(dealt) == [(d, i) for d in (0, 1) for i in range(10)]
        assert all(s == sorted(s) for s in shares)
        assert max(sum(cost[d] for d, _ in s) for s in shares) == slowest
    assert len(deal_tasks(["mw"], [3], 8)) == 3  # no idle workers
