"""`salctl study`: the paper's experiments by name, planned, run, followed and reported."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import typer

from salctl.cli._options import (
    ADDRESS_OPTION,
    BACKEND_OPTION,
    CPUS_PER_RUN_OPTION,
    DB_OPTION,
    DRY_RUN_OPTION,
    GPUS_PER_RUN_OPTION,
    NO_CALIBRATE_OPTION,
    OVERSIZE_OPTION,
    RECALIBRATE_OPTION,
    RETRY_FAILED_OPTION,
    STALE_OPTION,
    SWEEP_JSON_OPTION,
    TENSORBOARD_OPTION,
    WORKERS_OPTION,
    device_option,
    runs_dir_option,
    seed_option,
    settings_of,
)
from salctl.cli._out import console, print_json

app = typer.Typer(rich_markup_mode="markdown",
    help="The paper's studies (fig2, fig3, fig6, table1, fig7) and ours (table1-v2, kitchen) as named grids "
    "of runs, at scale mini, cpu or paper.", no_args_is_help=True,
)

SCALE_OPTION = typer.Option("cpu", "--scale", help="mini (seconds, tests), cpu (a 2-core machine) or paper (the paper preset, all twenty tasks).")
SEEDS_OPTION = typer.Option(None, "--seeds", help="Seeds per procedure, 0..N-1. (default: the study's, as the paper says)")
NAME_ARG = typer.Argument(..., help="Study name: fig2, fig3, fig6, table1, table1-v2, fig7 or kitchen (salctl study list).")


def _resolve(name: str, scale: str, seeds: int | None):
    from salctl.studies import check_seeds, get_scale, get_study

    study = get_study(name)
    sc = get_scale(scale)
    return study, sc, check_seeds(seeds, study)


_KEEP = "\xa0"
"""A space `study list` does not fold at (textwrap breaks at ASCII whitespace only)."""


@app.command("list")
def list_(json_out: bool = typer.Option(False, "--json", help="Print the studies as JSON.")) -> None:
    """Every study with its source in the paper (or "ours"), its procedures (the keys that
    ``study run --procedure`` takes, first), seeds and scales."""
    from salctl.studies import SCALES, STUDIES

    rows = [
        {"study": s.name, "source": s.source, "summary": s.summary, "seeds": s.seeds,
         "seeds_source": s.seeds_source, "report": s.report,
         "procedures": [{"key": p.key, "label": p.label, "arch": p.arch, "alignment": p.alignment,
                         "ratio": p.ratio, "domains": list(p.domains),
                         "tasks": list(p.tasks) if p.tasks else None,
                         "config": p.config or {}} for p in s.procedures]}
        for s in STUDIES.values()
    ]
    if json_out:
        print_json({"studies": rows, "scales": {k: {"summary": v.summary, "config": v.config,
                                                    "tasks": v.tasks} for k, v in SCALES.items()}})
        return
    out = console()
    from rich.markup import escape

    def say(text: str, indent: int = 8, bold: str = "") -> None:
        """``text`` folded to the terminal's width, its lines after the first indented."""
        lines = textwrap.wrap(text, width=max(out.width, 40), subsequent_indent=" " * indent,
                              break_on_hyphens=False, break_long_words=False)
        for n, line in enumerate(lines):
            line = escape(line.replace(_KEEP, " ").rstrip())
            if n == 0 and bold:
                line = f"[bold]{escape(bold)}[/]{line[len(escape(bold)):]}"
            out.print(line, soft_wrap=True, highlight=False)

    for s in STUDIES.values():
        say(f"{s.name:<7} {s.source}: {s.summary}", bold=s.name)
        say(f"        seeds {s.seeds} ({s.seeds_source}); report: {s.report}")
        keys = max(len(p.key) for p in s.procedures)
        width = max(len(p.label) for p in s.procedures)
        for p in s.procedures:
            only = ("" if p.domains == ("mw", "fk") and not p.tasks
                    else f"({', '.join(p.tasks) if p.tasks else '+'.join(p.domains) + ' tasks'} only)")
            label = f"{p.label:<{width}}".replace(" ", _KEEP)  # each part whole on a line
            how = f"{p.arch} / {p.alignment} / {p.ratio}".replace(" ", _KEEP)
            say(f"        {p.key:<{keys}}  {label}  {how}  {only.replace(' ', _KEEP).replace(','+_KEEP, ', ')}",
                indent=10 + keys)
    for k, v in SCALES.items():
        tasks = "all twenty tasks" if v.tasks is None else ", ".join(v.tasks)
        say(f"--scale {k}: {v.summary}; {tasks}", bold=f"--scale {k}")


