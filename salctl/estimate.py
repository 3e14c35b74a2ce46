"""What a planned run will need, measured before it starts (``salctl train --dry-run``).

Sizes are computed, with nothing built: parameter counts of the actor and critics (from the
layer sizes the run's networks will have, `salctl.sizes`), the replay buffers' bytes when
full, the checkpoint disk at most (the replay chunk files of the two kept checkpoints,
`salctl.checkpoints.disk_rows_bound`, plus two learner states, Adam moments included) and the
evaluation episodes. Times come from a few
seconds of calibration on this machine: vector steps of every domain's tasks with random
actions, acting on them, and gradient steps of the run's learner at its batch on random data.
The wall-time estimate is their sum over the run's schedule: every vector step steps all domains
and acts, every vector step after warm-up takes ``updates_per_step`` gradient steps, and every
evaluation runs ``eval_episodes`` whole episodes of every task (an upper bound: episodes that
succeed end early). With the ``inline`` collector all of it is serial; with ``parallel`` or
``decoupled`` a vector step's simulation is shared by the workers (at most one per core) and
overlaps the gradient steps, a step taking the longest of the two, or of their sum over the
cores where the processes outnumber them. With the
``parallel`` evaluator the evaluation is shared by its workers (at most one per core), and
overlapped with the next epoch only the part longer than an epoch's training, and the last
evaluation, count.

The calibration is cached (`salctl.calibration`): a dry run or a study plan reuses the times
measured for the same machine, versions, device, threads, domains and learner, and says when
and at what load they were measured; ``recalibrate`` measures again, and ``calibrate=False``
gives the sizes alone, measuring nothing.
"""

from __future__ import annotations

import time

import numpy as np

from salctl.plan import RunPlan, machine_memory

__all__ = ["estimate", "learner_state_bytes", "measure", "random_batches"]


def _timed(fn, budget_s: float, least: int = 3) -> float:
    """Mean seconds of ``fn()`` over at least ``least`` calls and about ``budget_s``."""
    fn()  # warm caches, lazy imports, allocator
    n, start = 0, time.perf_counter()
    while n < least or time.perf_counter() - start < budget_s:
        fn()
        n += 1
    return (time.perf_counter() - start) / n


def random_batches(plan: RunPlan, rng: np.random.Generator) -> dict:
    """Random batches of every domain with rows, of the run's batch size (its shares half way
    through a ratio's schedule, whatever they are)."""
    from salctl.buffers import Batch
    from salctl.ratio import batch_counts

    cfg = plan.config
    counts = batch_counts(cfg.sac.batch_size, cfg.ratio, {d.name: d.n_tasks for d in plan.domains},
                          progress=0.5)

    def fake(d, k: np.ndarray) -> Batch:
        n = int(k.sum())
        return Batch(
            obs=rng.standard_normal((n, d.obs_dim)).astype(np.float32),
            action=rng.uniform(-1, 1, (n, d.action_dim)).astype(np.float32),
            reward=rng.standard_normal(n).astype(np.float32),
            next_obs=rng.standard_normal((n, d.obs_dim)).astype(np.float32),
            terminated=np.zeros(n, np.float32),
            task_idx=np.repeat(np.arange(d.n_tasks), k),
        )

    return {d.name: fake(d, counts[d.name]) for d in plan.domains if counts[d.name].sum()}


