"""The Rich progress display of a training run, always on stderr."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Column


class TrainProgress:
    """The run id and "epoch E/N" (the epoch being trained, of the run's planned epochs), a
    bar over all epochs, then a status line: the phase, env steps/s, updates/s and the last
    mean success, the part a narrow terminal cuts."""

    def __init__(self, run_id: str):
        self.console = Console(stderr=True)
        self._bar = Progress(
            TextColumn(f"[bold]{run_id}[/] epoch {{task.fields[epoch]}}",
                       table_column=Column(no_wrap=True)),
            BarColumn(bar_width=10),
            TextColumn("{task.fields[status]}",
                       table_column=Column(no_wrap=True, overflow="ellipsis", ratio=1)),
            TimeElapsedColumn(),
            console=self.console,
            transient=False,
            expand=True,
        )
        self._task = None
        self._rates = "warm-up"
        self._success = "-"

    def __enter__(self) -> TrainProgress:
        self._bar.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._bar.__exit__(*exc)

    def notice(self, msg: str) -> None:
        self.console.print(msg)

    def update(self, p) -> None:
        epoch = epoch_text(p.epoch, p.epochs)
        if self._task is None:
            self._task = self._bar.add_task("train", total=p.epochs, completed=p.epoch - 1,
                                            status="", epoch=epoch)
        if p.phase == "train":
            self._rates = f"{p.env_steps_per_s:,.0f} env steps/s, {p.updates_per_s:,.1f} updates/s"
        if p.mean_success is not None:
            self._success = f"{p.mean_success:.3f}"
        done = p.epoch if p.phase == "done" else p.epoch - 1 + p.step / max(p.steps, 1) * 0.999
        status = f"{p.phase}: success {self._success}, {self._rates}"
        self._bar.update(self._task, completed=done, status=status, epoch=epoch)


def epoch_text(epoch: int, epochs: int) -> str:
    """``12/200``, the epoch padded to the width of the last, so the line does not move."""
    return f"{epoch:>{len(str(epochs))}}/{epochs}"


def say_interrupted(store, run_id: str, db: str) -> None:
    """After Ctrl-C stopped run ``run_id`` (`salctl.launch.execute_run` has marked it failed,
    "interrupted"): one line on stderr with the epochs the database kept and the command
    that resumes the run from its last checkpoint."""
    import shlex
    import sys

    try:
        run = store.get_run(run_id)
        done, planned = run["epochs_done"], run["epochs_planned"]
        kept = (f"kept {done}/{planned} epoch(s)" if done else f"no epoch of {planned} finished")
    except Exception:  # the database is out of reach: the command still resumes it
        kept = "kept the epochs it finished"
    print(f"salctl: interrupted: run {run_id} {kept} in {db}; resume it with "
          f"`salctl runs resume {run_id} --db {shlex.quote(db)}`", file=sys.stderr)