@app.command("plan")
def plan(
    ctx: typer.Context,
    name: str = NAME_ARG,
    scale: str = SCALE_OPTION,
    seeds: int | None = SEEDS_OPTION,
    workers: int = typer.Option(2, "--workers", min=1, help="Runs at once, for the wall-time estimate."),
    out: Path | None = typer.Option(None, "--out", help="Write the study's sweep spec here (salctl sweep takes it as is)."),
    json_out: bool = typer.Option(False, "--json", help="Print the plan and estimate as JSON."),
    recalibrate: bool = RECALIBRATE_OPTION,
    no_calibrate: bool = NO_CALIBRATE_OPTION,
) -> None:
    """The study's runs, what they cost on this machine and the sweep spec it runs. Nothing is
    written but --out (and the calibration cache).

    The times come from the dry run's calibration, a few seconds per procedure the first time
    and then from the calibration cache (keyed by machine, versions, device, threads, tasks and
    learner; the output says when and at what load they were measured): --recalibrate measures
    again, --no-calibrate measures nothing and plans without times."""
    from salctl.errors import SalctlError
    from salctl.studies import estimate_study, spec, spec_yaml

    if recalibrate and no_calibrate:
        raise SalctlError("--recalibrate measures the times and --no-calibrate measures none: pass one")
    study, sc, n = _resolve(name, scale, seeds)
    err = console(stderr=True)
    with err.status(f"{'planning' if no_calibrate else 'calibrating'} {study.name} at {sc.name} ...") as status:
        est = estimate_study(study, sc, n, workers, calibrate=not no_calibrate,
                             recalibrate=recalibrate, cache_dir=settings_of(ctx).cache_dir,
                             on_procedure=lambda k: status.update(f"{'planned' if no_calibrate else 'calibrated'} {k} ..."))
    if out is not None:
        out.write_text(spec_yaml(study, sc, n))
    if json_out:
        for p in est["procedures"]:
            p["calibration"] = p.pop("estimate")["calibration"]
        print_json({**est, "spec": spec(study, sc, n), "out": str(out) if out else None})
        return
    from rich.table import Table

    def hours(s: float) -> str:
        return f"{s / 3600:.1f} h" if s >= 3600 else f"{s / 60:.1f} min"

    timed = est["wall_time_s"] is not None
    t = Table(title=f"salctl study plan {study.name} --scale {sc.name}: {est['runs']} runs "
                    f"({n} seed(s) each), nothing written")
    cols = ["procedure", "runs", "tasks", "gradient steps per run", "evaluations, M samples/task each"]
    for col in cols + (["per run"] if timed else []):
        t.add_column(col, justify="left" if col == "procedure" else "right")
    for p in est["procedures"]:
        t.add_row(f"{p['label']} ({p['procedure']})", str(p["runs"]), str(p["tasks"]),
                  f"{p['gradient_steps']:,}", f"{p['evaluations']} x {p['samples_per_task_epoch'] / 1e6:.4g}",
                  *([hours(p["wall_time_s"])] if timed else []))
    out_con = console()
    out_con.print(t)
    if not timed:
        out_con.print(f"gradient steps in all: {est['gradient_steps']:,}; times not estimated "
                      "(--no-calibrate)", soft_wrap=True)
        if out is not None:
            out_con.print(f"wrote {out}")
        return
    cal = est["calibration"]
    if cal["cached"] == 0:
        source = f"times measured now for all {cal['measured']} procedures"
    elif cal["measured"] == 0:
        span = cal["oldest"] if cal["oldest"] == cal["newest"] else f"{cal['oldest']} to {cal['newest']}"
        source = (f"times from the calibration cache for all {cal['cached']} procedures, measured "
                  f"{span} (--recalibrate measures again)")
    else:
        source = (f"times from the calibration cache for {cal['cached']} procedures (measured from "
                  f"{cal['oldest']}), measured now for {cal['measured']}")
    out_con.print(source, soft_wrap=True, highlight=False)
    out_con.print(
        f"gradient steps in all: {est['gradient_steps']:,}; run time in all {hours(est['run_time_s'])}; "
        f"estimated wall time with --workers {workers} on {est['cores']} cores "
        f"({est['threads_per_run']} thread(s) per run): [bold]{hours(est['wall_time_s'])}[/] "
        f"(evaluation counted without early success)", soft_wrap=True)
    load = est["load_at_calibration"]
    busy = load is not None and load > 0.5
    out_con.print(
        "the times hold for a machine that runs nothing but the study"
        + (f"; these were measured beside other work (load {load:.1f} on {est['cores']} cores), "
           "which slowed them: plan again on an idle machine with --recalibrate for the study's "
           "own cost" if busy else ""),
        soft_wrap=True)
    if out is not None:
        out_con.print(f"wrote {out}")


