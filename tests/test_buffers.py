"""Replay buffer: ring wrap-around, per-task sampling, generator state in checkpoints."""

from pathlib import Path

import numpy as np
import pytest

from salctl.buffers import FIELDS, ReplayBuffer
from salctl.checkpoints import CHUNK_DIR, ChunkError, ChunkStore, disk_rows_bound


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


# ---------------------------------------------------------------- chunk files (salctl.checkpoints)


def same_storage(a: ReplayBuffer, b: ReplayBuffer) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def restored(run_dir, state, manifest, capacity=5) -> ReplayBuffer:
    other = ReplayBuffer(3, 4, 2, capacity, seed=1)
    other.load_state_dict(state, ChunkStore(run_dir).restore("d", other, state, manifest))
    return other


def test_chunks_rebuild_the_buffer_at_every_checkpoint_and_disk_stays_bounded(tmp_path):
    cap, step = 5, 0
    buf = ReplayBuffer(3, 4, 2, cap, seed=0)
    store = ChunkStore(tmp_path)
    gaps = [3, 1, 4, 0, 7, 2, 12, 5, 5, 1]  # adds between checkpoints; 7 and 12 lap the ring
    history = []  # (checkpoint, buffer state, manifest) of the kept checkpoints
    for i, gap in enumerate(gaps):
        for _ in range(gap):
            buf.add(**step_arrays(3, 4, 2, step))
            step += 1
        new = store.write({"d": buf})
        # Only the adds since the last checkpoint are written: the last `cap` of them at most.
        assert [r["stop"][0] - r["start"][0] for r in new] == ([min(gap, cap)] if gap else [])
        ck = tmp_path / f"checkpoint-{i:04d}.pt"
        store.remember(ck.name, store.manifest())
        history = [*history[-1:], (ck, buf.state_dict(storage=False), store.manifest())]
        store.collect([h[0] for h in history])
        same_storage(restored(tmp_path, history[-1][1], history[-1][2]), buf)
        # The previous checkpoint still restores: its chunks are kept while it is.
        prev = restored(tmp_path, history[0][1], history[0][2])
        np.testing.assert_array_equal(prev.sizes(), history[0][1]["size"])
        # Files on disk: those the kept checkpoints list, within the bound.
        listed = {r["file"]: r for _, _, m in history for r in m["domains"]["d"]}
        assert {p.name for p in (tmp_path / CHUNK_DIR).iterdir()} == set(listed)
        rows = sum(r["stop"][0] - r["start"][0] for r in listed.values())
        assert rows <= disk_rows_bound(cap, max(gaps[max(0, i - 1): i + 1]))
    # The newest manifest lists no chunk whose every row is overwritten.
    live_from = buf.added() - buf.sizes()
    assert all(r["stop"][0] > live_from[0] for r in store.manifest()["domains"]["d"])


def test_a_checkpoint_write_copies_no_buffer(tmp_path):
    import tracemalloc

    buf = ReplayBuffer(3, 40, 4, 20_000, seed=0)
    rows = step_arrays(3, 40, 4, 1)
    for _ in range(20_000):
        buf.add(**rows)
    store = ChunkStore(tmp_path)
    store.write({"d": buf})
    for _ in range(100):
        buf.add(**rows)
    total = sum(getattr(buf, f).nbytes for f in FIELDS)
    tracemalloc.start()
    store.write({"d": buf})
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < total / 50, (peak, total)


def test_a_damaged_or_mismatched_chunk_is_refused(tmp_path):
    buf = filled(capacity=5, steps=7)
    store = ChunkStore(tmp_path)
    store.write({"d": buf})
    state, manifest = buf.state_dict(storage=False), store.manifest()
    path = tmp_path / CHUNK_DIR / manifest["domains"]["d"][0]["file"]
    data = path.read_bytes()
    cases = [
        (data[:-1], "is cut short"),
        (data[:-1] + bytes([data[-1] ^ 0x80]), "fails its SHA-256 check"),
        (data.replace(b'"seq":1', b'"seq":2'), "does not match its checkpoint: its seq differs"),
        (b"x" * len(data), "is not a salctl replay chunk"),
    ]
    for damaged, message in cases:
        path.write_bytes(damaged)
        with pytest.raises(ChunkError, match=message):
            restored(tmp_path, state, manifest)
    path.unlink()
    with pytest.raises(ChunkError, match="is missing"):
        restored(tmp_path, state, manifest)
    # A manifest that does not cover the buffer state is refused before anything is read.
    later = {**state, "added": state["added"] + 1}
    with pytest.raises(ChunkError, match="ends at add 7 of task 0, its buffer at 8"):
        restored(tmp_path, later, manifest)


_RESIDENT = r"""
import sys
from pathlib import Path

import numpy as np
from salctl.buffers import ReplayBuffer
from salctl.checkpoints import ChunkStore

def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096

path, how = sys.argv[1], sys.argv[2]
# 1 task, 1.6M slots of 62 floats: obs and next_obs are 400 MB each; 100 transitions in it.
buf = ReplayBuffer(1, 62, 9, 1_600_000, seed=0)
for i in range(100):
    buf.add(np.full((1, 62), i, np.float32), np.zeros((1, 9), np.float32), np.zeros(1),
            np.full((1, 62), i, np.float32), np.zeros(1))
if how == "chunks":
    store = ChunkStore(path)
    store.write({"d": buf})
    state, manifest = buf.state_dict(storage=False), store.manifest()
else:
    state = buf.state_dict()
fresh = ReplayBuffer(1, 62, 9, 1_600_000, seed=1)
before = rss()
if how == "chunks":
    storage = ChunkStore(path).restore("d", fresh, state, manifest)
    fresh.load_state_dict(state, storage)
else:
    fresh.load_state_dict(state)
assert fresh.sizes()[0] == 100 and fresh.obs[0, 99, 0] == 99
print((rss() - before) / 2**20)
"""


@pytest.mark.parametrize("how", ["chunks", "inline"])
def test_a_resume_maps_only_the_filled_part_of_the_buffer(tmp_path, how):
    """Restoring a mostly empty 800 MB buffer costs megabytes of resident memory, as a fresh
    buffer does, not its capacity (np.zeros_like would write every page)."""
    import subprocess
    import sys

    if not Path("/proc/self/statm").exists():
        pytest.skip("needs /proc to read resident memory")
    out = subprocess.run([sys.executable, "-c", _RESIDENT, str(tmp_path), how],
                         capture_output=True, text=True, check=True)
    grew_mb = float(out.stdout.strip())
    assert grew_mb < 50, f"a resume took {grew_mb:.0f} MB for 100 transitions"
