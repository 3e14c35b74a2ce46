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
from salctl.checkpoints import ChunkError, ChunkStore, fsync_dir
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
        self._collector = None
        """The ``parallel`` collector's worker processes (`salctl.envs.collector`)."""
        self.epoch_timings: list[dict[str, float]] = []
        """Seconds each epoch of this process spent in each of `PHASES` (measurements only:
        not checkpointed)."""

    # ---------------------------------------------------------------- environments

    def _open_envs(self) -> None:
        if self._envs or self._collector is not None:
            return
        t = self.cfg.train
        if t.collector == "parallel":
            from salctl.envs.collector import ParallelCollector

            cores = os.cpu_count() or 1
            self._collector = ParallelCollector(
                {s.name: s.tasks for s in self.specs},
                {s.name: (s.obs_dim, s.action_dim) for s in self.specs},
                self.cfg.seed, t.max_episode_steps, t.workers or cores,
            )
            # The workers take the cores: a learner with as many threads again would only
            # make both wait (on 2 cores, 2 threads beside 2 workers quadruple a CPU update).
            threads = max(1, cores - self._collector.workers)
            self._threads_before = torch.get_num_threads()
            torch.set_num_threads(min(self._threads_before, threads))
        for s in self.specs:
            tasks = list(s.tasks)
            if self._collector is None:
                self._envs[s.name] = TaskVectorEnv(
                    s.name, tasks, self.cfg.seed, t.max_episode_steps, t.vector
                )
            # Same construction seed (Meta-World: the same 50 goals per task, built once per
            # process); every evaluation episode is reset with a seed of its own.
            self._eval_envs[s.name] = TaskVectorEnv(
                s.name, tasks, self.cfg.seed, t.max_episode_steps, t.vector
            )

    def close(self) -> None:
        if self._collector is not None:
            self._collector.close()
            self._collector = None
            torch.set_num_threads(self._threads_before)
        for env in [*self._envs.values(), *self._eval_envs.values()]:
            env.close()
        self._envs.clear()
        self._eval_envs.clear()

    # ---------------------------------------------------------------- checkpoints

    def _replay_store(self) -> ChunkStore:
        """The run directory's replay chunk files (`salctl.checkpoints`), opened on first use."""
        if "_replay" not in vars(self):
            self._replay = ChunkStore(self.run_dir)
        return self._replay

    def state_dict(self) -> dict:
        """The small state a checkpoint holds: learner, generators, counters, each buffer's
        positions and add counters, and the manifest of the replay chunk files its storage is
        in (`salctl.checkpoints`). The manifest describes the chunks written so far, so the
        state is complete once `save_checkpoint` has written the new transitions."""
        return {
            "format": 2,
            "config": self.cfg.to_dict(),
            "epoch": self.epoch,
            "env_steps": self.env_steps,
            "learner": self.learner.state_dict(),
            "buffers": {d: b.state_dict(storage=False) for d, b in self.buffers.items()},
            "replay": self._replay_store().manifest(),
            "rng": self._rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a `state_dict`, the buffers rebuilt from the chunk files it lists (a format 1
        state carries its buffers' storage itself). Raises `salctl.checkpoints.ChunkError`, with
        nothing changed, when a chunk is missing, cut short or altered."""
        if state.get("config") != self.cfg.to_dict():
            raise SalctlError("checkpoint was written by a run with another configuration")
        store = self._replay_store()
        chunked = int(state.get("format", 1)) >= 2
        storage = {
            d: store.restore(d, b, state["buffers"][d], state["replay"]) if chunked else None
            for d, b in self.buffers.items()
        }
        self.learner.load_state_dict(state["learner"])
        for d, b in self.buffers.items():
            b.load_state_dict(state["buffers"][d], storage[d])
        store.adopt(state["replay"] if chunked else None)
        self._rng.bit_generator.state = state["rng"]
        self.epoch = int(state["epoch"])
        self.env_steps = int(state["env_steps"])

    def save_checkpoint(self) -> Path:
        """Write the replay transitions added since the last checkpoint (one chunk file per
        domain), then ``checkpoint-EEEE.pt`` atomically (temp file, fsync, rename); then prune:
        this checkpoint and the newest older one stay, with the chunk files they list
        (`salctl.checkpoints` gives the order of writes and the pruning rule)."""
        store = self._replay_store()
        store.write(self.buffers)
        path = self.run_dir / f"checkpoint-{self.epoch:04d}.pt"
        tmp = path.with_suffix(".pt.tmp")
        state = self.state_dict()
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(self.run_dir)
        store.remember(path.name, state["replay"])
        # A newer checkpoint than this one is one a resume fell back past (unusable): it goes.
        older = [p for p in checkpoints(self.run_dir) if p.name < path.name]
        n_older = CHECKPOINT_KEEP - 1
        kept = [*(older[-n_older:] if n_older else []), path]
        for old in checkpoints(self.run_dir):
            if old not in kept:
                old.unlink(missing_ok=True)
        for stale in self.run_dir.glob("checkpoint-*.pt.tmp"):
            stale.unlink(missing_ok=True)
        store.collect(kept)
        return path

    def resume(self, on_notice: Callable[[str], None] | None = None) -> Path | None:
        """Load the newest usable checkpoint; fall back to an older one if it is cut short, or a
        replay chunk it lists is missing, cut short or altered (and say so through
        ``on_notice``, else the log)."""
        notice = on_notice or log.warning
        for path in reversed(checkpoints(self.run_dir)):
            try:
                state = torch.load(path, map_location=self.device, weights_only=False)
            except Exception as e:  # a truncated or corrupt file: any unpickling error
                notice(f"checkpoint {path.name} is unreadable ({type(e).__name__}); falling back to the previous one")
                continue
            try:
                self.load_state_dict(state)
            except ChunkError as e:
                notice(f"checkpoint {path.name} is unreadable ({e}); "
                       "falling back to the previous one")
                continue
            if "replay" in state:
                self._replay_store().remember(path.name, state["replay"])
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
        seeds = {s.name: _seed_of(cfg.seed, 3, epoch, i) for i, s in enumerate(self.specs)}
        if self._collector is not None:
            obs = self._collector.reset(seeds)
        else:
            obs = {d: env.reset(seed=seeds[d]) for d, env in self._envs.items()}
        task_idx = {s.name: np.arange(s.n_tasks) for s in self.specs}
        clock = time.perf_counter
        tm = dict.fromkeys(PHASES, 0.0)
        self.epoch_timings.append(tm)
        acc = {"stats": {}, "shares": dict.fromkeys(domains, 0.0), "updates": 0}
        report_every = max(1, t.steps_per_epoch // 50)
        for step in range(t.steps_per_epoch):
            warm = self.env_steps < t.warmup_steps
            t0 = clock()
            acts = {
                s.name: self._rng.uniform(-1.0, 1.0, (s.n_tasks, s.action_dim)).astype(np.float32)
                if warm else self.learner.act(s.name, obs[s.name], task_idx[s.name], False)
                for s in self.specs
            }
            tm["act"] += clock() - t0
            if self._collector is None:
                for s in self.specs:
                    d = s.name
                    t0 = clock()
                    st = self._envs[d].step(acts[d])
                    t1 = clock()
                    self.buffers[d].add(obs[d], acts[d], st.reward, st.next_obs, st.terminated)
                    obs[d] = st.obs
                    tm["env"] += t1 - t0
                    tm["replay_add"] += clock() - t1
                self.env_steps += 1
                if self.env_steps >= t.warmup_steps:
                    self._gradient_steps(epoch, total_steps, n_tasks, acc, tm)
            else:
                # The simulators step in the workers while the learner takes this step's
                # gradient steps, on the transitions up to the previous step (docs/protocol.md).
                self._collector.step_async(acts)
                self.env_steps += 1
                due = self.env_steps >= t.warmup_steps
                early = due and all(b.sizes().min() > 0 for b in self.buffers.values())
                if early:
                    self._gradient_steps(epoch, total_steps, n_tasks, acc, tm)
                t0 = clock()
                steps = self._collector.step_wait()
                t1 = clock()
                for s in self.specs:
                    d, st = s.name, steps[s.name]
                    self.buffers[d].add(obs[d], acts[d], st.reward, st.next_obs, st.terminated)
                    obs[d] = st.obs
                tm["env"] += t1 - t0
                tm["replay_add"] += clock() - t1
                if due and not early:
                    self._gradient_steps(epoch, total_steps, n_tasks, acc, tm)
            n_updates = acc["updates"]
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
            shares={d: (acc["shares"][d] / n_updates if n_updates else 0.0) for d in domains},
            tasks=tasks,
            stats={k: v / n_updates for k, v in acc["stats"].items()} if n_updates else {},
        )
        if on_progress is not None:
            mean = float(np.mean([x.success_rate for x in tasks]))
            on_progress(Progress(epoch, t.epochs, t.steps_per_epoch, t.steps_per_epoch, 0.0, 0.0, mean, "done"))
        return rec

    def _gradient_steps(self, epoch: int, total_steps: int, n_tasks: dict[str, int], acc: dict,
                        tm: dict[str, float]) -> None:
        """The ``updates_per_step`` gradient steps due after a vector step: batches drawn by
        the ratio's counts at the run's progress, statistics and shares summed into ``acc``;
        a non-finite statistic ends the run (`TrainingDiverged`)."""
        cfg, t = self.cfg, self.cfg.train
        clock = time.perf_counter
        progress = self.env_steps / total_steps
        share = shares(cfg.ratio, list(n_tasks), progress, t.ratio_ramp)
        for _ in range(t.updates_per_step):
            counts = batch_counts(
                cfg.sac.batch_size, cfg.ratio, n_tasks, progress, t.ratio_ramp,
                self.learner.updates,
            )
            t0 = clock()
            batches = {d: self.buffers[d].sample(c) for d, c in counts.items() if c.sum() > 0}
            t1 = clock()
            stats = self.learner.update(batches)
            tm["replay_sample"] += t1 - t0
            tm["update"] += clock() - t1
            for k, v in stats.items():
                acc["stats"][k] = acc["stats"].get(k, 0.0) + v
            for d in n_tasks:
                acc["shares"][d] += share[d]
            acc["updates"] += 1
        bad = [k for k, v in stats.items() if not math.isfinite(v)]
        if bad:
            raise TrainingDiverged(
                f"training diverged at epoch {epoch}, gradient step "
                f"{self.learner.updates}: {bad[0]} is {stats[bad[0]]}"
            )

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
