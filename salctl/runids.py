"""Run ids as people type them: the whole id, or a prefix that only one run's id starts with."""

from __future__ import annotations

SHOWN = 8
"""The most matches an ambiguous prefix's message names."""


def resolve_run_id(store, given: str, db: str) -> str:
    """The id of the run ``given`` names in ``store`` (a `salctl.db.ResultsDB` opened on
    ``db``): ``given`` itself when a run has that id, else the one run whose id starts with it.
    No such run, or a prefix of several, is a one-line `SalctlError` (the second names the
    matches)."""
    from salctl.errors import SalctlError

    if store.list_runs(run_ids=[given]):
        return given
    matches = [r["run_id"] for r in store.list_runs() if given and r["run_id"].startswith(given)]
    if len(matches) == 1:
        return matches[0]
    if not matches:
        raise SalctlError(f"no run {given!r} in {db}; `salctl runs list` lists the runs")
    named = ", ".join(matches[:SHOWN]) + (f" and {len(matches) - SHOWN} more" if len(matches) > SHOWN else "")
    raise SalctlError(f"run id prefix {given!r} matches {len(matches)} runs in {db}: {named}; "
                      "give more of the id")
