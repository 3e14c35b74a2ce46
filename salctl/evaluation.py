"""Evaluation of a policy snapshot: in the training process, or in worker processes.

An evaluation runs ``eval_episodes`` episodes of every task (paper appendix D; the
``train.eval_*`` fields say how). Its result depends only on the actor's weights and the run's
seed, never on which process runs it, how many there are, or what else they evaluate:

- every task is evaluated on its own environment (`salctl.envs.make_env`, seeded as the training
  envs are), episode ``ep`` of a task of domain ``d`` reset with ``episode_seed(seed, epoch, d,
  ep)``, keyed on the domain's name (`salctl.seeds.domain_key`), not its place among the run's
  domains: a task's evaluation episodes start from the same states whichever domains share
  its run, so single-domain and SAL runs of one seed are compared episode for episode;
- every action is computed for one task's observation alone (a forward pass of one row: on a
  CPU the rows of a batched matrix product can differ from it in the last bit, so the batch a
  task would share with others must not matter);
- a stochastic evaluation (``eval_deterministic: false``) draws its noise from a generator of
  its own per (epoch, task, episode), keyed on the task's name, not from the learner's;
- with ``stop_at_success`` (``train.eval_stop_at_success``, the default) an episode stops
  counting at its first success: its return is the sum up to and including that step.

`evaluate_units` is that computation for a list of ``(task, first episode, episodes)`` units;
`ParallelEvaluator` runs it in ``eval_workers`` processes, each with its own environments and a
CPU copy of the actor that receives the snapshot's weights with each request. `submit` returns
at once, so the next epoch's training overlaps the evaluation (``train.eval_overlap``), and
`collect` returns the same result an inline evaluation would have given. Work is dealt in
contiguous runs of episodes weighted by the domain's step cost, so each worker builds the
environments of few tasks.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from salctl.acting import action
from salctl.records import TaskEpoch
from salctl.seeds import domain_key, seed_of
from salctl.specs import DomainSpec, task_offsets
from salctl.workers import WorkerPool, report_failure, serve

__all__ = ["EvalSchedule", "EvalResult", "InlineEvaluator", "ParallelEvaluator", "deal_units",
           "episode_seed", "evaluate_units", "noise_seed", "open_evaluator", "seed_of",
           "task_units"]

def episode_seed(seed: int, epoch: int, domain: str, episode: int, *,
                 place: int | None = None) -> int:
    """Reset seed of evaluation episode ``episode`` of every task of domain ``domain`` after
    epoch ``epoch``. ``place``: the domain's index among the run's domains, which a run recorded
    before evaluation was keyed on names (`salctl.seeds.eval_by_place`) used instead."""
    return seed_of(seed, 4, epoch, domain_key(domain) if place is None else place, episode)


def noise_seed(seed: int, epoch: int, task: str, episode: int, *,
               place: int | None = None) -> int:
    """Seed of the action noise of a stochastic evaluation's episode ``episode`` of ``task`` (its
    key, ``domain/name``: whatever other tasks the run trains). ``place``: as for
    `episode_seed`, but the task's global index (`salctl.specs.task_offsets` plus its index in
    its domain), which such a run used."""
    return seed_of(seed, 5, epoch, domain_key(task) if place is None else place, episode)


@dataclass(frozen=True)
class EvalSchedule:
    """What one evaluation does (from the run's ``train`` fields) and for which epoch."""

    seed: int
    epoch: int
    episodes: int
    max_episode_steps: int
    """At most this many steps per episode; each domain's own length (its spec's) ends it too."""
    goals: str
    deterministic: bool
    stop_at_success: bool
    keep_states: int
    """States of episode 0 kept per task for the latents (0: none)."""
    by_place: bool = False
    """Seeds keyed on the domain's place among the run's (a run recorded before they were keyed
    on its name: `salctl.seeds.eval_by_place`)."""

    @classmethod
    def of_epoch(cls, cfg, specs: Sequence[DomainSpec], epoch: int,
                 by_place: bool = False) -> EvalSchedule:
        """The evaluation after epoch ``epoch`` of a run of config ``cfg`` (a
        `salctl.config.RunConfig`): its ``train`` fields, and the states of the latents kept
        after the first and the last epoch."""
        t = cfg.train
        longest = max(s.max_episode_steps for s in specs)
        capture = epoch == 1 or epoch == t.epochs
        return cls(seed=cfg.seed, epoch=epoch, episodes=t.eval_episodes, max_episode_steps=longest,
                   goals=t.eval_goals, deterministic=t.eval_deterministic,
                   stop_at_success=t.eval_stop_at_success,
                   keep_states=min(t.latent_states, *(s.max_episode_steps for s in specs))
                   if capture else 0, by_place=by_place)


@dataclass(frozen=True)
class Unit:
    """Episodes ``first .. first + count - 1`` of one task."""

    domain_index: int
    task_index: int
    first: int
    count: int


@dataclass
class EvalResult:
    """Per task key: successes, each episode's return by episode index, the kept states and
    the episodes that raised each of the domain's diagnostics (`salctl.envs.Domain.diagnostics`)."""

    successes: dict[str, int]
    returns: dict[str, dict[int, float]]
    states: dict[str, np.ndarray]
    diagnostics: dict[str, dict[str, int]] = field(default_factory=dict)

    def merge(self, other: EvalResult) -> None:
        for k, v in other.successes.items():
            self.successes[k] = self.successes.get(k, 0) + v
        for k, flags in other.diagnostics.items():
            mine = self.diagnostics.setdefault(k, {})
            for name, n in flags.items():
                mine[name] = mine.get(name, 0) + n
        for k, v in other.returns.items():
            self.returns.setdefault(k, {}).update(v)
        self.states.update(other.states)

    def mean_return(self, key: str) -> float:
        """The task's mean return, summed in episode order (however the episodes were dealt)."""
        rets = self.returns[key]
        return float(sum(rets[e] for e in sorted(rets)) / len(rets))

    def task_epochs(self, keys: Sequence[str], episodes: int, env_steps: int,
                    samples: dict[str, int]) -> tuple[TaskEpoch, ...]:
        """Each task's part of an epoch's record, in the order of ``keys``."""
        return tuple(TaskEpoch(task=k, successes=self.successes[k], episodes=episodes,
                               mean_return=self.mean_return(k), env_steps=env_steps,
                               samples_updated=samples[k]) for k in keys)


def diagnostic_rates(result: EvalResult, episodes: int) -> dict[str, float]:
    """``NAME@TASK_KEY`` -> the fraction of the ``episodes`` of that task that raised the
    diagnostic ``NAME`` (`salctl.envs.Domain.diagnostics`), as an epoch stores it."""
    return {f"{name}@{key}": n / episodes
            for key, flags in result.diagnostics.items() for name, n in flags.items()}


def task_units(specs: Sequence[DomainSpec], episodes: int) -> list[Unit]:
    """One unit per task with all its episodes, in the run's task order."""
    return [Unit(i, j, 0, episodes) for i, s in enumerate(specs) for j in range(s.n_tasks)]


def deal_units(specs: Sequence[DomainSpec], episodes: int, workers: int) -> list[list[Unit]]:
    """Split every task's episodes into at most ``workers`` lists of about equal simulator
    cost, each a contiguous stretch of (task, episode) in the run's order, so a worker sees few
    tasks. An episode goes to the worker whose share of the total cost holds its midpoint."""
    from salctl.envs.registry import DOMAINS

    cost = [DOMAINS[s.name].step_cost if s.name in DOMAINS else 1.0 for s in specs]
    total = episodes * sum(cost[i] * s.n_tasks for i, s in enumerate(specs))
    workers = max(1, int(workers))
    out: list[list[Unit]] = [[] for _ in range(workers)]
    used = 0.0
    for i, s in enumerate(specs):
        for j in range(s.n_tasks):
            for ep in range(episodes):
                w = min(workers - 1, int((used + cost[i] / 2) * workers / total))
                used += cost[i]
                last = out[w][-1] if out[w] else None
                if last is not None and (last.domain_index, last.task_index) == (i, j):
                    out[w][-1] = Unit(i, j, last.first, last.count + 1)
                else:
                    out[w].append(Unit(i, j, ep, 1))
    return [u for u in out if u]


def _act_row(actor, spec: DomainSpec, obs: np.ndarray, task_index: int,
             eps: torch.Tensor | None, dev: torch.device) -> np.ndarray:
    """The action of one observation: ``tanh(mean)``, or the tanh-Gaussian action of ``eps``."""
    obs_t = torch.as_tensor(np.asarray(obs, np.float32).reshape(1, -1), device=dev)
    task_t = torch.tensor([task_index], device=dev)
    ((mean, log_std),) = actor([(spec.name, obs_t, task_t)])
    a = action(mean, log_std, None if eps is None else eps.to(dev))
    return a[0].cpu().numpy()


@contextlib.contextmanager
def _one_thread(actor):
    """One torch thread for one-row passes on a CPU: more gain nothing there, and beside any
    other busy process (a worker, a simulator) their barrier waits cost many times the pass
    (on a 2-core machine with one other busy process, a one-row pass of the paper's actor took
    34 ms with 2 threads and 0.55 ms with 1)."""
    if next(actor.parameters()).device.type != "cpu":
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def evaluate_units(actor, specs: Sequence[DomainSpec], units: Sequence[Unit], envs: dict,
                   sched: EvalSchedule, global_offsets: Sequence[int] | None = None) -> EvalResult:
    """Run ``units`` with ``actor`` on ``envs`` (``(domain index, task index)`` -> env; see the
    module docstring for what makes the result independent of where it runs). A run evaluated
    by place (``sched.by_place``) draws noise per global task index (``global_offsets``,
    default `salctl.specs.task_offsets`)."""
    offsets = task_offsets(specs) if global_offsets is None else global_offsets
    with _one_thread(actor):
        return _evaluate(actor, specs, units, envs, sched, offsets)


def _evaluate(actor, specs, units, envs, sched, global_offsets) -> EvalResult:
    from salctl.envs.registry import DOMAINS

    out = EvalResult({}, {}, {})
    dev = next(actor.parameters()).device
    for u in units:
        spec = specs[u.domain_index]
        key = spec.task_keys[u.task_index]
        env = envs[(u.domain_index, u.task_index)]
        succ, rets = 0, out.returns.setdefault(key, {})
        names = DOMAINS[spec.name].diagnostics if spec.name in DOMAINS else ()
        flagged = out.diagnostics.setdefault(key, dict.fromkeys(names, 0)) if names else {}
        for ep in range(u.first, u.first + u.count):
            ret = 0.0
            keep = sched.keep_states if ep == 0 else 0
            kept = []
            options = {"goal_index": ep} if sched.goals == "cycle" else None
            place = u.domain_index if sched.by_place else None
            obs, _ = env.reset(seed=episode_seed(sched.seed, sched.epoch, spec.name, ep,
                                                 place=place), options=options)
            gen = None
            if not sched.deterministic:
                gen = torch.Generator().manual_seed(noise_seed(
                    sched.seed, sched.epoch, key, ep,
                    place=None if place is None else global_offsets[u.domain_index] + u.task_index))
            live, solved, raised = True, False, set()
            for k in range(min(sched.max_episode_steps, spec.max_episode_steps)):
                if k < keep:
                    kept.append(np.asarray(obs, np.float64).copy())
                eps = None if gen is None else torch.randn((1, spec.action_dim), generator=gen)
                with torch.no_grad():
                    act = _act_row(actor, spec, obs, u.task_index, eps, dev)
                obs, reward, terminated, truncated, info = env.step(act)
                if live:
                    ret += float(reward)
                    solved |= float(info["success"]) > 0
                    raised.update(n for n in names if float(info.get(n, 0.0)) > 0)
                    if sched.stop_at_success and solved:
                        live = False
                if terminated or truncated:
                    break
                if not live and k + 1 >= keep:
                    break
            succ += int(solved)
            for n in raised:
                flagged[n] += 1
            rets[ep] = ret
            if kept:
                out.states[key] = np.stack(kept)
        out.successes[key] = out.successes.get(key, 0) + succ
    return out


def open_envs(specs: Sequence[DomainSpec], units: Sequence[Unit], seed: int) -> dict:
    """One environment per task the units name, built as the training envs are (each domain's
    episode length and reward version from its spec)."""
    from salctl.envs import make_env

    envs = {}
    for u in units:
        key = (u.domain_index, u.task_index)
        if key not in envs:
            spec = specs[u.domain_index]
            envs[key] = make_env(spec.name, spec.task_keys[u.task_index].split("/", 1)[1], seed,
                                 spec.max_episode_steps, spec.reward_version)
    return envs


@dataclass(frozen=True)
class ActorRecipe:
    """What a worker needs to rebuild the actor (`salctl.networks.Actor`) on its CPU."""

    specs: tuple[DomainSpec, ...]
    num_ids: int
    arch: str
    net: object


def _worker(conn, recipe: ActorRecipe, units: list[Unit], seed: int, nice: int) -> None:
    """Evaluate ``units`` on each request's weights until told to close."""
    import os

    torch.set_num_threads(1)
    if nice:
        os.nice(nice)
    from salctl.networks import Actor

    envs = {}
    try:
        actor = Actor(recipe.specs, recipe.num_ids, recipe.arch, recipe.net,
                      torch.Generator().manual_seed(0))
        actor.eval()
        envs = open_envs(recipe.specs, units, seed)
    except Exception as e:
        report_failure(conn, e)
        for env in envs.values():
            env.close()
        return

    def handle(cmd, arg) -> EvalResult:
        weights, sched = arg
        actor.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})
        return evaluate_units(actor, recipe.specs, units, envs, sched)

    try:
        serve(conn, handle)
    finally:
        for env in envs.values():
            env.close()


