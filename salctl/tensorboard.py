"""TensorBoard: a live view of a run, written beside the results database, never instead of it.

`TensorBoardLog` is a sink like the database: `salctl.launch.execute_run` hands it each epoch's
record (`salctl.records.EpochRecord`) through the loop's ``on_epoch`` callback, and the
frames of each clip the run films through the video observer (`salctl.observers.VideoWriter`):
the frames written to the clip's MP4, encoded once more as a GIF, never decoded from the file.
The loop does not know it is there.

One TensorBoard run per salctl run, in a subfolder of the log folder named by the run's
procedure label, seed and id (`run_name`), so ``tensorboard --logdir DIR`` over a sweep shows
every run by what it is. Each epoch logs, at the step of its env steps per task (the x axis of
the paper's curves):

- ``success/<task>`` and ``return/<task>``: each task's evaluation success rate and mean return;
- ``success/<domain>/mean`` and ``return/<domain>/mean``: each domain's means over its tasks;
- ``learner/<statistic>``: the learner's losses and temperatures, means over the epoch;
- ``samples/<task>``: transitions of the task that went into gradient steps so far;
- ``share/<domain>``: the domain's share of each batch during the epoch;
- ``video/<domain>``: the epoch's clip of the domain when ``train.video_every`` films it (an
  animated image, which TensorBoard's Images tab plays).

A resumed run purges what its previous process logged after the checkpoint it resumes from
(``purge_step``), so each step is shown once. The ``tensorboard`` package is an optional extra:
``pip install 'salctl[tensorboard]'``.

A view never stops the run it shows: when a write to the log fails after it opened (a full disk,
a folder removed), the log says so once through ``notice`` and is written no more, and the run
goes on recording to the database. Only a log that cannot be opened at all stops a run before it
starts, in one line.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from salctl.errors import SalctlError

INSTALL = "pip install 'salctl[tensorboard]'"


def run_name(label: str, seed: int, run_id: str) -> str:
    """A TensorBoard run's folder name: ``FK&MW(50-50) seed 0 5106a69a69c4``, with every
    character a file name cannot hold replaced."""
    text = f"{label} seed {seed} {run_id}".replace("/", "-")
    return re.sub(r"[^\w&()+,.=\- ]", "_", text)


def _writer_class():
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as e:  # torch raises this when the tensorboard package is missing
        raise SalctlError(f"TensorBoard logging needs the tensorboard package ({e}): {INSTALL}") from None
    return SummaryWriter


class TensorBoardLog:
    """The TensorBoard run of one salctl run (module docstring). ``run`` is a
    `salctl.db.ResultsDB.get_run` dict; ``resumed_at`` the env steps per task of the checkpoint
    the run resumes from (0: a fresh start)."""

    def __init__(self, logdir: str | Path, run: Mapping[str, Any], resumed_at: int = 0,
                 notice: Callable[[str], None] = print):
        from salctl.labels import run_label

        writer = _writer_class()
        label = run_label(dict(run))
        if label == "Single domain":  # one per domain: say which
            domains = sorted({t.split("/", 1)[0] for t in run["tasks"]})
            label += f" {'+'.join(domains)}"
        self.path = Path(logdir).expanduser() / run_name(label, int(run["seed"]), run["run_id"])
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._w = writer(log_dir=str(self.path), purge_step=resumed_at + 1 if resumed_at else None)
        except OSError as e:
            raise SalctlError(f"cannot write the TensorBoard log {self.path} ({e.strerror or e})") from None
        self._domains: dict[str, list[str]] = {}
        for key in run["tasks"]:
            self._domains.setdefault(key.split("/", 1)[0], []).append(key)
        self._per_epoch = int(run["config"]["train"]["steps_per_epoch"])
        self._notice = notice
        self.failed: str | None = None  # why the log stopped, once a write failed

    def _write(self, what: str, fn: Callable[[], None]) -> None:
        """Run one write; the first failure stops the log, said once (module docstring)."""
        if self.failed is not None:
            return
        try:
            fn()
        except Exception as e:  # a view's failure is not the run's
            self.failed = f"{type(e).__name__}: {e}"
            self._notice(f"TensorBoard log {self.path} stopped at {what} ({self.failed}); "
                         "the run goes on, its records are in the database")

    def _step(self, epoch: int) -> int:
        """Env steps per task at the end of ``epoch`` (every task steps together)."""
        return epoch * self._per_epoch

    def epoch(self, rec) -> None:
        """Log one epoch's record (`salctl.records.EpochRecord`)."""
        self._write(f"epoch {rec.epoch}", lambda: self._epoch(rec))

    def _epoch(self, rec) -> None:
        w = self._w
        step = self._step(rec.epoch)
        by_task = {t.task: t for t in rec.tasks}
        for t in rec.tasks:
            w.add_scalar(f"success/{t.task}", t.success_rate, step)
            w.add_scalar(f"return/{t.task}", t.mean_return, step)
            w.add_scalar(f"samples/{t.task}", t.samples_updated, step)
        for domain, keys in self._domains.items():
            mine = [by_task[k] for k in keys if k in by_task]
            if mine:
                w.add_scalar(f"success/{domain}/mean", sum(t.success_rate for t in mine) / len(mine), step)
                w.add_scalar(f"return/{domain}/mean", sum(t.mean_return for t in mine) / len(mine), step)
        for name, value in sorted(rec.stats.items()):
            w.add_scalar(f"learner/{name}", value, step)
        for domain, share in sorted(rec.shares.items()):
            w.add_scalar(f"share/{domain}", share, step)
        w.flush()

    def clip(self, epoch: int, domain: str, frames: Sequence[np.ndarray], fps: float) -> None:
        """Log one clip of the run (`salctl.observers.VideoWriter` hands it the frames it wrote
        to the clip's MP4), as an animated GIF encoded from those frames."""
        self._write(f"epoch {epoch}'s clip of {domain}", lambda: self._clip(epoch, domain, frames, fps))

    def _clip(self, epoch: int, domain: str, frames: Sequence[np.ndarray], fps: float) -> None:
        from tensorboard.compat.proto.summary_pb2 import Summary

        from salctl.render.encoding import gif_bytes

        height, width = frames[0].shape[:2]
        image = Summary.Image(height=height, width=width, colorspace=3,
                              encoded_image_string=gif_bytes(frames, fps))
        tag = f"video/{domain}"
        # SummaryWriter's public add_image encodes one PNG frame and add_video needs moviepy; an
        # animated GIF goes in as an image summary through the writer's own event file (one
        # file per run, which TensorBoard reads back whole).
        self._w._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]),
                                               self._step(epoch))
        self._w.flush()

    def close(self) -> None:
        if self.failed is None:
            self._write("its close", self._w.close)
        else:  # its writer thread still ends
            with contextlib.suppress(Exception):
                self._w.close()

