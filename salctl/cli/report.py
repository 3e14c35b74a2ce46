"""`salctl report`: the paper's tables and success curves, rebuilt from the results database."""

from __future__ import annotations

from pathlib import Path

import typer

from salctl.cli._options import DB_OPTION, json_option
from salctl.cli._out import console, print_json

app = typer.Typer(rich_markup_mode="markdown", help="Tables 1, 4 and 5 and success curves from the results database.", no_args_is_help=True)

RUNS_OPTION = typer.Option(None, "--runs", help="Only these run ids (comma-separated).")
ARCH_OPTION = typer.Option(None, "--arch", help="Only runs of these architectures (comma-separated).")
ALIGNMENT_OPTION = typer.Option(None, "--alignment", help="Only runs with these alignments (comma-separated).")
RATIO_OPTION = typer.Option(None, "--ratio", help="Only runs with these data ratios (comma-separated).")
CURVE_METRICS = {"success": "success_rate", "return": "mean_return"}


@app.command("tables")
def tables(
    db: str = DB_OPTION,
    fmt: str = typer.Option("md", "--format", help="md (printed), csv, latex or json (long form, one object per cell)."),
    out: Path | None = typer.Option(None, "--out", help="Write one file per table (table1, table4, table5, success) into this directory instead of printing."),
    threshold: float = typer.Option(0.9, "--threshold", min=0.0, max=1.0, help="Success rate a task must reach (paper: 0.9)."),
    runs: str | None = RUNS_OPTION,
    arch: str | None = ARCH_OPTION,
    alignment: str | None = ALIGNMENT_OPTION,
    ratio: str | None = RATIO_OPTION,
    json_out: bool = json_option("Print the tables as JSON, as --format json does; with --out, write them as .json files and print their paths as a JSON list."),
) -> None:
    """Millions of a task's samples updated until it first reaches the threshold, then
    thousands of its env steps (Tables 1, 4, 5): the mean over the seeds that reached it with
    n/N, `- (0/N)` where none did, `-` where the procedure did not train the task; then the
    paper's total (its sum, which counts 0 for a task never reached), the tasks each column
    reached and the mean over the tasks every column reached. Also the final success per task
    with an IQM and its 95% stratified-bootstrap interval. The settings every column of a
    table shares are said once above it, not in each header.

    Only finished epochs are stored, so runs of any status count with the epochs they finished.
    """
    from salctl.errors import SalctlError
    from salctl.reports.tables import FORMATS, build_tables, render_all, select, write_all

    if fmt not in FORMATS:
        raise SalctlError(f"unknown format {fmt!r}; valid formats: {', '.join(FORMATS)}")
    if json_out and fmt not in ("md", "json"):  # md: the default, not asked for
        raise SalctlError(f"--json writes JSON; it does not take --format {fmt}")
    fmt = "json" if json_out else fmt
    sel = select(db, runs=runs, arch=arch, alignment=alignment, ratio=ratio)
    _warn_held(sel, threshold)
    built = build_tables(sel, threshold)
    if out is None:
        typer.echo(render_all(built, fmt), nl=False)
        return
    paths = write_all(built, fmt, out)
    if json_out:
        print_json([str(p) for p in paths])
        return
    for path in paths:
        typer.echo(str(path))


@app.command("curves")
def curves(
    db: str = DB_OPTION,
    out: Path = typer.Option(Path("figures"), "--out", help="Directory for curves_<mw|fk|all>.png and .pdf."),
    band: str = typer.Option("range", "--band", help="Shaded band: range (min-max over seeds, as the paper) or ci (95% stratified-bootstrap interval)."),
    metric: str = typer.Option("success", "--metric", help="success (curves_<domain>) or return (returns_<domain>: the mean return, which shows learning before any success)."),
    per_task: bool = typer.Option(False, "--per-task", help="Also tasks.png/.pdf: one column per task, its success curve above its return curve."),
    runs: str | None = RUNS_OPTION,
    arch: str | None = ARCH_OPTION,
    alignment: str | None = ALIGNMENT_OPTION,
    ratio: str | None = RATIO_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print the written paths as a JSON list."),
) -> None:
    """Mean success (or return) over tasks against env steps per task, one line per procedure:
    one figure per domain and one for all, PNG and PDF at paper column width (3.3 in)."""
    from salctl.errors import SalctlError
    from salctl.reports.curves import BANDS, plot_curves, plot_task_grid
    from salctl.reports.tables import select

    if band not in BANDS:
        raise SalctlError(f"unknown band {band!r}; valid bands: {', '.join(BANDS)}")
    if metric not in CURVE_METRICS:
        raise SalctlError(f"unknown metric {metric!r}; valid metrics: {', '.join(CURVE_METRICS)}")
    sel = select(db, runs=runs, arch=arch, alignment=alignment, ratio=ratio)
    paths = plot_curves(sel, out, band, CURVE_METRICS[metric])
    if per_task:
        paths += plot_task_grid(sel, out, band)
    if json_out:
        print_json([str(p) for p in paths])
        return
    for p in paths:
        typer.echo(str(p))


@app.command("compare")
def compare(
    db: str = DB_OPTION,
    baseline: str = typer.Option("single", "--baseline", help="The architecture every other procedure is compared with."),
    threshold: float | None = typer.Option(None, "--threshold", min=0.0, max=1.0, help="Also compare the samples to this success rate (the tables' measure; paper: 0.9), over the seeds that reached it."),
    runs: str | None = RUNS_OPTION,
    arch: str | None = ARCH_OPTION,
    alignment: str | None = ALIGNMENT_OPTION,
    ratio: str | None = RATIO_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print the comparisons as JSON."),
) -> None:
    """Every procedure against the single-domain learner, task by task: the areas under the
    success and return curves (mean over evaluations, over the epochs every compared run has),
    procedure minus baseline, with the exact 95% bootstrap interval over seeds, the exact
    permutation p-value and a verdict at p <= 0.05 (or why none is possible: 3 seeds against
    3 cannot reach it; docs/protocol.md)."""
    import dataclasses

    from salctl.errors import SalctlError
    from salctl.reports.findings import compare as compare_runs
    from salctl.reports.findings import render_compare_md
    from salctl.reports.names import shared_settings
    from salctl.reports.tables import select

    sel = select(db, runs=runs, arch=arch, alignment=alignment, ratio=ratio)
    if not any(c.arch == baseline for c in sel.columns):
        raise SalctlError(f"no run of architecture {baseline!r} among the selected runs of {db}: "
                          "nothing to compare with")
    if threshold is not None:
        _warn_held(sel, threshold)
    rows = compare_runs(sel, baseline, threshold)
    if not rows:
        raise SalctlError(f"no task of the selected runs of {db} was trained both by {baseline} "
                          "and by another procedure")
    if json_out:
        print_json([dataclasses.asdict(r) for r in rows])
        return
    # The settings every procedure shares, said once above the table instead of in every row.
    names, shared = shared_settings([c.label for c in sel.columns])
    short = dict(zip((c.label for c in sel.columns), names, strict=True))
    rows = [dataclasses.replace(r, procedure=short[r.procedure]) for r in rows]
    typer.echo((f"All procedures: {shared}.\n\n" if shared else "") + render_compare_md(rows, baseline), nl=False)


def _warn_held(sel, threshold: float) -> None:
    """Say on stderr when runs that stopped at 90% are read at a higher threshold."""
    if (text := sel.held_warning(threshold)) is not None:
        console(stderr=True).print(text, soft_wrap=True, markup=False, highlight=False)
