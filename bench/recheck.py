"""Recompute a table study's findings from its database, by other code, and compare.

``python bench/recheck.py DB REPORT_DIR`` reads the SQLite results database with the standard
library and numpy alone (nothing of salctl), and `REPORT_DIR/findings.json`, as
`salctl study report` wrote it. For every finding it takes what the row says it measures (the
treated procedure, its baseline, the tasks, the metric) and recomputes, from the task rows
themselves:

- each procedure's runs, found by their stored configuration (architecture, ratio, optimizer
  step, the domains trained);
- the window: areas over the epochs every compared run has; the steps to the threshold over
  every epoch, unless a compared run is still training, whose last epoch ends it;
- each seed's score: an area (the mean over evaluations of a task's success rate or mean
  return, then the mean over the tasks) or the sum over the tasks of the samples (millions) or
  env steps (thousands) at the first evaluation at the threshold (the seed counts only where it
  reached it in every task);
- the difference of means; its 95% bootstrap interval over every ordered resample of each
  side (n^n of them, equally likely: no multiset weights), read as the inverted CDF; the exact
  permutation p over every split of the pooled seeds.

And for every cell of `REPORT_DIR/tables.json` (a table row's procedure, by its label), each
seed's samples and env steps at its first evaluation at the threshold, their means over the
seeds that reached it, and how many seeds trained and reached it; and for every row, the procedures
tied for first by each measure and in the paper, and whether ours is the paper's.

And for every row of `REPORT_DIR/compare.json` (each procedure against the single-domain
learner on one task), the same as for a finding on that task alone.

It prints one line per finding or cell that differs (a field, ours, the report's) and a count; the exit
status is 1 when any differs. Use it on a study's database and report before citing them.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sqlite3
import sys
from pathlib import Path

import numpy as np

THRESHOLD = 0.9
TOL = 1e-9


def _procedure(config: dict, tasks: list[str]) -> str:
    """A run's procedure key in the table studies, from its stored configuration."""
    domains = sorted({t.split("/", 1)[0] for t in tasks})
    if config["arch"] == "single":
        return f"single-{domains[0]}"
    joint = (config.get("sac") or {}).get("actor_update") == "joint"
    return ("joint-" if joint else "") + config["ratio"]