@app.command("run")
def run(
    ctx: typer.Context,
    name: str = NAME_ARG,
    scale: str = SCALE_OPTION,
    seeds: int | None = SEEDS_OPTION,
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
    procedure: str | None = typer.Option(None, "--procedure", help="Only this procedure (its key, see `salctl study list`): with --seed, one cell of the study."),
    seed: int | None = seed_option(None, "Only this seed, instead of 0..N-1 (--seeds)."),
    tensorboard: Path | None = TENSORBOARD_OPTION,
    dry_run: bool = DRY_RUN_OPTION,
    json_out: bool = SWEEP_JSON_OPTION,
) -> None:
    """Run the study: its sweep, idempotent and resumable (a second call adds no run and
    resumes the unfinished ones from their checkpoints). ``--procedure P --seed S`` runs one
    cell, the same run the whole study makes (the same configuration, so the same records on
    a CPU)."""
    from salctl import sweep as sw
    from salctl.cli.sweep import run_sweep
    from salctl.errors import SalctlError
    from salctl.studies import spec

    study, sc, n = _resolve(name, scale, seeds)
    sw.check_backend(backend)
    source = f"study {study.name} --scale {sc.name}"
    grid = spec(study, sc, n)
    if procedure is not None:
        keys = [p.key for p in study.procedures]
        if procedure not in keys:
            raise SalctlError(f"study {study.name} has no procedure {procedure!r}; procedures: {', '.join(keys)}")
        grid["grids"] = [grid["grids"][keys.index(procedure)]]
        source += f" --procedure {procedure}"
    if seed is not None:
        grid["seed"] = [seed]
        source += f" --seed {seed}"
    plans = sw.plan(sw.parse_spec(grid, source), source, device, allow_oversize)
    _note_older(study, sc.name, db)
    if dry_run:
        from salctl.cli.sweep import preview

        preview(plans, source, db, stale_after, retry_failed, json_out)
        return
    run_sweep(plans, source, db, backend=backend, workers=workers, address=address,
              cpus_per_run=cpus_per_run, gpus_per_run=gpus_per_run, device=device,
              runs_dir=runs_dir, stale_after=stale_after, retry_failed=retry_failed,
              json_out=json_out, tensorboard=tensorboard, settings=settings_of(ctx))


def _open_study(name: str, scale: str | None, db: str):
    """The study, its scale (asked for when the database holds it at several) and its runs."""
    from salctl.db import ResultsDB
    from salctl.db.paths import database_exists
    from salctl.errors import SalctlError
    from salctl.studies import get_scale, get_study, runs_by_scale

    study = get_study(name)
    if scale is not None:
        get_scale(scale)
    if not database_exists(db):
        raise SalctlError(f"no database {db}; run the study with salctl study run {name}")
    aside: dict[str, list[dict]] = {}
    with ResultsDB(db, read_only=True) as store:
        found = runs_by_scale(store, study, aside)
        present = list(found)
        if scale is None:
            if not present:
                raise SalctlError(f"{db} holds no run of study {name}; salctl study run {name} --scale ...")
            if len(present) > 1:
                raise SalctlError(f"{db} holds study {name} at scales {', '.join(present)}; "
                                  f"pass --scale to choose one")
            scale = present[0]
    sc = get_scale(scale)
    runs = found.get(scale, {p.key: [] for p in study.procedures})
    if aside.get(scale):
        console(stderr=True).print(_aside_note(study.name, sc.name, aside[scale]),
                                   soft_wrap=True, markup=False, highlight=False)
    return study, sc, runs


