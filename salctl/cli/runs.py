"""`salctl runs`: the runs in a results database."""

from __future__ import annotations

import typer

from salctl.cli._options import DB_OPTION, DEVICE_OPTION, STALE_OPTION, settings_of
from salctl.cli._out import console, print_json
from salctl.status import RunStatus

app = typer.Typer(rich_markup_mode="markdown", help="List and inspect runs in the results database.", no_args_is_help=True)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400, "w": 7 * 86400}
"""Seconds of each unit of a ``--since`` duration (``30m``, ``2h``, ``3d``, ``1w``)."""

LIST_COLUMNS = ("run_id", "status", "label", "arch", "alignment", "ratio", "seed", "preset",
                "epochs", "success", "created")
"""The columns of `salctl runs list`, in display order."""
DROP_ORDER = ("created", "preset", "arch", "ratio", "alignment")
"""The columns a narrow terminal drops, first dropped first; the label names the arch and the
ratio (and the alignment where runs differ in it), so those go before the alignment. The rest
(run id, status, label, seed, epochs, success) always stay."""


def parse_since(text: str, now=None):
    """The time ``--since`` means: a duration before ``now`` (``30m``, ``2h``, ``3d``, ``1w``,
    ``45s``) or an ISO date or time (``2024-05-01``, ``2024-05-01T12:00``; local time unless it
    names its zone). An aware `datetime`."""
    import re
    from datetime import UTC, datetime, timedelta

    from salctl.errors import SalctlError

    value = text.strip()
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([smhdw])", value.lower())
    if m:
        now = now or datetime.now(UTC)
        return now - timedelta(seconds=float(m[1]) * _UNITS[m[2]])
    try:
        when = datetime.fromisoformat(value)
    except ValueError:
        raise SalctlError(
            f"--since {text!r} must be a duration (30m, 2h, 3d, 1w) or a date or time "
            "(2024-05-01, 2024-05-01T12:00)"
        ) from None
    return when.astimezone() if when.tzinfo is None else when


def _created(value):
    """A stored ``created_at`` as an aware datetime (stored times are UTC)."""
    from datetime import UTC, datetime

    when = value if isinstance(value, datetime) else datetime.fromisoformat(str(value))
    return when.replace(tzinfo=UTC) if when.tzinfo is None else when


def _cells(r: dict) -> dict[str, str]:
    return {
        "run_id": r["run_id"], "status": str(r["status"]), "label": r["label"],
        "arch": r["arch"], "alignment": r["alignment"], "ratio": r["ratio"],
        "seed": str(r["seed"]), "preset": str(r["preset"]),
        "epochs": f"{r['epochs_done']}/{r['epochs_planned']}", "success": _fmt(r["mean_success"]),
        "created": _created(r["created_at"]).astimezone().strftime("%Y-%m-%d %H:%M"),
    }


def tell_apart(rows: list[dict]) -> None:
    """Label each run so that runs of one seed differ in their labels where their tasks
    differ: a single-domain run's label names its domain ("Single domain (mw)"; a seed has one
    such run per domain), and runs of one label and seed whose tasks still differ add their
    number of tasks ("FK&MW(50/50) (2 tasks)"). ``rows`` have ``label``, ``arch``, ``seed`` and
    ``tasks``; their labels are changed in place."""
    from salctl.archs import ARCHS
    from salctl.envs.registry import DOMAINS

    for r in rows:
        spec = ARCHS.get(r["arch"])
        if spec is not None and spec.single_domain:
            trained = {t.split("/", 1)[0] for t in r["tasks"]}
            r["label"] += f" ({'+'.join(d for d in DOMAINS if d in trained)})"
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["label"], r["seed"]), []).append(r)
    for same in groups.values():
        if len({tuple(r["tasks"]) for r in same}) > 1:
            for r in same:
                r["label"] += f" ({len(r['tasks'])} tasks)"


def fit_columns(rows: list[dict[str, str]], width: int) -> list[str] | None:
    """The columns of `LIST_COLUMNS` that fit ``width`` terminal columns whole, dropping those
    of `DROP_ORDER` in turn; None when even the ones that always stay do not fit (a rich table
    draws ``| cell |``: two spaces of padding and one rule per column, one more rule)."""
    natural = {c: max([len(c), *(len(r[c]) for r in rows)]) for c in LIST_COLUMNS}
    cols = list(LIST_COLUMNS)

    def total() -> int:
        return sum(natural[c] + 3 for c in cols) + 1

    for c in DROP_ORDER:
        if total() <= width:
            break
        cols.remove(c)
    return cols if total() <= width else None


