"""`salctl sweep` and `salctl worker`: many runs through worker processes, locally or on Ray."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import typer

from salctl.cli._options import (
    ADDRESS_OPTION,
    BACKEND_OPTION,
    CPUS_PER_RUN_OPTION,
    DB_OPTION,
    DEVICE_OPTION,
    DRY_RUN_OPTION,
    GPUS_PER_RUN_OPTION,
    OVERSIZE_OPTION,
    RETRY_FAILED_OPTION,
    STALE_OPTION,
    SWEEP_JSON_OPTION,
    TENSORBOARD_OPTION,
    WORKERS_OPTION,
    device_option,
    json_option,
    runs_dir_option,
    settings_of,
)
from salctl.cli._out import console, print_json
from salctl.errors import SalctlError
from salctl.settings import Settings


def sweep(
    ctx: typer.Context,
    spec: Path = typer.Argument(..., help="YAML spec: values (one or a list) for config, arch, alignment, ratio, seed, tasks, epochs; several grids under grids:."),
    db: str = DB_OPTION,
    backend: str = BACKEND_OPTION,
    workers: int = WORKERS_OPTION,
    address: str | None = ADDRESS_OPTION,
    cpus_per_run: float = CPUS_PER_RUN_OPTION,
    gpus_per_run: float = GPUS_PER_RUN_OPTION,
    device: str = device_option("auto, cpu or cuda, for every run."),
    runs_dir: Path | None = runs_dir_option(),
    stale_after: float = STALE_OPTION,
    retry_failed: bool = RETRY_FAILED_OPTION,
    allow_oversize: bool = OVERSIZE_OPTION,
    tensorboard: Path | None = TENSORBOARD_OPTION,
    dry_run: bool = DRY_RUN_OPTION,
    json_out: bool = SWEEP_JSON_OPTION,
) -> None:
    """Create the spec's runs that are not in the database yet, then run every unfinished one."""
    from salctl import sweep as sw

    sw.check_backend(backend)  # before planning, which may take a while
    plans = sw.plan(sw.read_spec(spec), str(spec), device, allow_oversize)
    if dry_run:
        preview(plans, str(spec), db, stale_after, retry_failed, json_out)
        return
    run_sweep(plans, str(spec), db, backend=backend, workers=workers, address=address,
              cpus_per_run=cpus_per_run, gpus_per_run=gpus_per_run, device=device,
              runs_dir=runs_dir, stale_after=stale_after, retry_failed=retry_failed,
              json_out=json_out, tensorboard=tensorboard, settings=settings_of(ctx))


def preview(plans, source: str, db: str, stale_after: float, retry_failed: bool,
            json_out: bool) -> None:
    """What `run_sweep` would do with ``plans`` on ``db``, read only: each planned run's id in
    the database (none: it would be created) and status, and whether a worker would start it."""
    import contextlib

    from salctl.db import ResultsDB
    from salctl.status import RunStatus

    rows = []
    from salctl.db.paths import database_exists

    exists = database_exists(db)
    # No database yet: every run would be created.
    with ResultsDB(db, read_only=True) if exists else contextlib.nullcontext() as store:
        found = [(p, next(iter(store.find_runs_by_hash(p.config.config_hash())), None)
                  if store is not None else None) for p in plans]
        ids = [r["run_id"] for _, r in found if r]
        todo = set(store.claimable_runs(ids, stale_after_s=stale_after, retry_failed=retry_failed)
                   ) if store is not None and ids else set()
    for p, r in found:
        state = ("new" if r is None else "to run" if r["run_id"] in todo
                 else RunStatus.COMPLETED if r["status"] == RunStatus.COMPLETED
                 else f"{r['status']} (not started: a live worker holds it, or --retry-failed)")
        rows.append({"run_id": r["run_id"] if r else None, "seed": p.config.seed,
                     "tasks": list(p.task_keys), "config_hash": p.config.config_hash(),
                     "would": state})
    if json_out:
        print_json(rows)
        return
    count = {k: sum(r["would"] == k for r in rows) for k in ("new", "to run", RunStatus.COMPLETED)}
    other = len(rows) - sum(count.values())
    console(stderr=True).print(
        f"sweep {source} (dry run): {len(rows)} run(s): {count['new']} to create, "
        f"{count['to run']} to start or resume, {count[RunStatus.COMPLETED]} complete"
        + (f", {other} held by a live worker or failed" if other else "")
        + f"; nothing was created or started in {db}", soft_wrap=True, highlight=False)


