"""The `salctl` command line: a thin layer over the package.

Each noun is a sub-app in its own module; heavy imports (torch, MuJoCo, SQLAlchemy, pandas)
happen inside the commands, so ``salctl --help`` starts instantly.
"""

from __future__ import annotations

import sys

import typer

from salctl.cli import alignment, envs, render, report, runs, study, sweep, train, tsne
from salctl.errors import SalctlError

app = typer.Typer(
    name="salctl",
    help="Train one SAC agent across Meta-World MT10 and Franka Kitchen with a Shared, "
    "domain-Agnostic, Latent (SAL) policy, and rebuild the paper's tables and figures.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("envs")(envs.envs)
app.add_typer(alignment.app, name="alignment")
app.command("train")(train.train)
app.add_typer(runs.app, name="runs")
app.add_typer(report.app, name="report")
app.command("tsne")(tsne.tsne)
app.command("render")(render.render)
app.add_typer(study.app, name="study")
app.command("sweep")(sweep.sweep)
app.command("worker")(sweep.worker)


def main() -> None:
    """Console entry point: user errors become one line on stderr and exit status 2."""
    try:
        app()
    except SalctlError as e:
        print(f"salctl: error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        # A run being trained is already marked failed ("interrupted") and resumable.
        print("salctl: interrupted", file=sys.stderr)
        sys.exit(130)
