"""`salctl report`: the paper's tables and success curves, rebuilt from the results database."""

from __future__ import annotations

from pathlib import Path

import typer

from salctl.cli._options import DB_OPTION
from salctl.cli._out import print_json

app = typer.Typer(help="Tables 1, 4 and 5 and success curves from the results database.", no_args_is_help=True)

RUNS_OPTION = typer.Option(None, "--runs", help="Only these run ids (comma-separated).")
ARCH_OPTION = typer.Option(None, "--arch", help="Only runs of these architectures (comma-separated).")
ALIGNMENT_OPTION = typer.Option(None, "--alignment", help="Only runs with these alignments (comma-separated).")
RATIO_OPTION = typer.Option(None, "--ratio", help="Only runs with these data ratios (comma-separated).")


@app.command("tables")
def tables(
    db: str = DB_OPTION,
    fmt: str = typer.Option("md", "--format", help="md (printed), csv, latex or json (long form, one object per cell)."),
    out: Path | None = typer.Option(None, "--out", help="Write one file per table (table1, table4, table5, success) into this directory instead of printing."),
    threshold: float = typer.Option(0.9, "--threshold", help="Success rate a task must reach (paper: 0.9)."),
    runs: str | None = RUNS_OPTION,
    arch: str | None = ARCH_OPTION,
    alignment: str | None = ALIGNMENT_OPTION,
    ratio: str | None = RATIO_OPTION,
) -> None:
    """Millions of a task's samples updated until it first reaches the threshold (Tables 1, 4,
    5: mean over the seeds that reached it, n/N, 0 where none did, total row) and the final
    success per task with an IQM and its 95% stratified-bootstrap interval.

    Only finished epochs are stored, so runs of any status count with the epochs they finished.
    """
    from salctl.errors import SalctlError
    from salctl.reports.tables import FORMATS, build_tables, render_all, select, write_all

    if fmt not in FORMATS:
        raise SalctlError(f"unknown format {fmt!r}; valid formats: {', '.join(FORMATS)}")
    sel = select(db, runs=runs, arch=arch, alignment=alignment, ratio=ratio)
    built = build_tables(sel, threshold)
    if out is None:
        typer.echo(render_all(built, fmt), nl=False)
        return
    for path in write_all(built, fmt, out):
        typer.echo(str(path))


@app.command("curves")
def curves(
    db: str = DB_OPTION,
    out: Path = typer.Option(Path("figures"), "--out", help="Directory for curves_<mw|fk|all>.png and .pdf."),
    band: str = typer.Option("range", "--band", help="Shaded band: range (min-max over seeds, as the paper) or ci (95% stratified-bootstrap interval)."),
    runs: str | None = RUNS_OPTION,
    arch: str | None = ARCH_OPTION,
    alignment: str | None = ALIGNMENT_OPTION,
    ratio: str | None = RATIO_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print the written paths as a JSON list."),
) -> None:
    """Mean success over tasks against env steps per task, one line per procedure: one figure
    per domain and one for both, PNG and PDF at paper column width (3.3 in)."""
    from salctl.errors import SalctlError
    from salctl.reports.curves import BANDS, plot_curves
    from salctl.reports.tables import select

    if band not in BANDS:
        raise SalctlError(f"unknown band {band!r}; valid bands: {', '.join(BANDS)}")
    sel = select(db, runs=runs, arch=arch, alignment=alignment, ratio=ratio)
    paths = plot_curves(sel, out, band)
    if json_out:
        print_json([str(p) for p in paths])
        return
    for p in paths:
        typer.echo(str(p))