@app.command("list")
def list_runs(
    db: str = DB_OPTION,
    status: str | None = typer.Option(None, "--status", help=f"Only runs with this status ({', '.join(RunStatus)})."),
    since: str | None = typer.Option(None, "--since", help="Only runs created since then: a duration (30m, 2h, 3d, 1w) or a date or time (2024-05-01, 2024-05-01T12:00, local time)."),
    limit: int | None = typer.Option(None, "--limit", min=1, help="Only the newest N runs."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON list of run summaries."),
) -> None:
    """One line per run, oldest first: run id, status, procedure label, seed, epochs done and
    the last mean success; on a wide terminal also arch, alignment, ratio, preset and created
    (local time)."""
    from salctl.db import ResultsDB
    from salctl.errors import SalctlError

    if status is not None and status not in set(RunStatus):
        raise SalctlError(f"unknown status {status!r}; valid: {', '.join(RunStatus)}")
    after = parse_since(since) if since is not None else None
    with ResultsDB(db, read_only=True) as store:
        rows = store.list_runs(status=status)
        if after is not None:
            rows = [r for r in rows if _created(r["created_at"]) >= after]
        if limit is not None:
            rows = rows[-limit:]
        details = {r["run_id"]: store.get_run(r["run_id"]) for r in rows}
    from salctl.labels import run_label

    sal = {(details[r["run_id"]].get("config") or {}).get("alignment") or r["alignment"]
           for r in rows if r["arch"] == "sal"}
    for r in rows:
        d = details[r["run_id"]]
        r["label"] = run_label(d, show_alignment=len(sal) > 1)
        r["tasks"] = list(d.get("tasks", ()))
    tell_apart(rows)
    if json_out:
        print_json(rows)
        return
    out = console()
    shown = [f"status {status}"] * (status is not None) + [f"since {since}"] * (since is not None)
    where = f" ({', '.join(shown)})" if shown else ""
    if not rows:
        out.print(f"no runs in {db}{where}", highlight=False, soft_wrap=True)
        return
    cells = [_cells(r) for r in rows]
    out.print(f"{len(rows)} run(s) in {db}{where}", highlight=False, soft_wrap=True)
    cols = fit_columns(cells, out.width)
    if cols is None:
        # Too narrow for a table of whole cells: one run per line, wrapped by the terminal.
        keep = [c for c in LIST_COLUMNS if c not in DROP_ORDER]
        wide = {k: max(len(k), *(len(c[k]) for c in cells)) for k in keep}
        for c in [{k: k for k in keep}, *cells]:
            out.print("  ".join(c[k].ljust(wide[k]) for k in keep).rstrip(), highlight=False,
                      soft_wrap=True)
        return
    from rich.table import Table

    table = Table()
    for col in cols:
        right = col in ("seed", "epochs", "success")
        table.add_column(col, no_wrap=True, justify="right" if right else "left")
    for c in cells:
        table.add_row(*(c[k] for k in cols))
    out.print(table)


def _mean(epoch: dict, tasks: list[str], field: str) -> float | None:
    values = [epoch["tasks"][t][field] for t in tasks if t in epoch["tasks"]]
    return sum(values) / len(values) if values else None


def _fmt_return(x: float | None) -> str:
    return "-" if x is None or x != x else f"{x:,.1f}"


def shown_epochs(n: int, room: int) -> list[int]:
    """Which of ``n`` epochs (indices) a table with ``room`` epoch columns shows: all when they
    fit, else ``room`` spread evenly from the first to the last (the last always)."""
    if n <= room:
        return list(range(n))
    if room <= 1:
        return [n - 1]
    return sorted({round(i * (n - 1) / (room - 1)) for i in range(room)})


def _task_table(tasks: list[str], epochs: list[dict], width: int):
    """One row per task: its whole key, its success rate at the epochs that fit ``width``
    (evenly spread, the last always), and its mean return at the last epoch."""
    from rich.table import Table

    last = epochs[-1]
    returns = [_fmt_return(last["tasks"].get(t, {}).get("mean_return")) for t in tasks]
    # A rich table draws "| cell |": two spaces of padding and one rule per column, one more rule.
    fixed = max(len("task"), *map(len, tasks)) + 3 + max(len("return"), *map(len, returns)) + 3 + 1
    per = max(len(f"e{epochs[-1]['epoch']}"), len("0.00")) + 3
    picked = shown_epochs(len(epochs), max((width - fixed) // per, 1))
    what = ("every epoch" if len(picked) == len(epochs)
            else f"{len(picked)} of {len(epochs)} epochs (--json: all)")
    table = Table(title=f"success rate per task at {what}; return at epoch {last['epoch']}")
    table.add_column("task", no_wrap=True)
    for i in picked:
        table.add_column(f"e{epochs[i]['epoch']}", justify="right", no_wrap=True)
    table.add_column("return", justify="right", no_wrap=True)
    for t, ret in zip(tasks, returns, strict=True):
        cells = [epochs[i]["tasks"].get(t) for i in picked]
        table.add_row(t, *("-" if c is None else f"{c['success_rate']:.2f}" for c in cells), ret)
    return table


@app.command("show")
def show(
    run_id: str = typer.Argument(..., help="Run id, or a prefix only it starts with (see `salctl runs list`)."),
    db: str = DB_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print the run and its epochs as JSON."),
) -> None:
    """A run's configuration and, per epoch, env steps, gradient steps and success per task,
    then the files it wrote besides its checkpoints: clips (``train.video_every``), t-SNE
    latents, affinity sums, an inferred alignment. The replay copies it writes were recorded
    at its creation ($SALCTL_REPLAY_COPIES)."""
    from salctl.db import ResultsDB
    from salctl.runids import resolve_run_id
    from salctl.settings import recorded_replay_copies

    with ResultsDB(db, read_only=True) as store:
        run_id = resolve_run_id(store, run_id, db)
        run = store.get_run(run_id)
        epochs = store.run_epochs(run_id)
        files = store.artifacts(run_id)
    copies = recorded_replay_copies(run["versions"])
    if json_out:
        print_json(
            {
                "run_id": run["run_id"], "arch": run["arch"], "alignment": run["alignment"],
                "ratio": run["ratio"], "seed": run["seed"], "status": run["status"],
                "preset": run["preset"], "error": run["error"], "run_dir": run["run_dir"],
                "config": run["config"], "replay_copies": copies, "epochs": epochs,
                "artifacts": [{k: a[k] for k in ("epoch", "kind", "path", "meta")} for a in files],
            }
        )
        return
    from rich.table import Table

    out = console()
    out.print(
        f"[bold]{run['run_id']}[/] {run['status']}  arch={run['arch']} alignment={run['alignment']} "
        f"ratio={run['ratio']} seed={run['seed']} preset={run['preset']}", highlight=False
    )
    if run["error"]:
        out.print(f"[red]error:[/] {run['error']}", highlight=False)
    out.print("replay copies: " + ("not recorded (a run stored before runs recorded them)"
                                   if copies is None else f"{copies}"
                                   + (" (each chunk also under replay-copy/)" if copies == 2 else "")),
              highlight=False)
    tasks = list(run["tasks"])
    if not epochs:
        out.print(f"no epoch finished yet (0/{run['epochs_planned']})", highlight=False)
    else:
        table = Table(title="epochs (means over tasks)")
        for col in ("epoch", "env steps", "grad steps", "success", "return"):
            table.add_column(col, justify="right", no_wrap=True)
        for e in epochs:
            table.add_row(str(e["epoch"]), f"{e['env_steps']:,}", f"{e['gradient_steps']:,}",
                          _fmt(_mean(e, tasks, "success_rate")), _fmt_return(_mean(e, tasks, "mean_return")))
        out.print(table)
        out.print(_task_table(tasks, epochs, out.width))
    if files:
        from pathlib import Path

        home = Path(run["run_dir"])
        out.print(f"files in {home}:", soft_wrap=True)
        listed = Table("epoch", "kind", "file")
        listed.columns[2].overflow = "fold"
        for a in files:
            path = Path(a["path"])
            shown = path.name if path.parent == home else str(path)
            listed.add_row("-" if a["epoch"] is None else str(a["epoch"]), a["kind"], shown)
        out.print(listed)


@app.command("resume")
def resume(
    ctx: typer.Context,
    run_id: str = typer.Argument(..., help="The run to resume: its id, or a prefix only it starts with (see `salctl runs list`)."),
    db: str = DB_OPTION,
    device: str = DEVICE_OPTION,
    stale_after: float = STALE_OPTION,
    force: bool = typer.Option(False, "--force", help="Do not wait for a stale heartbeat: take the run now."),
    restart: bool = typer.Option(False, "--restart", help="When no checkpoint of the run can be read: delete its recorded epochs and train it again from the start (refused otherwise)."),
    json_out: bool = typer.Option(False, "--json", help="Print {run_id, status, final} as JSON."),
) -> None:
    """Resume a failed or abandoned run from its last checkpoint, in this process."""
    from salctl.cli._progress import TrainProgress, say_interrupted
    from salctl.db import ResultsDB
    from salctl.launch import execute_run
    from salctl.runids import resolve_run_id

    settings = settings_of(ctx)
    with ResultsDB(db, busy_timeout_s=settings.busy_timeout_s) as store:
        run_id = resolve_run_id(store, run_id, db)
        try:
            with TrainProgress(run_id) as progress:
                result = execute_run(store, run_id, device=device, stale_after_s=stale_after,
                                     force=force, restart=restart, on_progress=progress.update,
                                     on_notice=progress.notice, settings=settings)
        except KeyboardInterrupt:
            say_interrupted(store, run_id, db)
            raise typer.Exit(130) from None
    if json_out:
        print_json(result)
    else:
        console().print(f"run [bold]{run_id}[/] {result['status']}")