def _note_older(study, scale: str, db: str) -> None:
    """Before a study runs: say that its older runs in ``db`` (`_aside_note`) are not resumed."""
    from salctl.db import ResultsDB
    from salctl.db.paths import database_exists
    from salctl.studies import runs_by_scale

    if not database_exists(db):
        return
    aside: dict[str, list[dict]] = {}
    with ResultsDB(db, read_only=True) as store:
        found = runs_by_scale(store, study, aside)
    older = aside.get(scale) or [r for runs in found.get(scale, {}).values() for r in runs
                                 if _missing_of(r)]
    if older:
        console(stderr=True).print(_aside_note(study.name, scale, older, running=True),
                                   soft_wrap=True, markup=False, highlight=False)


def _aside_note(name: str, scale: str, older: list[dict], running: bool = False) -> str:
    """Why runs of a study stored before some of today's fields existed are left out (or,
    ``running``, are not resumed)."""
    fields = sorted({f for r in older for f in _missing_of(r)})
    head = (f"note: {len(older)} older run(s) of study {name} at scale {scale} (stored before "
            f"{', '.join(fields) or 'some fields'} existed)")
    if running:
        return (head + " are not resumed: this trains today's configuration as new runs, which "
                "salctl study status and report then read instead")
    return (head + " are set aside: the runs of today's configuration, which salctl study run "
            "trains, are the study now")


def _missing_of(run: dict) -> list[str]:
    """The fields of today's configuration that ``run``'s stored one lacks (those that decide
    its records: observers, such as videos, are left out)."""
    from salctl.config import RunConfig, results_config
    from salctl.studies import missing_fields

    return missing_fields(results_config(RunConfig.from_dict(run["config"]).to_dict()), run["config"])


@app.command("status")
def status(
    name: str = NAME_ARG,
    scale: str | None = typer.Option(None, "--scale", help="The scale to show. (default: the one the database holds)"),
    seeds: int | None = typer.Option(None, "--seeds", help="Seeds per procedure the study was run with, 0..N-1. (default: the study's, as the paper says)"),
    db: str = DB_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print each procedure's runs as JSON."),
) -> None:
    """What is done: each procedure's runs with their status and epochs, and the planned runs
    (each procedure at each seed) not created yet."""
    from salctl.studies import check_seeds

    study, sc, runs = _open_study(name, scale, db)
    n = check_seeds(seeds, study)
    rows = []
    for p in study.procedures:
        found = {r["seed"] for r in runs[p.key]}
        rows.append(
            {"procedure": p.key, "label": p.label,
             "runs": [{"run_id": r["run_id"], "seed": r["seed"], "status": r["status"],
                       "epochs_done": r["epochs_done"], "epochs_planned": r["epochs_planned"],
                       "held": _held(r), "mean_success": r["mean_success"]}
                      for r in runs[p.key]],
             "missing_seeds": [s for s in range(n) if s not in found]}
        )
    # A cell is a procedure at a seed: planned (seeds 0..n-1), or found at another seed.
    cells = {(row["procedure"], s) for row in rows for s in range(n)}
    cells |= {(row["procedure"], r["seed"]) for row in rows for r in row["runs"]}
    done = len({(row["procedure"], r["seed"]) for row in rows for r in row["runs"]
                if r["status"] == "completed"})
    missing = sum(len(row["missing_seeds"]) for row in rows)
    left = _time_left(study, sc, rows, db)
    if json_out:
        print_json({"study": study.name, "scale": sc.name, "seeds": n, "planned": len(cells),
                    "completed": done, "not_created": missing, "procedures": rows,
                    "left": {"run_hours": round(left.seconds / 3600, 2), "runs": left.runs,
                             "runs_not_counted": left.unknown}})
        return
    from rich.table import Table

    t = Table(title=f"study {study.name} at scale {sc.name} in {db}")
    for col in ("procedure", "run_id", "seed", "status", "epoch", "success"):
        t.add_column(col, no_wrap=col == "run_id")
    for row in rows:
        label = f"{row['label']} ({row['procedure']})"
        cells_of = [(r["seed"], [r["run_id"], r["status"], _epochs(r),
                                 "-" if r["mean_success"] is None else f"{r['mean_success']:.3f}"])
                    for r in row["runs"]]
        cells_of += [(s, ["-", "not created", "-", "-"]) for s in row["missing_seeds"]]
        for seed, (run_id, state, epochs, success) in sorted(cells_of, key=lambda c: c[0]):
            t.add_row(label, run_id, str(seed), state, epochs, success)
    out = console()
    out.print(t)
    tail = (f"; {missing} not created (salctl study run {study.name} --scale {sc.name}"
            f"{'' if seeds is None else f' --seeds {n}'} creates them)" if missing else "")
    out.print(f"{done}/{len(cells)} runs completed ({len(study.procedures)} procedures x {n} "
              f"seed(s)){tail}", soft_wrap=True, highlight=False)
    if any(_held(r) for row in rows for r in row["runs"]):
        out.print("held: completed before its last epoch, once every task had held 90% for "
                  "train.stop_after_held evaluations in a row", soft_wrap=True, highlight=False)
    if left.runs or left.unknown:
        counted = (f"left: about {left.seconds / 3600:.1f} run-hours for {left.runs} run(s) at the "
                   f"pace of the epochs recorded so far, each trained to its last epoch (a run "
                   f"that stops once its tasks hold costs less)" if left.runs else "left:")
        unknown = (f"{';' if left.runs else ''} {left.unknown} run(s) not counted, of procedures "
                   f"with no epoch on their tasks yet (salctl study plan {study.name} --scale "
                   f"{sc.name} estimates them)" if left.unknown else "")
        out.print(counted + unknown, soft_wrap=True, highlight=False)


