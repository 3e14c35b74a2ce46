"""The training loop: environments -> replay buffers -> the multi-task SAC learner.

One epoch = ``steps_per_epoch`` vector steps of every domain (one env step of every task each),
with ``updates_per_step`` gradient steps after each once warm-up is over, then a deterministic
evaluation of every task. The loop reports each finished epoch through the ``on_epoch`` callback
it is given (the results database supplies one); it never imports a sink itself.

Exact resume. At the start of every epoch the training environments are reset with a seed that
depends only on (run seed, epoch), so no simulator state has to be checkpointed: a checkpoint
written at an epoch's end (learner, optimisers, temperatures, buffers, every generator, counters)
is all a resumed run needs to continue bit for bit on CPU. An episode still running at an epoch's
end is cut there; its last transition keeps ``terminated = 0``, like a time-limit truncation.

Order of writes at an epoch's end: first ``on_epoch`` (the database), then the checkpoint. A
crash between the two leaves the database one epoch ahead; the resumed run recomputes that epoch
from the older checkpoint, identically, after the caller removed the orphan rows.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from salctl.buffers import ReplayBuffer
from salctl.envs.vector import TaskVectorEnv
from salctl.errors import SalctlError
from salctl.plan import RunPlan
from salctl.ratio import batch_counts, shares
from salctl.records import EpochRecord, TaskEpoch
from salctl.sac import MultiTaskSAC

log = logging.getLogger(__name__)

PHASES = ("env", "act", "replay_add", "replay_sample", "update", "evaluation", "latents",
          "database", "checkpoint")
"""Where an epoch's wall time goes (`Trainer.epoch_timings`): stepping the training
simulators, acting, replay writes and samples, gradient steps, evaluation, the t-SNE latents,
the ``on_epoch`` callback (the results database) and the checkpoint."""

CHECKPOINT_KEEP = 2
"""Checkpoints kept in a run directory: the newest, and one to fall back on if it is cut short."""


class TrainingDiverged(SalctlError):
    """A learner statistic became NaN or infinite."""


@dataclass(frozen=True)
class Progress:
    """What the progress display shows, sent every few vector steps and at each epoch's end."""

    epoch: int
    epochs: int
    step: int
    steps: int
    env_steps_per_s: float
    updates_per_s: float
    mean_success: float | None
    phase: str


def _seed_of(*parts: int) -> int:
    """A 31-bit seed that depends only on ``parts``."""
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0] & 0x7FFFFFFF)