BACKGROUND_NICE = 10
"""Niceness of evaluation workers whose work overlaps training: they then take the cores when
training leaves them idle (a worker waiting for its next step, the learner for the simulators)
instead of slowing the training they overlap (bench/loop.py measures the loop with them; the
README gives the figures)."""


class ParallelEvaluator:
    """Evaluation in ``workers`` processes (see the module docstring); ``background`` lowers
    their scheduling priority (`BACKGROUND_NICE`), for evaluations that overlap training."""

    def __init__(self, recipe: ActorRecipe, episodes: int, seed: int, workers: int,
                 background: bool = False):
        self.shares = deal_units(recipe.specs, episodes, workers)
        self.workers = len(self.shares)
        nice = BACKGROUND_NICE if background else 0
        self._pool = WorkerPool(
            _worker, [(recipe, u, seed, nice) for u in self.shares], "evaluation")
        self.pending: EvalSchedule | None = None
        """The schedule of the evaluation submitted and not yet collected."""
        self._pool.replies()

    def submit(self, weights: dict[str, torch.Tensor], sched: EvalSchedule) -> None:
        """Start evaluating ``weights`` (an actor state dict) as ``sched`` says; returns at once."""
        if self.pending is not None:
            raise RuntimeError("submit called twice without collect")
        # As numpy copies: a tensor would travel as a handle to shared memory (torch's
        # reductions for multiprocessing), and the workers would see the training move it.
        frozen = {k: v.detach().cpu().numpy().copy() for k, v in weights.items()}
        self._pool.send("eval", (frozen, sched))
        self.pending = sched

    def start(self, actor, sched: EvalSchedule, cpu_copy=None) -> None:
        """`submit` ``actor``'s weights (``cpu_copy`` is the inline evaluator's)."""
        self.submit(actor.state_dict(), sched)

    def collect(self) -> EvalResult:
        """Wait for the submitted evaluation and return its merged result."""
        if self.pending is None:
            raise RuntimeError("collect called with no evaluation submitted")
        out = EvalResult({}, {}, {})
        for part in self._pool.replies():
            out.merge(part)
        self.pending = None
        return out

    def close(self) -> None:
        self._pool.close()
        self.pending = None


