"""The training loop: collectors -> replay buffers -> the multi-task SAC learner.

One epoch = ``steps_per_epoch`` vector steps of every domain (one env step of every task each),
with ``updates_per_step`` gradient steps after each once warm-up is over, then a deterministic
evaluation of every task. The loop's rooms are elsewhere, each given to it or opened by name:

- where transitions come from: one `salctl.collectors.Collector` (inline, parallel or
  decoupled), driven the same way whichever it is;
- the evaluation: `salctl.evaluation.open_evaluator` (inline, or parallel and overlapped);
- checkpoints: `salctl.checkpoints.CheckpointManager` writes, prunes and reads them, with its
  one fallback policy;
- what a finished epoch writes beside its record (latents, TAG sums, clips): the epoch
  observers `run` is given (`salctl.observers`); the record itself goes to ``on_epoch`` (the
  results database supplies one). The loop imports no sink.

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
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from salctl import threads
from salctl.buffers import ReplayBuffer
from salctl.checkpoints import CHECKPOINT_KEEP, CheckpointManager, checkpoints
from salctl.collectors import Collector, open_collector
from salctl.config import PAPER_THRESHOLD, RunConfig
from salctl.errors import SalctlError
from salctl.evaluation import EvalSchedule, diagnostic_rates, open_evaluator
from salctl.plan import RunPlan
from salctl.records import EpochEnd, EpochRecord, Progress
from salctl.sac import MultiTaskSAC
from salctl.seeds import seed_of
from salctl.settings import Settings
from salctl.updates import GradientSteps, TrainingDiverged

__all__ = ["CHECKPOINT_KEEP", "PHASES", "Progress", "Trainer", "TrainingDiverged", "checkpoints"]

log = logging.getLogger(__name__)

PHASES = ("env", "act", "replay_add", "replay_sample", "update", "evaluation", "latents",
          "video", "database", "checkpoint")
"""Where an epoch's wall time goes (`Trainer.epoch_timings`): stepping the training
simulators, acting, replay writes and samples, gradient steps, evaluation, the epoch observers
(the t-SNE latents and TAG sums, the clips of ``train.video_every``), the ``on_epoch``
callback (the results database) and the checkpoint."""


class Trainer:
    """A run in memory: collector, buffers, learner and counters, built from a checked
    `salctl.plan.RunPlan` (the loop checks nothing itself).

    ``run_dir`` receives the checkpoints (``checkpoint-EEEE.pt``) and what the observers write.
    ``settings`` (default `Settings()`): the replay copies written and the collector workers'
    stall limit. ``eval_by_place``: evaluate as a run recorded before evaluation seeds were keyed
    on domain names did (`salctl.seeds.eval_by_place`).
    """

    def __init__(self, plan: RunPlan, run_dir: Path, settings: Settings | None = None,
                 eval_by_place: bool = False):
        self.settings = settings or Settings()
        self.eval_by_place = eval_by_place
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
        self.checkpoints = CheckpointManager(self.run_dir, copies=self.settings.replay_copies)
        self._rng = np.random.default_rng(seed_of(cfg.seed, 2))
        """Warm-up (uniform random) actions."""
        self.epoch = 0
        """Epochs finished."""
        self.held = 0
        """Evaluations in a row, up to the latest recorded, with every task at 90% or more."""
        self.env_steps = 0
        """Env steps per task so far (every task steps together)."""
        self._collector: Collector | None = None
        self._evaluator = None
        """`salctl.evaluation.open_evaluator`'s, while the run runs."""
        self._pending: dict | None = None
        """The finished epoch whose evaluation is still due: its record without the
        evaluation (checkpointed, so a resumed run evaluates it again)."""
        self._policy = None
        """A CPU copy of the actor evaluated, kept for the observers that asked for it."""
        self.gradient_steps = GradientSteps(plan, self.learner, self.buffers)
        """The gradient steps after each vector step (`salctl.updates`), and the TAG sums."""
        self.collector_workers: int | None = None
        """The ``decoupled`` collector's worker count once the run has started: its records
        depend on it (each worker acts for its tasks in one batched forward pass), so it is
        checkpointed and a resume uses it, whatever this machine's cores (``workers: 0``)."""
        self.torch_threads: int | None = None
        """The learner's torch threads once the run has started (`salctl.threads`: one beside
        simulator workers, else the free cores, at most what the process has): its records
        depend on it in their last digits, so it is checkpointed and a resume uses it."""
        self._threads_before: int | None = None
        self.epoch_timings: list[dict[str, float]] = []
        """Seconds each epoch of this process spent in each of `PHASES` (measurements only:
        not checkpointed)."""

    # ---------------------------------------------------------------- collector, evaluator

    def _act(self, obs, warm: bool) -> dict[str, np.ndarray]:
        """The actions of one vector step where the loop acts: uniform random in warm-up,
        else the learner's tanh-Gaussian sample, domain by domain."""
        return {
            s.name: self._rng.uniform(-1.0, 1.0, (s.n_tasks, s.action_dim)).astype(np.float32)
            if warm else self.learner.act(s.name, obs[s.name], np.arange(s.n_tasks), False)
            for s in self.specs
        }

    def _open_envs(self) -> None:
        if self._collector is not None:
            return
        t = self.cfg.train
        # Simulator workers beside the learner (collectors, evaluators) leave it one thread;
        # alone, it takes the free cores (`salctl.threads`).
        self._threads_before = torch.get_num_threads()
        if self.torch_threads is None:
            self.torch_threads = threads.pick(threads.simulator_pools(t),
                                              ceiling=self._threads_before)
        torch.set_num_threads(self.torch_threads)
        self._collector = open_collector(self.plan, self.learner, self._act, self.collector_workers,
                                         stall_s=self.settings.stall_s)
        if t.collector == "decoupled":
            self.collector_workers = self._collector.workers
        self._evaluator = open_evaluator(self.plan)

    def close(self) -> None:
        if self._evaluator is not None:
            self._evaluator.close()
            self._evaluator = None
        if self._collector is not None:
            self._collector.close()
            self._collector = None
        if self._threads_before is not None:
            torch.set_num_threads(self._threads_before)
            self._threads_before = None

    @property
    def held_out(self) -> bool:
        """Whether ``train.stop_after_held`` ends the run here: every task has held 90% for
        that many evaluations in a row."""
        n = self.cfg.train.stop_after_held
        return n > 0 and self.held >= n

    @property
    def recorded_epoch(self) -> int:
        """Epochs whose records are complete: `epoch`, or one less while the last finished
        epoch's evaluation is still due. A caller resuming a run drops the records after it."""
        return self.epoch - (self._pending is not None)

    # ---------------------------------------------------------------- checkpoints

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
            "replay": self.checkpoints.store.manifest(),
            "rng": self._rng.bit_generator.state,
            "pending": self._pending,
            "affinity": self.gradient_steps.affinity,
            "collector_workers": self.collector_workers,
            "torch_threads": self.torch_threads,
            "held": self.held,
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
        store = self.checkpoints.store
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
        self.torch_threads = state.get("torch_threads")  # None before checkpoints kept it
        self.held = int(state.get("held", 0))
        if "affinity" in state:
            self.gradient_steps.affinity.update(
                {k: np.asarray(v).copy() for k, v in state["affinity"].items()})

    def save_checkpoint(self) -> Path:
        """``checkpoint-EEEE.pt`` of the current epoch, its replay chunks first, then pruned
        (`salctl.checkpoints.CheckpointManager.write`)."""
        return self.checkpoints.write(self.epoch, self.buffers, self.state_dict)

    def resume(self, on_notice: Callable[[str], None] | None = None) -> Path | None:
        """Load the newest usable checkpoint by the manager's fallback policy
        (`salctl.checkpoints.CheckpointManager.newest`: an older one only where the newer is
        damaged, or a replay chunk it lists is, said through ``on_notice``, else the log). An
        intact checkpoint that does not load raises one line and changes nothing."""
        found = self.checkpoints.newest(lambda _, state: self.load_state_dict(state), self.device,
                                       on_notice)
        return None if found is None else found[0]

    # ---------------------------------------------------------------- the loop

    def run(
        self,
        on_epoch: Callable[[EpochRecord], None] | None = None,
        on_artifact: Callable[[int, str, Path, dict], None] | None = None,
        on_progress: Callable[[Progress], None] | None = None,
        observers: Sequence = (),
    ) -> list[EpochRecord]:
        """Train from the current epoch to ``train.epochs``, or until ``train.stop_after_held``
        ends it (`held_out`); returns the records of this call.

        Each epoch trains, then its evaluation starts on the policy as it is (`_submit`). With
        the ``parallel`` evaluator and ``eval_overlap`` the epoch is checkpointed at once, with
        its evaluation due, and the evaluation runs while the next epoch trains; its record
        goes to ``on_epoch`` when it is in (`_finish`), after each of ``observers``
        (`salctl.observers`) has written its files, each listed through ``on_artifact``.
        Otherwise the record goes first and the checkpoint after it."""
        t = self.cfg.train
        overlap = t.evaluator == "parallel" and t.eval_overlap
        self._observers = list(observers)
        finish = lambda: self._finish(on_epoch, on_artifact, on_progress)  # noqa: E731
        records = []
        try:
            self._open_envs()  # inside: a set-up that fails part-way is closed too
            if self._pending is not None:  # resumed with an evaluation due: the learner was
                self._submit()             # restored as it was when that epoch ended
            while self.epoch < t.epochs and not self.held_out:
                part = self._train_epoch(on_progress)
                if self._pending is not None:
                    records.append(finish())
                self._pending = part
                self._submit()
                if not overlap:
                    records.append(finish())
                self._checkpoint()
            if self._pending is not None:
                records.append(finish())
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
        """Train one epoch; returns its record without the evaluation (see `_finish`). Every
        collector is driven alike (`salctl.collectors`): ``launch``, the gradient steps due,
        ``land``; the transitions each hands back go to the buffers."""
        cfg, t = self.cfg, self.cfg.train
        epoch = self.epoch + 1
        clock = time.perf_counter
        start = clock()
        seeds = {s.name: seed_of(cfg.seed, 3, epoch, i) for i, s in enumerate(self.specs)}
        tm = dict.fromkeys(PHASES, 0.0)
        self.epoch_timings.append(tm)
        acc = self.gradient_steps.begin_epoch()

        def store(got: dict) -> None:
            t0 = clock()
            for d, row in got.items():
                self.buffers[d].add(*row)
            tm["replay_add"] += clock() - t0

        coll = self._collector
        steps = t.steps_per_epoch
        coll.begin(epoch, seeds, min(steps, max(0, t.warmup_steps - self.env_steps)), tm)
        filled = False  # every buffer holds a transition: gradient steps can be taken
        for step in range(steps):
            store(coll.launch(step, tm))
            self.env_steps += 1
            due = self.env_steps >= t.warmup_steps
            filled = filled or all(b.sizes().min() > 0 for b in self.buffers.values())
            if due and filled:
                self.gradient_steps.take(epoch, self.env_steps, acc, tm)
            store(coll.land(step, tm))
            if due and not filled and coll.late:
                self.gradient_steps.take(epoch, self.env_steps, acc, tm)
            if on_progress is not None and (p := Progress.of_step(
                    epoch, t.epochs, step, steps, len(self.task_keys), acc["updates"],
                    clock() - start)) is not None:
                on_progress(p)
        store(coll.end(tm))
        self.epoch = epoch
        n_updates = acc["updates"]
        samples = dict(zip(self.learner.task_keys, self.learner.samples.tolist(), strict=True))
        return {
            "epoch": epoch,
            "env_steps": self.env_steps,
            "gradient_steps": self.learner.updates,
            "train_s": clock() - start,
            "shares": {d: (v / n_updates if n_updates else 0.0) for d, v in acc["shares"].items()},
            "stats": {k: v / n_updates for k, v in acc["stats"].items()} if n_updates else {},
            "samples": {k: int(v) for k, v in samples.items()},
            "affinity": self.gradient_steps.affinity_copy(),
        }

    def _submit(self) -> None:
        """Start the evaluation of the pending epoch on the learner's current policy: in the
        workers (returns at once), or here (returns when done). A CPU copy of the policy is
        kept when an observer asked for it."""
        epoch = self._pending["epoch"]
        sched = EvalSchedule.of_epoch(self.cfg, self.specs, epoch, self.eval_by_place)
        wanted = any(o.wants_policy(self.plan, epoch, sched.keep_states > 0) for o in self._observers)
        self._policy = (copy.deepcopy(self.learner.actor).cpu().requires_grad_(False)
                        if wanted else None)
        self._keeps_states = sched.keep_states > 0
        t0 = time.perf_counter()
        self._evaluator.start(self.learner.actor, sched, self._policy)
        self._pending["eval_s"] = time.perf_counter() - t0
        self._timings()["evaluation"] += self._pending["eval_s"]

    def _finish(self, on_epoch, on_artifact, on_progress) -> EpochRecord:
        """Wait for the pending epoch's evaluation, let each observer write its files, and send
        its complete record to ``on_epoch``."""
        t = self.cfg.train
        part = self._pending
        epoch = part["epoch"]
        tm = self._timings()
        clock = time.perf_counter
        if on_progress is not None:
            on_progress(Progress.of_end(epoch, t.epochs, t.steps_per_epoch, "eval"))
        t0 = clock()
        res = self._evaluator.collect()
        t1 = clock()
        tm["evaluation"] += t1 - t0
        end = EpochEnd(epoch, self.plan, self.run_dir, self._policy,
                       res.states if self._keeps_states else None, part.get("affinity"),
                       self.eval_by_place)
        self._policy = None
        for obs in self._observers:
            t2 = clock()
            for kind, path, meta in obs(end):
                if on_artifact is not None:
                    on_artifact(epoch, kind, path, meta)
            tm[obs.phase] += clock() - t2
        t2 = clock()
        tasks = res.task_epochs(self.task_keys, t.eval_episodes, part["env_steps"], part["samples"])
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
        self.held = self.held + 1 if all(x.success_rate >= PAPER_THRESHOLD for x in tasks) else 0
        if on_epoch is not None:
            on_epoch(rec)
        tm["database"] += clock() - t2
        if on_progress is not None:
            on_progress(Progress.of_end(epoch, t.epochs, t.steps_per_epoch, "done",
                                        float(np.mean([x.success_rate for x in tasks]))))
        return rec
