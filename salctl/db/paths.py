"""Where a run's files are: the run directory and artifact paths as a results database stores
them, and as this machine finds them.

Storing (`stored_path`): a path below the directory of the SQLite file is stored relative to
that directory (``runs/RUN_ID`` beside ``results.db``, the default, and the files in it), so a
database copied, moved or committed together with its run directories works wherever it lands.
Any other path is stored absolute: a ``--runs-dir`` outside the database's folder (a relative
``../`` path would break as soon as the folder moves without its sibling), and every path of a
database URL (PostgreSQL, shared by workers on several machines, has no folder of its own).

Reading (`resolve_run_dir`, `resolve_path`; `salctl.db.queries.RunQueries` calls them, so
``get_run(...)["run_dir"]`` and ``artifacts(...)[i]["path"]`` are already resolved):

- a relative path is relative to the database file's directory;
- an absolute path that exists is used as it is;
- an absolute run directory that does not exist (a database written on another machine, or
  before its folder moved) is looked for beside the database: ``<db dir>/runs/<name>``, then
  ``<db dir>/<name>``, where ``<name>`` is the stored directory's name (the run id), then the
  run id itself; an absolute file missing from disk is looked for at the same place below the
  resolved run directory, then by its name directly in it;
- when nothing is found the stored path comes back unchanged, so that messages name it.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["resolve_path", "resolve_run_dir", "stored_path"]


def stored_path(db_dir: Path | None, path: str | Path) -> str:
    """``path`` as a run row stores it: relative to ``db_dir`` (the SQLite file's directory,
    absolute) when it lies below it, else unchanged; ``db_dir`` None (a database URL) keeps
    every path as given."""
    p = Path(path).expanduser()
    if db_dir is None or not p.is_absolute():
        return str(path)
    try:
        return p.resolve().relative_to(db_dir).as_posix()
    except ValueError:
        return str(path)


def _beside(db_dir: Path, stored: Path, run_id: str | None) -> list[Path]:
    names = dict.fromkeys(n for n in (stored.name, run_id) if n)
    return [place for n in names for place in (db_dir / "runs" / n, db_dir / n)]


def resolve_run_dir(db_dir: Path | None, stored: str | Path, run_id: str | None = None) -> Path:
    """The run directory that a run row's stored ``run_dir`` names on this machine (the module
    docstring gives the rule); ``db_dir`` is the SQLite file's absolute directory, None for a
    database URL (then a relative path is relative to the working directory)."""
    p = Path(stored).expanduser()
    if not p.is_absolute():
        return (db_dir or Path.cwd()) / p
    if p.is_dir() or db_dir is None:
        return p
    for place in _beside(db_dir, p, run_id):
        if place.is_dir():
            return place
    return p


def resolve_path(
    db_dir: Path | None, stored_run_dir: str | Path, stored: str | Path, run_id: str | None = None
) -> Path:
    """A file a run recorded (an artifact's stored ``path``) on this machine; ``stored_run_dir``
    is the run row's stored ``run_dir``."""
    p = Path(stored).expanduser()
    if not p.is_absolute():
        return (db_dir or Path.cwd()) / p
    if p.exists() or db_dir is None:
        return p
    home = resolve_run_dir(db_dir, stored_run_dir, run_id)
    old = Path(stored_run_dir).expanduser()
    if old.is_absolute() and p.is_relative_to(old):
        moved = home / p.relative_to(old)
        if moved.exists():
            return moved
    named = home / p.name
    return named if named.exists() else p


def database_exists(db: str) -> bool:
    """Whether ``db`` names a database there is: a URL (a server's, which the connection
    checks) or a SQLite file on disk. Read-only commands refuse a missing file rather than
    create an empty one."""
    return "://" in db or Path(db).expanduser().exists()
