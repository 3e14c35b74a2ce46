"""The read queries behind the reports and ``salctl runs list/show``: run summaries, one run's
epochs and artifacts, the claimable runs, and the long-form frame the reports aggregate.

Every query reads only; the writes are in `salctl.db.store`. JSON columns come back decoded and
NaN (stored as NULL) comes back as NaN. Run directories and artifact paths come back resolved
for this machine (`salctl.db.paths`: relative ones against the database file's directory, moved
ones found beside it), each with the value as stored beside it.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from salctl.db.claims import claimable
from salctl.db.connection import Connection
from salctl.db.paths import resolve_path, resolve_run_dir
from salctl.db.schema import artifacts as _artifacts
from salctl.db.schema import epoch_stats as _stats
from salctl.db.schema import epochs as _epochs
from salctl.db.schema import load_float
from salctl.db.schema import runs as _runs
from salctl.db.schema import task_epochs as _tasks

_JSON_COLUMNS = {
    "config_json": "config",
    "alignment_ids_json": "alignment_ids",
    "tasks_json": "tasks",
    "versions_json": "versions",
}
_SUMMARY_COLUMNS = (
    "run_id", "status", "arch", "alignment", "ratio", "seed", "preset", "config_hash",
    "epochs_planned", "created_at", "started_at", "finished_at", "heartbeat_at", "worker", "error",
)  # fmt: skip
_TASK_FIELDS = ("successes", "episodes", "success_rate", "mean_return", "env_steps",
                "samples_updated")  # fmt: skip


def _match(column: sa.ColumnElement, value: Any) -> sa.ColumnElement[bool] | None:
    if value is None:
        return None
    if isinstance(value, (str, int)):
        return column == value
    return column.in_(list(value))


class RunQueries(Connection):
    """The read side of `ResultsDB` (which adds the writes)."""

    # -- runs ----------------------------------------------------------------------------------

    def _summary_select(self) -> sa.Select:
        done = (
            sa.select(sa.func.count()).where(_epochs.c.run_id == _runs.c.run_id).scalar_subquery()
        )
        # Correlated to the outer run explicitly: nested inside `success`, auto-correlation
        # would take the max epoch over every run's rows.
        last = (
            sa.select(sa.func.max(_epochs.c.epoch))
            .where(_epochs.c.run_id == _runs.c.run_id)
            .correlate(_runs)
            .scalar_subquery()
        )
        success = (
            sa.select(sa.func.avg(_tasks.c.success_rate))
            .where(_tasks.c.run_id == _runs.c.run_id, _tasks.c.epoch == last)
            .correlate(_runs)
            .scalar_subquery()
        )
        return sa.select(
            _runs,
            done.label("epochs_done"),
            sa.func.coalesce(last, 0).label("last_epoch"),
            success.label("mean_success"),
        )

    def get_run(self, run_id: str) -> dict[str, Any]:
        """Every column of the run, JSON columns decoded (``config``, ``alignment_ids``,
        ``tasks``, ``versions``), plus ``epochs_done``, ``last_epoch`` and ``mean_success``
        (mean success rate over tasks at the last epoch, None before the first). ``run_dir`` is
        the run directory on this machine (`resolve_run_dir`), ``stored_run_dir`` the column
        as stored."""
        stmt = self._summary_select().where(_runs.c.run_id == run_id)
        with self._guard(), self._engine.connect() as conn:
            row = conn.execute(stmt).mappings().first()
        if row is None:
            raise self._unknown(run_id)
        out = {}
        for key, value in row.items():
            if key in _JSON_COLUMNS:
                out[_JSON_COLUMNS[key]] = json.loads(value)
            else:
                out[key] = value
        out["stored_run_dir"] = out["run_dir"]
        out["run_dir"] = str(self.resolve_run_dir(out["run_dir"], run_id))
        return out

    def resolve_run_dir(self, stored: str, run_id: str | None = None) -> Path:
        """A run row's stored ``run_dir`` as a directory on this machine: relative to the
        database file's directory, or found beside it when it moved (`salctl.db.paths`).
        `get_run` already returns ``run_dir`` resolved."""
        return resolve_run_dir(self.db_dir, stored, run_id)

    def list_runs(
        self,
        *,
        arch: str | Iterable[str] | None = None,
        alignment: str | Iterable[str] | None = None,
        ratio: str | Iterable[str] | None = None,
        seed: int | Iterable[int] | None = None,
        preset: str | Iterable[str] | None = None,
        status: str | Iterable[str] | None = None,
        run_ids: Iterable[str] | None = None,
    ) -> list[dict[str, Any]]:
        """Run summaries in creation order, optionally filtered (each filter a value or a list).

        Each has run_id, status, arch, alignment, ratio, seed, preset, config_hash,
        epochs_planned, epochs_done, last_epoch, mean_success, created_at, started_at,
        finished_at, heartbeat_at, worker and error.
        """
        if isinstance(run_ids, str):
            run_ids = [run_ids]
        filters = [
            _match(_runs.c.arch, arch),
            _match(_runs.c.alignment, alignment),
            _match(_runs.c.ratio, ratio),
            _match(_runs.c.seed, seed),
            _match(_runs.c.preset, preset),
            _match(_runs.c.status, status),
            _match(_runs.c.run_id, run_ids),
        ]
        return self._summaries([f for f in filters if f is not None])

    def find_runs_by_hash(self, config_hash: str) -> list[dict[str, Any]]:
        """Summaries (as `list_runs`) of the runs whose config has this hash, oldest first."""
        return self._summaries([_runs.c.config_hash == config_hash])

    def _summaries(self, where: list[sa.ColumnElement[bool]]) -> list[dict[str, Any]]:
        stmt = self._summary_select().where(*where).order_by(_runs.c.created_at, _runs.c.run_id)
        keys = (*_SUMMARY_COLUMNS, "epochs_done", "last_epoch", "mean_success")
        with self._guard(), self._engine.connect() as conn:
            rows = conn.execute(stmt).mappings().all()
        return [{k: row[k] for k in keys} for row in rows]

    def claimable_runs(
        self,
        run_ids: Iterable[str] | None = None,
        *,
        stale_after_s: float | None = None,
        force: bool = False,
        retry_failed: bool = False,
    ) -> list[str]:
        """The ids of the runs (of ``run_ids`` when given) that `claim_run` with the same
        arguments would let a worker claim now, in creation order. The rule is
        `salctl.db.claims.claimable`."""
        stmt = sa.select(_runs.c.run_id).where(
            claimable(stale_after_s=stale_after_s, force=force, retry_failed=retry_failed)
        )
        if run_ids is not None:
            ids = [run_ids] if isinstance(run_ids, str) else list(run_ids)
            stmt = stmt.where(_runs.c.run_id.in_(ids))
        stmt = stmt.order_by(_runs.c.created_at, _runs.c.run_id)
        with self._guard(), self._engine.connect() as conn:
            return list(conn.execute(stmt).scalars())

    # -- epochs --------------------------------------------------------------------------------

    def last_epoch(self, run_id: str) -> int:
        """The highest epoch written for the run, 0 when none."""
        with self._guard(), self._engine.connect() as conn:
            self._require_run(conn, run_id)
            last = conn.execute(
                sa.select(sa.func.max(_epochs.c.epoch)).where(_epochs.c.run_id == run_id)
            ).scalar()
        return int(last or 0)

    def run_epochs(self, run_id: str) -> list[dict[str, Any]]:
        """Every epoch of the run in order: ``{"epoch", "env_steps", "gradient_steps",
        "wall_time_s", "shares": {domain: share}, "stats": {name: value}, "tasks": {TASK_KEY:
        {"successes", "episodes", "success_rate", "mean_return", "env_steps",
        "samples_updated"}}}``; tasks in the run's task order. NaN was stored as NULL and comes
        back as NaN."""
        with self._guard(), self._engine.connect() as conn:
            tasks_json = conn.execute(
                sa.select(_runs.c.tasks_json).where(_runs.c.run_id == run_id)
            ).scalar()
            if tasks_json is None:
                raise self._unknown(run_id)
            epochs = (
                conn.execute(
                    sa.select(_epochs).where(_epochs.c.run_id == run_id).order_by(_epochs.c.epoch)
                )
                .mappings()
                .all()
            )
            task_rows = (
                conn.execute(
                    sa.select(_tasks)
                    .where(_tasks.c.run_id == run_id)
                    .order_by(_tasks.c.epoch, _tasks.c.task)
                )
                .mappings()
                .all()
            )
            stat_rows = (
                conn.execute(
                    sa.select(_stats)
                    .where(_stats.c.run_id == run_id)
                    .order_by(_stats.c.epoch, _stats.c.name)
                )
                .mappings()
                .all()
            )
        order = {task: i for i, task in enumerate(json.loads(tasks_json))}
        out = {
            e["epoch"]: {
                "epoch": e["epoch"],
                "env_steps": e["env_steps"],
                "gradient_steps": e["gradient_steps"],
                "wall_time_s": e["wall_time_s"],
                "shares": json.loads(e["shares_json"]),
                "stats": {},
                "tasks": {},
            }
            for e in epochs
        }
        for s in stat_rows:
            out[s["epoch"]]["stats"][s["name"]] = load_float(s["value"])
        for t in sorted(
            task_rows, key=lambda r: (r["epoch"], order.get(r["task"], len(order)), r["task"])
        ):
            fields = {k: t[k] for k in _TASK_FIELDS}
            fields["mean_return"] = load_float(fields["mean_return"])
            out[t["epoch"]]["tasks"][t["task"]] = fields
        return list(out.values())

    def epoch_walls(self, run_ids: Iterable[str]) -> dict[str, list[float]]:
        """Run id -> the wall time in seconds of each of its finished epochs, in epoch order
        (runs with none are left out)."""
        ids = list(run_ids)
        stmt = (sa.select(_epochs.c.run_id, _epochs.c.wall_time_s)
                .where(_epochs.c.run_id.in_(ids)).order_by(_epochs.c.run_id, _epochs.c.epoch))
        out: dict[str, list[float]] = {}
        with self._guard(), self._engine.connect() as conn:
            for run_id, wall in conn.execute(stmt):
                out.setdefault(run_id, []).append(float(wall))
        return out

    def task_epochs_frame(self, run_ids: Iterable[str] | None = None) -> Any:
        """A long-form pandas DataFrame, one row per (run, epoch, task), for reports.

        Columns: run_id, arch, alignment, ratio, seed, preset, epoch, env_steps, gradient_steps
        (cumulative over the run), task, success_rate, successes, episodes, mean_return (NaN
        where not finite), task_env_steps and samples_updated (cumulative for the task).
        """
        import pandas as pd

        stmt = (
            sa.select(
                _runs.c.run_id,
                _runs.c.arch,
                _runs.c.alignment,
                _runs.c.ratio,
                _runs.c.seed,
                _runs.c.preset,
                _epochs.c.epoch,
                _epochs.c.env_steps,
                _epochs.c.gradient_steps,
                _tasks.c.task,
                _tasks.c.success_rate,
                _tasks.c.successes,
                _tasks.c.episodes,
                _tasks.c.mean_return,
                _tasks.c.env_steps.label("task_env_steps"),
                _tasks.c.samples_updated,
            )  # fmt: skip
            .select_from(
                _tasks.join(
                    _epochs,
                    sa.and_(_epochs.c.run_id == _tasks.c.run_id, _epochs.c.epoch == _tasks.c.epoch),
                ).join(_runs, _runs.c.run_id == _tasks.c.run_id)
            )
            .order_by(_runs.c.run_id, _epochs.c.epoch, _tasks.c.task)
        )
        if run_ids is not None:
            stmt = stmt.where(
                _runs.c.run_id.in_([run_ids] if isinstance(run_ids, str) else list(run_ids))
            )
        with self._guard(), self._engine.connect() as conn:
            result = conn.execute(stmt)
            columns = list(result.keys())
            rows = result.all()
        frame = pd.DataFrame(rows, columns=columns)
        frame["mean_return"] = frame["mean_return"].astype(float)
        return frame

    # -- artifacts -----------------------------------------------------------------------------

    def artifacts(self, run_id: str, kind: str | None = None) -> list[dict[str, Any]]:
        """The run's artifacts (optionally of one kind) as ``{"run_id", "epoch", "kind", "path",
        "stored_path", "meta", "created_at"}``, run-level ones first, then by epoch and time;
        ``path`` is the file on this machine (`salctl.db.paths.resolve_path`), ``stored_path``
        the column as stored."""
        stmt = sa.select(_artifacts).where(_artifacts.c.run_id == run_id)
        if kind is not None:
            stmt = stmt.where(_artifacts.c.kind == kind)
        stmt = stmt.order_by(
            _artifacts.c.epoch.is_not(None),
            _artifacts.c.epoch,
            _artifacts.c.created_at,
            _artifacts.c.path,
        )
        with self._guard(), self._engine.connect() as conn:
            run_dir = conn.execute(
                sa.select(_runs.c.run_dir).where(_runs.c.run_id == run_id)
            ).scalar()
            if run_dir is None:
                raise self._unknown(run_id)
            rows = conn.execute(stmt).mappings().all()
        return [
            {
                "run_id": r["run_id"],
                "epoch": r["epoch"],
                "kind": r["kind"],
                "path": str(resolve_path(self.db_dir, run_dir, r["path"], run_id)),
                "stored_path": r["path"],
                "meta": json.loads(r["meta_json"]),
                "created_at": r["created_at"],
            }
            for r in rows
        ]
