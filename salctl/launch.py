"""Creating and executing runs: the glue between a configuration, the database and the loop.

`create_run` adds a pending run row for a checked `salctl.plan.RunPlan` (planning it from a
config when given one); `execute_run` claims a run, plans it from its stored configuration and
alignment IDs,
resumes it from its newest readable checkpoint, trains it while the database records each
epoch (the loop's callback), and ends it completed, or failed with its error. `salctl train` and
`salctl worker` both go through these two functions.

Settings (`salctl.settings.Settings`): both take the command line's as ``settings``; a caller
that passes none gets the defaults, ``Settings()``, not the environment's. A run records the
settings that change what it writes (its replay copies) when it is created, and every
execution of it writes as recorded.
"""

from __future__ import annotations

import contextlib
import functools
import os
import socket
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from salctl.alignments import AUTO
from salctl.config import RunConfig
from salctl.db import DatabaseBusy, ResultsDB, new_run_id
from salctl.errors import SalctlError
from salctl.plan import RunPlan, check_device, check_memory, plan_run
from salctl.seeds import EVAL_SEEDS, eval_by_place
from salctl.settings import Settings
from salctl.status import RunStatus


def default_runs_dir(db_url: str) -> Path:
    """Run directories sit beside a SQLite file (``results.db`` -> ``runs/``), else in ``./runs``."""
    path = db_url.removeprefix("sqlite:///")
    if "://" in path or path in ("", ":memory:"):
        return Path("runs")
    return Path(path).resolve().parent / "runs"


def create_run(
    db: ResultsDB, run: RunConfig | RunPlan, runs_dir: Path, device: str | None = None,
    *, allow_oversize: bool = False, if_absent: bool = False, run_id: str | None = None,
    settings: Settings | None = None,
) -> str:
    """Add a pending run row for ``run``: a plan (`salctl.plan.plan_run`, whose device is
    used), or a config, planned here on ``device``. Nothing is written unless it plans and,
    without ``allow_oversize``, its full replay buffers fit in this machine's memory. With
    ``if_absent``, the id of a run of the same configuration is returned when there is one
    (`ResultsDB.create_run`). The run's directory is ``runs_dir/RUN_ID``, which the database
    stores relative to its own folder when it lies below it (`salctl.db.paths`), so a study
    travels with its runs; `ResultsDB.get_run` gives it back resolved for this machine.
    What ``settings`` (default `Settings()`) change of the run's records, its replay copies,
    is recorded with its versions (`Settings.recorded`), outside its configuration and hash."""
    if isinstance(run, RunPlan):
        plan = run  # checked where it was planned, its device included (`salctl.sweep.plan`)
    else:
        plan = plan_run(run, device or "auto")
        check_device(plan.device)
        check_memory(plan, allow_oversize)
    cfg = plan.config
    run_id = run_id or new_run_id()
    run_dir = Path(runs_dir).resolve() / run_id
    return db.create_run(
        cfg,
        alignment_ids=dict(plan.alignment_ids),
        run_dir=str(run_dir),
        device=plan.device,
        versions={**versions(), **(settings or Settings()).recorded(), "eval_seeds": EVAL_SEEDS},
        epochs_planned=cfg.train.epochs,
        run_id=run_id,
        if_absent=if_absent,
    )


HEARTBEAT_S = 10.0
"""Seconds between a worker's heartbeats (shorter when the staleness window is short)."""


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


class Heartbeat:
    """Refresh a run's heartbeat every ``interval`` seconds from a daemon thread."""

    def __init__(self, db: ResultsDB, run_id: str, interval: float):
        self._db, self._run_id, self._interval = db, run_id, interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat-{run_id}", daemon=True)

    def _beat(self) -> None:
        while not self._stop.wait(self._interval):
            # A busy database: the next beat, or the epoch write, will do.
            with contextlib.suppress(SalctlError):
                self._db.heartbeat(self._run_id)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


class RunTaken(SalctlError):
    """The run is completed, or another live worker holds it: nothing for this worker to do."""


DB_PATIENCE_S = 600.0
"""Seconds a run goes on retrying a write the database refused as locked by another writer
(each try waits the busy timeout first), before it fails: the default of ``patience_s``
(`execute_run` passes `Settings.db_patience_s`, ``$SALCTL_DB_PATIENCE_S``)."""


def patiently(write: Callable[[], object], what: str, notice: Callable[[str], None],
              patience_s: float = DB_PATIENCE_S) -> object:
    """``write()``, tried again while another writer holds the database past its busy timeout
    (`salctl.db.DatabaseBusy`: nothing was written), for up to ``patience_s`` seconds."""
    patience = float(patience_s)
    deadline = time.monotonic() + patience
    wait = 1.0
    while True:
        try:
            return write()
        except DatabaseBusy as e:
            if time.monotonic() + wait > deadline:
                raise DatabaseBusy(f"{e} (still locked after {patience:.0f} s of retries)") from None
            notice(f"{what}: the database is locked by another writer; trying again in {wait:.0f} s")
            time.sleep(wait)
            wait = min(2 * wait, 30.0)