def load(db: str) -> tuple[dict, dict]:
    """(run id -> (procedure, seed, complete)), ((run, task) -> [(epoch, success, return,
    env steps, samples), ...] in epoch order)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    runs = {}
    for run_id, status, cfg, seed, tasks in con.execute(
            "select run_id, status, config_json, seed, tasks_json from runs"):
        runs[run_id] = (_procedure(json.loads(cfg), json.loads(tasks)), int(seed), status == "completed")
    rows: dict[tuple[str, str], list] = {}
    for r in con.execute("select run_id, task, epoch, success_rate, mean_return, env_steps, "
                         "samples_updated from task_epochs order by run_id, task, epoch"):
        rows.setdefault((r[0], r[1]), []).append(r[2:])
    con.close()
    return runs, rows


def _bootstrap(t: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    def means(x):
        return np.array([x[list(i)].mean() for i in itertools.product(range(x.size), repeat=x.size)])

    d = np.sort((means(t)[:, None] - means(c)[None, :]).ravel())
    lo, hi = np.quantile(d, [0.025, 0.975], method="inverted_cdf")
    return float(lo), float(hi)


def _p(t: np.ndarray, c: np.ndarray) -> float:
    pooled = np.concatenate([t, c])
    observed = abs(t.mean() - c.mean())
    hits = total = 0
    for idx in itertools.combinations(range(pooled.size), t.size):
        mask = np.zeros(pooled.size, bool)
        mask[list(idx)] = True
        hits += abs(pooled[mask].mean() - pooled[~mask].mean()) >= observed - 1e-12 * max(1, abs(pooled).max())
        total += 1
    return hits / total


def _score(series: list, metric: str, upto: int) -> float | None:
    kept = [r for r in series if r[0] <= upto]
    if metric in ("success AUC", "return AUC"):
        col = 1 if metric == "success AUC" else 2
        values = [r[col] for r in kept if r[col] is not None]  # a non-finite return is stored NULL
        return float(np.mean(values)) if values else None
    for _epoch, success, _ret, steps, samples in kept:
        if success >= THRESHOLD:
            return samples / 1e6 if metric.startswith("samples") else steps / 1e3
    return None


def recheck(finding: dict, runs: dict, rows: dict) -> dict:
    tasks, metric = finding["tasks"], finding["metric"]
    baseline = finding.get("baseline", "single")
    base = {baseline} if baseline != "single" else {f"single-{t.split('/', 1)[0]}" for t in tasks}
    sides = {"treated": {finding["treated"]}, "baseline": base}
    ids = [r for r, (p, _, _) in runs.items() if p in sides["treated"] | base]
    last = {r: max(e[0] for t in tasks for e in rows.get((r, t), [])) for r in ids
            if any((r, t) in rows for t in tasks)}
    if not last:
        return {}
    area = metric.endswith("AUC")
    going = [e for r, e in last.items() if not runs[r][2]]
    upto = min(last.values()) if area else (min(going) if going else max(last.values()))
    out: dict = {"epochs": upto}
    scores = {}
    for side, procs in sides.items():
        by_seed: dict[int, list[float]] = {}
        for r in ids:
            if runs[r][0] not in procs:
                continue
            for t in tasks:
                if (r, t) in rows:
                    v = _score(rows[r, t], metric, upto)
                    if v is not None:
                        by_seed.setdefault(runs[r][1], []).append(v)
        agg = np.mean if area else np.sum
        scores[side] = {s: float(agg(v)) for s, v in by_seed.items() if len(v) == len(tasks)}
    t = np.array([scores["treated"][s] for s in sorted(scores["treated"])])
    c = np.array([scores["baseline"][s] for s in sorted(scores["baseline"])])
    out["treated_seeds"], out["single_seeds"] = sorted(scores["treated"]), sorted(scores["baseline"])
    if t.size and c.size:
        out["treated_mean"], out["single_mean"] = float(t.mean()), float(c.mean())
        out["difference"] = float(t.mean() - c.mean())
    if t.size >= 2 and c.size >= 2 and not (np.all(t == t[0]) and np.all(c == t[0])):
        out["low"], out["high"] = _bootstrap(t, c)
        out["p"] = _p(t, c)
    return out


LABELS = {"FK&MW(50/50)": "50-50", "High FK": "high-fk", "High MW": "high-mw",
          "FK&MW(50/50), joint step": "joint-50-50"}
"""The table studies' column labels (`salctl study list`); "Single domain" is each task's
domain's single-domain learner."""


def recheck_cell(cell: dict, runs: dict, rows: dict) -> dict:
    task = cell["task"]
    key = LABELS.get(cell["procedure"], f"single-{task.split('/', 1)[0]}")
    mine = sorted((r for r, (p, _, _) in runs.items() if p == key and (r, task) in rows),
                  key=lambda r: runs[r][1])
    per_seed = [{"seed": runs[r][1], "value": _score(rows[r, task], "samples", 10**9),
                 "env_steps_k": _score(rows[r, task], "env steps", 10**9)} for r in mine]
    samples = [s["value"] for s in per_seed if s["value"] is not None]
    steps = [s["env_steps_k"] for s in per_seed if s["env_steps_k"] is not None]
    return {"seeds": len(mine), "seeds_reached": len(samples),
            "value": (float(np.mean(samples)) if samples else 0.0) if mine else None,
            "env_steps_k": float(np.mean(steps)) if steps else None, "per_seed": per_seed}


def recheck_comparison(row: dict, runs: dict, rows: dict) -> dict:
    """One row of `compare.json`: the procedure against the single-domain learner on one task,
    recomputed as a finding on that task alone."""
    ours = recheck({"tasks": [row["task"]], "metric": row["metric"],
                    "treated": LABELS[row["procedure"]], "baseline": "single"}, runs, rows)
    names = {"treated_mean": "mean", "treated_seeds": "seeds"}
    return {names.get(k, k): v for k, v in ours.items()}


