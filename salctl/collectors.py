"""Where the training loop's transitions come from: one interface, three collectors.

``train.collector`` picks one (`open_collector`):

- ``inline`` (`InlineCollector`): one `salctl.envs.vector.TaskVectorEnv` per domain, stepped
  here, with the actions the loop's ``act`` gives;
- ``parallel`` (`SteppedCollector`): the same environments in worker processes
  (`salctl.envs.collector.ParallelCollector`); the actions are computed here, the simulators
  step in the background while the learner takes its gradient steps;
- ``decoupled`` (`ActingCollector`): the workers act too, each with CPU copies of the policy
  the learner publishes (`salctl.decoupled.DecoupledCollector`).

The loop drives every one the same way (`Collector`): per epoch `Collector.begin`, then per
vector step ``launch(step)``, its gradient steps, ``land(step)``, and at the epoch's end
`Collector.end`. Each of the three calls returns the transitions that have come in by then (by
domain, what `salctl.buffers.ReplayBuffer.add` takes), which the loop stores. A gradient step
of step t uses the transitions up to step t (inline) or t-1 (the workers' collectors), as
docs/protocol.md describes; a step whose buffers were still empty when its gradient steps were
due takes them after it lands with ``parallel`` (`Collector.late`), and not at all with
``decoupled``, as each collector always did.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping

import numpy as np

from salctl.specs import DomainSpec

__all__ = ["ActingCollector", "Collector", "InlineCollector", "SteppedCollector", "Transitions",
           "open_collector"]

Transitions = dict[str, tuple[np.ndarray, ...]]
"""Domain -> ``(obs, action, reward, next_obs, terminated)``, each with a leading task axis."""

Act = Callable[[Mapping[str, np.ndarray], bool], dict[str, np.ndarray]]
"""The loop's acting: observations by domain and whether the step is a warm-up step (uniform
random actions) -> actions by domain."""


class Collector:
    """The interface the loop drives (module docstring); ``timings`` is the loop's phase
    counter dict, whose ``env`` and ``act`` entries a collector adds its seconds to."""

    late = False
    """Whether a step whose buffers were empty when its gradient steps were due takes them
    once it has landed."""
    workers: int | None = None
    """Worker processes whose count the run's records depend on (checkpointed; None: none)."""

    def begin(self, epoch: int, seeds: Mapping[str, int], warm: int, timings: dict) -> None:
        """Start epoch ``epoch``: every domain reset with its seed, the first ``warm`` steps
        acting uniformly at random."""

    def launch(self, step: int, timings: dict) -> Transitions:
        return {}

    def land(self, step: int, timings: dict) -> Transitions:
        return {}

    def end(self, timings: dict) -> Transitions:
        return {}

    def close(self) -> None:
        pass


def _row(obs, act, st) -> tuple[np.ndarray, ...]:
    return obs, act, st.reward, st.next_obs, st.terminated


class InlineCollector(Collector):
    """``inline``: each domain's `TaskVectorEnv` stepped here in ``launch``."""

    def __init__(self, specs: list[DomainSpec], seed: int, vector: str, act: Act):
        from salctl.envs.vector import TaskVectorEnv

        self.specs, self._act = specs, act
        self._envs = {}
        try:
            for s in specs:
                self._envs[s.name] = TaskVectorEnv(s.name, list(s.tasks), seed, s.max_episode_steps,
                                                   vector, s.reward_version)
        except BaseException:
            self.close()
            raise

    def begin(self, epoch, seeds, warm, timings) -> None:
        self._obs = {d: env.reset(seed=seeds[d]) for d, env in self._envs.items()}
        self._warm = warm

    def launch(self, step, timings) -> Transitions:
        clock = time.perf_counter
        t0 = clock()
        acts = self._act(self._obs, step < self._warm)
        timings["act"] += clock() - t0
        out = {}
        for d, env in self._envs.items():
            t0 = clock()
            st = env.step(acts[d])
            timings["env"] += clock() - t0
            out[d] = _row(self._obs[d], acts[d], st)
            self._obs[d] = st.obs
        return out

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs = {}


class _Cores:
    """A collector with worker processes: the learner keeps the cores they leave."""

    def _share_cores(self, workers: int) -> None:
        # The workers take the cores: a learner with as many threads again would only make
        # both wait (on 2 cores, 2 threads beside 2 workers quadruple a CPU update).
        import torch

        cores = os.cpu_count() or 1
        self._threads_before = torch.get_num_threads()
        torch.set_num_threads(min(self._threads_before, max(1, cores - workers)))

    def _restore_cores(self) -> None:
        import torch

        if getattr(self, "_threads_before", None) is not None:
            torch.set_num_threads(self._threads_before)
            self._threads_before = None


