"""Per-domain replay buffers with per-task storage (MTMHSAC-style, paper appendix B.1).

One `ReplayBuffer` holds one domain's tasks: ``[n_tasks, capacity_per_task, dim]`` float32 arrays,
preallocated, each task a ring of its own. A vector env step adds one transition of every task; a
sample asks for a number of transitions of each task, drawn uniformly within that task, so the
caller fixes every task's share of a gradient step. ``terminated`` is the true-termination flag
only: a time-limit truncation is not stored as an end, so targets bootstrap through it (the time
limit is not part of the observed state, and in both domains every episode ends by truncation
alone; docs/domains.md).

The buffer owns a seeded numpy ``Generator`` whose state is part of `ReplayBuffer.state_dict`,
so a restored buffer draws the same next sample. It also counts the transitions ever added to each
task (`ReplayBuffer.added`): add ``k`` of a task lives in slot ``k % capacity`` until add
``k + capacity`` overwrites it, which is what lets a checkpoint write only the transitions added
since the previous one (`salctl.checkpoints`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FIELDS", "Batch", "ReplayBuffer"]

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


def lazy_zeros(like: np.ndarray) -> np.ndarray:
    """Zeros of ``like``'s shape and dtype whose pages the OS maps only when written:
    ``np.zeros`` gets them from calloc, while ``np.zeros_like`` fills every page, so a restored
    replay buffer would take its whole capacity in memory at once."""
    return np.zeros(like.shape, like.dtype)
"""The stored arrays of a `ReplayBuffer`, each ``[n_tasks, capacity_per_task, ...]`` float32."""


@dataclass
class Batch:
    """Transitions of one domain; ``n`` rows, grouped by task."""

    obs: np.ndarray
    """``[n, obs_dim]`` float32."""
    action: np.ndarray
    """``[n, action_dim]`` float32, in [-1, 1]."""
    reward: np.ndarray
    """``[n]`` float32."""
    next_obs: np.ndarray
    """``[n, obs_dim]`` float32."""
    terminated: np.ndarray
    """``[n]`` float32, 1.0 only for a true termination (not a truncation)."""
    task_idx: np.ndarray
    """``[n]`` int64, the task's index within its domain."""

    def __len__(self) -> int:
        return int(self.task_idx.shape[0])


