"""`salctl train`: one run, written epoch by epoch into the results database."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import typer

from salctl.cli._options import (
    DB_OPTION,
    DEVICE_OPTION,
    NO_CALIBRATE_OPTION,
    OVERSIZE_OPTION,
    RECALIBRATE_OPTION,
    TENSORBOARD_OPTION,
    runs_dir_option,
    seed_option,
    settings_of,
)
from salctl.cli._out import print_json


def train(
    ctx: typer.Context,
    alignment: str | None = typer.Option(None, "--alignment", help="Task-ID alignment: unique, manual, random-0..4, a YAML path, or auto (inferred from a calibration run with unique IDs: train.infer_method, infer_epochs, infer_threshold). (default: the config's; manual, or unique for --arch single)"),
    ratio: str | None = typer.Option(None, "--ratio", help="Data ratio schedule: 50-50, high-fk or high-mw (paper 4.5). (default: 50-50)"),
    arch: str | None = typer.Option(None, "--arch", help="Architecture: sal, pad-heads, pad-max, trans-max or single. (default: sal)"),
    config: str = typer.Option("mini", "--config", help="Preset (mini, cpu, paper, paper-proto) or a YAML file of overrides."),
    tasks: str | None = typer.Option(None, "--tasks", help="Comma-separated task keys, e.g. mw/reach-v3,fk/microwave. (default: the preset's, else all twenty)"),
    epochs: int | None = typer.Option(None, "--epochs", min=1, help="Number of epochs. (default: the config's)"),
    seed: int | None = seed_option(None, "Seed of everything random in the run, 0 to 2**32 - 1. (default: 0)"),
    db: str = DB_OPTION,
    device: str = DEVICE_OPTION,
    resume: str | None = typer.Option(None, "--resume", help="Resume this run (its id, or a prefix only it starts with) from its latest checkpoint instead of starting a new run."),
    runs_dir: Path | None = runs_dir_option("Where run directories (checkpoints, latents) go. (default: runs/ beside a SQLite file)"),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print what the run would need (tasks, parameters, replay memory, checkpoint disk, evaluation episodes, estimated wall time from a few seconds of calibration here, reused from the calibration cache once measured) and write nothing but the cache."),
    recalibrate: bool = RECALIBRATE_OPTION,
    no_calibrate: bool = NO_CALIBRATE_OPTION,
    allow_oversize: bool = OVERSIZE_OPTION,
    tensorboard: Path | None = TENSORBOARD_OPTION,
    video_every: int | None = typer.Option(None, "--video-every", min=0, help="Film a clip of each domain every N epochs and at the last, beside the checkpoints (train.video_every; 0: never). (default: the config's, 0)"),
    stop_after_held: int | None = typer.Option(None, "--stop-after-held", min=0, help="End the run, completed, once every task has been at 90% success or more in N evaluations in a row (train.stop_after_held; 0: never). Recorded with the run and out of its hash: the epochs kept are those of the run trained to the end. (default: the config's, 0)"),
    json_out: bool = typer.Option(False, "--json", help="Print only {run_id, status, final} as JSON on stdout (with --dry-run: the estimate); progress goes to stderr."),
) -> None:
    """Train one SAL (or baseline) agent and write every epoch to the results database.

    A config's sac.batch_size counts transitions per domain per gradient step, split equally over the domain's tasks (paper preset 1280: 128 per task with ten tasks; the prototype 640); a ratio splits the total between domains, and by default each domain takes its own optimizer step on its own batch (sac.actor_update: per-domain). --arch single defaults to one-hot task IDs (--alignment unique). docs/protocol.md lists the paper preset value by value.

    The learner takes one torch thread beside simulator workers (a parallel or decoupled collector, a parallel evaluator), otherwise the free cores (the cores less those the 1-minute load average says are busy), at most OMP_NUM_THREADS; a resumed run keeps the count it started with.
    """
    from salctl.envs.registry import parse_task_keys
    from salctl.errors import SalctlError
    from salctl.plan import check_device, check_memory, plan_run
    from salctl.presets import load_config, make_config

    if (recalibrate or no_calibrate) and not dry_run:
        raise SalctlError(f"{'--recalibrate' if recalibrate else '--no-calibrate'} goes with --dry-run")
    if recalibrate and no_calibrate:
        raise SalctlError("--recalibrate measures the times and --no-calibrate measures none: pass one")
    settings = settings_of(ctx)
    plan = None
    if resume is None:
        cfg = make_config(
            load_config(config), alignment=alignment, ratio=ratio, arch=arch, seed=seed,
            epochs=epochs, tasks=parse_task_keys(tasks) if tasks else None,
        )
        # Observers (salctl.config.OBSERVER): stored with the run, so a resume keeps them.
        watch = {"video_every": video_every, "stop_after_held": stop_after_held,
                 "tensorboard": None if tensorboard is None else str(tensorboard.resolve())}
        watch = {k: v for k, v in watch.items() if v is not None}
        if watch:
            cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **watch))
        plan = plan_run(cfg, device)
        check_device(device)
        if dry_run:
            from salctl.estimate import estimate

            if no_calibrate:
                est = estimate(plan, calibrate=False, cache_dir=settings.cache_dir)
            else:
                from salctl.cli._out import console

                with console(stderr=True).status("calibrating ..."):
                    est = estimate(plan, recalibrate=recalibrate, cache_dir=settings.cache_dir)
            _show_estimate(est, json_out)
            return
        check_memory(plan, allow_oversize)
    elif dry_run:
        raise SalctlError("--dry-run plans a new run; it does not take --resume")
    # Only a run loads the database and the training machinery (a dry run answers without).
    from salctl.cli._progress import TrainProgress, say_interrupted
    from salctl.db import ResultsDB
    from salctl.launch import create_run, default_runs_dir, execute_run

    with ResultsDB(db, busy_timeout_s=settings.busy_timeout_s) as store:
        if plan is not None:
            run_id = create_run(store, plan, runs_dir or default_runs_dir(db), settings=settings)
        else:
            from salctl.runids import resolve_run_id

            run_id = resolve_run_id(store, resume, db)
        try:
            with TrainProgress(run_id) as progress:
                # A resumed run keeps its recorded device unless one is asked for; a run whose
                # worker still beats is refused (`salctl runs resume --force` takes it anyway).
                result = execute_run(
                    store, run_id, device=device if resume is None or device != "auto" else None,
                    stale_after_s=60.0, on_progress=progress.update, on_notice=progress.notice,
                    tensorboard=None if resume is None or tensorboard is None else str(tensorboard),
                    settings=settings,
                )
        except KeyboardInterrupt:
            say_interrupted(store, run_id, db)
            raise typer.Exit(130) from None
    if json_out:
        print_json(result)
    else:
        from salctl.cli._out import console

        final = result["final"]
        mean = sum(final.values()) / len(final) if final else 0.0
        console().print(f"run [bold]{run_id}[/] {result['status']}: mean final success {mean:.3f} over {len(final)} tasks")


def _show_estimate(est: dict, json_out: bool) -> None:
    """The dry run's estimate: JSON, or a table for people."""
    if json_out:
        print_json(est)
        return
    from rich.table import Table

    from salctl.cli._out import console

    def size(n: float) -> str:
        return f"{n / 2**30:.2f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"

    def hours(s: float) -> str:
        return f"{s / 3600:.1f} h" if s >= 3600 else f"{s / 60:.1f} min"

    t = Table(title="salctl train --dry-run: what the run needs (nothing written)", show_header=False)
    t.add_column(style="bold")
    t.add_column()
    domains = ", ".join(f"{d['name']} ({d['tasks']} tasks)" for d in est["domains"])
    t.add_row("tasks", f"{est['tasks']}: {domains}")
    t.add_row("parameters", f"actor {est['actor_parameters']:,}, critics {est['critic_parameters']:,}")
    t.add_row("replay memory", f"{size(est['replay_bytes'])} when full (machine: {size(est['machine_memory'])})")
    t.add_row("checkpoint disk", f"about {size(est['checkpoint_disk_bytes'])} (replay and learner state)")
    t.add_row("gradient steps", f"{est['gradient_steps']:,}")
    unit = est["samples_per_task_epoch"] / 1e6
    t.add_row("evaluations", f"{est['evaluations']}, one every {unit:.4g}M samples of each task at equal shares ({unit * est['evaluations']:.4g}M in all)")
    t.add_row("evaluation episodes", f"{est['eval_episodes_per_task']:,} per task, {est['eval_episodes']:,} in all")
    c = est["calibration"]
    if c is None:
        t.add_row("estimated wall time", "not estimated (--no-calibrate)")
        console().print(t)
        return
    t.add_row("measured here", f"vector step {c['vector_step_s'] * 1e3:.1f} ms, acting {c['act_s'] * 1e3:.1f} ms, gradient step {c['update_s'] * 1e3:.1f} ms on {est['device']} ({c['torch_threads']} thread(s)), {_calibrated_when(c)}")
    w = est["wall_time_s"]
    t.add_row("estimated wall time", f"{hours(w['total'])}: training {hours(w['training'])}, evaluation at most {hours(w['evaluation'])} (no early success)")
    console().print(t)


def _calibrated_when(cal: dict) -> str:
    """Where a calibration's times came from: "measured now at load 0.4", or "from the
    calibration cache, measured 2025-01-31T12:00:00+00:00 at load 1.9 ..."."""
    load = cal.get("load_at_calibration")
    at = "" if load is None else f" at load {load:.1f}"
    if cal["source"] == "cache":
        return f"from the calibration cache, measured {cal['measured_at']}{at} (--recalibrate measures again)"
    return f"measured now{at}" + ("" if cal.get("cache_file") else " (not cached: the cache directory is not writable)")