def measure(plan: RunPlan, learner, budget_s: float) -> dict:
    """Seconds on this machine, now: per domain, a vector step of its tasks with random
    actions (``vector_step_s``) and acting on them (``act_s``); and a gradient step of
    ``learner`` at the run's batch on random data (``update_s``). ``budget_s`` is spent on
    each of the env steps and the gradient steps."""
    import torch

    from salctl.envs.vector import TaskVectorEnv

    cfg, t = plan.config, plan.config.train
    device = plan.torch_device()
    rng = np.random.default_rng(0)
    domains = {}
    for d in plan.domains:
        env = TaskVectorEnv(d.name, d.tasks, cfg.seed, d.max_episode_steps, t.vector,
                            d.reward_version)
        try:
            obs = env.reset(seed=cfg.seed)
            idx = np.arange(d.n_tasks)
            actions = rng.uniform(-1, 1, (d.n_tasks, d.action_dim)).astype(np.float32)
            step = _timed(lambda e=env, a=actions: e.step(a), budget_s / len(plan.domains))
            act = _timed(lambda n=d.name, o=obs, i=idx: learner.act(n, o, i, False),
                         budget_s / (4 * len(plan.domains)))
        finally:
            env.close()
        domains[d.name] = {"vector_step_s": step, "act_s": act}
    batches = random_batches(plan, rng)

    def update() -> None:
        learner.update(batches)
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    return {"domains": domains, "update_s": _timed(update, budget_s)}


def learner_state_bytes(learner) -> int:
    """Bytes of the checkpointed state of ``learner`` (a built `salctl.sac.MultiTaskSAC`) once
    it has stepped: the actor, the critics and their targets, and the Adam moments of every
    parameter its optimizers hold (two tensors of the parameter's size, and a step counter)
    -- computed, so it needs no step. The estimate computes the same from the configuration
    alone (`salctl.sizes.learner_state_bytes`); the tests hold the two equal."""
    import torch

    state = learner.state_dict()
    out = sum(v.numel() * v.element_size()
              for part in ("actor", "critics", "critic_targets") for v in state[part].values())
    for opt in (*learner.actor_opts.values(), learner.critic_opt, learner.alpha_opt):
        for group in opt.param_groups:
            for p in group["params"]:
                moments = 3 if group.get("amsgrad") else 2
                out += moments * p.numel() * p.element_size()
                out += torch.tensor(0.0, dtype=torch.float32).element_size()  # its step
    return int(out)


