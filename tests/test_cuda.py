"""The CUDA path (``--device cuda``): a paper-size learner resumed from its checkpoint, a
`Trainer` run stopped and resumed, compiled against eager updates, and inline against parallel
evaluation. Every test is skipped where torch sees no CUDA device; bench/gpu.sh runs them on a
GPU machine (the ones without ``compiled`` in their names first: they compile nothing).

Tolerances. The eager CUDA learner is deterministic: its scatter-adds (the backward passes of
the per-task gathers and of the temperature lookup) run through PyTorch's sorted, deterministic
CUDA kernels, and cuBLAS sums a product of one shape on one device in one order, so an eager
run resumed from its checkpoint must continue bit for bit. A compiled learner is held to float
tolerance where its kernels may differ from eager ones (other summation orders), and to bit
equality only where nothing can differ: the forward passes of one state. Inductor lowers the
temperatures' scatter-add (the backward pass of ``log_alpha[gidx]`` in `salctl.sac`'s
``_alpha_loss``) to atomic adds, whose float sums depend on the order the threads arrive in,
so two compiled CUDA runs may part in the last bit after their first temperature step; the
compiled tests record whether they stayed bitwise equal (junit properties) and assert the
tolerance. With Adam, a gradient element that is rounding noise near zero becomes a step of
about ``lr`` whatever its size, so a few elements of a few steps may part by up to a few ``lr``
while all others agree to ``RTOL``/``ATOL`` (`assert_adam_close`).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import torch

from salctl.buffers import Batch
from salctl.observers import run_observers
from salctl.sac import MultiTaskSAC

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")

# torch.compile's own tracing calls a deprecated torch.jit API: that warning only.
pytestmark = pytest.mark.filterwarnings(
    "ignore:`torch.jit.script_method` is deprecated:DeprecationWarning"
)

RTOL, ATOL = 1e-4, 1e-6
"""Parameters of a compiled learner against an eager one: within 1e-4 relative (1e-6 absolute
near zero), as tests/test_compile.py holds them on the CPU, but for `LOOSE_SHARE` of them."""
LOOSE_SHARE = 1e-3
"""The share of learned elements allowed outside ``RTOL``/``ATOL`` (each within `ADAM_STEPS`
steps of ``lr``): the rounding-noise gradients Adam turns into whole steps."""
ADAM_STEPS = 4.0
"""Adam moves an element by at most about ``lr * (1 - beta1) / sqrt(1 - beta2)`` (3.2 ``lr``
with torch's defaults) per step; 4 per step bounds the difference of any element."""
STATS_REL = 1e-3
"""The learner's statistics of a step taken from states that already differ by the above."""


# ------------------------------------------------------------------------------ helpers

def paper_plan():
    """The ``paper`` preset on all twenty tasks: its networks (3 + 6 + 3 layers of 400,
    critics 3 x 400), its batch (1280 per domain) and per-domain steps."""
    from salctl.plan import plan_run
    from salctl.presets import PRESETS, make_config

    return plan_run(make_config(PRESETS["paper"]), "cuda")


def paper_learner(plan, compile: str, seed: int = 0) -> MultiTaskSAC:
    cfg = plan.config
    sac = dataclasses.replace(cfg.sac, compile=compile)
    return MultiTaskSAC(plan.domains, plan.num_ids, cfg.arch, cfg.net, sac, "cuda", seed)


def paper_batches(plan, count: int, seed: int = 0) -> list[dict[str, Batch]]:
    """``count`` batches of the preset's size per domain, random, grouped by task (the shapes
    and dtypes bench/update.py times, so either warms the compile cache for the other)."""
    rng = np.random.default_rng(seed)
    n = plan.config.sac.batch_size
    out = []
    for _ in range(count):
        one = {}
        for d in plan.domains:
            one[d.name] = Batch(
                obs=rng.standard_normal((n, d.obs_dim)).astype(np.float32),
                action=rng.uniform(-1, 1, (n, d.action_dim)).astype(np.float32),
                reward=rng.standard_normal(n).astype(np.float32),
                next_obs=rng.standard_normal((n, d.obs_dim)).astype(np.float32),
                terminated=(rng.random(n) < 0.05).astype(np.float32),
                task_idx=np.repeat(np.arange(d.n_tasks), n // d.n_tasks),
            )
        out.append(one)
    return out


def flat(x, prefix: str = "") -> dict:
    """Every leaf of a (nested) state dict by its path: tensors on the CPU, arrays as arrays."""
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            out.update(flat(v, f"{prefix}{k}."))
        return out
    if isinstance(x, list | tuple):
        out = {}
        for i, v in enumerate(x):
            out.update(flat(v, f"{prefix}{i}."))
        return out
    if isinstance(x, torch.Tensor):
        return {prefix[:-1]: x.detach().cpu().clone()}
    return {prefix[:-1]: x}


def state_of(agent: MultiTaskSAC) -> dict:
    """The learner's whole resumable state, flattened (weights, targets, temperatures, every
    optimizer's moments and steps, both generators, the counters)."""
    return flat(agent.state_dict())


def differences(a: dict, b: dict) -> list[str]:
    """The paths where two flattened states differ in the least bit (or in structure)."""
    if a.keys() != b.keys():
        return [f"keys: {sorted(a.keys() ^ b.keys())[:5]}"]
    bad = []
    for k, v in a.items():
        w = b[k]
        if isinstance(v, torch.Tensor):
            same = isinstance(w, torch.Tensor) and v.dtype == w.dtype and torch.equal(v, w)
        elif isinstance(v, np.ndarray):
            same = np.array_equal(v, w)
        else:
            same = v == w
        if not same:
            bad.append(k)
    return bad


def learned(agent: MultiTaskSAC) -> dict[str, torch.Tensor]:
    """Every learned tensor by name, on the CPU."""
    out = {}
    for part in ("actor", "critics", "critic_targets", "log_alpha"):
        out.update({f"{part}.{k}": v.detach().cpu().clone()
                    for k, v in getattr(agent, part).state_dict().items()})
    return out


def max_difference(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a)


def assert_adam_close(got: dict[str, torch.Tensor], want: dict[str, torch.Tensor], lr: float,
                      steps: int) -> None:
    """``got`` within ``RTOL``/``ATOL`` of ``want`` but for at most `LOOSE_SHARE` of all
    elements, each of those within ``ADAM_STEPS * lr * steps`` (the module docstring)."""
    loose = total = 0
    worst = ("", 0.0)
    for k, w in want.items():
        g = got[k]
        assert g.shape == w.shape, k
        d = (g.double() - w.double()).abs()
        loose += int((d > ATOL + RTOL * w.double().abs()).sum())
        total += d.numel()
        if d.numel() and float(d.max()) > worst[1]:
            worst = (k, float(d.max()))
    bound = ADAM_STEPS * lr * steps + ATOL
    assert worst[1] <= bound, f"{worst[0]} differs by {worst[1]:.3g} > {bound:.3g}"
    assert loose <= LOOSE_SHARE * total, (
        f"{loose} of {total} elements outside rtol {RTOL} / atol {ATOL} (worst: {worst[0]}, "
        f"{worst[1]:.3g})")


@pytest.fixture
def fresh_dynamo():
    """A compiled test starts and ends with torch.compile's in-process caches empty, so the
    learners of earlier tests count toward no recompile limit (past it dynamo would quietly run
    eagerly); the compile cache on disk stays."""
    torch._dynamo.reset()
    yield
    torch._dynamo.reset()


def _graphs() -> int:
    from torch._dynamo.utils import counters

    return int(counters["stats"]["unique_graphs"])


# ------------------------------------------------------------------------------ (a) resume

@needs_cuda
def test_paper_size_update_resumes_exactly_on_cuda(tmp_path):
    """A paper-size eager learner on CUDA, checkpointed after two real-size updates (torch.save,
    torch.load as a checkpoint is) and resumed into a learner of another seed, continues as the
    uninterrupted one bit for bit: every statistic, weight, target, temperature, Adam moment
    and generator. A second learner of the same seed takes the same first steps (CUDA is
    deterministic here, so the resume check has teeth)."""
    plan = paper_plan()
    batches = paper_batches(plan, 4)
    a, twin = paper_learner(plan, "off"), paper_learner(plan, "off")
    assert not a.compiled
    start = learned(a)
    stats = [a.update(b) for b in batches[:2]]
    assert [twin.update(b) for b in batches[:2]] == stats
    path = tmp_path / "learner.pt"
    torch.save(a.state_dict(), path)
    assert differences(state_of(twin), state_of(a)) == []
    stats += [a.update(b) for b in batches[2:]]

    resumed = paper_learner(plan, "off", seed=7)
    resumed.load_state_dict(torch.load(path, weights_only=False))
    assert [resumed.update(b) for b in batches[2:]] == stats[2:]
    assert differences(state_of(resumed), state_of(a)) == []
    now = learned(a)
    assert [k for k in now if torch.equal(now[k], start[k])] == []  # every tensor moved
    assert a.updates == resumed.updates == 4
    assert all(torch.isfinite(v).all() for v in learned(a).values())


@needs_cuda
def test_a_trainer_run_on_cuda_resumes_exactly(tmp_path, monkeypatch):
    """A `Trainer` run on CUDA (eager learner) stopped after its first epoch, its checkpoint
    read back the way ``salctl runs resume`` reads it (`Trainer.resume`, the tensors mapped to
    the run's device), ends with the records of an uninterrupted run. On a fake point-mass
    domain (tests/toy_domain.py), so it needs no simulator."""
    pytest.importorskip("gymnasium")
    import toy_domain

    from salctl.alignments import Alignment
    from salctl.config import NetConfig, RunConfig, SACConfig, TrainConfig
    from salctl.envs.registry import DOMAINS
    from salctl.plan import plan_run
    from salctl.training import Trainer

    monkeypatch.setitem(DOMAINS, "toy", toy_domain.DOMAIN)
    align = Alignment("toy", "mem", {"toy/left": 0, "toy/right": 1, "toy/up": 1})
    cfg = RunConfig(
        arch="sal", alignment="toy", tasks=tuple(f"toy/{t}" for t in toy_domain.TASKS), seed=3,
        preset="test",
        net=NetConfig(translation_hidden=(16,), latent_dim=16, trunk_hidden=(16,),
                      head_hidden=(16,), critic_hidden=(16,)),
        sac=SACConfig(batch_size=24, compile="off"),
        train=TrainConfig(epochs=3, steps_per_epoch=12, warmup_steps=6, buffer_capacity=20,
                          eval_episodes=2, max_episode_steps=5, latent_states=3),
    )
    strip = lambda recs: [dataclasses.replace(r, wall_time_s=0.0) for r in recs]  # noqa: E731
    full = Trainer(plan_run(cfg, "cuda", align.ids), tmp_path / "full")
    assert str(full.learner.device).startswith("cuda")
    full_recs = strip(full.run())
    assert full_recs[-1].gradient_steps > 0

    class Stop(Exception):
        pass

    first = []

    def stop_after_first(rec):
        first.append(rec)
        trainer.save_checkpoint()
        raise Stop

    trainer = Trainer(plan_run(cfg, "cuda", align.ids), tmp_path / "cut")
    with pytest.raises(Stop):
        trainer.run(on_epoch=stop_after_first)
    resumed = Trainer(plan_run(cfg, "cuda", align.ids), tmp_path / "cut")
    assert resumed.resume().name == "checkpoint-0001.pt"
    assert strip(first + resumed.run()) == full_recs


# ------------------------------------------------------------------------------ compiled

@needs_cuda
def test_compiled_paper_size_update_resumes_on_cuda(tmp_path, record_property, fresh_dynamo):
    """A paper-size compiled learner (``sac.compile: auto`` on CUDA) resumed from its
    checkpoint: its first step after the resume computes the same critic loss, Q values,
    temperatures, entropy and temperature loss bit for bit (forward passes of one state), and
    the two continue to the tolerance of the module docstring. Recorded: the first compiled
    update's seconds (the compile), and whether the resumed learner stayed bitwise equal."""
    plan = paper_plan()
    batches = paper_batches(plan, 4)
    a = paper_learner(plan, "auto")
    assert a.compiled
    graphs = _graphs()
    t0 = time.perf_counter()
    a.update(batches[0])
    torch.cuda.synchronize()
    record_property("first_compiled_update_s", round(time.perf_counter() - t0, 1))
    assert _graphs() > graphs  # compiled, not quietly eager
    a.update(batches[1])
    path = tmp_path / "learner.pt"
    torch.save(a.state_dict(), path)
    resumed = paper_learner(plan, "auto", seed=7)
    resumed.load_state_dict(torch.load(path, weights_only=False))
    sa = [a.update(b) for b in batches[2:]]
    sr = [resumed.update(b) for b in batches[2:]]
    for k in ("critic_loss", "q", "alpha", "entropy", "alpha_loss"):
        assert sr[0][k] == sa[0][k], k
    assert sr == [pytest.approx(s, rel=STATS_REL, abs=ATOL) for s in sa]
    diff = differences(state_of(resumed), state_of(a))
    record_property("bitwise_after_resume", not diff)
    record_property("parted_tensors", len(diff))
    record_property("max_difference", max_difference(learned(resumed), learned(a)))
    assert torch.equal(resumed._update_gen.get_state(), a._update_gen.get_state())
    assert_adam_close(learned(resumed), learned(a), plan.config.sac.actor_lr, 2)


@needs_cuda
def test_compiled_and_eager_updates_agree_on_cuda(record_property, fresh_dynamo):
    """Compiled (``sac.compile: on``) and eager paper-size updates on CUDA from one seed: the
    same actions before any step, the first step's statistics within ``RTOL`` (one state,
    other kernels), the next ones within `STATS_REL`, the same generator states (the noise is
    drawn outside the compiled code), and every learned tensor within the tolerance of the
    module docstring after three steps. Also acts on ten rows per domain, the loop's shape,
    so the compile cache holds what bench/loop.py will ask for."""
    plan = paper_plan()
    batches = paper_batches(plan, 3, seed=1)
    eager, comp = paper_learner(plan, "off"), paper_learner(plan, "on")
    assert comp.compiled and not eager.compiled
    rng = np.random.default_rng(2)
    obs = {d.name: rng.standard_normal((d.n_tasks, d.obs_dim)).astype(np.float32)
           for d in plan.domains}
    for d in plan.domains:
        idx = np.arange(d.n_tasks)
        for det in (True, False):
            np.testing.assert_allclose(comp.act(d.name, obs[d.name], idx, det),
                                       eager.act(d.name, obs[d.name], idx, det),
                                       rtol=RTOL, atol=1e-5, err_msg=f"{d.name} {det}")
    graphs = _graphs()
    t0 = time.perf_counter()
    for s, b in enumerate(batches):
        se, sc = eager.update(b), comp.update(b)
        if s == 0:
            torch.cuda.synchronize()
            record_property("first_compiled_update_s", round(time.perf_counter() - t0, 1))
        assert sc == pytest.approx(se, rel=RTOL if s == 0 else STATS_REL, abs=ATOL), s
    assert _graphs() > graphs
    assert torch.equal(comp._update_gen.get_state(), eager._update_gen.get_state())
    assert torch.equal(comp._act_gen.get_state(), eager._act_gen.get_state())
    assert comp.samples.tolist() == eager.samples.tolist() and comp.updates == eager.updates
    got, want = learned(comp), learned(eager)
    record_property("max_difference", max_difference(got, want))
    assert_adam_close(got, want, plan.config.sac.actor_lr, len(batches))
    for d in plan.domains:
        np.testing.assert_allclose(
            comp.act(d.name, obs[d.name], np.arange(d.n_tasks), True),
            eager.act(d.name, obs[d.name], np.arange(d.n_tasks), True), rtol=0, atol=1e-3)


# ------------------------------------------------------------------------------ (c) evaluation

@needs_cuda
def test_inline_and_parallel_evaluation_give_the_same_records_on_cuda(tmp_path):
    """A tiny run on CUDA evaluated inline (on a CPU copy of the actor, `Trainer._submit`) and
    one evaluated by the parallel evaluator (CPU actors in worker processes, the weights sent as
    arrays) give the same records, bit for bit: both act with one thread on the same CPU from
    the same float32 weights, one row at a time, and stochastic evaluation draws its noise per
    episode (salctl/evaluation.py). The learner is eager, so both runs train alike (checked
    first: a difference there would not be the evaluators')."""
    for mod in ("mujoco", "metaworld", "gymnasium_robotics"):
        pytest.importorskip(mod)
    from salctl.alignments import load_alignment
    from salctl.plan import plan_run
    from salctl.presets import PRESETS
    from salctl.training import Trainer

    base = PRESETS["mini"]
    cfg = dataclasses.replace(
        base, tasks=("mw/reach-v3", "mw/push-v3", "fk/microwave"), alignment="manual",
        sac=dataclasses.replace(base.sac, compile="off"),
        train=dataclasses.replace(base.train, eval_episodes=3, max_episode_steps=12,
                                  steps_per_epoch=15, warmup_steps=5, latent_states=4,
                                  eval_deterministic=False),
    )

    def run(c, name):
        trainer = Trainer(plan_run(c, "cuda", load_alignment("manual").ids), tmp_path / name)
        assert str(trainer.learner.device).startswith("cuda")
        records, latents = [], {}
        trainer.run(on_epoch=records.append,
                    on_artifact=lambda epoch, kind, p, meta: latents.__setitem__(
                        epoch, dict(np.load(p))), observers=run_observers())
        return [dataclasses.replace(r, wall_time_s=0.0) for r in records], latents

    inline, lat_inline = run(cfg, "inline")
    par, lat_par = run(dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, evaluator="parallel", eval_workers=3)), "parallel")
    assert [r.stats for r in par] == [r.stats for r in inline]  # trained alike
    assert par == inline
    returns = [t.mean_return for r in inline for t in r.tasks]
    assert len(set(returns)) == len(returns)  # real episodes, not a constant
    assert sorted(lat_par) == sorted(lat_inline) == [1, 2]
    for e in lat_inline:
        for k in ("translation", "trunk"):
            np.testing.assert_array_equal(lat_par[e][k], lat_inline[e][k])
