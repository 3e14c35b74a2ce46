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
from the older checkpoint, identically, after the caller removed the orphan rows (those after
`Trainer.recorded_epoch`). With evaluation overlapped (``train.evaluator: parallel``,
``eval_overlap``) the checkpoint of epoch e comes first and carries epoch e's record without
its evaluation; the record follows once the evaluation, run while epoch e+1 trains, is in. A
resumed run evaluates that epoch again from the restored policy, which is the one evaluated
(salctl/evaluation.py: the result depends only on the policy and the seed).
"""

from __future__ import annotations

import copy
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
from salctl.checkpoints import (
    CHUNK_DIR,
    COPY_DIR,
    ChunkError,
    ChunkStore,
    check_digest,
    checkpoints,
    digest_path,
    fsync_dir,
    write_digest,
)
from salctl.config import RunConfig
from salctl.envs.vector import TaskVectorEnv
from salctl.errors import SalctlError
from salctl.evaluation import (
    ActorRecipe,
    EvalResult,
    EvalSchedule,
    ParallelEvaluator,
    diagnostic_rates,
    evaluate_units,
    open_envs,
    task_units,
)
from salctl.plan import RunPlan
from salctl.ratio import batch_counts, ramp_progress, shares
from salctl.records import EpochRecord, TaskEpoch
from salctl.sac import MultiTaskSAC
from salctl.seeds import seed_of

log = logging.getLogger(__name__)

PHASES = ("env", "act", "replay_add", "replay_sample", "update", "evaluation", "latents",
          "video", "database", "checkpoint")
"""Where an epoch's wall time goes (`Trainer.epoch_timings`): stepping the training
simulators, acting, replay writes and samples, gradient steps, evaluation, the t-SNE latents,
the clips (``train.video_every``), the ``on_epoch`` callback (the results database) and the
checkpoint."""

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
                seed=seed_of(cfg.seed, 1, i),
            )
            for i, s in enumerate(self.specs)
        }
        self._rng = np.random.default_rng(seed_of(cfg.seed, 2))
        """Warm-up (uniform random) actions."""
        self.epoch = 0
        """Epochs finished."""
        self.env_steps = 0
        """Env steps per task so far (every task steps together)."""
        self._envs: dict[str, TaskVectorEnv] = {}
        self._eval_envs: dict = {}
        """The inline evaluator's environments, one per task (`salctl.evaluation`)."""
        self._evaluator: ParallelEvaluator | None = None
        """The ``parallel`` evaluator's worker processes."""
        self._pending: dict | None = None
        """The finished epoch whose evaluation is still due: its record without the
        evaluation (checkpointed, so a resumed run evaluates it again)."""
        self._result: EvalResult | None = None
        self._snapshot = None
        """A CPU copy of the actor evaluated, kept for the latents of a capture epoch."""
        self._filmed = None
        """A CPU copy of the actor evaluated, kept for the clips of a filming epoch."""
        n = len(self.task_keys)
        self._affinity = {"sum": np.zeros((n, n)), "count": np.zeros((n, n), np.int64),
                          "epoch_sum": np.zeros((n, n)),
                          "epoch_count": np.zeros((n, n), np.int64)}
        """Sum and count of the TAG measurements (``train.affinity_every``): the whole run's and
        the current epoch's."""
        self._collector = None
        """The ``parallel`` collector's worker processes (`salctl.envs.collector`)."""
        self.collector_workers: int | None = None
        """The ``decoupled`` collector's worker count once the run has started: its records
        depend on it (each worker acts for its tasks in one batched forward pass), so it is
        checkpointed and a resume uses it, whatever this machine's cores (``workers: 0``)."""
        self.epoch_timings: list[dict[str, float]] = []
        """Seconds each epoch of this process spent in each of `PHASES` (measurements only:
        not checkpointed)."""

    # ---------------------------------------------------------------- environments

    def _open_envs(self) -> None:
        if self._envs or self._collector is not None:
            return
        t = self.cfg.train
        if t.collector in ("parallel", "decoupled"):
            cores = os.cpu_count() or 1
            if t.collector == "parallel":
                from salctl.envs.collector import ParallelCollector

                self._collector = ParallelCollector(
                    {s.name: s.tasks for s in self.specs},
                    {s.name: (s.obs_dim, s.action_dim) for s in self.specs},
                    self.cfg.seed, t.workers or cores,
                    {s.name: s.max_episode_steps for s in self.specs},
                    {s.name: s.reward_version for s in self.specs},
                )
            else:
                from salctl.decoupled import DecoupledCollector

                self._collector = DecoupledCollector(
                    ActorRecipe(tuple(self.specs), self.num_ids, self.cfg.arch, self.cfg.net),
                    self.learner.actor, self.cfg.seed,
                    self.collector_workers or t.workers or cores,
                )
                self.collector_workers = self._collector.workers
            # The workers take the cores: a learner with as many threads again would only
            # make both wait (on 2 cores, 2 threads beside 2 workers quadruple a CPU update).
            threads = max(1, cores - self._collector.workers)
            self._threads_before = torch.get_num_threads()
            torch.set_num_threads(min(self._threads_before, threads))
        for s in self.specs:
            tasks = list(s.tasks)
            if self._collector is None:
                self._envs[s.name] = TaskVectorEnv(
                    s.name, tasks, self.cfg.seed, s.max_episode_steps, t.vector, s.reward_version
                )
        # Same construction seed as the training envs (Meta-World: the same 50 goals per task);
        # every evaluation episode is reset with a seed of its own.
        if t.evaluator == "parallel":
            recipe = ActorRecipe(tuple(self.specs), self.num_ids, self.cfg.arch, self.cfg.net)
            self._evaluator = ParallelEvaluator(
                recipe, t.eval_episodes, self.cfg.seed,
                t.eval_workers or os.cpu_count() or 1, background=t.eval_overlap,
            )
        else:
            self._eval_envs = open_envs(
                self.specs, task_units(self.specs, 1), self.cfg.seed
            )

    def close(self) -> None:
        if self._evaluator is not None:
            self._evaluator.close()
            self._evaluator = None
        if self._collector is not None:
            self._collector.close()
            self._collector = None
            torch.set_num_threads(self._threads_before)
        for env in [*self._envs.values(), *self._eval_envs.values()]:
            env.close()
        self._envs.clear()
        self._eval_envs = {}

    @property
    def recorded_epoch(self) -> int:
        """Epochs whose records are complete: `epoch`, or one less while the last finished
        epoch's evaluation is still due. A caller resuming a run drops the records after it."""
        return self.epoch - (self._pending is not None)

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
            "pending": self._pending,
            "affinity": self._affinity,
            "collector_workers": self.collector_workers,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a `state_dict`, the buffers rebuilt from the chunk files it lists (a format 1
        state carries its buffers' storage itself). Raises `salctl.checkpoints.ChunkError`, with
        nothing changed, when a chunk is missing, cut short or altered."""
        # Read as a stored run's config is (fields added since take the values it trained with),
        # so a run checkpointed before a field existed resumes under a newer salctl.
        stored = state.get("config")
        if not isinstance(stored, dict) or RunConfig.from_dict(stored).to_dict() != self.cfg.to_dict():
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
        self._pending = state.get("pending")
        self.collector_workers = state.get("collector_workers")
        if "affinity" in state:
            self._affinity.update({k: np.asarray(v).copy() for k, v in state["affinity"].items()})

    def save_checkpoint(self) -> Path:
        """Write the replay transitions added since the last checkpoint (one chunk file per
        domain), then ``checkpoint-EEEE.pt`` atomically (temp file, fsync, rename); then prune:
        this checkpoint and the newest older one stay, with the chunk files they list
        (`salctl.checkpoints` gives the order of writes and the pruning rule). A write the
        disk refuses (full, or past a file size limit) leaves the kept checkpoints as they
        were, deletes its own temp files and raises one line."""
        try:
            return self._write_checkpoint()
        except OSError as e:
            for tmp in [*self.run_dir.glob("checkpoint-*.tmp"),
                        *(self.run_dir / CHUNK_DIR).glob(".*.chunk.tmp"),
                        *(self.run_dir / COPY_DIR).glob(".*.chunk.tmp")]:
                tmp.unlink(missing_ok=True)
            kept = checkpoints(self.run_dir)
            raise SalctlError(
                f"checkpoint of epoch {self.epoch} not written ({e.strerror or e}); the run "
                f"resumes from {kept[-1].name if kept else 'its start'} once the disk has room"
            ) from None

    def _write_checkpoint(self) -> Path:
        store = self._replay_store()
        store.write(self.buffers)
        path = self.run_dir / f"checkpoint-{self.epoch:04d}.pt"
        tmp = path.with_suffix(".pt.tmp")
        state = self.state_dict()
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        # Its length and checksum, so a resume tells a damaged file from one it cannot load
        # for another reason (`resume`). Written before the checkpoint appears under its name.
        write_digest(tmp, digest_path(path))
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
                digest_path(old).unlink(missing_ok=True)
        for stale in [*self.run_dir.glob("checkpoint-*.pt.tmp"),
                      *self.run_dir.glob("checkpoint-*.sha256.tmp")]:
            stale.unlink(missing_ok=True)
        store.collect(kept)
        return path

    def resume(self, on_notice: Callable[[str], None] | None = None) -> Path | None:
        """Load the newest usable checkpoint; fall back to an older one only if it is damaged:
        cut short or altered (its length or checksum, or for a checkpoint written without one,
        an unpickling error), or a replay chunk it lists is missing, cut short or altered (and
        say so through ``on_notice``, else the log). An intact checkpoint that fails to load
        for any other reason (out of memory on the device, a library that cannot read it)
        raises one line and changes nothing: falling back would throw its epochs away."""
        notice = on_notice or log.warning
        for path in reversed(checkpoints(self.run_dir)):
            damage = check_digest(path, digest_path(path))
            if damage is not None:
                notice(f"checkpoint {path.name} is unreadable ({damage}); falling back to the previous one")
                continue
            try:
                state = torch.load(path, map_location=self.device, weights_only=False)
            except Exception as e:
                if digest_path(path).exists() or not _damaged(e):
                    raise SalctlError(
                        f"checkpoint {path.name} is intact but could not be loaded "
                        f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
                        "nothing was changed: mend the cause and resume again"
                    ) from None
                notice(f"checkpoint {path.name} is unreadable ({type(e).__name__}); falling back to the previous one")
                continue
            try:
                self.load_state_dict(state)
            except ChunkError as e:
                notice(f"checkpoint {path.name} is unreadable ({e}); "
                       "falling back to the previous one")
                continue
            except ValueError as e:  # intact, but of another learner (`MultiTaskSAC.load_state_dict`)
                raise SalctlError(f"checkpoint {path.name} does not fit this run: {e}; nothing "
                                  "was changed") from None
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
        """Train from the current epoch to ``train.epochs``; returns the records of this call.

        Each epoch trains, then its evaluation starts on the policy as it is (`_submit`). With
        the ``parallel`` evaluator and ``eval_overlap`` the epoch is checkpointed at once, with
        its evaluation due, and the evaluation runs while the next epoch trains; its record
        goes to ``on_epoch`` when it is in (`_finish`). Otherwise the record goes first and
        the checkpoint after it."""
        t = self.cfg.train
        overlap = t.evaluator == "parallel" and t.eval_overlap
        records = []
        try:
            self._open_envs()  # inside: a set-up that fails part-way is closed too
            if self._pending is not None:  # resumed with an evaluation due: the learner was
                self._submit()             # restored as it was when that epoch ended
            while self.epoch < t.epochs:
                part = self._train_epoch(on_progress)
                if self._pending is not None:
                    records.append(self._finish(on_epoch, on_artifact, on_progress))
                self._pending = part
                self._submit()
                if not overlap:
                    records.append(self._finish(on_epoch, on_artifact, on_progress))
                self._checkpoint()
            if self._pending is not None:
                records.append(self._finish(on_epoch, on_artifact, on_progress))
                self._checkpoint()  # the same epoch again, now with nothing due
        finally:
            self.close()
        return records

    def _timings(self) -> dict[str, float]:
        """The phase counters of the latest epoch this process trained (or a fresh entry)."""
        if not self.epoch_timings:
            self.epoch_timings.append(dict.fromkeys(PHASES, 0.0))
        return self.epoch_timings[-1]

    def _checkpoint(self) -> None:
        t0 = time.perf_counter()
        self.save_checkpoint()
        self._timings()["checkpoint"] += time.perf_counter() - t0

    def _train_epoch(self, on_progress) -> dict:
        """Train one epoch; returns its record without the evaluation (see `_finish`)."""
        cfg, t = self.cfg, self.cfg.train
        epoch = self.epoch + 1
        start = time.perf_counter()
        domains = [s.name for s in self.specs]
        n_tasks = {s.name: s.n_tasks for s in self.specs}
        total_steps = t.epochs * t.steps_per_epoch
        seeds = {s.name: seed_of(cfg.seed, 3, epoch, i) for i, s in enumerate(self.specs)}
        tm = dict.fromkeys(PHASES, 0.0)
        self.epoch_timings.append(tm)
        acc = {"stats": {}, "shares": dict.fromkeys(domains, 0.0), "updates": 0}
        for kind in ("epoch_sum", "epoch_count"):
            self._affinity[kind][...] = 0
        if t.collector == "decoupled":
            return self._train_epoch_decoupled(epoch, seeds, start, tm, acc, on_progress)
        if self._collector is not None:
            obs = self._collector.reset(seeds)
        else:
            obs = {d: env.reset(seed=seeds[d]) for d, env in self._envs.items()}
        task_idx = {s.name: np.arange(s.n_tasks) for s in self.specs}
        clock = time.perf_counter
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
            self._report(on_progress, epoch, step, start, acc)
        return self._epoch_part(epoch, start, acc)

    def _report(self, on_progress, epoch: int, step: int, start: float, acc: dict) -> None:
        """Training progress after vector step ``step``, about 50 times an epoch."""
        t = self.cfg.train
        if on_progress is None or (step + 1) % max(1, t.steps_per_epoch // 50):
            return
        el = time.perf_counter() - start
        on_progress(Progress(
            epoch, t.epochs, step + 1, t.steps_per_epoch,
            (step + 1) * len(self.task_keys) / el, acc["updates"] / el, None, "train",
        ))

    def _epoch_part(self, epoch: int, start: float, acc: dict) -> dict:
        """The trained epoch's record so far (see `_train_epoch`); the epoch counts as done."""
        t = self.cfg.train
        domains = [s.name for s in self.specs]
        self.epoch = epoch
        n_updates = acc["updates"]
        samples = dict(zip(self.learner.task_keys, self.learner.samples.tolist(), strict=True))
        return {
            "epoch": epoch,
            "env_steps": self.env_steps,
            "gradient_steps": self.learner.updates,
            "train_s": time.perf_counter() - start,
            "shares": {d: (acc["shares"][d] / n_updates if n_updates else 0.0) for d in domains},
            "stats": {k: v / n_updates for k, v in acc["stats"].items()} if n_updates else {},
            "samples": {k: int(v) for k, v in samples.items()},
            "affinity": {k: v.copy() for k, v in self._affinity.items()} if t.affinity_every else None,
        }

    def _train_epoch_decoupled(self, epoch: int, seeds: dict, start: float, tm: dict, acc: dict,
                               on_progress) -> dict:
        """`_train_epoch` with ``train.collector: decoupled`` (`salctl.decoupled`): the
        workers act and step; the learner stores step t-1, takes step t's gradient steps and
        publishes the policy of step t+1."""
        t = self.cfg.train
        n_tasks = {s.name: s.n_tasks for s in self.specs}
        total_steps = t.epochs * t.steps_per_epoch
        clock = time.perf_counter
        steps = t.steps_per_epoch
        coll = self._collector
        coll.start(epoch, steps, min(steps, max(0, t.warmup_steps - self.env_steps)), seeds,
                   self.learner.updates)

        def store(step: int) -> None:
            t0 = clock()
            got = coll.take(step)
            t1 = clock()
            for d, row in got.items():
                self.buffers[d].add(*row)
            tm["env"] += t1 - t0
            tm["replay_add"] += clock() - t1

        filled = False  # every buffer holds a transition: gradient steps can be taken
        for step in range(steps):
            if step > 0:
                store(step - 1)
            self.env_steps += 1
            filled = filled or all(b.sizes().min() > 0 for b in self.buffers.values())
            if self.env_steps >= t.warmup_steps and filled:
                self._gradient_steps(epoch, total_steps, n_tasks, acc, tm)
            if step + 1 < steps:
                t0 = clock()
                coll.publish(step + 1, self.learner.updates)
                tm["act"] += clock() - t0
            self._report(on_progress, epoch, step, start, acc)
        store(steps - 1)
        coll.finish()
        return self._epoch_part(epoch, start, acc)

    def _schedule(self, epoch: int) -> EvalSchedule:
        t = self.cfg.train
        capture = epoch == 1 or epoch == t.epochs
        return EvalSchedule(
            seed=self.cfg.seed, epoch=epoch, episodes=t.eval_episodes,
            max_episode_steps=max(s.max_episode_steps for s in self.specs), goals=t.eval_goals,
            deterministic=t.eval_deterministic, stop_at_success=t.eval_stop_at_success,
            keep_states=min(t.latent_states, *(s.max_episode_steps for s in self.specs))
            if capture else 0,
        )

    def films(self, epoch: int) -> bool:
        """Whether ``epoch`` is filmed: every ``train.video_every`` epochs, and the last."""
        t = self.cfg.train
        return t.video_every > 0 and (epoch % t.video_every == 0 or epoch == t.epochs)

    def _submit(self) -> None:
        """Start the evaluation of the pending epoch on the learner's current policy: in the
        workers (returns at once), or here (returns when done)."""
        sched = self._schedule(self._pending["epoch"])
        self._snapshot = (copy.deepcopy(self.learner.actor).cpu().requires_grad_(False)
                          if sched.keep_states else None)
        if self.films(self._pending["epoch"]):
            self._filmed = self._snapshot or copy.deepcopy(self.learner.actor).cpu().requires_grad_(False)
        t0 = time.perf_counter()
        if self._evaluator is not None:
            self._evaluator.submit(self.learner.actor.state_dict(), sched)
        else:
            actor = self.learner.actor
            if next(actor.parameters()).device.type != "cpu":
                # A CPU copy, as the parallel evaluator's workers act: the same records
                # whichever evaluator runs (salctl/evaluation.py).
                actor = self._snapshot or copy.deepcopy(actor).cpu().requires_grad_(False)
            self._result = evaluate_units(
                actor, self.specs, task_units(self.specs, sched.episodes),
                self._eval_envs, sched,
            )
        self._pending["eval_s"] = time.perf_counter() - t0
        self._timings()["evaluation"] += self._pending["eval_s"]

    def _finish(self, on_epoch, on_artifact, on_progress) -> EpochRecord:
        """Wait for the pending epoch's evaluation, save its latents (first and last epoch),
        and send its complete record to ``on_epoch``."""
        t = self.cfg.train
        part = self._pending
        epoch = part["epoch"]
        tm = self._timings()
        clock = time.perf_counter
        if on_progress is not None:
            on_progress(Progress(epoch, t.epochs, t.steps_per_epoch, t.steps_per_epoch, 0.0, 0.0, None, "eval"))
        t0 = clock()
        res = self._evaluator.collect() if self._evaluator is not None else self._result
        self._result = None
        t1 = clock()
        tm["evaluation"] += t1 - t0
        if self._snapshot is not None and on_artifact is not None:
            states = {s.name: np.stack([res.states[k] for k in s.task_keys]) for s in self.specs}
            path, meta = self._save_latents(epoch, states, self._snapshot)
            on_artifact(epoch, "latents", path, meta)
        self._snapshot = None
        if part.get("affinity") is not None and on_artifact is not None:
            path, meta = self._save_affinity(epoch, part["affinity"])
            on_artifact(epoch, "affinity", path, meta)
        t2 = clock()
        tm["latents"] += t2 - t1
        if self._filmed is not None:
            from salctl.render import film_epoch

            actor, self._filmed = self._filmed, None
            for path, meta in film_epoch(actor, self.specs, self.cfg, epoch, self.run_dir):
                if on_artifact is not None:
                    on_artifact(epoch, "video", path, meta)
            t3 = clock()
            tm["video"] += t3 - t2
            t2 = t3
        tasks = tuple(
            TaskEpoch(
                task=k, successes=res.successes[k], episodes=t.eval_episodes,
                mean_return=res.mean_return(k), env_steps=part["env_steps"],
                samples_updated=part["samples"][k],
            )
            for k in self.task_keys
        )
        rec = EpochRecord(
            epoch=epoch,
            env_steps=part["env_steps"] * len(self.task_keys),
            gradient_steps=part["gradient_steps"],
            # Training, the evaluation where it ran here (`_submit`), and any wait for it.
            wall_time_s=part["train_s"] + part.get("eval_s", 0.0) + (t1 - t0),
            shares=part["shares"],
            tasks=tasks,
            stats={**part["stats"], **diagnostic_rates(res, t.eval_episodes)},
        )
        self._pending = None  # handed over: a checkpoint from here on owes no evaluation
        if on_epoch is not None:
            on_epoch(rec)
        tm["database"] += clock() - t2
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
        progress = ramp_progress(t.ratio_ramp_steps, self.learner.updates,
                                 self.env_steps / total_steps, t.ratio_ramp)
        share = shares(cfg.ratio, list(n_tasks), progress)
        for _ in range(t.updates_per_step):
            counts = batch_counts(
                cfg.sac.batch_size, cfg.ratio, n_tasks, progress, 1.0, self.learner.updates,
            )
            t0 = clock()
            batches = {d: self.buffers[d].sample(c) for d, c in counts.items() if c.sum() > 0}
            t1 = clock()
            if t.affinity_every and self.learner.updates % t.affinity_every == 0:
                self._measure_affinity(batches)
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

    def _measure_affinity(self, batches) -> None:
        """One TAG measurement on this update's batches, added to the run's and the epoch's
        sums."""
        from salctl.affinity import action_affinity, lookahead_affinity

        t = self.cfg.train
        if t.affinity_space == "action":
            z = action_affinity(self.learner, batches, t.affinity_lr)
        else:
            z = lookahead_affinity(self.learner, batches, t.affinity_lr,
                                   seed_of(self.cfg.seed, 8, self.learner.updates))
        seen = np.isfinite(z)
        for kind in ("", "epoch_"):
            self._affinity[kind + "sum"][seen] += z[seen]
            self._affinity[kind + "count"] += seen

    def _save_affinity(self, epoch: int, acc: dict) -> tuple[Path, dict]:
        """The TAG sums up to ``epoch`` as ``affinity-EEEE.npz``: ``tasks``, ``space``, ``sum``
        and ``count`` (the whole run), ``epoch_sum`` and ``epoch_count`` (this epoch alone);
        `salctl.infer.methods` reads it."""
        path = self.run_dir / f"affinity-{epoch:04d}.npz"
        tmp = self.run_dir / f".affinity-{epoch:04d}.tmp.npz"
        np.savez(tmp, tasks=np.array(self.task_keys), space=np.array(self.cfg.train.affinity_space),
                 **acc)
        os.replace(tmp, path)
        return path, {"measurements": int(acc["count"].max(initial=0)), "epoch": epoch}

    def _save_latents(self, epoch: int, states: dict[str, np.ndarray], actor) -> tuple[Path, dict]:
        """Latents of evaluation states for t-SNE (paper 4.6) through ``actor`` (the evaluated
        policy's copy): one ``.npz`` per capture."""
        arrays: dict[str, np.ndarray] = {}
        tasks, domains, trans, trunk = [], [], [], []
        for s in self.specs:
            st = states[s.name]
            n, k = st.shape[:2]
            idx = np.repeat(np.arange(n), k)
            obs_t = torch.as_tensor(st.reshape(n * k, -1), dtype=torch.float32)
            with torch.no_grad():
                _, xs, hs = actor.forward_with_latents([(s.name, obs_t, torch.as_tensor(idx))])
            tasks += [s.task_keys[j] for j in idx]
            domains += [s.name] * (n * k)
            trans.append(xs[0].numpy())
            trunk.append(hs[0].numpy())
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


def _damaged(e: Exception) -> bool:
    """Whether ``torch.load``'s error says the file itself is damaged (for checkpoints written
    before they had checksums): an unpickling or archive error."""
    import pickle
    import zipfile

    if isinstance(e, pickle.UnpicklingError | EOFError | zipfile.BadZipFile):
        return True
    text = str(e)
    return isinstance(e, RuntimeError) and any(
        k in text for k in ("PytorchStreamReader", "zip archive", "invalid load key", "unexpected EOF")
    )
