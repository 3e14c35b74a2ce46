"""`salctl render`: episodes as video, from a run's checkpoint or a scripted solver."""

from __future__ import annotations

from pathlib import Path

import typer

from salctl.cli._options import DB_OPTION, seed_option, settings_of
from salctl.cli._out import console, print_json
from salctl.errors import SalctlError


def render(
    ctx: typer.Context,
    run_id: str | None = typer.Argument(None, help="Run id, or a prefix only it starts with (see `salctl runs list`); or --scripted."),
    out: Path = typer.Option(..., "--out", help="Output video: FILE.mp4 (needs imageio-ffmpeg) or FILE.gif."),
    scripted: str | None = typer.Option(None, "--scripted", help="Comma-separated task keys to film with their scripted solvers instead of a run, e.g. fk/microwave."),
    epoch: str = typer.Option("latest", "--epoch", help="The run's checkpoint to act with: an epoch number or latest (only the newest two are kept)."),
    tasks: str | None = typer.Option(None, "--tasks", help="Comma-separated task keys of the run to film (default: all its tasks), one grid tile each."),
    episodes: int = typer.Option(1, "--episodes", min=1, help="Episodes per task, one after another (a run's: its evaluation episodes 0..K-1 of that epoch)."),
    steps: int | None = typer.Option(None, "--steps", min=1, help="Steps per episode (default: the run's or the domain's episode length)."),
    every: int = typer.Option(1, "--every", min=1, help="Film every N-th step (and each episode's first and last)."),
    size: str = typer.Option("320x240", "--size", help="Width x height of one tile in pixels."),
    fps: float = typer.Option(25.0, "--fps", min=1.0, help="Frames per second of the video."),
    cols: int | None = typer.Option(None, "--cols", min=1, help="Columns of the grid (default: the squarest)."),
    seed: int = seed_option(0, "--scripted: reset seed of the first episode (episode e: seed + e)."),
    db: str = DB_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print what was written as JSON."),
) -> None:
    """Film episodes: a run acting deterministically from one of its checkpoints, as its
    evaluation does, or a scripted solver; several tasks make a grid of labelled tiles."""
    from salctl.render import check_output, parse_size, render_run, render_scripted

    check_output(out)
    tile = parse_size(size)
    err = console(stderr=True)

    def notice(msg: str) -> None:
        err.print(msg, highlight=False)

    common = dict(episodes=episodes, steps=steps, every=every, size=tile, fps=fps, cols=cols,
                  notice=notice, gl=settings_of(ctx).mujoco_gl)
    if scripted is not None:
        if run_id is not None:
            raise SalctlError("pass a run id or --scripted KEYS, not both")
        if tasks is not None or epoch != "latest":
            raise SalctlError("--tasks and --epoch are for a run; --scripted takes the task keys itself")
        result = render_scripted(scripted, out, seed=seed, **common)
    else:
        if run_id is None:
            raise SalctlError("pass a run id (see `salctl runs list`) or --scripted KEYS")
        result = render_run(db, run_id, out, epoch=epoch, tasks=tasks, **common)
    if json_out:
        print_json(result.to_dict())
        return
    per = ", ".join(f"{d} {s:.3f} s" for d, s in result.seconds_per_frame.items())
    console().print(
        f"wrote {result.out}: {result.frames} frames, {result.width}x{result.height}"
        f"{'' if result.epoch is None else f', epoch {result.epoch}'}; "
        f"rendering per tile frame: {per}", highlight=False,
    )
