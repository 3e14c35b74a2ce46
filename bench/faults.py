"""Fault campaign: a seeded series of faults against real runs and sweeps, and what survives.

    .venv/bin/python bench/faults.py [--trials 3] [--seed 0] [--faults a,b,...] [--runs full|inline] [--json]

Every trial trains a real run (the mini preset on Meta-World's drawer-close and the kitchen's
slide cabinet, SAL with the manual alignment, worker collectors and a parallel evaluator, so
that every kind of process is there to fail) in a fresh SQLite database, does one fault to it
at a moment drawn from the trial's seed, recovers as a user would (``salctl runs resume``, or
the sweep again), and compares every epoch row with a clean run of the same seed (wall times
aside: the runs are deterministic on CPU). The table gives, per fault: the trials, the runs
completed after recovery, the epoch rows lost (a row written before recovery that is missing
or changed after it), the runs whose rows equal the clean run's, and the failures that said
why in one line. A fault whose defence refuses to go on (both checkpoints unreadable) counts
its run completed only through the explicit ``--restart`` a user is told to pass.

The faults: ``kill-trainer``, ``kill-collector``, ``kill-evaluator`` (SIGKILL at a random
moment), ``stop-worker`` (SIGSTOP of a worker for 2 s, then SIGCONT), ``cut-checkpoint`` and
``alter-chunk`` (after a kill, the newest checkpoint cut short, or a byte of the newest replay
chunk changed), ``alter-shared-chunk`` (a byte of a chunk both kept checkpoints list, in a run
that keeps a copy of each chunk, ``SALCTL_REPLAY_COPIES=2``), ``both-unreadable`` (every
checkpoint altered), ``full-disk`` (a file size
limit, RLIMIT_FSIZE, below a checkpoint's size), ``db-locked`` (another writer holds the
database three busy timeouts long), ``two-sweeps`` (two sweeps started at once on one
database) and ``kill-sweep`` (the sweep and its workers killed, then started again).
``--runs inline`` trains the same runs with the loop's own collector and evaluator (no worker
processes): the faults that do not aim at a worker (``full-disk``, ``db-locked``,
``two-sweeps``, ``kill-sweep``) test the same defences in a fraction of the time, which is
how the test suite runs them. The processes run with a busy timeout of 1 s (``$SALCTL_BUSY_TIMEOUT_S``) so a lock "past the
busy timeout" takes seconds, not minutes.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import resource
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SALCTL = [sys.executable, "-m", "salctl"]
BUSY_S = 1.0
CONFIG = {
    "preset": "mini", "arch": "sal", "alignment": "manual", "ratio": "50-50",
    "tasks": ["mw/drawer-close-v3", "fk/slide-cabinet"],
    "train": {"epochs": 5, "steps_per_epoch": 40, "warmup_steps": 20, "eval_episodes": 2,
              "max_episode_steps": 20, "collector": "decoupled", "workers": 2,
              "evaluator": "parallel", "eval_workers": 1},
}
RUNS = {
    "full": CONFIG,
    "inline": {**CONFIG, "train": {**CONFIG["train"], "collector": "inline", "workers": 0,
                                   "evaluator": "inline", "eval_workers": 0}},
}
"""The runs a campaign hurts: with every kind of worker process (``full``), or none."""
WORKER_FAULTS = ("kill-collector", "kill-evaluator", "stop-worker")
"""The faults that need worker processes to aim at (``--runs full`` only)."""


def env(**extra: str) -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "SALCTL_BUSY_TIMEOUT_S": str(BUSY_S),
            "SALCTL_DB_PATIENCE_S": "120", "PYTHONWARNINGS": "ignore", **extra}


@dataclass
class Trial:
    """One fault done to one run (or sweep), and what it left."""

    fault: str
    seed: int
    completed: int = 0
    runs: int = 1
    rows_lost: int = 0
    equal: int = 0
    failures: int = 0
    clear_failures: int = 0
    notes: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------ runs and their rows

class Bench:
    def __init__(self, work: Path, config: dict | None = None):
        self.work = work
        self.config = config or CONFIG
        self.clean: dict[int, list[dict]] = {}
        self.checkpoint_bytes = 0
        self.clean_s = 0.0

    def config_file(self, seed: int, where: Path) -> Path:
        path = where / f"config-{seed}.yaml"
        path.write_text(yaml.safe_dump({**self.config, "seed": seed}))
        return path

    def new_run(self, seed: int, where: Path, replay_copies: int = 1) -> tuple[Path, str]:
        """A fresh database in ``where`` with one pending run of seed ``seed``, created to keep
        ``replay_copies`` copies of its replay chunks (recorded with it: every worker keeps them)."""
        from salctl.db import ResultsDB
        from salctl.launch import create_run
        from salctl.presets import config_from_mapping
        from salctl.settings import Settings

        db_path = where / "results.db"
        cfg = config_from_mapping({**self.config, "seed": seed}, "faults")
        with ResultsDB(str(db_path)) as db:
            run_id = create_run(db, cfg, where / "runs", device="cpu",
                                settings=Settings(replay_copies=replay_copies))
        return db_path, run_id

    def rows(self, db_path: Path, run_id: str) -> list[dict]:
        from salctl.db import ResultsDB

        with ResultsDB(str(db_path)) as db:
            return [{k: v for k, v in e.items() if k != "wall_time_s"} for e in db.run_epochs(run_id)]

    def run_info(self, db_path: Path, run_id: str) -> dict:
        from salctl.db import ResultsDB

        with ResultsDB(str(db_path)) as db:
            return db.get_run(run_id)

    def worker(self, db_path: Path, run_id: str, extra_env: dict | None = None, **kw) -> subprocess.Popen:
        return subprocess.Popen(
            [*SALCTL, "worker", run_id, "--db", str(db_path), "--device", "cpu"],
            env=env(**(extra_env or {})), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True, **kw)

    def resume(self, db_path: Path, run_id: str, *extra: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [*SALCTL, "runs", "resume", run_id, "--db", str(db_path), "--device", "cpu", "--force",
             *extra], env=env(), capture_output=True, text=True, timeout=600)

    def reference(self, seed: int) -> list[dict]:
        """The clean run's rows of ``seed`` (trained once, then reused)."""
        if seed not in self.clean:
            where = Path(tempfile.mkdtemp(dir=self.work, prefix=f"clean-{seed}-"))
            db_path, run_id = self.new_run(seed, where)
            t0 = time.monotonic()
            p = self.worker(db_path, run_id)
            out, err = p.communicate(timeout=600)
            if p.returncode != 0:
                raise SystemExit(f"the clean run of seed {seed} failed: {err.strip().splitlines()[-1:]}")
            self.clean_s = max(self.clean_s, time.monotonic() - t0)
            self.clean[seed] = self.rows(db_path, run_id)
            run_dir = Path(self.run_info(db_path, run_id)["run_dir"])
            self.checkpoint_bytes = max(p.stat().st_size for p in run_dir.glob("checkpoint-*.pt"))
        return self.clean[seed]


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (the forkserver's workers are its grandchildren)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def named(pid: int, comm: str) -> list[int]:
    """The processes below ``pid`` named ``comm`` (`salctl.workers` names its workers)."""
    found = []
    for c in descendants(pid):
        try:
            if Path(f"/proc/{c}/comm").read_text().strip() == comm:
                found.append(c)
        except OSError:
            pass
    return sorted(found)


def wait_for(cond: Callable[[], object], timeout: float, step: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(step)
    return None


def kill_group(p: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
    p.communicate()


def one_line_error(stderr: str, info: dict) -> bool:
    """Whether a failed process said why in one line: the last line of its output names the
    error, and the run's recorded error is one line."""
    last = [line for line in stderr.strip().splitlines() if line.strip()][-1:]
    recorded = info.get("error") or ""
    return bool(last) and ("error" in last[0].lower() or "failed" in last[0].lower()) and "\n" not in recorded


def lost(before: list[dict], after: list[dict]) -> int:
    """Rows written before recovery that are missing or changed after it."""
    now = {r["epoch"]: r for r in after}
    return sum(1 for r in before if now.get(r["epoch"]) != r)


# ------------------------------------------------------------------------------------ faults

def _settle(b: Bench, t: Trial, db: Path, run_id: str, before: list[dict] | None = None,
            *resume_args: str) -> None:
    """Recover the run as a user would when it is not completed, then score it against the
    rows it had before (``before``; None: the rows it has now)."""
    if before is None:
        before = b.rows(db, run_id)
    if b.run_info(db, run_id)["status"] != "completed":
        r = b.resume(db, run_id, *resume_args)
        if r.returncode != 0:
            t.notes.append(f"resume: {r.stderr.strip().splitlines()[-1:]}")
    _score(b, t, db, run_id, before)


def _score(b: Bench, t: Trial, db: Path, run_id: str, before: list[dict]) -> None:
    after = b.rows(db, run_id)
    t.completed += b.run_info(db, run_id)["status"] == "completed"
    t.rows_lost += lost(before, after)
    t.equal += after == b.reference(t.seed)


def _failed(b: Bench, t: Trial, p: subprocess.Popen, db: Path, run_id: str, err: str) -> None:
    if p.returncode != 0:
        t.failures += 1
        t.clear_failures += one_line_error(err, b.run_info(db, run_id))


def _kill_at_random(b: Bench, t: Trial, rng: random.Random, where: Path,
                    target: Callable[[subprocess.Popen], list[int]] | None = None):
    """Start the run, and at a random moment SIGKILL the trainer (``target`` None) or one of
    the processes ``target`` finds."""
    db, run_id = b.new_run(t.seed, where)
    p = b.worker(db, run_id)
    time.sleep(rng.uniform(0.15, 0.9) * b.clean_s)
    if target is None:
        kill_group(p)
        return db, run_id, p, ""
    pids = wait_for(lambda: target(p), 30)
    if pids and p.poll() is None:
        os.kill(rng.choice(pids), signal.SIGKILL)
    else:
        t.notes.append("the run ended before its worker could be killed")
    _, err = p.communicate(timeout=600)
    _failed(b, t, p, db, run_id, err)
    return db, run_id, p, err


def _kill(comm: str | None) -> Callable:
    """The fault that SIGKILLs, at a random moment, the trainer (``comm`` None) or one of its
    workers named ``comm``; the run is then resumed."""

    def fault(b, t, rng, where):
        target = None if comm is None else (lambda p: named(p.pid, comm))
        db, run_id, _, _ = _kill_at_random(b, t, rng, where, target)
        _settle(b, t, db, run_id)

    return fault


def stop_worker(b, t, rng, where):
    db, run_id = b.new_run(t.seed, where)
    p = b.worker(db, run_id)
    time.sleep(rng.uniform(0.15, 0.9) * b.clean_s)
    pids = named(p.pid, "sal-collector") + named(p.pid, "sal-evaluation")
    if pids:
        victim = rng.choice(pids)
        os.kill(victim, signal.SIGSTOP)
        time.sleep(2.0)
        os.kill(victim, signal.SIGCONT)
    else:
        t.notes.append("no worker alive at the drawn moment")
    _, err = p.communicate(timeout=600)
    _failed(b, t, p, db, run_id, err)
    _score(b, t, db, run_id, b.rows(db, run_id))


def _killed_with_checkpoint(b, t, rng, where, at_least: int = 1, replay_copies: int = 1):
    """A run killed at a random moment after ``at_least`` checkpoints were written."""
    db, run_id = b.new_run(t.seed, where, replay_copies)
    run_dir = Path(b.run_info(db, run_id)["run_dir"])
    p = b.worker(db, run_id)
    wait_for(lambda: len(list(run_dir.glob("checkpoint-*.pt"))) >= at_least, 600)
    time.sleep(rng.uniform(0.0, 0.3) * b.clean_s)
    kill_group(p)
    return db, run_id, run_dir


def _flip(path: Path, rng: random.Random) -> None:
    data = bytearray(path.read_bytes())
    data[rng.randrange(len(data))] ^= 0xFF
    path.write_bytes(bytes(data))


def cut_checkpoint(b, t, rng, where):
    db, run_id, run_dir = _killed_with_checkpoint(b, t, rng, where, at_least=2)
    newest = sorted(run_dir.glob("checkpoint-*.pt"))[-1]
    with open(newest, "r+b") as f:
        f.truncate(rng.randrange(newest.stat().st_size))
    _settle(b, t, db, run_id)


def _kept_chunks(run_dir: Path) -> tuple[set[str], set[str]]:
    """The chunk files the older and the newest kept checkpoint list."""
    from salctl.checkpoints import read_manifest

    older, newest = (
        {r["file"] for rs in read_manifest(c)["domains"].values() for r in rs}
        for c in sorted(run_dir.glob("checkpoint-*.pt"))[-2:]
    )
    return older, newest


def _alter_one_chunk(b, t, rng, db, run_id, run_dir, choices: set[str], none: str) -> None:
    """Change a byte of one of ``choices`` (or note ``none``), then recover and score."""
    if choices:
        _flip(run_dir / "replay" / rng.choice(sorted(choices)), rng)
    else:
        t.notes.append(none)
    _settle(b, t, db, run_id)


def alter_chunk(b, t, rng, where):
    db, run_id, run_dir = _killed_with_checkpoint(b, t, rng, where, at_least=2)
    older, newest = _kept_chunks(run_dir)
    _alter_one_chunk(b, t, rng, db, run_id, run_dir, newest - older,
                     "the newest checkpoint had no chunk of its own")


def alter_shared_chunk(b, t, rng, where):
    """A byte of a chunk both kept checkpoints list, in a run created to keep a copy of each
    chunk (as ``SALCTL_REPLAY_COPIES=2`` creates one; the run records it): the resume reads the
    copy."""
    db, run_id, run_dir = _killed_with_checkpoint(b, t, rng, where, at_least=2, replay_copies=2)
    older, newest = _kept_chunks(run_dir)
    _alter_one_chunk(b, t, rng, db, run_id, run_dir, older & newest,
                     "the kept checkpoints shared no chunk")


def both_unreadable(b, t, rng, where):
    db, run_id, run_dir = _killed_with_checkpoint(b, t, rng, where, at_least=2)
    for ckpt in sorted(run_dir.glob("checkpoint-*.pt")):
        _flip(ckpt, rng)
    before = b.rows(db, run_id)
    refused = b.resume(db, run_id)
    if refused.returncode == 0:
        t.notes.append("a run with no readable checkpoint was resumed without --restart")
    else:
        t.failures += 1
        t.clear_failures += one_line_error(refused.stderr, b.run_info(db, run_id))
    t.rows_lost += lost(before, b.rows(db, run_id))  # the refusal must keep every row
    # --restart deletes the rows by request and trains them again: scored against the clean run.
    _settle(b, t, db, run_id, [], "--restart")


def full_disk(b, t, rng, where):
    db, run_id = b.new_run(t.seed, where)
    limit = int(rng.uniform(0.3, 0.95) * b.checkpoint_bytes)

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    p = b.worker(db, run_id, preexec_fn=small_disk)
    _, err = p.communicate(timeout=600)
    _failed(b, t, p, db, run_id, err)
    if p.returncode == 0:
        t.notes.append(f"no write reached the {limit}-byte limit")
    _settle(b, t, db, run_id)


def db_locked(b, t, rng, where):
    db, run_id = b.new_run(t.seed, where)
    p = b.worker(db, run_id)
    time.sleep(rng.uniform(0.15, 0.8) * b.clean_s)
    conn = sqlite3.connect(db, isolation_level=None)
    conn.execute("BEGIN IMMEDIATE")
    time.sleep(3 * BUSY_S)
    conn.execute("ROLLBACK")
    conn.close()
    _, err = p.communicate(timeout=600)
    _failed(b, t, p, db, run_id, err)
    _score(b, t, db, run_id, b.rows(db, run_id))


def _spec(b, where: Path, seeds: list[int]) -> Path:
    run = b.config
    config = {k: v for k, v in run.items() if k not in ("arch", "alignment", "ratio", "tasks")}
    spec = {"config": config, "arch": run["arch"], "alignment": run["alignment"],
            "ratio": run["ratio"], "tasks": ",".join(run["tasks"]), "seed": seeds}
    path = where / "spec.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def _sweep(spec: Path, db: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*SALCTL, "sweep", str(spec), "--db", str(db), "--workers", "1", "--device", "cpu",
         "--stale-after", "5"],
        env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _score_sweep(b, t, db: Path, seeds: list[int], before: dict[str, list[dict]]) -> None:
    from salctl.db import ResultsDB

    with ResultsDB(str(db)) as store:
        runs = store.list_runs()
    t.runs = len(seeds)
    if len(runs) != len(seeds):
        t.notes.append(f"{len(runs)} runs for {len(seeds)} configurations")
    for r in runs:
        after = b.rows(db, r["run_id"])
        t.completed += r["status"] == "completed"
        t.rows_lost += lost(before.get(r["run_id"], []), after)
        t.equal += after == b.reference(int(r["seed"]))


def two_sweeps(b, t, rng, where):
    seeds = [t.seed, t.seed + 1]
    spec, db = _spec(b, where, seeds), where / "results.db"
    first = _sweep(spec, db)
    time.sleep(rng.uniform(0.0, 0.5))
    second = _sweep(spec, db)
    for p in (first, second):
        _, err = p.communicate(timeout=900)
        if p.returncode != 0:
            t.failures += 1
            t.notes.append(f"a sweep exited {p.returncode}: {err.strip().splitlines()[-1:]}")
    _score_sweep(b, t, db, seeds, {})


def kill_sweep(b, t, rng, where):
    seeds = [t.seed, t.seed + 1]
    spec, db = _spec(b, where, seeds), where / "results.db"
    p = _sweep(spec, db)
    time.sleep(rng.uniform(0.3, 1.6) * b.clean_s)
    if p.poll() is not None:
        t.notes.append("the sweep ended before the kill")
    kill_group(p)
    from salctl.db import ResultsDB

    with ResultsDB(str(db)) as store:
        before = {r["run_id"]: b.rows(db, r["run_id"]) for r in store.list_runs()}
    time.sleep(5.5)  # past --stale-after: the killed run's heartbeat is stale
    again = _sweep(spec, db)
    _, err = again.communicate(timeout=900)
    if again.returncode != 0:
        t.notes.append(f"the sweep again exited {again.returncode}: {err.strip().splitlines()[-1:]}")
    _score_sweep(b, t, db, seeds, before)


FAULTS: dict[str, Callable] = {
    "kill-trainer": _kill(None),
    "kill-collector": _kill("sal-collector"),
    "kill-evaluator": _kill("sal-evaluation"),
    "stop-worker": stop_worker,
    "cut-checkpoint": cut_checkpoint,
    "alter-chunk": alter_chunk,
    "alter-shared-chunk": alter_shared_chunk,
    "both-unreadable": both_unreadable,
    "full-disk": full_disk,
    "db-locked": db_locked,
    "two-sweeps": two_sweeps,
    "kill-sweep": kill_sweep,
}


def campaign(faults: list[str], trials: int, seed: int, work: Path, seeds: int = 3,
             on_trial: Callable[[Trial], None] = lambda t: None, runs: str = "full") -> list[Trial]:
    """Each fault ``trials`` times, on runs (`RUNS`) of seeds drawn from ``range(seeds)`` (a
    sweep's runs: the drawn seed and the next)."""
    aimless = [f for f in faults if f in WORKER_FAULTS] if runs != "full" else []
    if aimless:
        raise ValueError(f"{', '.join(aimless)} need worker processes: use the full runs")
    bench = Bench(work, RUNS[runs])
    bench.reference(0)  # the clean run's duration sets the fault moments
    out = []
    for name in faults:
        for i in range(trials):
            rng = random.Random(f"{seed}/{name}/{i}")
            t = Trial(name, seed=rng.randrange(seeds))
            where = Path(tempfile.mkdtemp(dir=work, prefix=f"{name}-{i}-"))
            FAULTS[name](bench, t, rng, where)
            on_trial(t)
            out.append(t)
    return out


def table(trials: list[Trial]) -> list[dict]:
    rows = {}
    for t in trials:
        r = rows.setdefault(t.fault, {"fault": t.fault, "trials": 0, "runs": 0, "completed": 0,
                                      "rows_lost": 0, "equal_to_clean": 0, "failures": 0,
                                      "said_why_in_one_line": 0, "notes": []})
        r["trials"] += 1
        r["runs"] += t.runs
        r["completed"] += t.completed
        r["rows_lost"] += t.rows_lost
        r["equal_to_clean"] += t.equal
        r["failures"] += t.failures
        r["said_why_in_one_line"] += t.clear_failures
        r["notes"] += t.notes
    return list(rows.values())


def say(t: Trial) -> None:
    """One line per trial on stderr, as the campaign goes."""
    print(f"  {t.fault:18s} seed {t.seed}: completed {t.completed}/{t.runs}, rows lost {t.rows_lost}, "
          f"equal {t.equal}/{t.runs}, failures {t.failures} ({t.clear_failures} said why in one line)"
          + (f" ({'; '.join(t.notes)})" if t.notes else ""), file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=3, help="trials of each fault")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fault moments and targets")
    ap.add_argument("--faults", default=",".join(FAULTS), help="comma-separated faults to try")
    ap.add_argument("--runs", choices=tuple(RUNS), default="full",
                    help="the runs hurt: with worker collectors and evaluators (full), or none")
    ap.add_argument("--json", action="store_true", help="print the table as JSON")
    ap.add_argument("--keep", action="store_true", help="keep the trials' databases and run directories")
    args = ap.parse_args(argv)
    faults = [f.strip() for f in args.faults.split(",") if f.strip()]
    unknown = [f for f in faults if f not in FAULTS]
    if unknown:
        ap.error(f"unknown fault(s) {', '.join(unknown)}; faults: {', '.join(FAULTS)}")
    if args.runs != "full" and set(faults) & set(WORKER_FAULTS):
        if args.faults != ",".join(FAULTS):
            ap.error(f"{', '.join(WORKER_FAULTS)} need worker processes: --runs full")
        faults = [f for f in faults if f not in WORKER_FAULTS]
    work = Path(tempfile.mkdtemp(prefix="salctl-faults-"))
    t0 = time.monotonic()
    trials = campaign(faults, args.trials, args.seed, work, on_trial=say, runs=args.runs)
    rows = table(trials)
    if not args.keep:
        import shutil
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        print(json.dumps({"seed": args.seed, "trials": args.trials, "wall_s": round(time.monotonic() - t0),
                          "faults": rows}, indent=2))
    else:
        cols = ("fault", "trials", "runs", "completed", "rows_lost", "equal_to_clean", "failures",
                "said_why_in_one_line")
        print("| " + " | ".join(cols) + " |")
        print("|" + "---|" * len(cols))
        for r in rows:
            print("| " + " | ".join(str(r[c]) for c in cols) + " |")
        print(f"\nseed {args.seed}, {args.trials} trial(s) per fault, {time.monotonic() - t0:.0f} s")
    bad = [r for r in rows if r["rows_lost"] or r["completed"] < r["runs"] or r["equal_to_clean"] < r["runs"]
           or r["said_why_in_one_line"] < r["failures"]]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
