"""What a planned run will need, measured before it starts (``salctl train --dry-run``).

Sizes are computed: parameter counts of the actor and critics (built as the run would build
them), the replay buffers' bytes when full, the checkpoint disk at most (the replay chunk files
of the two kept checkpoints, `salctl.checkpoints.disk_rows_bound`, plus two learner states,
Adam moments included) and the evaluation episodes. Times come from a few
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
"""

from __future__ import annotations

import time

import numpy as np

from salctl.plan import RunPlan, machine_memory

__all__ = ["estimate"]


def _timed(fn, budget_s: float, least: int = 3) -> float:
    """Mean seconds of ``fn()`` over at least ``least`` calls and about ``budget_s``."""
    fn()  # warm caches, lazy imports, allocator
    n, start = 0, time.perf_counter()
    while n < least or time.perf_counter() - start < budget_s:
        fn()
        n += 1
    return (time.perf_counter() - start) / n


def estimate(plan: RunPlan, budget_s: float = 1.0) -> dict:
    """The dry run's figures for ``plan`` (see the module docstring); ``budget_s`` is the
    calibration time spent on each of env steps and gradient steps."""
    import torch

    from salctl.buffers import Batch
    from salctl.envs.vector import TaskVectorEnv
    from salctl.sac import MultiTaskSAC

    cfg, t = plan.config, plan.config.train
    device = plan.torch_device()
    learner = MultiTaskSAC(plan.domains, plan.num_ids, cfg.arch, cfg.net, cfg.sac, device,
                           cfg.seed)
    actor = sum(p.numel() for p in learner.actor.parameters())
    critics = sum(p.numel() for p in learner.critics.parameters())

    rng = np.random.default_rng(0)
    step_s = act_s = episode_s = 0.0
    for d in plan.domains:
        env = TaskVectorEnv(d.name, d.tasks, cfg.seed, d.max_episode_steps, t.vector,
                            d.reward_version)
        obs = env.reset(seed=cfg.seed)
        idx = np.arange(d.n_tasks)
        actions = rng.uniform(-1, 1, (d.n_tasks, d.action_dim)).astype(np.float32)
        one_step = _timed(lambda e=env, a=actions: e.step(a), budget_s / len(plan.domains))
        one_act = _timed(lambda n=d.name, o=obs, i=idx: learner.act(n, o, i, False),
                         budget_s / (4 * len(plan.domains)))
        env.close()
        step_s, act_s = step_s + one_step, act_s + one_act
        # An evaluation episode of every task of the domain: its own episode length.
        episode_s += d.max_episode_steps * (one_step + one_act)

    from salctl.ratio import batch_counts

    counts = batch_counts(cfg.sac.batch_size, cfg.ratio, {d.name: d.n_tasks for d in plan.domains},
                          progress=0.5)  # a batch's size, whatever its shares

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

    batches = {d.name: fake(d, counts[d.name]) for d in plan.domains if counts[d.name].sum()}

    def update() -> None:
        learner.update(batches)
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    update_s = _timed(update, budget_s)
    state = learner.state_dict()
    state_bytes = sum(
        v.numel() * v.element_size()
        for part in ("actor", "critics", "critic_targets") for v in state[part].values()
    )
    state_bytes += sum(
        v.numel() * v.element_size()
        for opt in (*learner.actor_opts.values(), learner.critic_opt, learner.alpha_opt)
        for s in opt.state.values() for v in s.values() if torch.is_tensor(v)
    )

    vector_steps = t.epochs * t.steps_per_epoch
    updating = max(0, vector_steps - max(t.warmup_steps - 1, 0))
    gradient_steps = updating * t.updates_per_step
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
    return {
        "tasks": len(plan.task_keys),
        "domains": [{"name": d.name, "tasks": d.n_tasks} for d in plan.domains],
        "device": device,
        "actor_parameters": int(actor),
        "critic_parameters": int(critics),
        "replay_bytes": int(replay),
        "machine_memory": machine_memory(),
        "learner_state_bytes": int(state_bytes),
        "checkpoint_disk_bytes": int(chunks + 2 * state_bytes),
        "gradient_steps": int(gradient_steps),
        "evaluations": t.epochs,
        "samples_per_task_epoch": t.steps_per_epoch * t.updates_per_step * per_task,
        "eval_episodes_per_task": t.epochs * t.eval_episodes,
        "eval_episodes": t.epochs * t.eval_episodes * len(plan.task_keys),
        "calibration": {"vector_step_s": step_s, "act_s": act_s, "update_s": update_s,
                        "torch_threads": torch.get_num_threads()},
        "wall_time_s": {"training": train_s, "evaluation": eval_s, "total": train_s + eval_s},
    }
