"""``train.collector: decoupled``: workers that act with the published policy and step the real
simulators, meeting the learner through shared memory (salctl/decoupled.py). Its runs'
determinism and exact resume are tested with the other collectors' in test_training.py."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time

import numpy as np
import pytest
import torch

from salctl.errors import SalctlError
from salctl.evaluation import ActorRecipe, seed_of
from salctl.networks import Actor
from salctl.plan import plan_run
from salctl.presets import PRESETS, make_config

TASKS = ("mw/reach-v3", "mw/push-v3", "mw/door-open-v3", "fk/microwave", "fk/kettle")
FAST = ("mw/reach-v3", "mw/push-v3")
"""Two quick simulators, where the test is about the plumbing."""


def _setup(workers: int, tasks=TASKS, **kw):
    from salctl.decoupled import DecoupledCollector

    cfg = make_config(PRESETS["mini"], tasks=tasks)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, max_episode_steps=7))
    plan = plan_run(cfg, "cpu")
    specs = tuple(plan.domains)
    actor = Actor(specs, plan.num_ids, cfg.arch, cfg.net, torch.Generator().manual_seed(1))
    recipe = ActorRecipe(specs, plan.num_ids, cfg.arch, cfg.net)
    return specs, actor, DecoupledCollector(recipe, actor, seed=3, workers=workers, **kw)


@pytest.mark.slow
@pytest.mark.sim
def test_workers_act_with_the_policy_published_for_each_step():
    """Each step's transitions are the simulators' for the actions taken (across autoresets),
    the actions are uniform during warm-up and afterwards the tanh-Gaussian action of the
    weights published for that very step, with each task's own noise: after step 3 the
    weights change, and steps 4 on follow the new ones."""
    from salctl.envs import make_env
    from salctl.networks import squash

    specs, actor, coll = _setup(workers=2)
    offsets = np.cumsum([0, *(s.n_tasks for s in specs)]).tolist()
    envs = {(d, i): make_env(s.name, s.task_keys[i].split("/", 1)[1], 3, 7)
            for d, s in enumerate(specs) for i in range(s.n_tasks)}
    noise = {k: torch.Generator().manual_seed(seed_of(3, 6, 1, offsets[k[0]] + k[1])) for k in envs}
    uniform = {k: np.random.default_rng(seed_of(3, 7, 1, offsets[k[0]] + k[1])) for k in envs}
    seeds = {"mw": 11, "fk": 12}
    obs = {k: env.reset(seed=seeds[specs[k[0]].name])[0] for k, env in envs.items()}
    steps, warm = 12, 2
    weights = []
    try:
        coll.start(1, steps, warm, seeds, tag=0)
        weights.append([p.detach().clone() for p in actor.parameters()])
        ended = 0
        for t in range(steps):
            got = coll.take(t)
            if t + 1 < steps:
                if t == 3:
                    with torch.no_grad():
                        for p in actor.parameters():
                            p.mul_(1.5)
                coll.publish(t + 1, tag=int(t >= 3))
                weights.append([p.detach().clone() for p in actor.parameters()])
            reference = Actor(specs, actor.num_ids, actor.arch, _net(), torch.Generator())
            with torch.no_grad():
                for p, w in zip(reference.parameters(), weights[t], strict=True):
                    p.copy_(w)
            for (d, i), env in envs.items():
                s = specs[d]
                o, a, r, nxt, term = (x[i] for x in got[s.name])
                np.testing.assert_array_equal(o, obs[(d, i)])
                if t < warm:
                    want = uniform[(d, i)].uniform(-1.0, 1.0, s.action_dim).astype(np.float32)
                    np.testing.assert_array_equal(a, want)
                else:
                    eps = torch.randn((1, s.action_dim), generator=noise[(d, i)])
                    x = torch.as_tensor(np.asarray(o, np.float32)[None])
                    with torch.no_grad():
                        ((mean, log_std),) = reference([(s.name, x, torch.tensor([i]))])
                        want = squash(mean, log_std, eps)[0][0].numpy()
                    np.testing.assert_allclose(a, want, rtol=0, atol=1e-5)
                n2, r2, term2, trunc2, _ = env.step(a)
                np.testing.assert_array_equal(nxt, n2)
                assert (r, term) == (r2, term2)
                if term2 or trunc2:
                    ended += 1
                    n2, _ = env.reset()
                obs[(d, i)] = n2
        coll.finish()
        assert ended == len(envs)  # every task truncated once: the autoreset path is compared
    finally:
        coll.close()
        for env in envs.values():
            env.close()


def _net():
    return make_config(PRESETS["mini"], tasks=TASKS).net


@pytest.mark.slow
@pytest.mark.sim
def test_a_killed_worker_ends_the_epoch_with_one_line():
    """A worker killed mid-epoch (SIGKILL) is reported by the learner waiting for its step, as
    one line naming the dead worker, and the pool is gone."""
    _, _, coll = _setup(workers=2)
    try:
        coll.start(1, 50, 0, {"mw": 1, "fk": 2}, tag=0)
        coll.take(0)
        os.kill(coll._pool._procs[1].pid, signal.SIGKILL)
        with pytest.raises(SalctlError, match=r"^collector worker failed: collector worker \d+ died"):
            for t in range(1, 50):
                coll.publish(t, tag=0)
                coll.take(t)
        assert len(coll._pool) == 0
    finally:
        coll.close()


@pytest.mark.slow
@pytest.mark.sim
def test_a_worker_stopped_for_two_seconds_is_waited_for(monkeypatch):
    """SIGSTOP of one worker for 2 s (a suspend, Ctrl-Z then fg) while the other hands in its
    steps: the epoch goes on; the other worker's end-of-epoch answer waiting is no failure."""
    _, _, coll = _setup(workers=2)
    try:
        coll.start(1, 6, 0, {"mw": 1, "fk": 2}, tag=0)
        coll.take(0)
        for t in range(1, 5):
            coll.publish(t, tag=0)
            coll.take(t)
        # Stopped before the last step: the other worker hands it in and answers the epoch's
        # end while the learner still waits.
        pid = coll._pool._procs[1].pid
        os.kill(pid, signal.SIGSTOP)
        wake = threading.Timer(2.0, os.kill, (pid, signal.SIGCONT))
        wake.start()
        start = time.monotonic()
        try:
            coll.publish(5, tag=0)
            coll.take(5)
        finally:
            wake.join()
            os.kill(pid, signal.SIGCONT)
        assert time.monotonic() - start >= 1.9  # it did wait for the stopped worker
        coll.finish()
    finally:
        coll.close()