def estimate(plan: RunPlan, budget_s: float = 1.0, *, calibrate: bool = True,
             recalibrate: bool = False, threads: int | None = None,
             cache_dir: str | None = None) -> dict:
    """The dry run's figures for ``plan`` (see the module docstring); ``budget_s`` is the
    calibration time spent on each of env steps and gradient steps, where they are measured.
    The times come from the calibration cache when it has them and ``recalibrate`` is off;
    with ``calibrate`` off nothing is measured and ``calibration`` and ``wall_time_s`` are
    None. The learner is calibrated with the threads the run's learner will take
    (`salctl.threads`), at most ``threads`` (None: torch's thread count, asked only where the
    rule gives more than one). ``cache_dir``: the calibration cache's directory
    (`salctl.calibration.cache_dir`; the command line's `salctl.settings.Settings.cache_dir`).

    The sizes are computed from the configuration (`salctl.sizes`), so a plan without
    calibration, or with its times in the cache, imports no torch where the device is the CPU
    (or ``auto`` with a torch built without GPU support): only a measurement builds the
    learner."""
    from salctl import calibration as cache
    from salctl import sizes
    from salctl import threads as rule

    cfg, t = plan.config, plan.config.train
    device = plan.torch_device()
    measured = None
    if calibrate:
        n_threads = rule.pick(rule.simulator_pools(t))
        if n_threads > 1:  # a ceiling only lowers a count above one
            if threads is None:
                import torch

                threads = torch.get_num_threads()
            n_threads = max(1, min(n_threads, int(threads)))
        key = cache.key(plan, device, n_threads)
        measured = None if recalibrate else cache.load(key, cache_dir)
        if measured is None:
            import torch

            from salctl.sac import MultiTaskSAC

            before = torch.get_num_threads()
            torch.set_num_threads(n_threads)
            try:
                learner = MultiTaskSAC(plan.domains, plan.num_ids, cfg.arch, cfg.net, cfg.sac,
                                       device, cfg.seed)
                load = rule.load_1min()
                measured = cache.store(key, measure(plan, learner, budget_s), load, budget_s,
                                       cache_dir)
            finally:
                torch.set_num_threads(before)
    actor = sizes.actor_parameters(plan.domains, plan.num_ids, cfg.arch, cfg.net)
    critics = sizes.critic_parameters(plan.domains, plan.num_ids, cfg.net)
    state_bytes = sizes.learner_state_bytes(plan.domains, plan.num_ids, cfg.arch, cfg.net,
                                            cfg.sac)

    from salctl.ratio import batch_counts

    vector_steps = t.epochs * t.steps_per_epoch
    updating = max(0, vector_steps - max(t.warmup_steps - 1, 0))
    gradient_steps = updating * t.updates_per_step
    # Samples of a task per epoch once a ratio is at equal shares: the unit of the tables
    # (docs/protocol.md, "The paper's grid").
    even = batch_counts(cfg.sac.batch_size, cfg.ratio, {d.name: d.n_tasks for d in plan.domains},
                        progress=1.0)
    per_task = float(np.mean(np.concatenate(list(even.values()))))
    replay = plan.replay_bytes()
    from salctl.checkpoints import disk_rows_bound
    from salctl.plan import transition_bytes

    rows = disk_rows_bound(t.buffer_capacity, t.steps_per_epoch)
    chunks = sum(d.n_tasks * rows * transition_bytes(d.obs_dim, d.action_dim)
                 for d in plan.domains)
    out = {
        "tasks": len(plan.task_keys),
        "domains": [{"name": d.name, "tasks": d.n_tasks} for d in plan.domains],
        "device": device,
        "actor_parameters": int(actor),
        "critic_parameters": int(critics),
        "replay_bytes": int(replay),
        "machine_memory": machine_memory(),
        "learner_state_bytes": state_bytes,
        "checkpoint_disk_bytes": int(chunks + 2 * state_bytes),
        "gradient_steps": int(gradient_steps),
        "evaluations": t.epochs,
        "samples_per_task_epoch": t.steps_per_epoch * t.updates_per_step * per_task,
        "eval_episodes_per_task": t.epochs * t.eval_episodes,
        "eval_episodes": t.epochs * t.eval_episodes * len(plan.task_keys),
        "calibration": None,
        "wall_time_s": None,
    }
    if measured is None:
        return out
    times = measured["times"]
    step_s = sum(times["domains"][d.name]["vector_step_s"] for d in plan.domains)
    act_s = sum(times["domains"][d.name]["act_s"] for d in plan.domains)
    update_s = times["update_s"]
    # An evaluation episode of every task of a domain: its own episode length.
    episode_s = sum(d.max_episode_steps * (times["domains"][d.name]["vector_step_s"]
                                           + times["domains"][d.name]["act_s"])
                    for d in plan.domains)
    train_s = vector_steps * (step_s + act_s) + gradient_steps * update_s
    if t.collector != "inline":
        import os

        cores = os.cpu_count() or 1
        workers = max(1, min(t.workers or cores, len(plan.task_keys)))
        sim = step_s + act_s  # one vector step of every task, serially
        upd = t.updates_per_step * update_s
        # The simulators share the workers; the learner's update overlaps them, and where the
        # processes outnumber the cores they share those too.
        busy = max(sim / min(workers, cores), upd, (sim + upd) / cores)
        train_s = (vector_steps - updating) * sim / min(workers, cores) + updating * busy
    eval_s = t.epochs * t.eval_episodes * episode_s
    if t.evaluator == "parallel":
        import os

        cores = os.cpu_count() or 1
        eval_s /= max(1, min(t.eval_workers or cores, cores))
        if t.eval_overlap:
            per_eval, per_epoch = eval_s / t.epochs, train_s / t.epochs
            eval_s = (t.epochs - 1) * max(0.0, per_eval - per_epoch) + per_eval
    out["calibration"] = {
        "vector_step_s": step_s, "act_s": act_s, "update_s": update_s,
        "torch_threads": n_threads, "source": measured["source"],
        "measured_at": measured["measured_at"], "load_at_calibration": measured["load_1min"],
        "cache_file": measured["path"],
    }
    out["wall_time_s"] = {"training": train_s, "evaluation": eval_s, "total": train_s + eval_s}
    return out
