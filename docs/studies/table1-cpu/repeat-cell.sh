#!/usr/bin/env bash
# Repeat one cell of the table1 study at cpu scale (one procedure, one seed) in a fresh database,
# then compare its records, epoch by epoch and task by task (wall times aside), with the run of
# the same configuration in this folder's results.db. Runs are deterministic on a CPU, so they
# are the same. Usage: repeat-cell.sh [PROCEDURE] [SEED]   (default: single-mw 0; procedures:
# single-mw, single-fk, 50-50, high-fk, high-mw). SCALE and DB override the scale (cpu) and the
# database compared with (this folder's results.db); WORK keeps the fresh run in a folder of your choice.
set -euo pipefail
proc=${1:-single-mw}
seed=${2:-0}
here=$(cd "$(dirname "$0")" && pwd)
scale=${SCALE:-cpu}
db=${DB:-$here/results.db}
work=${WORK:-$(mktemp -d)}
# The study ran two runs at once on two cores, one torch thread each: the same thread count
# gives the same floating-point sums.
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
[ -f "$db" ] || { echo "no database $db" >&2; exit 2; }
salctl study run table1 --scale "$scale" --procedure "$proc" --seed "$seed" --workers 1 --device cpu \
    --db "$work/cell.db" --runs-dir "$work/runs"
python - "$db" "$work/cell.db" <<'PY'
import sys

from salctl.db import ResultsDB

committed, fresh = sys.argv[1:]
with ResultsDB(fresh) as new:
    (run,) = new.list_runs()
    rows = new.run_epochs(run["run_id"])
    config_hash = new.get_run(run["run_id"])["config_hash"]
with ResultsDB(committed) as old:
    same = old.find_runs_by_hash(config_hash)
    if not same:
        sys.exit(f"{committed} holds no run of this configuration ({config_hash})")
    ref = old.run_epochs(same[0]["run_id"])
strip = lambda rs: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rs]  # noqa: E731
a, b = strip(rows), strip(ref[: len(rows)])
if a != b:
    bad = next(i for i, (x, y) in enumerate(zip(a, b)) if x != y)
    sys.exit(f"epoch {a[bad]['epoch']} differs from run {same[0]['run_id']}")
print(f"the same records as run {same[0]['run_id']} of {committed}: {len(rows)} epoch(s)")
PY