def _time_left(study, sc, rows: list[dict], db: str):
    """`salctl.studies.time_left` of the status rows, from the runs' recorded epochs."""
    from salctl.db import ResultsDB
    from salctl.studies import procedure_tasks, time_left

    ids = [r["run_id"] for row in rows for r in row["runs"]]
    with ResultsDB(db, read_only=True) as store:
        walls = store.epoch_walls(ids) if ids else {}
    planned = next((r["epochs_planned"] for row in rows for r in row["runs"]), None)
    return time_left(rows, walls, {p.key: procedure_tasks(sc, p) for p in study.procedures}, planned)


def _held(run: dict) -> bool:
    """Whether a run completed before its planned last epoch: `train.stop_after_held` ended it."""
    from salctl.status import stopped_held

    return stopped_held(run["status"], run["epochs_done"], run["epochs_planned"])


def _epochs(run: dict) -> str:
    return f"{run['epochs_done']}/{run['epochs_planned']}" + (", held" if _held(run) else "")


@app.command("report")
def report(
    name: str = NAME_ARG,
    scale: str | None = typer.Option(None, "--scale", help="The scale to report. (default: the one the database holds; asked for when it holds several)"),
    db: str = DB_OPTION,
    out: Path = typer.Option(Path("figures"), "--out", help="Directory for the tables, curves or t-SNE."),
    threshold: float = typer.Option(0.9, "--threshold", min=0.0, max=1.0, help="Success rate a task must reach (paper: 0.9)."),
    perplexity: float = typer.Option(30.0, "--perplexity", min=1.0, help="fig7: t-SNE perplexity (below the number of stored states)."),
    json_out: bool = typer.Option(False, "--json", help="Print the report's rows (tables) or written paths as JSON."),
) -> None:
    """The study's table or figure from the database: for table1, Tables 1, 4 and 5 with the
    paper's value beside ours in every cell and whether each task's procedures rank as in the
    paper, then each seed's best success and env steps to the threshold; for figures, success
    curves and the final-success table; for fig7, the t-SNE."""
    from salctl.errors import SalctlError
    from salctl.reports import study as rs
    from salctl.reports.tables import build_tables, render, select

    study, sc, runs = _open_study(name, scale, db)
    labels = {r["run_id"]: p.label for p in study.procedures for r in runs[p.key]}
    finished = [rid for p in study.procedures for r in runs[p.key] if r["epochs_done"] > 0
                for rid in [r["run_id"]]]
    if not finished:
        raise SalctlError(f"no run of study {name} at scale {sc.name} in {db} has finished an epoch")
    from salctl.studies import code_versions

    codes = code_versions([r for p in study.procedures for r in runs[p.key]
                           if r["run_id"] in set(finished)])
    if len(codes) > 1:
        console(stderr=True).print(
            f"warning: the {len(finished)} runs of this study were trained by {len(codes)} "
            f"versions of salctl's code: " + "; ".join(
                f"{code}: {len(ids)} run(s)" for code, ids in codes.items()),
            soft_wrap=True, markup=False)
    if study.report == "tsne":
        from salctl.db import ResultsDB
        from salctl.reports.tsne import TsneParams, draw

        run_id = sorted((r for k in runs for r in runs[k] if r["epochs_done"] > 0),
                        key=lambda r: (r["seed"], r["run_id"]))[0]["run_id"]
        with ResultsDB(db, read_only=True) as store:
            paths = draw(store, run_id, out, TsneParams(perplexity=perplexity))
        _paths(paths, json_out)
        return
    sel = select(db, runs=finished)
    rs.relabel(sel, labels)
    if study.report in ("tables", "learning") and (text := sel.held_warning(threshold)) is not None:
        console(stderr=True).print(text, soft_wrap=True, markup=False, highlight=False)
    from salctl.reports.curves import plot_curves, plot_task_grid

    if study.report == "tables":
        from salctl.reports import findings as rf

        tables = rs.study_tables(study, sel, labels, threshold)
        written = rs.write(tables, out)
        found = rf.findings(sel, {r["run_id"]: p.key for p in study.procedures for r in runs[p.key]},
                            list(sel.tasks), rf.claims_for(p.key for p in study.procedures),
                            threshold=threshold)
        (out / "findings.md").write_text(
            rf.preamble("Findings: the paper's claims and our controls", threshold,
                        "its baseline (single: the single-domain learner of each task's domain)")
            + rf.render_md(found))
        (out / "findings.json").write_text(json.dumps(rf.to_dicts(found), indent=2, allow_nan=False) + "\n")
        # Beside the paper's claims, every procedure against single on each task by itself.
        per_task = rf.compare(sel, threshold=threshold)
        (out / "compare.md").write_text(
            rf.preamble("Each procedure against the single-domain learner, task by task",
                        threshold, "the single-domain learner of the task's domain")
            + rf.render_compare_md(per_task))
        (out / "compare.json").write_text(json.dumps(rf.to_dicts(per_task), indent=2, allow_nan=False) + "\n")
        written += [out / "findings.md", out / "findings.json", out / "compare.md", out / "compare.json"]
        written += plot_curves(sel, out, "range") + plot_curves(sel, out, "range", "mean_return")
        written += plot_task_grid(sel, out, "range")
        if json_out:
            typer.echo(rs.to_json(tables), nl=False)
            return
        header = f"study {study.name} at scale {sc.name} ({len(finished)} runs in {db})\n\n"
        typer.echo(header + rs.render_md(tables) + "\nFindings (areas under the learning curves and "
                   "samples and env steps to the threshold, treated minus its baseline):\n\n" + rf.render_md(found) + "\nEach task by itself "
                   "(procedure minus single):\n\n" + (rf.render_compare_md(per_task) if per_task else
                   "none: no task was trained both by a single-domain learner and by another "
                   "procedure\n"), nl=False)
        console(stderr=True).print(f"wrote {', '.join(str(p) for p in written)}", soft_wrap=True)
        return

    if study.report == "learning":
        from salctl.reports import learning

        rows = learning.learning_rows(sel, threshold)
        written = learning.write(rows, out, threshold) + learning.figures(sel, out)
        if json_out:
            print_json(json.loads(written[1].read_text()))
            return
        typer.echo(f"study {study.name} at scale {sc.name} ({len(finished)} runs in {db})\n")
        typer.echo(learning.render_md(rows, threshold), nl=False)
        console(stderr=True).print(f"wrote {', '.join(str(p) for p in written)}", soft_wrap=True)
        return

    paths = plot_curves(sel, out, "range") + plot_task_grid(sel, out, "range")
    success = build_tables(sel, threshold)["success"]
    path = out / "success.md"
    path.write_text(render(success, "md"))
    if json_out:
        print_json([str(p) for p in [*paths, path]])
        return
    typer.echo(f"study {study.name} at scale {sc.name} ({len(finished)} runs in {db})\n")
    typer.echo(render(success, "md"), nl=False)
    console(stderr=True).print(f"wrote {', '.join(str(p) for p in [*paths, path])}", soft_wrap=True)


def _paths(paths, json_out: bool) -> None:
    if json_out:
        print_json([str(p) for p in paths])
    else:
        for p in paths:
            console().print(f"wrote {p}")
