"""Do two results databases hold the same records? ``python bench/same_rows.py BEFORE.db AFTER.db``

Every stored row of every table is compared, column by column, except what differs between two
trainings of one configuration by nature: run ids, timestamps, the worker's name, paths (a
file is compared by its name in the run directory), durations (``wall_time_s``, and in an
artifact's meta every ``*_s`` and ``seconds_per_frame`` value) and the code identity in
``versions_json`` (``salctl_source``, ``salctl_commit``: which code ran is what differs). Runs
are paired in creation order. Each difference is printed on one line; the exit status is 1 when
there is any, else 0.

Use it to show that a change to the code leaves what a run records as it was: train the same
configuration before and after it, each into a database of its own, and compare the two.
"""

from __future__ import annotations

import json
import sqlite3
import sys
from pathlib import PurePath

IGNORED = {"run_id", "created_at", "started_at", "finished_at", "heartbeat_at", "worker",
           "wall_time_s"}
"""Columns never compared."""
CODE = ("salctl_source", "salctl_commit")
"""Keys of ``versions_json`` that name the code itself."""


def _duration(key: str) -> bool:
    return key.endswith("_s") or key == "seconds_per_frame"


def _clean_meta(value):
    if isinstance(value, dict):
        return {k: _clean_meta(v) for k, v in value.items() if not _duration(k)}
    if isinstance(value, list):
        return [_clean_meta(v) for v in value]
    return value


def _value(table: str, column: str, value):
    """The comparable form of one stored value."""
    if value is None:
        return None
    if column in ("run_dir", "path"):
        return PurePath(value).name if column == "path" else None
    if column == "versions_json":
        return {k: v for k, v in json.loads(value).items() if k not in CODE}
    if column == "meta_json":
        return _clean_meta(json.loads(value))
    if column.endswith("_json"):
        return json.loads(value)
    return value


def _rows(con: sqlite3.Connection) -> dict[str, dict[tuple, dict]]:
    """Table -> row key -> comparable columns; a run's id is replaced by its creation rank."""
    runs = [r for (r,) in con.execute("SELECT run_id FROM runs ORDER BY created_at, run_id")]
    rank = {r: i for i, r in enumerate(runs)}
    out: dict[str, dict[tuple, dict]] = {}
    tables = [t for (t,) in con.execute(
        "SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
    for table in tables:
        cur = con.execute(f"SELECT * FROM {table}")  # noqa: S608 (names from sqlite_master)
        cols = [c[0] for c in cur.description]
        rows: dict[tuple, dict] = {}
        for raw in cur:
            row = dict(zip(cols, raw, strict=True))
            key_parts = [("run", rank.get(row["run_id"]))] if "run_id" in row else []
            for k in ("epoch", "task", "name", "kind"):
                if k in row:
                    key_parts.append((k, row[k]))
            if "path" in row:
                key_parts.append(("file", PurePath(row["path"]).name))
            key = tuple(key_parts)
            rows[key] = {c: _value(table, c, v) for c, v in row.items() if c not in IGNORED}
        out[table] = rows
    return out


def differences(before: str, after: str) -> list[str]:
    """One line per difference between the records of the two SQLite files."""
    a, b = (sqlite3.connect(f"file:{p}?mode=ro", uri=True) for p in (before, after))
    try:
        ra, rb = _rows(a), _rows(b)
    finally:
        a.close()
        b.close()
    out = []
    for table in sorted(set(ra) | set(rb)):
        ta, tb = ra.get(table, {}), rb.get(table, {})
        for key in sorted(set(ta) | set(tb), key=repr):
            where = f"{table} {dict(key)}"
            if key not in tb:
                out.append(f"{where}: only in {before}")
            elif key not in ta:
                out.append(f"{where}: only in {after}")
            else:
                for col in sorted(set(ta[key]) | set(tb[key])):
                    va, vb = ta[key].get(col), tb[key].get(col)
                    if va != vb:
                        out.append(f"{where} {col}: {va!r} != {vb!r}")
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.splitlines()[0], file=sys.stderr)
        return 2
    diff = differences(*argv)
    for line in diff:
        print(line)
    counts = _counts(argv[0])
    print(f"{len(diff)} difference(s); compared {counts}")
    return 1 if diff else 0


def _counts(path: str) -> str:
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        rows = _rows(con)
    finally:
        con.close()
    return ", ".join(f"{t}: {len(r)} rows" for t, r in rows.items())


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