class SteppedCollector(_Cores, Collector):
    """``parallel``: act here in ``launch`` and start the workers' step; ``land`` waits for
    it."""

    late = True

    def __init__(self, specs: list[DomainSpec], seed: int, workers: int, act: Act):
        from salctl.envs.collector import ParallelCollector

        self._act = act
        self._pool = ParallelCollector(
            {s.name: s.tasks for s in specs}, {s.name: (s.obs_dim, s.action_dim) for s in specs},
            seed, workers, {s.name: s.max_episode_steps for s in specs},
            {s.name: s.reward_version for s in specs},
        )
        self._share_cores(self._pool.workers)

    def begin(self, epoch, seeds, warm, timings) -> None:
        self._obs = self._pool.reset(seeds)
        self._warm = warm

    def launch(self, step, timings) -> Transitions:
        t0 = time.perf_counter()
        self._acts = self._act(self._obs, step < self._warm)
        timings["act"] += time.perf_counter() - t0
        self._pool.step_async(self._acts)
        return {}

    def land(self, step, timings) -> Transitions:
        t0 = time.perf_counter()
        steps = self._pool.step_wait()
        timings["env"] += time.perf_counter() - t0
        out = {d: _row(self._obs[d], self._acts[d], st) for d, st in steps.items()}
        self._obs = {d: st.obs for d, st in steps.items()}
        return out

    def close(self) -> None:
        self._pool.close()
        self._restore_cores()


class ActingCollector(_Cores, Collector):
    """``decoupled``: the workers act and step; ``launch(t)`` takes step t-1's transitions,
    ``land(t)`` publishes the policy of step t+1 (the learner's weights after step t's
    gradient steps), `end` takes the last step's."""

    def __init__(self, recipe, learner, seed: int, workers: int, steps: int,
                 stall_s: float | None = None):
        from salctl.decoupled import DecoupledCollector

        self._learner, self._steps = learner, steps
        self._pool = DecoupledCollector(recipe, learner.actor, seed, workers, stall_s=stall_s)
        self.workers = self._pool.workers
        self._share_cores(self.workers)

    def begin(self, epoch, seeds, warm, timings) -> None:
        self._pool.start(epoch, self._steps, warm, seeds, self._learner.updates)

    def _take(self, step: int, timings) -> Transitions:
        t0 = time.perf_counter()
        got = self._pool.take(step)
        timings["env"] += time.perf_counter() - t0
        return got

    def launch(self, step, timings) -> Transitions:
        return self._take(step - 1, timings) if step > 0 else {}

    def land(self, step, timings) -> Transitions:
        if step + 1 < self._steps:
            t0 = time.perf_counter()
            self._pool.publish(step + 1, self._learner.updates)
            timings["act"] += time.perf_counter() - t0
        return {}

    def end(self, timings) -> Transitions:
        got = self._take(self._steps - 1, timings)
        self._pool.finish()
        return got

    def close(self) -> None:
        self._pool.close()
        self._restore_cores()


def open_collector(plan, learner, act: Act, workers: int | None = None,
                   stall_s: float | None = None) -> Collector:
    """The collector ``plan``'s ``train.collector`` names, for ``learner``, acting with ``act``
    where the loop acts. ``workers``: the decoupled collector's worker count a checkpoint
    recorded (else ``train.workers``, 0 being one per core). ``stall_s``: how long a decoupled
    worker may hand in no step (`salctl.decoupled.DecoupledCollector`; the run's settings)."""
    from salctl.evaluation import ActorRecipe

    cfg, t = plan.config, plan.config.train
    specs = list(plan.domains)
    cores = os.cpu_count() or 1
    if t.collector == "parallel":
        return SteppedCollector(specs, cfg.seed, t.workers or cores, act)
    if t.collector == "decoupled":
        recipe = ActorRecipe(tuple(specs), plan.num_ids, cfg.arch, cfg.net)
        return ActingCollector(recipe, learner, cfg.seed, workers or t.workers or cores,
                               t.steps_per_epoch, stall_s=stall_s)
    return InlineCollector(specs, cfg.seed, t.vector, act)