class ReplayBuffer:
    """Ring buffers of ``capacity_per_task`` transitions for each of ``n_tasks`` tasks."""

    def __init__(
        self, n_tasks: int, obs_dim: int, action_dim: int, capacity_per_task: int, seed: int
    ):
        if n_tasks < 1 or capacity_per_task < 1:
            raise ValueError("a replay buffer needs n_tasks >= 1 and capacity_per_task >= 1")
        self.n_tasks = n_tasks
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.capacity = capacity_per_task
        # np.zeros maps pages lazily: a 1e6-per-task buffer costs memory only as it fills.
        shape = (n_tasks, capacity_per_task)
        self.obs = np.zeros((*shape, obs_dim), np.float32)
        self.action = np.zeros((*shape, action_dim), np.float32)
        self.reward = np.zeros(shape, np.float32)
        self.next_obs = np.zeros((*shape, obs_dim), np.float32)
        self.terminated = np.zeros(shape, np.float32)
        self._pos = np.zeros(n_tasks, np.int64)
        self._size = np.zeros(n_tasks, np.int64)
        self._added = np.zeros(n_tasks, np.int64)
        self._tasks = np.arange(n_tasks)
        self._rng = np.random.default_rng(seed)

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        """Store one transition of every task (arrays with leading dimension ``n_tasks``).

        ``next_obs`` is the observation the step led to (the final one before an autoreset), and
        ``terminated`` the true-termination flag.
        """
        t, p = self._tasks, self._pos
        self.obs[t, p] = self._check(obs, (self.n_tasks, self.obs_dim), "obs")
        self.action[t, p] = self._check(action, (self.n_tasks, self.action_dim), "action")
        self.reward[t, p] = self._check(reward, (self.n_tasks,), "reward")
        self.next_obs[t, p] = self._check(next_obs, (self.n_tasks, self.obs_dim), "next_obs")
        self.terminated[t, p] = self._check(terminated, (self.n_tasks,), "terminated")
        self._pos = (p + 1) % self.capacity
        self._size = np.minimum(self._size + 1, self.capacity)
        self._added += 1

    @staticmethod
    def _check(x, shape: tuple[int, ...], name: str) -> np.ndarray:
        a = np.asarray(x, dtype=np.float32)
        if a.shape != shape:
            raise ValueError(f"replay buffer add: {name} has shape {a.shape}, expected {shape}")
        return a

    def sizes(self) -> np.ndarray:
        """Stored transitions of each task, ``[n_tasks]`` int64."""
        return self._size.copy()

    def added(self) -> np.ndarray:
        """Transitions ever added to each task, ``[n_tasks]`` int64: the next add of task ``i``
        is add number ``added()[i]`` and goes to slot ``added()[i] % capacity``."""
        return self._added.copy()

    def sample(self, counts: np.ndarray) -> Batch:
        """``counts[i]`` transitions of task ``i``, uniform (with replacement) within task ``i``."""
        counts = np.asarray(counts)
        if counts.shape != (self.n_tasks,) or not np.issubdtype(counts.dtype, np.integer):
            raise ValueError(
                f"sample counts must be {self.n_tasks} integers, got shape {counts.shape} "
                f"dtype {counts.dtype}"
            )
        if (counts < 0).any():
            raise ValueError(f"sample counts must be non-negative, got {counts.tolist()}")
        empty = np.flatnonzero((counts > 0) & (self._size == 0))
        if empty.size:
            raise ValueError(
                f"cannot sample tasks {empty.tolist()}: they have no stored transitions"
            )
        task = np.repeat(self._tasks, counts)
        idx = self._rng.integers(0, np.maximum(self._size, 1)[task])
        return Batch(
            obs=self.obs[task, idx],
            action=self.action[task, idx],
            reward=self.reward[task, idx],
            next_obs=self.next_obs[task, idx],
            terminated=self.terminated[task, idx],
            task_idx=task.astype(np.int64),
        )

    def state_dict(self, storage: bool = True) -> dict:
        """Ring positions, sizes, add counters and generator state, and with ``storage`` copies
        of the filled part of the storage. Without it the state is a few numbers per task; the
        storage is then saved elsewhere (`salctl.checkpoints` writes it as chunk files)."""
        n = int(self._size.max())
        d = {f: getattr(self, f)[:, :n].copy() for f in FIELDS} if storage else {}
        d.update(
            n_tasks=self.n_tasks,
            obs_dim=self.obs_dim,
            action_dim=self.action_dim,
            capacity=self.capacity,
            pos=self._pos.copy(),
            size=self._size.copy(),
            added=self._added.copy(),
            rng=self._rng.bit_generator.state,
        )
        return d

    def load_state_dict(self, d: dict, storage: dict[str, np.ndarray] | None = None) -> None:
        """Restore a `state_dict` taken from a buffer of the same shape. ``storage`` (field ->
        full ``[n_tasks, capacity, ...]`` array, as `salctl.checkpoints` rebuilds it) is adopted
        as it is, without a copy, in place of the copies in ``d``."""
        want = (self.n_tasks, self.obs_dim, self.action_dim, self.capacity)
        got = (d["n_tasks"], d["obs_dim"], d["action_dim"], d["capacity"])
        if tuple(int(v) for v in got) != want:
            raise ValueError(
                "replay buffer state is for (n_tasks, obs_dim, action_dim, capacity) = "
                f"{got}, this buffer is {want}"
            )
        if storage is not None:
            for f in FIELDS:
                arr = storage[f]
                ref = getattr(self, f)
                if arr.shape != ref.shape or arr.dtype != ref.dtype:
                    raise ValueError(
                        f"replay buffer storage {f} is {arr.dtype}{list(arr.shape)}, this buffer "
                        f"holds {ref.dtype}{list(ref.shape)}"
                    )
            for f in FIELDS:
                setattr(self, f, storage[f])
        else:
            n = int(np.max(d["size"]))
            for f in FIELDS:
                # Fresh zeros rather than clearing the tail: untouched pages stay unallocated.
                arr = lazy_zeros(getattr(self, f))
                arr[:, :n] = d[f]
                setattr(self, f, arr)
        self._pos = np.asarray(d["pos"], np.int64).copy()
        self._size = np.asarray(d["size"], np.int64).copy()
        if "added" in d:
            self._added = np.asarray(d["added"], np.int64).copy()
        else:
            # A state written before add counters existed: any count consistent with the ring
            # (count % capacity == pos, the last ``size`` adds stored) serves.
            full = self._size >= self.capacity
            self._added = np.where(full, self.capacity + self._pos, self._size)
        self._rng.bit_generator.state = d["rng"]
