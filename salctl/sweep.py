"""Sweeps: a grid of runs from a YAML spec, executed by worker processes, locally or on Ray.

A spec lists values for any of ``arch, alignment, ratio, seed, config, tasks, epochs``; each is
one value or a list, and the sweep is their grid. ``tasks`` values are comma-separated task-key
strings (one task set each)::

    config: mini
    arch: [sal, pad-max]
    ratio: [50-50, high-fk]
    seed: [0, 1]
    tasks: "mw/reach-v3,fk/microwave"

A spec may also list several grids under ``grids:``, each a mapping of the same keys; the keys
at the top are shared by every grid, and a grid's own value wins. ``config`` is a preset name, a
YAML path, or the config itself as a mapping (``preset:`` and the fields it overrides, as in a
config file), so a spec can hold everything a study needs (`salctl.studies` writes such specs)::

    config: {preset: cpu, train: {epochs: 8}}
    seed: [0, 1, 2]
    grids:
      - {arch: single, alignment: unique, tasks: "mw/drawer-close-v3"}
      - {arch: sal, alignment: manual, ratio: [50-50, high-fk], tasks: "mw/drawer-close-v3,fk/slide-cabinet"}

`plan` validates every combination before anything is written; `ensure_runs` adds a pending run
for each combination not already in the database (same config hash), so running a sweep twice
adds nothing. Both backends start the same unit, ``salctl worker RUN_ID --db URL``, in its own
process: a worker that dies (even by SIGKILL) loses at most its current epoch, and the next
sweep or ``salctl runs resume`` picks its run up from its last checkpoint once its heartbeat
is stale.

Settings: the sweep's (`salctl.settings.Settings`, read once by its command line) are recorded
with the runs it creates and handed to every worker on its command line
(``salctl worker --settings JSON``), so a worker, on this machine or a Ray node, runs with the
sweep's settings rather than whatever its own environment holds.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from salctl import yamlio
from salctl.errors import SalctlError
from salctl.plan import RunPlan
from salctl.settings import Settings

SPEC_KEYS = ("config", "arch", "alignment", "ratio", "seed", "tasks", "epochs")
"""Keys a sweep spec may have, in the order the grid is expanded."""

BACKENDS = ("local", "ray")


def check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise SalctlError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")


def read_spec(path: str | Path) -> list[dict[str, list]]:
    """The spec file as its grids, each key -> list of values; unknown keys and bad YAML
    refused."""
    path = Path(path)
    try:
        data = yamlio.safe_load(path.read_text(), str(path))
    except FileNotFoundError:
        raise SalctlError(f"{path}: sweep spec not found") from None
    except yaml.YAMLError as e:
        raise SalctlError(f"{path}: YAML syntax error: {getattr(e, 'problem', e)}") from None
    return parse_spec(data, str(path))


def parse_spec(data: Any, source: str) -> list[dict[str, list]]:
    """A spec mapping (module docstring) as its grids: one, or one per entry of ``grids``
    with the top-level keys filled in."""
    if not isinstance(data, dict) or not data:
        raise SalctlError(f"{source}: a sweep spec is a mapping of {', '.join(SPEC_KEYS)} to values")
    shared = _grid({k: v for k, v in data.items() if k != "grids"}, source)
    if "grids" not in data:
        return [shared]
    grids = data["grids"]
    if not isinstance(grids, list) or not grids or not all(isinstance(g, dict) for g in grids):
        raise SalctlError(f"{source}: grids must be a list of mappings of {', '.join(SPEC_KEYS)}")
    out = []
    for i, g in enumerate(grids):
        own = _grid(g, f"{source}: grids[{i}]")
        out.append({k: own.get(k, shared.get(k)) for k in SPEC_KEYS if k in own or k in shared})
    return out


def _grid(data: dict, source: str) -> dict[str, list]:
    unknown = [k for k in data if k not in SPEC_KEYS]
    if unknown:
        raise SalctlError(f"{source}: unknown key {unknown[0]!r}; valid keys: {', '.join(SPEC_KEYS)}, grids")
    spec = {}
    for key in SPEC_KEYS:
        if key in data:
            values = data[key] if isinstance(data[key], list) else [data[key]]
            if not values:
                raise SalctlError(f"{source}: {key} has no values")
            spec[key] = values
    return spec


def plan(
    spec: dict[str, list] | Sequence[dict[str, list]], source: str, device: str = "auto",
    allow_oversize: bool = False,
) -> list[RunPlan]:
    """Every combination of ``spec`` (one grid, or the grids of `read_spec`, in order) as a
    checked `salctl.plan.RunPlan`, before anything is created (its replay buffers within this
    machine's memory unless ``allow_oversize``)."""
    from salctl.envs.registry import parse_task_keys
    from salctl.plan import check_device, check_memory, plan_run
    from salctl.presets import config_from_mapping, load_config, make_config

    check_device(device)
    grids = [spec] if isinstance(spec, dict) else list(spec)
    combos = [
        dict(zip(list(g), combo, strict=True))
        for g in grids for combo in itertools.product(*g.values())
    ]
    plans: list[RunPlan] = []
    for values in combos:
        where = ", ".join(f"{k}={v}" for k, v in values.items() if not isinstance(v, dict))
        try:
            for k in ("seed", "epochs"):
                if k in values and (isinstance(values[k], bool) or not isinstance(values[k], int)):
                    raise SalctlError(f"{k} must be an integer, got {values[k]!r}")
            tasks = values.get("tasks")
            if tasks is not None and not isinstance(tasks, str):
                raise SalctlError(f"tasks must be a comma-separated string, got {tasks!r}")
            base = values.get("config", "mini")
            base = (config_from_mapping(base, "config") if isinstance(base, dict)
                    else load_config(str(base)))
            cfg = make_config(
                base,
                arch=values.get("arch"), alignment=values.get("alignment"),
                ratio=values.get("ratio"), seed=values.get("seed"), epochs=values.get("epochs"),
                tasks=parse_task_keys(tasks) if tasks else None,
            )
            planned = plan_run(cfg, device)
            check_memory(planned, allow_oversize)
            plans.append(planned)
        except SalctlError as e:
            raise SalctlError(f"{source}: {where}: {e}") from None
    hashes = [p.config.config_hash() for p in plans]
    if len(set(hashes)) != len(hashes):
        raise SalctlError(f"{source}: two combinations give the same run configuration")
    return plans


def ensure_runs(db, plans: Sequence[RunPlan], runs_dir: Path,
                settings: Settings | None = None) -> tuple[list[str], int]:
    """Run ids of ``plans``, creating pending runs for the ones not yet in ``db`` (recording
    what ``settings`` change of their records, `salctl.launch.create_run`); returns the ids and
    how many were created."""
    from salctl.db import new_run_id
    from salctl.launch import create_run

    ids, created = [], 0
    for p in plans:
        found = db.find_runs_by_hash(p.config.config_hash())
        if found:
            ids.append(found[0]["run_id"])
            continue
        # Checked again under the write lock: another sweep may have created it meanwhile.
        new = new_run_id()
        run_id = create_run(db, p, runs_dir, if_absent=True, run_id=new, settings=settings)
        created += run_id == new
        ids.append(run_id)
    return ids, created


def runnable(db, run_ids: Sequence[str], stale_after_s: float, retry_failed: bool) -> list[str]:
    """The runs a sweep should start: pending ones, running ones whose heartbeat is stale (their
    worker died), and failed ones with ``retry_failed``: those a worker may claim now, by the
    database's one claim rule (`salctl.db.claims.claimable`)."""
    out = db.claimable_runs(list(run_ids), stale_after_s=stale_after_s, retry_failed=retry_failed)
    order = {r: i for i, r in enumerate(run_ids)}
    return sorted(out, key=order.__getitem__)


def worker_argv(run_id: str, db_url: str, device: str, stale_after_s: float, python: str | None = None,
                tensorboard: str | None = None, settings: Settings | None = None) -> list[str]:
    """The command line of one worker: ``python -m salctl worker RUN_ID --db URL ...``, with
    ``--settings JSON`` when ``settings`` are given (the worker then takes them, not its
    environment's)."""
    return [
        python or sys.executable, "-m", "salctl", "worker", run_id, "--db", db_url,
        "--device", device, "--stale-after", str(stale_after_s),
        *(["--tensorboard", tensorboard] if tensorboard else []),
        *(["--settings", settings.to_json()] if settings is not None else []),
    ]


@dataclass
class WorkerResult:
    run_id: str
    exit_code: int
    """0 completed; 1 crashed; 2 refused or failed with a message; `WORKER_TAKEN`: the run was
    completed or held by another live worker (another sweep on the same database); negative:
    killed by signal."""


WORKER_TAKEN = 3
"""``salctl worker``'s exit code when its run needs nothing of it (`salctl.launch.RunTaken`)."""


def run_local(
    run_ids: Sequence[str], db_url: str, *, workers: int, device: str, stale_after_s: float,
    on_tick: Callable[[dict[str, int | None]], None] | None = None, tensorboard: str | None = None,
    settings: Settings | None = None,
) -> list[WorkerResult]:
    """Run each worker in its own process, at most ``workers`` at a time (each logging to
    TensorBoard under ``tensorboard`` when given, each with ``settings``, `worker_argv`).

    Torch threads are split over the workers (``OMP_NUM_THREADS``); with CUDA GPUs visible, the
    workers are spread over them round-robin (``CUDA_VISIBLE_DEVICES``).
    """
    gpus = _visible_gpus() if device in ("auto", "cuda") else 0
    threads = worker_threads(max(1, (os.cpu_count() or 1) // max(1, workers)))
    queue = list(run_ids)
    live: dict[str, tuple[subprocess.Popen, int, Any]] = {}
    codes: dict[str, int | None] = dict.fromkeys(run_ids)
    free_slots = list(range(workers))
    while queue or live:
        while queue and free_slots:
            run_id, slot = queue.pop(0), free_slots.pop(0)
            env = dict(os.environ, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
            if gpus:
                env["CUDA_VISIBLE_DEVICES"] = str(slot % gpus)
            # A file, not a pipe: a chatty worker must never block on a full pipe.
            log = tempfile.TemporaryFile("w+")  # noqa: SIM115 (closed when the worker ends)
            proc = subprocess.Popen(
                worker_argv(run_id, db_url, device, stale_after_s, tensorboard=tensorboard,
                            settings=settings), env=env,
                stdout=subprocess.DEVNULL, stderr=log, text=True,
            )
            live[run_id] = (proc, slot, log)
        for run_id, (proc, slot, log) in list(live.items()):
            if proc.poll() is not None:
                codes[run_id] = proc.returncode
                log.seek(0)
                relay(run_id, log.read())
                log.close()
                free_slots.append(slot)
                del live[run_id]
        if on_tick is not None:
            on_tick(codes)
        time.sleep(0.5)
    if on_tick is not None:
        on_tick(codes)
    return [WorkerResult(r, int(codes[r])) for r in run_ids]


def worker_threads(share: int) -> str:
    """Torch threads of each worker: the user's ``OMP_NUM_THREADS`` when set (two sweeps on
    one machine are the user's to share out), else this sweep's share of the cores."""
    return os.environ.get("OMP_NUM_THREADS") or str(share)


def relay(run_id: str, text: str) -> None:
    """What a worker said on stderr (resumes, fall-backs, errors), each line marked with its run."""
    for line in text.splitlines():
        if line.strip():
            sys.stderr.write(f"worker {run_id}: {line}\n")


def _visible_gpus() -> int:
    try:
        import torch

        return torch.cuda.device_count()
    except Exception:  # no usable CUDA runtime: CPU workers
        return 0


def run_ray(
    run_ids: Sequence[str], db_url: str, *, address: str | None, device: str, stale_after_s: float,
    cpus_per_run: float, gpus_per_run: float,
    on_tick: Callable[[dict[str, int | None]], None] | None = None, tensorboard: str | None = None,
    settings: Settings | None = None,
) -> list[WorkerResult]:
    """Each worker is a Ray task on the cluster at ``address`` (a local Ray when None), with its
    CPU and GPU needs declared; the task runs the same ``salctl worker`` unit as a subprocess,
    with ``settings`` on its command line (`worker_argv`).

    On a cluster every node needs salctl installed and the database reachable (PostgreSQL).
    """
    import ray

    if address is None:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    else:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    try:
        task = ray.remote(_ray_worker).options(num_cpus=cpus_per_run, num_gpus=gpus_per_run)
        refs = {task.remote(r, db_url, device, stale_after_s, int(max(1, cpus_per_run)), tensorboard,
                            settings): r
                for r in run_ids}
        codes: dict[str, int | None] = dict.fromkeys(run_ids)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            for ref in done:
                try:
                    code, err = ray.get(ref)
                except Exception as e:  # the task itself died (node lost, ...)
                    code, err = 1, f"{type(e).__name__}: {e}"
                codes[refs[ref]] = code
                relay(refs[ref], err)
            if on_tick is not None:
                on_tick(codes)
        return [WorkerResult(r, int(codes[r])) for r in run_ids]
    finally:
        ray.shutdown()


def normal_priority() -> None:
    """In the worker process, before it starts: back to the ordinary priority. Ray runs its
    workers at niceness 15 (ray-project/ray#24928), which would starve training beside any
    ordinary process; where lowering it is not allowed, the worker keeps Ray's."""
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, 0)


def _ray_worker(run_id: str, db_url: str, device: str, stale_after_s: float, threads: int,
                tensorboard: str | None = None,
                settings: Settings | None = None) -> tuple[int, str]:
    """Body of a Ray task: one ``salctl worker`` process on whatever node Ray chose."""
    n = worker_threads(threads)
    env = dict(os.environ, OMP_NUM_THREADS=n, MKL_NUM_THREADS=n)
    proc = subprocess.run(
        worker_argv(run_id, db_url, device, stale_after_s, tensorboard=tensorboard,
                    settings=settings), env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False,
        preexec_fn=normal_priority,
    )
    return proc.returncode, proc.stderr[-4000:]
