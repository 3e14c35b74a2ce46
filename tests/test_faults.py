"""The fault campaign's short version (`bench/faults.py`): real runs and sweeps, each hurt by
one fault at a seeded moment, recovered as a user would, and compared row by row with a clean
run. The full campaign, with more trials of every fault, is run from the command line."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "faults.py"
# The faults no other test covers: the kills of a trainer or a worker and the damaged checkpoints
# and chunks are tested in test_sweep.py, test_decoupled.py and test_training.py.
SHORT = ("full-disk", "db-locked", "two-sweeps", "kill-sweep")


def _campaign():
    spec = importlib.util.spec_from_file_location("salctl_bench_faults", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up by name
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.sim
def test_nothing_written_is_lost_and_every_recovered_run_equals_a_clean_one(tmp_path):
    faults = _campaign()
    assert set(SHORT) <= set(faults.FAULTS)
    # Runs without worker processes: none of these faults aims at one (bench/faults.py).
    rows = faults.table(faults.campaign(list(SHORT), trials=1, seed=0, work=tmp_path, seeds=1,
                                        runs="inline"))
    bad = [r for r in rows if r["rows_lost"] or r["completed"] < r["runs"]
           or r["equal_to_clean"] < r["runs"] or r["said_why_in_one_line"] < r["failures"]]
    assert bad == [], json.dumps(bad, indent=1)  # whole, with each trial's notes
    by = {r["fault"]: r for r in rows}
    # The faults that must stop a run did, and said why in one line; the others did not.
    assert by["full-disk"]["failures"] == 1
    assert by["db-locked"]["failures"] == 0 and by["two-sweeps"]["failures"] == 0
    assert by["two-sweeps"]["runs"] == 2 and not by["two-sweeps"]["notes"]
    assert by["kill-sweep"]["runs"] == 2 and not by["kill-sweep"]["notes"]