def recheck_ranks(cells: list[dict]) -> dict:
    """(table, task) -> the procedures tied for first by samples, by env steps and in the
    paper (in the cells' order), among the paper's procedures with runs of the task (a value of
    0, never reached, ranks nowhere), and whether ours is the paper's: ``yes`` (ours alone, or neither learned it), ``tied`` (the paper's shares our first
    place) or ``no``."""
    by_row: dict[tuple[str, str], list[dict]] = {}
    for cell in cells:
        by_row.setdefault((cell["table"], cell["task"]), []).append(cell)

    def least(row: list[dict], key: str) -> list[str]:
        # Only the paper's procedures (a paper value) that have runs of the task (a value).
        got = [(c[key], c["procedure"]) for c in row
               if c.get(key) and c["paper_value"] is not None and c["value"] is not None]
        low = min((v for v, _ in got), default=None)
        return [p for v, p in got if abs(v - low) <= TOL * max(1.0, abs(low))]

    out = {}
    for key, row in by_row.items():
        ours, paper = least(row, "value"), least(row, "paper_value")
        agree = ("yes" if ours == paper else "tied" if paper and set(paper) <= set(ours) else "no")
        out[key] = {"first_ours": ours, "first_ours_env_steps": least(row, "env_steps_k"),
                    "first_paper": paper, "as_paper": agree}
    return out


def _same(value, other) -> bool:
    """Equal, floats within TOL, lists and objects element by element."""
    if isinstance(value, float):
        return isinstance(other, (int, float)) and abs(value - other) <= TOL * max(1.0, abs(value))
    if isinstance(value, list):
        return (isinstance(other, list) and len(value) == len(other)
                and all(_same(a, b) for a, b in zip(value, other, strict=True)))
    if isinstance(value, dict):
        return (isinstance(other, dict) and value.keys() == other.keys()
                and all(_same(value[k], other[k]) for k in value))
    return value == other


def _differs(what: str, ours: dict, theirs: dict) -> int:
    bad = 0
    for key, value in ours.items():
        other = theirs.get(key)
        if not _same(value, other):
            bad += 1
            print(f"differs: {what} | {key}: recomputed {value}, report {other}")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("report", type=Path, help="the directory salctl study report wrote")
    args = ap.parse_args(argv)
    for path in (Path(args.db), args.report / "findings.json", args.report / "tables.json"):
        if not path.is_file():
            ap.error(f"no file {path}: give a study's database and the directory its "
                     "salctl study report wrote")
    runs, rows = load(args.db)
    found = json.loads((args.report / "findings.json").read_text())
    bad = checked = 0
    for f in found:
        ours = recheck(f, runs, rows)
        checked += len(ours)
        bad += _differs(f"{f['claim']} | {f['metric']}", ours, f)
        if f.get("p") is not None and f["p"] <= 0.05 and f["verdict"].startswith(("no verdict", "inconclusive")):
            bad += 1
            print(f"differs: {f['claim']} | {f['metric']}: p {f['p']} but verdict {f['verdict']!r}")
    cells = json.loads((args.report / "tables.json").read_text())
    for cell in cells:
        ours = recheck_cell(cell, runs, rows)
        for key in ("env_steps_k", "per_seed"):  # a report written before tables.json gave them
            if key not in cell:
                ours.pop(key)
        checked += len(ours)
        bad += _differs(f"{cell['table']} | {cell['task']} | {cell['procedure']}", ours, cell)
    ranks = recheck_ranks(cells) if all(isinstance(c.get("first_ours"), list) for c in cells) else {}
    for cell in cells:  # a report written before ties were named gives one first, or none
        ours = ranks.get((cell["table"], cell["task"]), {})
        checked += len(ours)
        bad += _differs(f"{cell['table']} | {cell['task']} | {cell['procedure']} | rank", ours, cell)
    compared = []
    if (args.report / "compare.json").is_file():  # each procedure against single, task by task
        compared = json.loads((args.report / "compare.json").read_text())
    for row in compared:
        ours = recheck_comparison(row, runs, rows)
        checked += len(ours)
        bad += _differs(f"{row['task']} | {row['procedure']} | {row['metric']}", ours, row)
    print(f"{len(found)} findings, {len(cells)} table cells and {len(compared)} per-task "
          f"comparisons, {checked} values recomputed, {bad} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
