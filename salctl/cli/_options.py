"""Options that several commands share, defined once so every command shows the same flag,
default and help text.

Only typer is imported here: command modules import this at ``salctl --help`` time.
"""

from __future__ import annotations

from typing import Any

import typer

from salctl.config import MAX_SEED
from salctl.settings import Settings


def settings_of(ctx: typer.Context) -> Settings:
    """The settings this command line read from the environment once, before the command ran
    (`salctl.cli`'s callback); read here when the command was invoked without it."""
    obj = ctx.find_root().obj
    return obj if isinstance(obj, Settings) else Settings.from_env()


def _db_default(ctx: typer.Context, value: str | None) -> str:
    return settings_of(ctx).db if value is None else value


DB_OPTION = typer.Option(
    None, "--db", callback=_db_default, show_default="results.db, or $SALCTL_DB",
    help="Results database: a SQLite path or any SQLAlchemy URL.",
)

STALE_OPTION = typer.Option(
    60.0, "--stale-after", min=0.0,
    help="Seconds without a heartbeat after which a running run counts as abandoned by its worker.",
)


def device_option(help: str = "auto (CUDA when visible), cpu or cuda.") -> Any:
    """`--device` (default auto); a command may word the help for its own case."""
    return typer.Option("auto", "--device", help=help)


def runs_dir_option(help: str = "Where run directories go. (default: runs/ beside a SQLite file)") -> Any:
    """`--runs-dir` (default: runs/ beside a SQLite results file); help worded per command."""
    return typer.Option(None, "--runs-dir", help=help)


DEVICE_OPTION = device_option()


def seed_option(default: Any, help: str) -> Any:
    """`--seed`, refused outside 0 .. `salctl.config.MAX_SEED` before anything runs or is
    written (a negative seed would fail deep in numpy, after the run's row was created)."""
    return typer.Option(default, "--seed", min=0, max=MAX_SEED, help=help)

TENSORBOARD_OPTION = typer.Option(
    None, "--tensorboard", metavar="DIR",
    help="Also log every run to TensorBoard under DIR, one TensorBoard run per salctl run named by its procedure label, seed and id (needs pip install 'salctl\\[tensorboard]'). The database stays the record.",
)

OVERSIZE_OPTION = typer.Option(
    False, "--allow-oversize",
    help="Start runs whose full replay buffers exceed this machine's memory (refused otherwise).",
)


def json_option(help: str) -> Any:
    """`--json`: one JSON document on stdout instead of text for people; help worded per
    command."""
    return typer.Option(False, "--json", help=help)


# The options of a sweep's launch (`salctl sweep`, `salctl study run`).
BACKEND_OPTION = typer.Option("local", "--backend", help="local (worker processes on this machine) or ray.")
WORKERS_OPTION = typer.Option(1, "--workers", min=1, help="Local backend: worker processes at once.")
ADDRESS_OPTION = typer.Option(None, "--address", help="Ray backend: cluster address (e.g. ray://head:10001); a local Ray when omitted.")
CPUS_PER_RUN_OPTION = typer.Option(1.0, "--cpus-per-run", min=0.0, help="Ray backend: CPUs each run declares.")
GPUS_PER_RUN_OPTION = typer.Option(0.0, "--gpus-per-run", min=0.0, help="Ray backend: GPUs each run declares.")
RETRY_FAILED_OPTION = typer.Option(False, "--retry-failed", help="Also restart runs that failed.")
SWEEP_JSON_OPTION = typer.Option(False, "--json", help="Print the outcome of every run as JSON on stdout.")


# The dry run's calibration (`salctl train --dry-run`, `salctl study plan`; salctl/calibration.py).
RECALIBRATE_OPTION = typer.Option(
    False, "--recalibrate",
    help="Measure the times again instead of reusing the calibration cache ($SALCTL_CACHE_DIR, default ~/.cache/salctl), and store the new ones.",
)
NO_CALIBRATE_OPTION = typer.Option(
    False, "--no-calibrate",
    help="Measure nothing: sizes, parameters and memory only, no times (answers at once).",
)

DRY_RUN_OPTION = typer.Option(
    False, "--dry-run", help="Say what the sweep would do (runs new, to run, complete, held by a "
    "live worker) and stop: nothing is created or started.")