def execute_run(
    db: ResultsDB,
    run_id: str,
    *,
    device: str | None = None,
    stale_after_s: float | None = None,
    force: bool = False,
    restart: bool = False,
    heartbeat_s: float = HEARTBEAT_S,
    on_progress: Callable | None = None,
    on_notice: Callable[[str], None] | None = None,
    tensorboard: str | None = None,
    settings: Settings | None = None,
) -> dict:
    """Claim ``run_id``, train it to its planned epochs, and return ``{"run_id", "status",
    "final"}``. A failure marks the run failed (finished epochs stay) and re-raises. A run
    with recorded epochs but no readable checkpoint is refused, its rows kept, unless
    ``restart``: then it is trained again from its first epoch. ``tensorboard`` (else the
    run's ``train.tensorboard``) is a folder the run also logs to (`salctl.tensorboard`).
    ``settings`` (default `Settings()`): how long to wait on a locked database and a stalled
    worker, how to render; the run's replay copies are the ones it recorded at its creation
    (this process's for a run stored before runs recorded them)."""
    from salctl.observers import run_observers
    from salctl.training import Trainer

    given = settings or Settings()
    notice = on_notice or (lambda _msg: None)
    row = db.get_run(run_id)
    settings = given.for_run(row["versions"])
    patient = functools.partial(patiently, patience_s=settings.db_patience_s)
    if row["status"] == RunStatus.COMPLETED:
        raise RunTaken(f"run {run_id} is already completed")
    claimed = patient(lambda: db.claim_run(run_id, worker_name(), stale_after_s=stale_after_s,
                                           force=force, retry_failed=True),
                      f"run {run_id}: its claim", notice)
    if not claimed:
        if db.get_run(run_id)["status"] == RunStatus.COMPLETED:  # finished since the read above
            raise RunTaken(f"run {run_id} is already completed")
        raise RunTaken(
            f"run {run_id} is {row['status']} by {row.get('worker') or 'another worker'}; "
            "wait for its heartbeat to go stale or pass --force"
        )
    if settings.replay_copies != given.replay_copies:
        n = settings.replay_copies
        notice(f"run {run_id} writes the {n} replay cop{'y' if n == 1 else 'ies'} recorded at its "
               f"creation (SALCTL_REPLAY_COPIES={given.replay_copies} applies to new runs)")
    stack = contextlib.ExitStack()  # what the run opened besides the trainer: its TensorBoard log
    try:
        # The IDs recorded at creation, not the file: a worker on another machine, or after the
        # file changed, trains exactly what was planned.
        cfg = RunConfig.from_dict(row["config"])
        if cfg.train.video_every:
            from salctl.render import headless_gl

            headless_gl(backend=settings.mujoco_gl)  # before MuJoCo is imported: it fixes it
        ids = row["alignment_ids"]
        if cfg.alignment == AUTO and not db.artifacts(run_id, "alignment"):
            ids = infer_ids(db, run_id, cfg, device or row["device"], Path(row["run_dir"]), notice,
                            settings)
        plan = plan_run(cfg, device or row["device"], alignment_ids=ids)
        trainer = Trainer(plan, Path(row["run_dir"]), settings=settings,
                          eval_by_place=eval_by_place(row["versions"]))
        ckpt = trainer.resume(notice)
        if ckpt is not None:
            notice(f"resuming run {run_id} from {ckpt.name} (epoch {trainer.epoch})")
        elif db.last_epoch(run_id) > 1 and not restart:
            # One recorded epoch and no checkpoint is the window the write order leaves (the
            # first record, then the first checkpoint): that epoch is recomputed as it was.
            raise SalctlError(
                f"run {run_id} has {db.last_epoch(run_id)} recorded epoch(s) but no readable "
                f"checkpoint; nothing was changed. `salctl runs resume {run_id} --restart` "
                "deletes those epochs and trains it again from the start"
            )
        removed = patient(lambda: db.delete_epochs_after(run_id, trainer.recorded_epoch),
                          f"run {run_id}: the epochs after its checkpoint", notice)
        if removed:
            notice(f"removed {removed} epoch(s) of run {run_id} written after its last checkpoint")
        view = None
        if tensorboard or cfg.train.tensorboard:
            from salctl.tensorboard import TensorBoardLog

            view = TensorBoardLog(tensorboard or cfg.train.tensorboard, row, trainer.env_steps,
                                  notice)
            stack.callback(view.close)

        # Re-adding an artifact replaces its row, and rows of removed epochs went with them.
        def on_artifact(epoch: int, kind: str, path: Path, meta: dict) -> None:
            patient(lambda: db.add_artifact(run_id, epoch, kind, str(path), meta),
                    f"run {run_id}: epoch {epoch}'s {kind}", notice)

        def on_epoch(rec) -> None:
            patient(lambda: db.record_epoch(run_id, rec), f"run {run_id}: epoch {rec.epoch}", notice)
            if view is not None:  # the database first: it is the record, TensorBoard a view
                view.epoch(rec)

        # Beat well inside the staleness window others judge this worker by.
        interval = heartbeat_s if stale_after_s is None else min(heartbeat_s, max(stale_after_s / 3, 0.1))
        with Heartbeat(db, run_id, interval):
            trainer.run(
                on_epoch=on_epoch,
                on_artifact=on_artifact,
                on_progress=on_progress,
                observers=run_observers([view.clip] if view is not None else []),
            )
    except BaseException as e:
        with contextlib.suppress(Exception):
            stack.close()
        msg = str(e) if isinstance(e, SalctlError) else f"{type(e).__name__}: {e}"
        if isinstance(e, KeyboardInterrupt):
            msg = "interrupted"
        error = msg or type(e).__name__
        with contextlib.suppress(DatabaseBusy):  # then it goes stale, and is claimed again
            patient(lambda: db.finish_run(run_id, RunStatus.FAILED, error=error), f"run {run_id}", notice)
        if not isinstance(e, SalctlError | KeyboardInterrupt):
            notice("".join(traceback.format_exception(e)).rstrip())
        raise
    stack.close()
    patient(lambda: db.finish_run(run_id, RunStatus.COMPLETED), f"run {run_id}", notice)
    return summary(db, run_id)