class Trainer:
    """A run in memory: environments, buffers, learner and counters, built from a checked
    `salctl.plan.RunPlan` (the loop checks nothing itself).

    ``run_dir`` receives checkpoints (``checkpoint-EEEE.pt``) and latent artifacts.
    """

    def __init__(self, plan: RunPlan, run_dir: Path):
        self.plan = plan
        self.cfg = cfg = plan.config
        self.device = plan.torch_device()
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.num_ids = plan.num_ids
        self.specs = list(plan.domains)
        self.task_keys = plan.task_keys
        self.learner = MultiTaskSAC(
            self.specs, self.num_ids, cfg.arch, cfg.net, cfg.sac, self.device, cfg.seed
        )
        self.buffers = {
            s.name: ReplayBuffer(
                s.n_tasks, s.obs_dim, s.action_dim, cfg.train.buffer_capacity,
                seed=_seed_of(cfg.seed, 1, i),
            )
            for i, s in enumerate(self.specs)
        }
        self._rng = np.random.default_rng(_seed_of(cfg.seed, 2))
        """Warm-up (uniform random) actions."""
        self.epoch = 0
        """Epochs finished."""
        self.env_steps = 0
        """Env steps per task so far (every task steps together)."""
        self._envs: dict[str, TaskVectorEnv] = {}
        self._eval_envs: dict[str, TaskVectorEnv] = {}
        self.epoch_timings: list[dict[str, float]] = []
        """Seconds each epoch of this process spent in each of `PHASES` (measurements only:
        not checkpointed)."""

    # ---------------------------------------------------------------- environments

    def _open_envs(self) -> None:
        if self._envs:
            return
        t = self.cfg.train
        for s in self.specs:
            tasks = list(s.tasks)
            self._envs[s.name] = TaskVectorEnv(
                s.name, tasks, self.cfg.seed, t.max_episode_steps, t.vector
            )
            # Same construction seed (Meta-World: the same 50 goals per task, built once per
            # process); every evaluation episode is reset with a seed of its own.
            self._eval_envs[s.name] = TaskVectorEnv(
                s.name, tasks, self.cfg.seed, t.max_episode_steps, t.vector
            )

    def close(self) -> None:
        for env in [*self._envs.values(), *self._eval_envs.values()]:
            env.close()
        self._envs.clear()
        self._eval_envs.clear()

    # ---------------------------------------------------------------- checkpoints

    def state_dict(self) -> dict:
        return {
            "format": 1,
            "config": self.cfg.to_dict(),
            "epoch": self.epoch,
            "env_steps": self.env_steps,
            "learner": self.learner.state_dict(),
            "buffers": {d: b.state_dict() for d, b in self.buffers.items()},
            "rng": self._rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        if state.get("config") != self.cfg.to_dict():
            raise SalctlError("checkpoint was written by a run with another configuration")
        self.learner.load_state_dict(state["learner"])
        for d, b in self.buffers.items():
            b.load_state_dict(state["buffers"][d])
        self._rng.bit_generator.state = state["rng"]
        self.epoch = int(state["epoch"])
        self.env_steps = int(state["env_steps"])

    def save_checkpoint(self) -> Path:
        """Write ``checkpoint-EEEE.pt`` atomically (temp file, fsync, rename); prune old ones."""
        path = self.run_dir / f"checkpoint-{self.epoch:04d}.pt"
        tmp = path.with_suffix(".pt.tmp")
        with open(tmp, "wb") as f:
            torch.save(self.state_dict(), f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        for old in checkpoints(self.run_dir)[:-CHECKPOINT_KEEP]:
            old.unlink(missing_ok=True)
        return path

    def resume(self, on_notice: Callable[[str], None] | None = None) -> Path | None:
        """Load the newest readable checkpoint; fall back to an older one if it is cut short
        (and say so through ``on_notice``, else the log)."""
        notice = on_notice or log.warning
        for path in reversed(checkpoints(self.run_dir)):
            try:
                state = torch.load(path, map_location=self.device, weights_only=False)
            except Exception as e:  # a truncated or corrupt file: any unpickling error
                notice(f"checkpoint {path.name} is unreadable ({type(e).__name__}); falling back to the previous one")
                continue
            self.load_state_dict(state)
            return path
        return None

    # ---------------------------------------------------------------- the loop

    def run(
        self,
        on_epoch: Callable[[EpochRecord], None] | None = None,
        on_artifact: Callable[[int, str, Path, dict], None] | None = None,
        on_progress: Callable[[Progress], None] | None = None,
    ) -> list[EpochRecord]:
        """Train from the current epoch to ``train.epochs``; returns the records of this call."""
        self._open_envs()
        records = []
        try:
            while self.epoch < self.cfg.train.epochs:
                rec = self._train_epoch(on_artifact, on_progress)
                tm = self.epoch_timings[-1]
                t0 = time.perf_counter()
                if on_epoch is not None:
                    on_epoch(rec)
                t1 = time.perf_counter()
                self.save_checkpoint()
                tm["database"] += t1 - t0
                tm["checkpoint"] += time.perf_counter() - t1
                records.append(rec)
        finally:
            self.close()
        return records

    def _train_epoch(self, on_artifact, on_progress) -> EpochRecord:
        cfg, t = self.cfg, self.cfg.train
        epoch = self.epoch + 1
        start = time.perf_counter()
        domains = [s.name for s in self.specs]
        n_tasks = {s.name: s.n_tasks for s in self.specs}
        total_steps = t.epochs * t.steps_per_epoch
        obs = {
            d: env.reset(seed=_seed_of(cfg.seed, 3, epoch, i))
            for i, (d, env) in enumerate(self._envs.items())
        }
        task_idx = {s.name: np.arange(s.n_tasks) for s in self.specs}
        clock = time.perf_counter
        tm = dict.fromkeys(PHASES, 0.0)
        self.epoch_timings.append(tm)
        stat_sums: dict[str, float] = {}
        share_sums = dict.fromkeys(domains, 0.0)
        n_updates = 0
        report_every = max(1, t.steps_per_epoch // 50)
        for step in range(t.steps_per_epoch):
            warm = self.env_steps < t.warmup_steps
            for s in self.specs:
                d = s.name
                t0 = clock()
                if warm:
                    act = self._rng.uniform(-1.0, 1.0, (s.n_tasks, s.action_dim)).astype(np.float32)
                else:
                    act = self.learner.act(d, obs[d], task_idx[d], deterministic=False)
                t1 = clock()
                st = self._envs[d].step(act)
                t2 = clock()
                self.buffers[d].add(obs[d], act, st.reward, st.next_obs, st.terminated)
                obs[d] = st.obs
                t3 = clock()
                tm["act"] += t1 - t0
                tm["env"] += t2 - t1
                tm["replay_add"] += t3 - t2
            self.env_steps += 1
            if self.env_steps >= t.warmup_steps:
                progress = self.env_steps / total_steps
                share = shares(cfg.ratio, domains, progress, t.ratio_ramp)
                for _ in range(t.updates_per_step):
                    counts = batch_counts(
                        cfg.sac.batch_size, cfg.ratio, n_tasks, progress, t.ratio_ramp,
                        self.learner.updates,
                    )
                    t0 = clock()
                    batches = {
                        d: self.buffers[d].sample(c) for d, c in counts.items() if c.sum() > 0
                    }
                    t1 = clock()
                    stats = self.learner.update(batches)
                    t2 = clock()
                    tm["replay_sample"] += t1 - t0
                    tm["update"] += t2 - t1
                    for k, v in stats.items():
                        stat_sums[k] = stat_sums.get(k, 0.0) + v
                    for d in domains:
                        share_sums[d] += share[d]
                    n_updates += 1
                bad = [k for k, v in stats.items() if not math.isfinite(v)]
                if bad:
                    raise TrainingDiverged(
                        f"training diverged at epoch {epoch}, gradient step "
                        f"{self.learner.updates}: {bad[0]} is {stats[bad[0]]}"
                    )
            if on_progress is not None and (step + 1) % report_every == 0:
                el = time.perf_counter() - start
                on_progress(Progress(
                    epoch, t.epochs, step + 1, t.steps_per_epoch,
                    (step + 1) * len(self.task_keys) / el, n_updates / el, None, "train",
                ))
        if on_progress is not None:
            on_progress(Progress(epoch, t.epochs, t.steps_per_epoch, t.steps_per_epoch, 0.0, 0.0, None, "eval"))
        capture = epoch == 1 or epoch == t.epochs
        t0 = clock()
        evals, states = self._evaluate(epoch, capture)
        t1 = clock()
        self.epoch = epoch
        if capture and on_artifact is not None:
            path, meta = self._save_latents(epoch, states)
            on_artifact(epoch, "latents", path, meta)
        tm["evaluation"] += t1 - t0
        tm["latents"] += clock() - t1
        samples = dict(zip(self.learner.task_keys, self.learner.samples.tolist(), strict=True))
        tasks = tuple(
            TaskEpoch(
                task=k, successes=evals[k][0], episodes=t.eval_episodes, mean_return=evals[k][1],
                env_steps=self.env_steps, samples_updated=int(samples[k]),
            )
            for k in self.task_keys
        )
        rec = EpochRecord(
            epoch=epoch,
            env_steps=self.env_steps * len(self.task_keys),
            gradient_steps=self.learner.updates,
            wall_time_s=time.perf_counter() - start,
            shares={d: (share_sums[d] / n_updates if n_updates else 0.0) for d in domains},
            tasks=tasks,
            stats={k: v / n_updates for k, v in stat_sums.items()} if n_updates else {},
        )
        if on_progress is not None:
            mean = float(np.mean([x.success_rate for x in tasks]))
            on_progress(Progress(epoch, t.epochs, t.steps_per_epoch, t.steps_per_epoch, 0.0, 0.0, mean, "done"))
        return rec

    def _evaluate(
        self, epoch: int, capture: bool
    ) -> tuple[dict[str, tuple[int, float]], dict[str, np.ndarray]]:
        """``eval_episodes`` episodes of every task, as the ``train.eval_*`` fields say (by
        default deterministic, each ended at its first success as in Meta-World's protocol,
        Meta-World goals in a fixed cycle; paper appendix D). Returns task -> (successes, mean
        return), and, when ``capture``, each domain's first ``latent_states`` states per task
        ``[n_tasks, k, obs_dim]``."""
        t = self.cfg.train
        out: dict[str, tuple[int, float]] = {}
        states: dict[str, np.ndarray] = {}
        for i, s in enumerate(self.specs):
            env, idx = self._eval_envs[s.name], np.arange(s.n_tasks)
            succ = np.zeros(s.n_tasks, np.int64)
            ret = np.zeros(s.n_tasks)
            kept: list[np.ndarray] = []
            keep = min(t.latent_states, t.max_episode_steps) if capture else 0
            for ep in range(t.eval_episodes):
                options = {"goal_index": ep} if t.eval_goals == "cycle" else None
                obs = env.reset(seed=_seed_of(self.cfg.seed, 4, epoch, i, ep), options=options)
                live = np.ones(s.n_tasks, bool)
                solved = np.zeros(s.n_tasks, bool)
                for k in range(t.max_episode_steps):
                    if ep == 0 and k < keep:
                        kept.append(obs.copy())
                    act = self.learner.act(s.name, obs, idx, deterministic=t.eval_deterministic)
                    st = env.step(act)
                    ret += np.where(live, st.reward, 0.0)
                    solved |= live & (st.success > 0)
                    if t.eval_stop_at_success:
                        live &= ~solved
                    obs = st.obs
                    if not live.any() and (ep > 0 or k + 1 >= keep):
                        break
                succ += solved
            for j, key in enumerate(s.task_keys):
                out[key] = (int(succ[j]), float(ret[j] / t.eval_episodes))
            if kept:
                states[s.name] = np.stack(kept, axis=1)
        return out, states

    def _save_latents(self, epoch: int, states: dict[str, np.ndarray]) -> tuple[Path, dict]:
        """Latents of evaluation states for t-SNE (paper 4.6): one ``.npz`` per capture."""
        arrays: dict[str, np.ndarray] = {}
        tasks, domains, trans, trunk = [], [], [], []
        for s in self.specs:
            st = states[s.name]
            n, k = st.shape[:2]
            idx = np.repeat(np.arange(n), k)
            lat = self.learner.latents(s.name, st.reshape(n * k, -1), idx)
            tasks += [s.task_keys[j] for j in idx]
            domains += [s.name] * (n * k)
            trans.append(lat["translation"])
            trunk.append(lat["trunk"])
        # Every domain's trunk input has one width (the latent, or the padded input).
        arrays["translation"] = np.concatenate(trans)
        arrays["trunk"] = np.concatenate(trunk)
        arrays["task"] = np.array(tasks)
        arrays["domain"] = np.array(domains)
        path = self.run_dir / f"latents-{epoch:04d}.npz"
        tmp = self.run_dir / f".latents-{epoch:04d}.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
        meta = {"points": len(tasks), "arch": self.cfg.arch, "epoch": epoch}
        return path, meta


def checkpoints(run_dir: Path) -> list[Path]:
    """Checkpoints of ``run_dir``, oldest first."""
    return sorted(Path(run_dir).glob("checkpoint-*.pt"))
