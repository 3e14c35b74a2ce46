"""Replay buffer: ring wrap-around, per-task sampling, generator state in checkpoints."""

import numpy as np
import pytest

from salctl.buffers import ReplayBuffer


def step_arrays(n_tasks, obs_dim, action_dim, step):
    """Transition ``step`` of every task, values encoding (task, step) so rows can be traced."""
    task = np.arange(n_tasks, dtype=np.float32)[:, None]
    obs = np.broadcast_to(100.0 * task + step, (n_tasks, obs_dim))
    return dict(
        obs=obs,
        action=np.broadcast_to(-(100.0 * task + step), (n_tasks, action_dim)) / 1000.0,
        reward=100.0 * task[:, 0] + step,
        next_obs=obs + 0.5,
        terminated=np.full(n_tasks, float(step % 3 == 0)),
    )


def filled(n_tasks=3, obs_dim=4, action_dim=2, capacity=5, steps=7, seed=0):
    buf = ReplayBuffer(n_tasks, obs_dim, action_dim, capacity, seed)
    for s in range(steps):
        buf.add(**step_arrays(n_tasks, obs_dim, action_dim, s))
    return buf


def test_sizes_grow_then_cap_at_capacity():
    buf = ReplayBuffer(2, 3, 1, 4, seed=0)
    seen = []
    for s in range(6):
        buf.add(**step_arrays(2, 3, 1, s))
        seen.append(buf.sizes().tolist())
    assert seen == [[1, 1], [2, 2], [3, 3], [4, 4], [4, 4], [4, 4]]


def test_wrap_around_overwrites_oldest():
    buf = filled(capacity=5, steps=7)
    # Steps 5 and 6 overwrote slots 0 and 1; slots 2..4 hold steps 2..4.
    assert buf.obs[1, :, 0].tolist() == [105.0, 106.0, 102.0, 103.0, 104.0]
    assert buf.sizes().tolist() == [5, 5, 5]
    batch = buf.sample(np.array([400, 0, 0]))
    steps = set((batch.obs[:, 0]).astype(int).tolist())
    assert steps == {2, 3, 4, 5, 6}


def test_sample_counts_per_task_and_rows_consistent():
    buf = filled(capacity=10, steps=6)
    batch = buf.sample(np.array([3, 0, 5]))
    assert batch.task_idx.tolist() == [0, 0, 0, 2, 2, 2, 2, 2]
    assert batch.obs.shape == (8, 4) and batch.action.shape == (8, 2)
    assert batch.obs.dtype == np.float32 and batch.task_idx.dtype == np.int64
    task_of_row = (batch.obs[:, 0] // 100).astype(int)
    step = batch.obs[:, 0] % 100
    np.testing.assert_array_equal(task_of_row, batch.task_idx)
    # Every field of a row comes from the same stored transition.
    np.testing.assert_array_equal(batch.reward, batch.obs[:, 0])
    np.testing.assert_array_equal(batch.next_obs, batch.obs + 0.5)
    np.testing.assert_allclose(batch.action[:, 0], -batch.obs[:, 0] / 1000.0)
    np.testing.assert_array_equal(batch.terminated, (step % 3 == 0).astype(np.float32))


def test_sample_is_uniform_within_task():
    buf = filled(n_tasks=1, capacity=4, steps=4)
    batch = buf.sample(np.array([8000]))
    freq = np.bincount(batch.obs[:, 0].astype(int), minlength=4) / 8000
    np.testing.assert_allclose(freq, 0.25, atol=0.03)


def test_sampling_an_empty_task_is_refused():
    buf = ReplayBuffer(2, 3, 1, 4, seed=0)
    with pytest.raises(ValueError, match="no stored transitions"):
        buf.sample(np.array([1, 0]))
    empty = buf.sample(np.array([0, 0]))
    assert len(empty) == 0


def test_bad_counts_and_shapes_are_refused():
    buf = filled()
    with pytest.raises(ValueError, match="counts"):
        buf.sample(np.array([1, 2]))
    with pytest.raises(ValueError, match="non-negative"):
        buf.sample(np.array([1, -1, 0]))
    with pytest.raises(ValueError, match="obs has shape"):
        buf.add(np.zeros((3, 5)), np.zeros((3, 2)), np.zeros(3), np.zeros((3, 4)), np.zeros(3))


def test_state_dict_restores_storage_and_generator():
    buf = filled(capacity=5, steps=7, seed=3)
    buf.sample(np.array([2, 2, 2]))  # advance the generator past its seed state
    state = buf.state_dict()
    expected = buf.sample(np.array([4, 1, 6]))

    # Without the generator state the same storage gives another sample.
    other = ReplayBuffer(3, 4, 2, 5, seed=99)
    other.load_state_dict({**state, "rng": np.random.default_rng(99).bit_generator.state})
    assert not np.array_equal(other.sample(np.array([4, 1, 6])).obs, expected.obs)

    other.load_state_dict(state)
    got = other.sample(np.array([4, 1, 6]))
    for f in ("obs", "action", "reward", "next_obs", "terminated", "task_idx"):
        np.testing.assert_array_equal(getattr(got, f), getattr(expected, f))
    # Positions restored: the next add lands in the same slot in both.
    nxt = step_arrays(3, 4, 2, 7)
    buf.add(**nxt)
    other.add(**nxt)
    np.testing.assert_array_equal(other.obs, buf.obs)
    assert other.sizes().tolist() == buf.sizes().tolist()


def test_state_dict_of_a_different_shape_is_refused():
    state = filled().state_dict()
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(3, 4, 2, 6, seed=0).load_state_dict(state)
