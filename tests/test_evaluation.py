"""Evaluation in worker processes on a policy snapshot (salctl/evaluation.py): the same records
as the inline evaluation, overlapped with the next epoch, and an exact resume when a run stops
with an evaluation due."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest
import torch

from salctl.alignments import load_alignment
from salctl.errors import SalctlError
from salctl.evaluation import deal_units
from salctl.observers import run_observers
from salctl.plan import DomainSpec, plan_run
from salctl.presets import PRESETS
from salctl.training import Trainer, checkpoints

TASKS = ("mw/reach-v3", "mw/push-v3", "fk/microwave")


def config(**train):
    base = PRESETS["mini"]
    return dataclasses.replace(
        base, tasks=TASKS, alignment="manual",
        train=dataclasses.replace(base.train, eval_episodes=3, max_episode_steps=12,
                                  steps_per_epoch=15, warmup_steps=5, latent_states=4, **train),
    )


def run(cfg, path, on_epoch=None):
    trainer = Trainer(plan_run(cfg, "cpu", load_alignment("manual").ids), path)
    trainer.resume()
    records, latents = [], {}

    def on_artifact(epoch, kind, p, meta):
        latents[epoch] = dict(np.load(p))

    trainer.run(on_epoch=on_epoch or records.append, on_artifact=on_artifact,
                observers=run_observers())
    return records, latents


def strip(records):
    return [dataclasses.replace(r, wall_time_s=0.0) for r in records]


def test_deal_units_covers_every_episode_once_in_balanced_contiguous_shares():
    mw = DomainSpec("mw", 39, 4, 3, tuple(f"mw/t{i}" for i in range(10)), tuple(range(10)))
    fk = DomainSpec("fk", 62, 9, 3, tuple(f"fk/t{i}" for i in range(10)), tuple(range(10, 20)))
    for workers in (1, 2, 3, 16, 64):
        shares = deal_units([mw, fk], 7, workers)
        assert len(shares) <= workers
        seen = [(u.domain_index, u.task_index, e) for s in shares for u in s
                for e in range(u.first, u.first + u.count)]
        assert sorted(seen) == [(d, t, e) for d in (0, 1) for t in range(10) for e in range(7)]
        assert seen == sorted(seen)  # contiguous, in the run's order
        cost = [sum(u.count * (5 if u.domain_index else 1) for u in s) for s in shares]
        assert max(cost) - min(cost) <= 5 * 2  # within two kitchen episodes of each other


@pytest.mark.slow
def test_parallel_evaluation_gives_the_inline_records(tmp_path):
    """Three workers, the kitchen task's episodes split between two of them, and stochastic
    evaluation (each episode's noise its own): the inline run's records and latents."""
    inline, lat_inline = run(config(eval_deterministic=False), tmp_path / "inline")
    par, lat_par = run(config(eval_deterministic=False, evaluator="parallel", eval_workers=3),
                       tmp_path / "par")
    assert strip(par) == strip(inline)
    returns = [t.mean_return for r in inline for t in r.tasks]
    assert len(set(returns)) == len(returns)  # real episodes, not a constant
    assert sorted(lat_par) == sorted(lat_inline) == [1, 2]
    for e in lat_inline:
        for k in ("translation", "trunk"):
            np.testing.assert_array_equal(lat_par[e][k], lat_inline[e][k])


@pytest.mark.slow
def test_a_run_stopped_with_an_evaluation_due_resumes_exactly(tmp_path):
    cfg = config(evaluator="parallel", eval_workers=2, epochs=3)
    # The uninterrupted run evaluates without overlap in one worker: neither changes a record.
    full, _ = run(config(evaluator="parallel", eval_workers=1, eval_overlap=False, epochs=3),
                  tmp_path / "full")

    class Stop(Exception):
        pass

    def stop(rec):
        raise Stop  # epoch 1's record, sent while epoch 2 trained: lost with the process

    with pytest.raises(Stop):
        run(cfg, tmp_path / "cut", on_epoch=stop)
    # Epoch 1's checkpoint was written before its evaluation was in: it owes that evaluation.
    assert [p.name for p in checkpoints(tmp_path / "cut")] == ["checkpoint-0001.pt"]
    resumed = Trainer(plan_run(cfg, "cpu", load_alignment("manual").ids), tmp_path / "cut")
    resumed.resume()
    assert (resumed.epoch, resumed.recorded_epoch) == (1, 0)
    rest = []
    resumed.run(on_epoch=rest.append)
    assert strip(rest) == strip(full)
    assert resumed.recorded_epoch == resumed.epoch == 3


def test_unknown_evaluator_is_refused():
    with pytest.raises(SalctlError, match="train.evaluator"):
        plan_run(config(evaluator="gpu"), "cpu", load_alignment("manual").ids)


@pytest.mark.slow
@pytest.mark.sim
def test_an_overlapping_evaluator_works_in_the_background():
    """Workers of an evaluation that overlaps training run at lower priority, so training keeps
    the cores; others at the parent's."""
    import os

    from salctl.evaluation import BACKGROUND_NICE, ActorRecipe, ParallelEvaluator

    plan = plan_run(config(), "cpu", load_alignment("manual").ids)
    cfg = plan.config
    recipe = ActorRecipe(tuple(plan.domains), plan.num_ids, cfg.arch, cfg.net)
    mine = os.getpriority(os.PRIO_PROCESS, 0)
    for background, want in ((True, min(19, mine + BACKGROUND_NICE)), (False, mine)):
        ev = ParallelEvaluator(recipe, 1, 0, 2, background=background)
        try:
            assert [os.getpriority(os.PRIO_PROCESS, p.pid) for p in ev._pool._procs] == [want] * 2
        finally:
            ev.close()


def test_seed_streams_differ_in_the_number_of_parts():
    from salctl.evaluation import seed_of

    # A SeedSequence alone ignores trailing zeros: (s, 6, u) would be (s, 6, u, 0)'s stream.
    assert seed_of(3, 6, 5) != seed_of(3, 6, 5, 0)
    assert seed_of(3, 6, 5) == seed_of(3, 6, 5)
    assert len({seed_of(3, tag, 1, 0) for tag in range(1, 10)}) == 9


class _Zero(torch.nn.Module):
    """An actor whose mean action is zero: evaluation's call, nothing learned."""

    def __init__(self, specs):
        super().__init__()
        self.dims = {s.name: s.action_dim for s in specs}
        self.anchor = torch.nn.Parameter(torch.zeros(()))

    def forward(self, batches):
        return [(torch.zeros(len(o), self.dims[n]), torch.zeros(len(o), self.dims[n]))
                for n, o, _t in batches]


class _Starts(gymnasium.Wrapper):
    """Keeps the observation of every reset, and every action taken."""

    def __init__(self, env):
        super().__init__(env)
        self.starts, self.actions = [], []

    def step(self, action):
        self.actions.append(np.asarray(action).copy())
        return self.env.step(action)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        self.starts.append(np.asarray(obs).copy())
        return obs, info


def _starts(tasks, key, by_place, deterministic=True):
    """The start observations of ``key``'s evaluation episodes (2 epochs, 3 episodes) in a run
    of ``tasks``."""
    from salctl.evaluation import EvalSchedule, evaluate_units, open_envs, task_units

    cfg = dataclasses.replace(config(eval_deterministic=deterministic), tasks=tasks)
    specs = list(plan_run(cfg, "cpu", load_alignment("manual").ids).domains)
    units = [u for u in task_units(specs, 3) if specs[u.domain_index].task_keys[u.task_index] == key]
    envs = {k: _Starts(e) for k, e in open_envs(specs, units, cfg.seed).items()}
    try:
        for epoch in (1, 2):
            sched = dataclasses.replace(EvalSchedule.of_epoch(cfg, specs, epoch, by_place),
                                        max_episode_steps=2, keep_states=0)
            evaluate_units(_Zero(specs), specs, units, envs, sched)
        (env,) = envs.values()
        return np.stack(env.starts) if deterministic else (np.stack(env.starts),
                                                            np.stack(env.actions))
    finally:
        for e in envs.values():
            e.close()


@pytest.mark.parametrize("deterministic", [True, False])
def test_a_task_is_evaluated_from_the_same_starts_whichever_domains_share_its_run(deterministic):
    # The kitchen is the first domain of a kitchen-only run and the second of a SAL run: its
    # evaluation episodes must start alike in both, so the two are compared episode for episode.
    alone = _starts(("fk/microwave",), "fk/microwave", False, deterministic)
    shared = _starts(("mw/reach-v3", "fk/microwave"), "fk/microwave", False, deterministic)
    if not deterministic:  # the zero mean's actions are tanh(noise): the noise is the same too
        (alone, noise), (shared, shared_noise) = alone, shared
        assert np.array_equal(noise, shared_noise) and np.abs(noise).max() > 0
        # Another task of the kitchen beside it in the run changes neither.
        _, beside = _starts(("fk/light-switch", "fk/microwave"), "fk/microwave", False, False)
        assert np.array_equal(noise, beside)
    assert len(alone) == 6 and np.array_equal(alone, shared)
    assert not np.array_equal(alone[:3], alone[3:])  # each epoch's episodes start anew
    # Meta-World's start states are its own: its place among the run's domains is the same.
    assert np.array_equal(_starts(("mw/reach-v3",), "mw/reach-v3", False),
                          _starts(("mw/reach-v3", "fk/microwave"), "mw/reach-v3", False))


def test_a_run_recorded_before_keys_its_evaluation_on_the_domain_place():
    from salctl.launch import versions as current
    from salctl.seeds import EVAL_SEEDS, eval_by_place

    assert eval_by_place({"salctl": "0.1.0"}) and eval_by_place(None)
    assert not eval_by_place({**current(), "eval_seeds": EVAL_SEEDS})
    # Resumed so, such a run goes on being evaluated from the starts it was.
    alone = _starts(("fk/microwave",), "fk/microwave", True)
    shared = _starts(("mw/reach-v3", "fk/microwave"), "fk/microwave", True)
    assert not np.array_equal(alone, shared)


def test_a_new_run_records_its_evaluation_seeding(tmp_path):
    from salctl.db import ResultsDB
    from salctl.launch import create_run
    from salctl.seeds import eval_by_place

    with ResultsDB(tmp_path / "r.db") as db:
        run_id = create_run(db, config(), tmp_path / "runs", "cpu")
        assert not eval_by_place(db.get_run(run_id)["versions"])
