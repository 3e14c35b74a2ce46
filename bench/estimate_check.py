"""The dry run's estimate beside what a study cost: `salctl study plan table1 --scale cpu`'s
figures for each procedure, next to the run times measured by the committed ``table1-cpu``
study (docs/studies/table1-cpu/results.db, opened read-only: the sum of each run's epoch wall
times, as `salctl runs show` gives them).

    .venv/bin/python bench/estimate_check.py [--db docs/studies/table1-cpu/results.db]
        [--workers 2] [--recalibrate | --no-calibrate] [--json]

The estimate is calibrated here and now (or taken from the calibration cache, which says when
and at what load it was measured); the study's runs shared their 2 cores with other work for
much of their time (its README), so the measured times are an upper side of its own cost. The
ratio is measured / estimated, per run.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def measured(db: str, study) -> dict[str, list[float]]:
    """Procedure key -> seconds of each of its completed runs at the ``cpu`` scale."""
    from salctl.db import ResultsDB
    from salctl.studies import runs_by_scale

    with ResultsDB(db, read_only=True) as store:
        runs = runs_by_scale(store, study).get("cpu", {})
        return {key: [sum(e["wall_time_s"] for e in store.run_epochs(r["run_id"]))
                      for r in found if r["status"] == "completed"]
                for key, found in runs.items()}


def main() -> None:
    from salctl.settings import Settings
    from salctl.studies import estimate_study, get_scale, get_study

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=str(ROOT / "docs/studies/table1-cpu/results.db"))
    ap.add_argument("--workers", type=int, default=2, help="runs at once, as the study ran")
    ap.add_argument("--recalibrate", action="store_true", help="measure again, not from the cache")
    ap.add_argument("--no-calibrate", action="store_true", help="sizes only (no estimate to compare)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    study, scale = get_study("table1"), get_scale("cpu")
    got = measured(args.db, study)
    seeds = max((len(v) for v in got.values()), default=study.seeds) or study.seeds
    # The environment's settings, read here as the command line reads them: $SALCTL_CACHE_DIR.
    est = estimate_study(study, scale, seeds, args.workers, calibrate=not args.no_calibrate,
                         recalibrate=args.recalibrate, cache_dir=Settings.from_env().cache_dir)
    rows = []
    for p in est["procedures"]:
        times = got.get(p["procedure"], [])
        mean = statistics.mean(times) if times else None
        rows.append({
            "procedure": p["procedure"], "label": p["label"], "estimated_s": p["wall_time_s"],
            "measured_runs": len(times), "measured_mean_s": mean,
            "measured_min_s": min(times) if times else None,
            "measured_max_s": max(times) if times else None,
            "ratio": None if mean is None or not p["wall_time_s"] else mean / p["wall_time_s"],
            "calibration": None if p["estimate"]["calibration"] is None else {
                k: p["estimate"]["calibration"][k]
                for k in ("source", "measured_at", "load_at_calibration", "torch_threads")},
        })
    total = sum(t for v in got.values() for t in v)
    res = {"db": args.db, "workers": args.workers, "seeds": seeds, "procedures": rows,
           "estimated_run_time_s": est["run_time_s"], "estimated_wall_time_s": est["wall_time_s"],
           "measured_run_time_s": total,
           "load_at_calibration": est["load_at_calibration"], "calibration": est["calibration"]}
    if args.json:
        print(json.dumps(res, indent=2))
        return

    def h(s: float | None) -> str:
        return "-" if s is None else f"{s / 3600:.2f} h" if s >= 3600 else f"{s / 60:.1f} min"

    print(f"table1 at scale cpu: estimate here (load at calibration "
          f"{est['load_at_calibration']}) beside {args.db}")
    print(f"{'procedure':<24}{'estimated/run':>15}{'measured/run (mean, min-max, n)':>36}{'ratio':>8}")
    for r in rows:
        spread = (f"{h(r['measured_mean_s'])} ({h(r['measured_min_s'])}-{h(r['measured_max_s'])}, "
                  f"{r['measured_runs']})")
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}x"
        print(f"{r['label'] + ' (' + r['procedure'] + ')':<24}{h(r['estimated_s']):>15}{spread:>36}{ratio:>8}")
        c = r["calibration"]
        if c is not None:
            print(f"{'':<24}  calibration: {c['source']}, measured {c['measured_at']} at load "
                  f"{c['load_at_calibration']}, {c['torch_threads']} thread(s)")
    print(f"run time in all: estimated {h(res['estimated_run_time_s'])}, measured "
          f"{h(total)}; estimated wall time with {args.workers} runs at once "
          f"{h(res['estimated_wall_time_s'])}")


if __name__ == "__main__":
    main()