@pytest.mark.slow
@pytest.mark.sim
def test_a_living_worker_that_stops_answering_fails_the_epoch_by_name():
    _, _, coll = _setup(workers=2, tasks=FAST, stall_s=1.0)
    pid = coll._pool.pid(0)
    try:
        coll.start(1, 50, 0, {"mw": 1, "fk": 2}, tag=0)
        coll.take(0)
        os.kill(pid, signal.SIGSTOP)
        coll.publish(1, tag=0)
        with pytest.raises(SalctlError, match=rf"^collector worker failed: collector worker 0 \(pid {pid}\) "
                                              r"handed in no transition of step 1 for 1 s$"):
            coll.take(1)
    finally:
        os.kill(pid, signal.SIGCONT)
        coll.close()


@pytest.mark.slow
@pytest.mark.sim
def test_a_set_up_that_fails_leaves_no_shared_memory_threads_or_processes(tmp_path, monkeypatch):
    """A worker that cannot start fails the run in one line; the run's shared memory is
    unlinked, its worker processes are gone and torch has its threads back."""
    import multiprocessing as mp
    from multiprocessing import shared_memory

    from salctl.training import Trainer
    from salctl.workers import WorkerPool

    # The segments this run creates, by name: other processes (a parallel test run) make their
    # own, so the whole of /dev/shm is no measure.
    made: list[str] = []

    class Recorded(shared_memory.SharedMemory):
        def __init__(self, name=None, create=False, size=0, **kw):
            super().__init__(name, create, size, **kw)
            if create:
                made.append(self.name)

    monkeypatch.setattr(shared_memory, "SharedMemory", Recorded)
    real = WorkerPool.replies

    def refuse(self):
        real(self)  # every worker ready, then one reports it could not build its simulators
        self.fail("RuntimeError: no MuJoCo for worker 1")

    monkeypatch.setattr(WorkerPool, "replies", refuse)
    cfg = make_config(PRESETS["mini"], tasks=FAST)
    import dataclasses

    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, collector="decoupled", workers=2))
    threads = torch.get_num_threads()
    trainer = Trainer(plan_run(cfg, "cpu"), tmp_path / "run")
    with pytest.raises(SalctlError, match="^collector worker failed: RuntimeError: no MuJoCo"):
        trainer.run()
    assert made  # the run did make its segments before it failed
    assert not [n for n in made if os.path.exists(f"/dev/shm/{n.lstrip('/')}")]
    assert torch.get_num_threads() == threads
    assert not [c for c in mp.active_children() if c.is_alive()]


def test_weights_are_loaded_only_into_an_actor_of_the_same_layout():
    from salctl.decoupled import check_layout, layout

    cfg = make_config(PRESETS["mini"], tasks=TASKS)
    plan = plan_run(cfg, "cpu")
    specs = tuple(plan.domains)
    a = Actor(specs, plan.num_ids, cfg.arch, cfg.net, torch.Generator().manual_seed(1))
    check_layout(Actor(specs, plan.num_ids, cfg.arch, cfg.net, torch.Generator()), layout(a))
    import dataclasses

    wider = dataclasses.replace(cfg.net, latent_dim=cfg.net.latent_dim + 1)
    b = Actor(specs, plan.num_ids, cfg.arch, wider, torch.Generator())
    with pytest.raises(SalctlError, match="^a worker's actor differs from the learner's: "):
        check_layout(b, layout(a))
