"""``--alignment auto``: a calibration run with unique IDs, the alignment inferred from it, then
the run itself with the inferred IDs.

The calibration is the run's own configuration with ``alignment: unique`` and
``train.infer_epochs`` epochs (with ``infer_method: affinity`` it measures TAG every
``train.affinity_every`` steps, 10 if that is 0). It trains in ``RUN_DIR/calibration/`` with its
own checkpoints, so a run killed while calibrating resumes there, and with the run's seed, so
the whole of it is deterministic. Its latents or affinities give the matrix
(`salctl.infer.methods`), `salctl.infer.matching` the groups (``train.infer_threshold``), and
the alignment file with its evidence is written to ``RUN_DIR/alignment-auto.yaml``; the caller
records the IDs on the run (`salctl.launch.execute_run`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path

from salctl.config import RunConfig
from salctl.infer import Inferred
from salctl.infer.matching import ids_from_groups, match, pairs_of
from salctl.infer.methods import evidence
from salctl.settings import Settings

CALIBRATION_DIR = "calibration"
ALIGNMENT_FILE = "alignment-auto.yaml"


def calibration_config(cfg: RunConfig) -> RunConfig:
    """The calibration run's configuration (see the module docstring)."""
    t = cfg.train
    every = t.affinity_every or (10 if t.infer_method == "affinity" else 0)
    return dataclasses.replace(
        cfg, alignment="unique",
        train=dataclasses.replace(t, epochs=t.infer_epochs, affinity_every=every),
    )


def _stored(run_dir: Path) -> list[dict]:
    """The calibration's latents and affinity files as artifact rows (newest last)."""
    rows = []
    for kind, pattern in (("latents", "latents-*.npz"), ("affinity", "affinity-*.npz")):
        for p in sorted(run_dir.glob(pattern)):
            rows.append({"kind": kind, "epoch": int(p.stem.rsplit("-", 1)[1]), "path": str(p)})
    return rows


def calibrate(cfg: RunConfig, device: str, run_dir: Path, run_id: str,
              notice: Callable[[str], None] = lambda _m: None,
              settings: Settings | None = None) -> tuple[dict[str, int], Inferred, Path]:
    """Train (or resume) the calibration, infer the alignment, write its file; returns the run
    tasks' IDs, the inference and the file. ``settings``: the run's (`salctl.launch`)."""
    from salctl.observers import run_observers
    from salctl.plan import plan_run
    from salctl.training import Trainer

    calib = calibration_config(cfg)
    cdir = Path(run_dir) / CALIBRATION_DIR
    plan = plan_run(calib, device)
    trainer = Trainer(plan, cdir, settings=settings)
    if trainer.resume(notice) is not None and trainer.epoch < calib.train.epochs:
        notice(f"resuming the calibration of run {run_id} at epoch {trainer.epoch}")
    if trainer.recorded_epoch < calib.train.epochs:
        notice(f"calibrating run {run_id}: {calib.train.epochs} epoch(s) with unique IDs")
        trainer.run(observers=run_observers())
    t = cfg.train
    ev = evidence(t.infer_method, artifacts=_stored(cdir), run_dir=cdir, config=calib,
                  alignment_ids=dict(plan.alignment_ids))
    groups = match(ev.tasks, ev.matrix, t.infer_threshold)
    res = Inferred(run_id, ev, groups, pairs_of(ev.tasks, ev.matrix, groups), t.infer_threshold)
    path = Path(run_dir) / ALIGNMENT_FILE
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(res.yaml(f"auto-{t.infer_method}-{run_id}"))
    os.replace(tmp, path)
    ids = ids_from_groups(ev.tasks, groups)
    return {k: ids[k] for k in cfg.tasks}, res, path