def run_sweep(
    plans, source: str, db: str, *, backend: str, workers: int, address: str | None,
    cpus_per_run: float, gpus_per_run: float, device: str, runs_dir: Path | None,
    stale_after: float, retry_failed: bool, json_out: bool, tensorboard: Path | None = None,
    settings: Settings | None = None,
) -> None:
    """Create the planned runs not in ``db`` yet and run every unfinished one on ``backend``,
    with a live table on stderr; exit 1 when a worker failed. `salctl sweep` and `salctl study
    run` both end here. ``settings`` (`salctl.settings.Settings`, default the defaults): the
    runs' and every worker's (`salctl.sweep`)."""
    from salctl import sweep as sw
    from salctl.db import ResultsDB
    from salctl.launch import default_runs_dir
    from salctl.status import RunStatus

    settings = settings or Settings()
    with ResultsDB(db, busy_timeout_s=settings.busy_timeout_s) as store:
        run_ids, created = sw.ensure_runs(store, plans, runs_dir or default_runs_dir(db), settings)
        todo = sw.runnable(store, run_ids, stale_after, retry_failed)
        err = console(stderr=True)
        err.print(f"sweep {source}: {len(run_ids)} runs ({created} new), {len(todo)} to run on {backend}",
                  soft_wrap=True)
        table = LiveTable(store, run_ids)
        board = None if tensorboard is None else str(Path(tensorboard).resolve())
        with table:
            if backend == "local":
                results = sw.run_local(todo, db, workers=workers, device=device,
                                       stale_after_s=stale_after, on_tick=table.tick, tensorboard=board,
                                       settings=settings)
            else:
                results = sw.run_ray(todo, db, address=address, device=device, stale_after_s=stale_after,
                                     cpus_per_run=cpus_per_run, gpus_per_run=gpus_per_run, on_tick=table.tick,
                                     tensorboard=board, settings=settings)
        rows = {r["run_id"]: r for r in store.list_runs(run_ids=run_ids)}
    gone = [rid for rid in run_ids if rid not in rows]
    if gone:  # the database was replaced or its rows deleted while the sweep ran
        raise SalctlError(f"{len(gone)} run(s) of this sweep are no longer in {db} ({', '.join(gone)}): "
                          "was the database file replaced or edited while the sweep ran? Run the sweep "
                          "again to find or recreate them")
    codes = {r.run_id: r.exit_code for r in results}
    outcome = [
        {"run_id": rid, "status": rows[rid]["status"], "epochs_done": rows[rid]["epochs_done"],
         "mean_success": rows[rid]["mean_success"], "exit_code": codes.get(rid), "error": rows[rid]["error"]}
        for rid in run_ids
    ]
    failed = [o for o in outcome if o["exit_code"] not in (None, 0, sw.WORKER_TAKEN)]
    taken = [o for o in outcome if o["exit_code"] == sw.WORKER_TAKEN]
    if json_out:
        print_json(outcome)
    else:
        err.print(f"sweep done: {sum(o['status'] == RunStatus.COMPLETED for o in outcome)}/{len(outcome)} completed, "
                  f"{len(failed)} worker(s) failed"
                  + (f", {len(taken)} run(s) taken by another worker" if taken else ""), soft_wrap=True)
    if failed:
        raise typer.Exit(1)


