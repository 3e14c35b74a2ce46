"""The one rule for salctl's thread counts (`salctl.threads`) and where it is kept."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from salctl import threads


@pytest.mark.parametrize(
    ("cores", "load", "simulators", "expected"),
    [
        (2, 0.0, 0, 2),     # an idle machine: every core
        (2, 0.4, 0, 2),     # less than half a core busy: still free
        (2, 0.6, 0, 1),     # about one core busy
        (2, 2.05, 0, 1),    # every core busy: at least one
        (2, 7.0, 0, 1),
        (16, 3.4, 0, 13),   # three cores busy
        (16, 3.5, 0, 12),
        (16, None, 0, 16),  # no load average: taken as idle
        (16, float("nan"), 0, 16),
        (16, -1.0, 0, 16),
        (16, 0.0, 1, 1),    # simulators beside the learner: one thread, however idle
        (2, 0.0, 2, 1),
        (1, 0.0, 0, 1),
        (0, 0.0, 0, 1),     # never below one
    ],
)
def test_the_rule(cores, load, simulators, expected):
    assert threads.choose(cores, load, simulators) == expected


def test_never_more_than_the_cores_or_fewer_than_one():
    for cores in range(1, 9):
        for load in (0.0, 0.5, 1.0, 3.3, 100.0):
            n = threads.choose(cores, load)
            assert 1 <= n <= cores


def test_pick_reads_this_machine_and_keeps_under_the_ceiling(monkeypatch):
    monkeypatch.setattr(threads, "cores", lambda: 8)
    monkeypatch.setattr(threads, "load_1min", lambda: 2.0)
    assert threads.pick() == 6
    assert threads.pick(ceiling=3) == 3
    assert threads.pick(simulators=1) == 1
    assert threads.pick(ceiling=0) == 1


def test_the_simulator_pools_of_a_run():
    from salctl.config import TrainConfig

    t = TrainConfig()
    assert threads.simulator_pools(dataclasses.replace(t, collector="inline", evaluator="inline")) == 0
    assert threads.simulator_pools(dataclasses.replace(t, collector="decoupled", evaluator="inline")) == 1
    assert threads.simulator_pools(dataclasses.replace(t, collector="inline", evaluator="parallel")) == 1
    assert threads.simulator_pools(dataclasses.replace(t, collector="parallel", evaluator="parallel")) == 2


def test_cores_are_the_affinity_of_this_process():
    import os

    if hasattr(os, "sched_getaffinity"):
        assert threads.cores() == len(os.sched_getaffinity(0))
    assert threads.cores() >= 1


def test_limited_sets_the_pools_and_gives_torch_its_threads_back():
    from threadpoolctl import threadpool_info

    before = torch.get_num_threads()
    with threads.limited(1) as n:
        assert n == 1 and torch.get_num_threads() == 1
        assert all(p["num_threads"] == 1 for p in threadpool_info())
    assert torch.get_num_threads() == before


def test_a_run_keeps_the_threads_it_started_with(tmp_path, monkeypatch):
    """The learner takes the rule's threads at its start; they go into its checkpoints, a
    resume takes them again whatever the load then, and torch has its own back after."""
    import toy_domain
    from test_training import ALIGN, Stop, stop_after, toy_config

    from salctl.envs.registry import DOMAINS
    from salctl.plan import plan_run
    from salctl.training import Trainer, checkpoints

    monkeypatch.setitem(DOMAINS, "toy", toy_domain.DOMAIN)
    monkeypatch.setattr(threads, "cores", lambda: 2)
    monkeypatch.setattr(threads, "load_1min", lambda: 1.0)  # one core busy: the rule says 1
    before = torch.get_num_threads()
    torch.set_num_threads(2)  # the process may have 2: the rule decides
    try:
        seen = []
        cut = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), tmp_path / "cut")
        first: list = []
        on_epoch = stop_after(cut, 1, first)
        with pytest.raises(Stop):
            cut.run(on_epoch=lambda rec: (seen.append(torch.get_num_threads()), on_epoch(rec)))
        assert cut.torch_threads == 1 and seen == [1]
        assert torch.get_num_threads() == 2  # given back
        saved = torch.load(checkpoints(tmp_path / "cut")[-1], weights_only=False)
        assert saved["torch_threads"] == 1

        monkeypatch.setattr(threads, "load_1min", lambda: 0.0)  # idle now: the rule says 2
        resumed = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), tmp_path / "cut")
        resumed.resume()
        seen.clear()
        resumed.run(on_epoch=lambda rec: seen.append(torch.get_num_threads()))
        assert resumed.torch_threads == 1 and set(seen) == {1}

        fresh = Trainer(plan_run(toy_config(), "cpu", ALIGN.ids), tmp_path / "fresh")
        try:
            fresh._open_envs()  # a new run: the rule, now
            assert fresh.torch_threads == 2 and torch.get_num_threads() == 2
        finally:
            fresh.close()
        monkeypatch.setattr(threads, "cores", lambda: 16)

        class NoWorkers:  # the evaluator's processes do not know the toy domain
            def __init__(self, *a, **kw):
                pass

            def close(self):
                pass

        import salctl.evaluation

        monkeypatch.setattr(salctl.evaluation, "ParallelEvaluator", NoWorkers)
        par = Trainer(plan_run(toy_config(evaluator="parallel"), "cpu", ALIGN.ids), tmp_path / "par")
        try:
            par._open_envs()  # evaluation workers beside the learner: one thread
            assert par.torch_threads == 1 and torch.get_num_threads() == 1
        finally:
            par.close()
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
