"""The `salctl` command line: a thin layer over the package.

Each noun is a sub-app in its own module; heavy imports (torch, MuJoCo, SQLAlchemy, pandas)
happen inside the commands, so ``salctl --help`` starts instantly.

The environment's settings (``SALCTL_*``, ``MUJOCO_GL``: `salctl.settings`) are read here, once,
before any command runs: a bad value is one line and exit status 2, whatever the command. The
commands take them from the context (`salctl.cli._options.settings_of`) and pass them down.
"""

from __future__ import annotations

import os
import sys

import typer

from salctl.cli import alignment, envs, render, report, runs, study, sweep, train, tsne
from salctl.errors import SalctlError
from salctl.settings import Settings

app = typer.Typer(rich_markup_mode="markdown",
    name="salctl",
    help="Train one SAC agent across Meta-World MT10 and Franka Kitchen with a Shared, "
    "domain-Agnostic, Latent (SAL) policy, and rebuild the paper's tables and figures.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _read_settings(ctx: typer.Context) -> None:
    # Once per command line, before the command's options: --db's default is SALCTL_DB's.
    ctx.obj = Settings.from_env(os.environ)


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
    """Console entry point: every error is one line on stderr. A user error (a `SalctlError`,
    or an option or argument the command line refuses) exits with status 2, Ctrl-C with 130
    (`salctl train` and `salctl runs resume` first say what was kept and how to resume)."""
    try:
        code = app(standalone_mode=False)
    except SalctlError as e:
        print(f"salctl: error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        # A run being trained is already marked failed ("interrupted") and resumable.
        print("salctl: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as e:
        # Typer's usage errors (click's, vendored by some Typer versions: matched by shape).
        kind = type(e).__name__
        if kind == "NoArgsIsHelpError":  # `salctl runs`: Typer has printed its help
            sys.exit(2)
        if kind == "Abort":  # end of input at a prompt
            print("salctl: aborted", file=sys.stderr)
            sys.exit(1)
        if not (hasattr(e, "format_message") and isinstance(getattr(e, "exit_code", None), int)):
            raise
        print(f"salctl: error: {_usage_error(e)}", file=sys.stderr)
        sys.exit(e.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


def _usage_error(e: Exception) -> str:
    """A usage error as one line: its message, then where the command's help is."""
    message = " ".join(e.format_message().split())  # type: ignore[attr-defined]
    ctx = getattr(e, "ctx", None)
    return message if ctx is None else f"{message} (see {ctx.command_path} --help)"