class LiveTable:
    """Each run's status, epoch and mean success, redrawn on stderr while workers run."""

    def __init__(self, store, run_ids):
        from rich.live import Live

        self.store, self.run_ids = store, list(run_ids)
        self.codes: dict[str, int | None] = {}
        self._last = 0.0
        self._live = Live(self._render(), console=console(stderr=True), refresh_per_second=2,
                          transient=False)

    def _render(self):
        from rich.table import Table

        table = Table(title="sweep")
        for col in ("run_id", "arch", "alignment", "ratio", "seed", "status", "epoch", "success", "exit"):
            table.add_column(col, no_wrap=col == "run_id")
        for r in self.store.list_runs(run_ids=self.run_ids):
            code = self.codes.get(r["run_id"])
            success = "-" if r["mean_success"] is None else f"{r['mean_success']:.3f}"
            table.add_row(r["run_id"], r["arch"], r["alignment"], r["ratio"], str(r["seed"]), r["status"],
                          f"{r['epochs_done']}/{r['epochs_planned']}", success, "" if code is None else str(code))
        return table

    def tick(self, codes) -> None:
        self.codes = dict(codes)
        now = time.monotonic()
        if now - self._last >= 1.0 or all(c is not None for c in codes.values()):
            self._last = now
            self._live.update(self._render())

    def __enter__(self):
        self._live.__enter__()
        return self

    def __exit__(self, *exc):
        self._live.update(self._render())
        self._live.__exit__(*exc)
        if not self._live.console.is_terminal:  # a log: the table's last line ends too
            self._live.console.line()


def worker(
    ctx: typer.Context,
    run_id: str = typer.Argument(..., help="The run to execute: its id, or a prefix only it starts with."),
    db: str = DB_OPTION,
    device: str = DEVICE_OPTION,
    stale_after: float = STALE_OPTION,
    force: bool = typer.Option(False, "--force", help="Take the run even if its heartbeat is fresh."),
    tensorboard: Path | None = TENSORBOARD_OPTION,
    json_out: bool = json_option("Print {run_id, status, final} as JSON on stdout."),
    settings_json: str | None = typer.Option(
        None, "--settings", hidden=True,
        help="The sweep's settings as JSON (variable -> value), in place of this environment's.",
    ),
) -> None:
    """Claim one run, resume it from its last checkpoint, and train it to the end (one process)."""
    from salctl.db import ResultsDB
    from salctl.launch import RunTaken, execute_run
    from salctl.runids import resolve_run_id
    from salctl.sweep import WORKER_TAKEN

    # A sweep's worker runs with the sweep's settings, whatever this process's environment holds.
    settings = settings_of(ctx) if settings_json is None else Settings.from_json(settings_json)
    with ResultsDB(db, busy_timeout_s=settings.busy_timeout_s) as store:
        run_id = resolve_run_id(store, run_id, db)
        try:
            result = execute_run(store, run_id, device=device, stale_after_s=stale_after, force=force,
                                 on_notice=lambda m: print(m, file=sys.stderr),
                                 tensorboard=None if tensorboard is None else str(tensorboard),
                                 settings=settings)
        except RunTaken as e:  # not a failure: another worker has it, or it is done
            print(f"salctl: {e}", file=sys.stderr)
            raise typer.Exit(WORKER_TAKEN) from None
        except Exception as e:  # the run is marked failed; the exit code says so
            if isinstance(e, SalctlError):
                raise
            print(f"salctl: run {run_id} failed: {type(e).__name__}: {e}", file=sys.stderr)
            raise typer.Exit(1) from None
    if json_out:
        print_json(result)
    else:
        final = result["final"]
        mean = sum(final.values()) / len(final) if final else 0.0
        console().print(f"run {run_id} {result['status']}: mean final success {mean:.3f} over "
                        f"{len(final)} tasks", highlight=False)