def infer_ids(db: ResultsDB, run_id: str, cfg: RunConfig, device: str, run_dir: Path,
              notice: Callable[[str], None], settings: Settings | None = None) -> dict[str, int]:
    """``--alignment auto``: calibrate, infer, and record the IDs on the run and the alignment
    file as its ``alignment`` artifact (`salctl.infer.auto`). Deterministic, so a crash between
    the two records only repeats the inference."""
    from salctl.infer.auto import calibrate

    settings = settings or Settings()
    patient = functools.partial(patiently, patience_s=settings.db_patience_s)
    ids, res, path = calibrate(cfg, device, run_dir, run_id, notice, settings=settings)
    patient(lambda: db.set_alignment_ids(run_id, ids), f"run {run_id}: its inferred IDs", notice)
    pairs = [[p.a, p.b] for p in res.pairs]
    meta = {"method": cfg.train.infer_method, "pairs": pairs, "threshold": cfg.train.infer_threshold}
    patient(lambda: db.add_artifact(run_id, None, "alignment", str(path), meta),
            f"run {run_id}: its inferred alignment", notice)
    notice(f"run {run_id}: inferred alignment ({cfg.train.infer_method}): "
           + ("; ".join("~".join(p) for p in pairs) or "no pair above the threshold"))
    return ids


def summary(db: ResultsDB, run_id: str) -> dict:
    """``{"run_id", "status", "final": {task: success_rate of the last epoch}}``."""
    row = db.get_run(run_id)
    epochs = db.run_epochs(run_id)
    final = {k: v["success_rate"] for k, v in epochs[-1]["tasks"].items()} if epochs else {}
    return {"run_id": run_id, "status": row["status"], "final": final}


def versions() -> dict[str, str]:
    """Versions of the software a run's numbers depend on, and the code that trained it
    (`code_identity`: ``salctl_source``, and ``salctl_commit`` in a git checkout)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("salctl", "torch", "numpy", "gymnasium", "metaworld", "gymnasium-robotics", "mujoco"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return {**out, **code_identity()}


@functools.cache
def code_identity() -> dict[str, str]:
    """What code this process runs: ``salctl_source``, the sha256 (16 hex digits) of every file
    of the imported salctl package (path and bytes, in path order), which tells two trainings
    apart whether or not they ran from a checkout; and where the package lies in a git checkout,
    ``salctl_commit``, its HEAD commit, with ``+dirty`` when the package's files differ from it."""
    import hashlib
    import subprocess

    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts
                       and p.suffix not in (".pyc", ".pyo")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    out = {"salctl_source": digest.hexdigest()[:16]}
    try:
        git = ["git", "-C", str(root)]
        head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        # A checkout of salctl itself, not some other repository the package was installed in.
        ours = subprocess.run([*git, "ls-files", "--error-unmatch", "__init__.py"],
                              capture_output=True, timeout=10).returncode == 0
        if head.returncode == 0 and ours:
            dirty = subprocess.run([*git, "status", "--porcelain", "--", "."],
                                   capture_output=True, text=True, timeout=10).stdout.strip()
            out["salctl_commit"] = head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass  # no git here: the source hash still names the code
    return out
