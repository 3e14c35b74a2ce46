"""Wall time of a 4-run `mini` sweep: 1 and 2 local workers, and local Ray. Each on a fresh
SQLite file, with the same spec (two seeds x two ratios on mw/reach-v3 + fk/microwave).

    .venv/bin/python bench/sweep.py [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SPEC = "config: mini\nratio: [50-50, high-fk]\nseed: [0, 1]\ntasks: 'mw/reach-v3,fk/microwave'\n"


def timed_sweep(tmp: Path, name: str, *args: str) -> dict:
    spec = tmp / "spec.yaml"
    spec.write_text(SPEC)
    db = tmp / f"{name}.db"
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "salctl", "sweep", str(spec), "--db", str(db), "--device", "cpu", "--json", *args],
        capture_output=True, text=True, check=False,
    )
    wall = time.perf_counter() - start
    out = json.loads(proc.stdout) if proc.returncode == 0 else []
    return {
        "how": name, "wall_s": round(wall, 1), "exit": proc.returncode,
        "completed": sum(o["status"] == "completed" for o in out),
        "error": proc.stderr.strip().splitlines()[-1] if proc.returncode else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [
            timed_sweep(Path(tmp), "local-1", "--workers", "1"),
            timed_sweep(Path(tmp), "local-2", "--workers", "2"),
            timed_sweep(Path(tmp), "ray-local", "--backend", "ray"),
        ]
    if args.json:
        print(json.dumps({"cores": os.cpu_count(), "rows": rows}, indent=2))
        return
    print(f"4-run mini sweep on {os.cpu_count()} cores (each run 2 epochs of 2 tasks)")
    for r in rows:
        print(f"  {r['how']:<10} {r['wall_s']:7.1f} s   {r['completed']}/4 completed" + (f"   {r['error']}" if r["error"] else ""))


if __name__ == "__main__":
    main()