class InlineEvaluator:
    """Evaluation here, on environments of its own (one per task, built as the training
    envs are): `ParallelEvaluator`'s interface, `start` returning once the evaluation is done."""

    def __init__(self, specs: Sequence[DomainSpec], seed: int):
        self.specs = list(specs)
        self._envs = open_envs(self.specs, task_units(self.specs, 1), seed)
        self._result: EvalResult | None = None

    def start(self, actor, sched: EvalSchedule, cpu_copy=None) -> None:
        """Evaluate ``actor`` as ``sched`` says; off the CPU, a CPU copy of it (``cpu_copy``
        when given) acts, as the parallel evaluator's workers do: the same records whichever
        evaluator runs."""
        if next(actor.parameters()).device.type != "cpu":
            import copy

            actor = cpu_copy or copy.deepcopy(actor).cpu().requires_grad_(False)
        self._result = evaluate_units(actor, self.specs, task_units(self.specs, sched.episodes),
                                      self._envs, sched)

    def collect(self) -> EvalResult:
        res, self._result = self._result, None
        return res

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs = {}


def open_evaluator(plan) -> InlineEvaluator | ParallelEvaluator:
    """The evaluator ``plan``'s ``train.evaluator`` names. Its environments take the training
    envs' construction seed (Meta-World: the same 50 goals per task); every evaluation episode
    is reset with a seed of its own."""
    import os

    cfg, t = plan.config, plan.config.train
    if t.evaluator == "parallel":
        recipe = ActorRecipe(tuple(plan.domains), plan.num_ids, cfg.arch, cfg.net)
        return ParallelEvaluator(recipe, t.eval_episodes, cfg.seed,
                                 t.eval_workers or os.cpu_count() or 1, background=t.eval_overlap)
    return InlineEvaluator(plan.domains, cfg.seed)
