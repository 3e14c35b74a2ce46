"""`salctl runs`: the runs in a results database."""

from __future__ import annotations

import typer

from salctl.cli._options import DB_OPTION, DEVICE_OPTION, STALE_OPTION
from salctl.cli._out import console, print_json
from salctl.status import RunStatus

app = typer.Typer(help="List and inspect runs in the results database.", no_args_is_help=True)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


@app.command("list")
def list_runs(
    db: str = DB_OPTION,
    status: str | None = typer.Option(None, "--status", help=f"Only runs with this status ({', '.join(RunStatus)})."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON list of run summaries."),
) -> None:
    """One line per run: status, configuration, epochs done and the last mean success."""
    from salctl.db import ResultsDB

    with ResultsDB(db) as store:
        rows = store.list_runs(status=status)
    if json_out:
        print_json(rows)
        return
    from rich.table import Table

    table = Table(title=f"runs in {db}")
    for col in ("run_id", "status", "arch", "alignment", "ratio", "seed", "preset", "epochs", "success", "created"):
        table.add_column(col, no_wrap=col in ("run_id", "status"))
    for r in rows:
        table.add_row(
            r["run_id"], r["status"], r["arch"], r["alignment"], r["ratio"], str(r["seed"]),
            r["preset"], f"{r['epochs_done']}/{r['epochs_planned']}", _fmt(r["mean_success"]),
            str(r["created_at"])[:16],
        )
    console().print(table)


@app.command("show")
def show(
    run_id: str = typer.Argument(..., help="Run id (see `salctl runs list`)."),
    db: str = DB_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print the run and its epochs as JSON."),
) -> None:
    """A run's configuration and, per epoch, env steps, gradient steps and success per task."""
    from salctl.db import ResultsDB

    with ResultsDB(db) as store:
        run = store.get_run(run_id)
        epochs = store.run_epochs(run_id)
    if json_out:
        print_json(
            {
                "run_id": run["run_id"], "arch": run["arch"], "alignment": run["alignment"],
                "ratio": run["ratio"], "seed": run["seed"], "status": run["status"],
                "preset": run["preset"], "error": run["error"], "run_dir": run["run_dir"],
                "config": run["config"], "epochs": epochs,
            }
        )
        return
    from rich.table import Table

    out = console()
    out.print(
        f"[bold]{run['run_id']}[/] {run['status']}  arch={run['arch']} alignment={run['alignment']} "
        f"ratio={run['ratio']} seed={run['seed']} preset={run['preset']}"
    )
    if run["error"]:
        out.print(f"[red]error:[/] {run['error']}")
    tasks = run["tasks"]
    table = Table()
    for col in ("epoch", "env steps", "grad steps", "mean", *[t.split("/", 1)[1][:12] for t in tasks]):
        table.add_column(col, justify="right")
    for e in epochs:
        rates = [e["tasks"][t]["success_rate"] for t in tasks]
        table.add_row(
            str(e["epoch"]), f"{e['env_steps']:,}", f"{e['gradient_steps']:,}",
            _fmt(sum(rates) / len(rates)), *[f"{r:.2f}" for r in rates],
        )
    out.print(table)


@app.command("resume")
def resume(
    run_id: str = typer.Argument(..., help="The run to resume (see `salctl runs list`)."),
    db: str = DB_OPTION,
    device: str = DEVICE_OPTION,
    stale_after: float = STALE_OPTION,
    force: bool = typer.Option(False, "--force", help="Do not wait for a stale heartbeat: take the run now."),
    restart: bool = typer.Option(False, "--restart", help="When no checkpoint of the run can be read: delete its recorded epochs and train it again from the start (refused otherwise)."),
    json_out: bool = typer.Option(False, "--json", help="Print {run_id, status, final} as JSON."),
) -> None:
    """Resume a failed or abandoned run from its last checkpoint, in this process."""
    from salctl.cli._progress import TrainProgress
    from salctl.db import ResultsDB
    from salctl.launch import execute_run

    with ResultsDB(db) as store, TrainProgress(run_id) as progress:
        result = execute_run(store, run_id, device=device, stale_after_s=stale_after, force=force,
                             restart=restart, on_progress=progress.update, on_notice=progress.notice)
    if json_out:
        print_json(result)
    else:
        console().print(f"run [bold]{run_id}[/] {result['status']}")
