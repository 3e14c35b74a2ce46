"""The Python half of bench/gpu.sh: machine facts, a short env step-rate measurement, the size of
the loop measurements, and the summary of every step. A measurement and a report; not a test.

    .venv/bin/python bench/gpu_report.py info                  # versions, devices, cores: JSON
    .venv/bin/python bench/gpu_report.py envrate [--steps 200] [--tasks KEYS | --per-domain N]
    .venv/bin/python bench/gpu_report.py loop-steps --timeout 60 [--update update.json]
    .venv/bin/python bench/gpu_report.py summary OUT           # OUT/summary.json, OUT/summary.md

``envrate`` steps every task (or ``--tasks``, or the first ``--per-domain`` of each domain) alone
in this one process with uniform random actions, after a few warm-up steps, and reports each
task's seconds per step, each domain's mean, and the serial cost of one vector step of the run's
tasks (a domain measured on fewer tasks than the run has counts its mean once per run task).
Its ``per_core_env_steps_per_s`` is the run's task mix stepped by one core; ``cores`` of them
give the simulation bound of the summary: no loop collects the paper schedule's transitions
faster than that many cores can simulate them.

``loop-steps`` sizes the ``bench/loop.py --only paper`` measurements to a time limit from the
updates per second ``bench/update.py --compile`` measured on the machine and the simulator cost
of one evaluation step in a worker that the README gives (Meta-World 1.21 ms, kitchen 3.08 ms),
so each collector's run ends inside its limit.

``summary`` reads the steps table bench/gpu.sh writes (``steps.tsv``: name, status, exit code,
seconds, limit, files, command) and every step's files, and writes ``summary.json`` (each step,
each figure with its source file and command, the comparisons) and ``summary.md`` (the same for
people). A figure whose step failed or was skipped is left out, and the step says why.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import sys
import time
from pathlib import Path

# One evaluation step of one task in a worker, a one-row forward pass of the paper's actor and a
# simulator step (README, "Benchmarks"): the prior of `loop_steps` before the machine is measured.
MW_STEP_S, FK_STEP_S = 1.21e-3, 3.08e-3

MODULES = ("torch", "numpy", "yaml", "triton", "pytest", "pytest_timeout", "gymnasium", "mujoco",
           "metaworld", "gymnasium_robotics", "sqlalchemy", "typer", "rich", "pandas")
"""Modules whose presence the info step records: the learner needs torch, numpy and yaml; the
simulators (loop, dry run, env rate, the CUDA tests of whole runs) gymnasium, mujoco, metaworld
and gymnasium_robotics; the loop and the dry run sqlalchemy too."""

SIM_MODULES = ("gymnasium", "mujoco", "metaworld", "gymnasium_robotics")


# ---------------------------------------------------------------------------------- info

def info() -> dict:
    """Versions of Python, torch, CUDA and the modules in `MODULES`, the GPU torch sees, and
    this machine's cores: ``os.cpu_count()`` (what salctl counts) beside the cores this process
    may run on."""
    import importlib.util

    out: dict = {
        "python": sys.version.split()[0], "executable": sys.executable,
        "platform": platform.platform(), "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "modules": {}, "missing": [],
    }
    for name in MODULES:
        found = importlib.util.find_spec(name) is not None
        out["modules"][name] = found
        if not found:
            out["missing"].append(name)
    try:
        import torch

        out["torch"] = torch.__version__
        out["torch_cuda"] = torch.version.cuda
        out["cuda_available"] = bool(torch.cuda.is_available())
        out["torch_threads"] = torch.get_num_threads()
        if out["cuda_available"]:
            p = torch.cuda.get_device_properties(0)
            out["gpu"] = {"name": p.name, "capability": f"{p.major}.{p.minor}",
                          "memory_gib": round(p.total_memory / 2**30, 1),
                          "multiprocessors": p.multi_processor_count,
                          "count": torch.cuda.device_count()}
            out["cudnn"] = torch.backends.cudnn.version()
            out["tf32_matmul"] = bool(torch.backends.cuda.matmul.allow_tf32)
    except Exception as e:  # torch missing or broken: the report says so
        out["torch_error"] = f"{type(e).__name__}: {e}"
        out["cuda_available"] = False
    for name in ("numpy", "triton"):
        try:
            out[name] = __import__(name).__version__
        except Exception:
            out[name] = None
    return out


# ---------------------------------------------------------------------------------- envrate

def envrate(tasks: list[str] | None, steps: int, warmup: int = 5,
            per_domain: int = 0) -> dict:
    """Seconds per step of each task alone (see the module docstring): ``tasks``, or the first
    ``per_domain`` tasks of every domain, or (neither given) every task."""
    import numpy as np

    from salctl.envs import make_env
    from salctl.envs.registry import DOMAINS, all_task_keys

    run_tasks = list(all_task_keys())
    keys = tasks or run_tasks
    if per_domain and not tasks:
        seen: dict[str, int] = {}
        keys = []
        for k in run_tasks:
            d = k.split("/", 1)[0]
            if seen.get(d, 0) < per_domain:
                keys.append(k)
                seen[d] = seen.get(d, 0) + 1
    per_task, make_s = {}, {}
    for key in keys:
        domain, task = key.split("/", 1)
        t0 = time.perf_counter()
        env = make_env(domain, task, seed=0)
        env.reset(seed=0)
        make_s[key] = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        acts = rng.uniform(-1, 1, (warmup + steps, DOMAINS[domain].action_dim)).astype(np.float32)
        for a in acts[:warmup]:
            env.step(a)
        t0 = time.perf_counter()
        for a in acts[warmup:]:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        per_task[key] = (time.perf_counter() - t0) / steps
        env.close()
    domains: dict[str, list[float]] = {}
    for key, s in per_task.items():
        domains.setdefault(key.split("/", 1)[0], []).append(s)
    means = {d: sum(v) / len(v) for d, v in domains.items()}
    # One vector step of the run's tasks, serially: a task measured counts itself, one not
    # measured its domain's mean; a domain not measured at all is left out.
    counted = [k for k in run_tasks if k.split("/", 1)[0] in means]
    vector_s = sum(per_task.get(k, means[k.split("/", 1)[0]]) for k in counted)
    return {
        "source": "bench/gpu_report.py envrate: each task alone in one process, uniform random "
                  f"actions, {steps} timed steps after {warmup}",
        "steps_per_task": steps, "tasks_measured": keys, "run_tasks": len(counted),
        "domains_left_out": sorted({k.split("/", 1)[0] for k in run_tasks} - set(means)),
        "per_task_step_s": per_task, "per_domain_step_s": means, "make_s": make_s,
        "vector_step_s": vector_s, "max_task_step_s": max(per_task.values()),
        "per_core_env_steps_per_s": len(counted) / vector_s,
        "cpu_count": os.cpu_count(),
    }


# ---------------------------------------------------------------------------------- loop sizing

def loop_steps(update: dict | None, timeout_s: float, epochs: int, episode_steps: int,
               workers: int, tasks: int = 20, overhead_s: float = 25.0) -> dict:
    """Vector steps per epoch for each collector so a ``bench/loop.py --only paper`` run of
    ``epochs`` epochs ends in about 70% of ``timeout_s`` (see the module docstring).
    ``overhead_s`` covers the start: imports, worker processes, the compiled learner's
    tracing with a warm compile cache."""
    ups = None
    if update:
        ups = update.get("compiled_updates_per_s") or update.get("eager_updates_per_s")
    upd_s = 1.0 / ups if ups else 0.02
    sim_s = tasks / 2 * (MW_STEP_S + FK_STEP_S)  # one vector step of every task, serially
    w = max(1, min(workers, tasks))
    spread_s = max(sim_s / w * 1.5, FK_STEP_S)  # the workers' share, unevenly dealt
    eval_s = tasks * episode_steps * (MW_STEP_S + FK_STEP_S) / 2  # one episode of every task
    per_step = {
        "inline": sim_s + upd_s + 0.002,
        "parallel": max(spread_s, upd_s) + 0.002,
        "decoupled": max(spread_s, upd_s + 0.003) + 0.002,
    }
    per_eval = {"inline": eval_s, "parallel": eval_s / w, "decoupled": eval_s / w}
    budget = max(1.0, 0.7 * timeout_s - overhead_s)
    steps = {}
    for c, s in per_step.items():
        train = budget / epochs - per_eval[c]
        steps[c] = int(min(20_000, max(10, train / s)))
    return {"steps": steps, "assumed": {
        "update_s": upd_s, "updates_per_s_source": "bench/update.py" if ups else "default 50/s",
        "vector_step_sim_s": sim_s, "per_step_s": per_step, "eval_s": per_eval,
        "timeout_s": timeout_s, "overhead_s": overhead_s, "epochs": epochs, "workers": w}}


# ---------------------------------------------------------------------------------- summary

STEP_TEXT = {
    "info": "nvidia-smi (card, driver) and the Python, torch and CUDA versions",
    "wheels": "the carried wheels installed for this run",
    "tests-eager": "CUDA tests without torch.compile (tests/test_cuda.py)",
    "tests-compiled": "CUDA tests of compiled updates (tests/test_cuda.py, "
                      "tests/test_sac.py::test_runs_on_cuda)",
    "update": "paper-size updates/s, eager and compiled (bench/update.py --compile)",
    "loop-inline": "the paper loop, collector inline (bench/loop.py --only paper)",
    "loop-parallel": "the paper loop, collector parallel (bench/loop.py --only paper)",
    "loop-decoupled": "the paper loop, collector decoupled (bench/loop.py --only paper)",
    "dry-run": "the paper preset's estimate calibrated here (salctl train --dry-run)",
    "envrate": "env steps/s of one core over the run's tasks (bench/gpu_report.py envrate)",
}


def read_steps(out: Path) -> list[dict]:
    """The rows of ``out/steps.tsv``."""
    rows = []
    path = out / "steps.tsv"
    if not path.exists():
        return rows
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        parts = line.split("\t")
        parts += [""] * (7 - len(parts))
        name, status, rc, secs, limit, files, command = parts[:7]
        rows.append({
            "name": name, "what": STEP_TEXT.get(name, ""), "status": status,
            "rc": int(rc) if rc.lstrip("-").isdigit() else None,
            "seconds": float(secs) if secs else None,
            "limit_s": float(limit) if limit else None,
            "files": [f for f in files.split(",") if f], "command": command,
        })
    return rows


def _json(path: Path):
    """The JSON document in ``path``, or the last one printed in it, or None."""
    try:
        text = path.read_text()
    except OSError:
        return None
    try:
        return json.loads(text)
    except ValueError:
        pass
    start = text.rfind("\n{")  # a document after other output
    for i in (start + 1 if start >= 0 else -1, text.find("{"), text.find("[")):
        if i >= 0:
            try:
                return json.loads(text[i:])
            except ValueError:
                continue
    return None


def tests_outcome(xml: Path, log: Path) -> dict | None:
    """Each test's outcome (and recorded properties) from a junit file, or from the pytest log
    (``-v`` lines) when the run was cut short before the junit file was written."""
    cases = []
    if xml.exists():
        import xml.etree.ElementTree as ET

        try:
            root = ET.parse(xml).getroot()
        except ET.ParseError:
            root = None
        for tc in (root.iter("testcase") if root is not None else []):
            outcome, message = "passed", ""
            for kind in ("failure", "error", "skipped"):
                el = tc.find(kind)
                if el is not None:
                    outcome = {"failure": "failed", "error": "error", "skipped": "skipped"}[kind]
                    text = el.get("message") or ""
                    message = text.splitlines()[0][:300] if text else ""
                    break
            props = {p.get("name"): p.get("value") for p in tc.iter("property")}
            cases.append({"test": f"{tc.get('classname')}::{tc.get('name')}", "outcome": outcome,
                          "seconds": float(tc.get("time") or 0), "message": message,
                          "properties": props})
        source = xml.name
    elif log.exists():
        pat = re.compile(r"^(\S+::\S+)\s+(PASSED|FAILED|SKIPPED|ERROR|XFAIL|XPASS)")
        for line in log.read_text(errors="replace").splitlines():
            m = pat.match(line)
            if m:
                cases.append({"test": m.group(1), "outcome": m.group(2).lower(), "seconds": None,
                              "message": "", "properties": {}})
        source = log.name
    else:
        return None
    counts: dict[str, int] = {}
    for c in cases:
        counts[c["outcome"]] = counts.get(c["outcome"], 0) + 1
    return {"source": source, "counts": counts, "cases": cases}


class Figures:
    """The summary's figures, each with its value, unit, source file and command."""

    def __init__(self, steps: dict[str, dict]):
        self.rows: list[dict] = []
        self.steps = steps

    def add(self, step: str, name: str, value, unit: str, source: str, note: str = "") -> None:
        if value is None:
            return
        if isinstance(value, float):
            value = round(value, 6 if abs(value) < 1 else 3)
        self.rows.append({"step": step, "name": name, "value": value, "unit": unit,
                          "source": source, "command": self.steps.get(step, {}).get("command", ""),
                          "note": note})


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def summary(out: Path, budget_s: float | None = None, quick: bool = False,
            elapsed_s: float | None = None) -> dict:
    """Write ``summary.json`` and ``summary.md`` in ``out`` (see the module docstring)."""
    steps = read_steps(out)
    by = {s["name"]: s for s in steps}
    figs = Figures(by)
    ok = lambda name: by.get(name, {}).get("status") == "ok"  # noqa: E731
    dev = _json(out / "info-python.json") or {}
    csv = out / "info-nvidia-smi.csv"
    smi = csv.read_text().strip() if csv.exists() else ""
    tests = {}
    for name in ("tests-eager", "tests-compiled"):
        if by.get(name, {}).get("status", "").startswith("skipped"):
            continue
        res = tests_outcome(out / f"{name}.xml", out / f"{name}.log")
        if res is None:
            continue
        tests[name] = res
        src = res["source"]
        for k in ("passed", "failed", "error", "skipped"):
            figs.add(name, f"tests {k}", res["counts"].get(k, 0), "tests", src)
        for c in res["cases"]:
            for p, v in c["properties"].items():
                figs.add(name, f"{c['test'].split('::')[-1]}: {p}", v, "", src)

    upd = _json(out / "update.json") if ok("update") else None
    if upd:
        for k, unit in (("eager_updates_per_s", "updates/s"),
                        ("compiled_updates_per_s", "updates/s"), ("speedup", "x"),
                        ("compiled_warmup_s", "s"), ("eager_warmup_s", "s")):
            figs.add("update", k, upd.get(k), unit, "update.json")

    loops = {}
    for c in ("inline", "parallel", "decoupled"):
        name = f"loop-{c}"
        rows = _json(out / f"{name}.json") if ok(name) else None
        row = rows[-1] if isinstance(rows, list) and rows else rows
        row = row if isinstance(row, dict) else None
        if not row:
            continue
        loops[c] = row
        src = f"{name}.json"
        for k, unit in (("train_transitions_per_s", "transitions/s"),
                        ("train_updates_per_s", "updates/s"),
                        ("transitions_per_s", "transitions/s"),
                        ("epoch_s", "s"), ("vector_steps_per_epoch", "vector steps"),
                        ("gradient_steps_last_epoch", "gradient steps"), ("workers", "processes"),
                        ("max_episode_steps", "steps")):
            figs.add(name, k, row.get(k), unit, src)
        for p, v in (row.get("phases_s") or {}).items():
            figs.add(name, f"phase {p}", v, "s per epoch", src)

    dry = _json(out / "dry-run.json") if ok("dry-run") else None
    if dry:
        src = "dry-run.json"
        for k in ("training", "evaluation", "total"):
            figs.add("dry-run", f"projected {k}", _get(dry, "wall_time_s", k), "s", src)
        for k in ("vector_step_s", "act_s", "update_s"):
            figs.add("dry-run", f"calibration {k}", _get(dry, "calibration", k), "s", src)
        figs.add("dry-run", "gradient_steps", dry.get("gradient_steps"), "steps", src)
        figs.add("dry-run", "device", dry.get("device"), "", src)

    env = _json(out / "envrate.json") if ok("envrate") else None
    if env:
        figs.add("envrate", "per_core_env_steps_per_s", env.get("per_core_env_steps_per_s"),
                 "env steps/s", "envrate.json")
        figs.add("envrate", "vector_step_s (serial, all run tasks)", env.get("vector_step_s"), "s",
                 "envrate.json")
        figs.add("envrate", "max_task_step_s", env.get("max_task_step_s"), "s", "envrate.json")
        for d, v in (env.get("per_domain_step_s") or {}).items():
            figs.add("envrate", f"{d} step", v, "s", "envrate.json")

    comparison = compare(dev, upd, loops, dry, env)
    result = {
        "generated": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "quick": quick,
        "cuda": bool(dev.get("cuda_available")), "budget_s": budget_s,
        "elapsed_s": elapsed_s if elapsed_s is not None
        else sum(s["seconds"] or 0.0 for s in steps),
        "device": {k: dev.get(k) for k in ("gpu", "torch", "torch_cuda", "cudnn", "triton",
                                            "numpy", "python", "cpu_count", "cpu_affinity",
                                            "missing", "tf32_matmul")},
        "nvidia_smi": smi, "steps": steps, "tests": tests, "figures": figs.rows,
        "comparison": comparison,
    }
    (out / "summary.json").write_text(json.dumps(result, indent=2, default=str) + "\n")
    (out / "summary.md").write_text(markdown(result))
    return result


def compare(dev: dict, upd: dict | None, loops: dict, dry: dict | None, env: dict | None) -> dict:
    """The dry run's projected wall time beside the simulation bound (cores x one core's env
    steps/s over the paper schedule's env steps), the learner bound (its gradient steps at the
    measured updates/s) and each measured loop's training rate carried over the schedule."""
    try:
        from salctl.presets import PRESETS

        t = PRESETS["paper"].train
    except Exception:  # salctl not importable: the paper preset's schedule (salctl/presets.py)
        import types

        t = types.SimpleNamespace(epochs=40, steps_per_epoch=50_000, eval_episodes=100,
                                  max_episode_steps=500, warmup_steps=1000)
    tasks = (dry or {}).get("tasks") or (env or {}).get("run_tasks") or 20
    vector_steps = t.epochs * t.steps_per_epoch
    train_steps = vector_steps * tasks
    eval_steps = t.epochs * t.eval_episodes * t.max_episode_steps * tasks
    cores = dev.get("cpu_affinity") or dev.get("cpu_count") or os.cpu_count() or 1
    out: dict = {"schedule": {"epochs": t.epochs, "vector_steps": vector_steps, "tasks": tasks,
                              "train_env_steps": train_steps,
                              "eval_env_steps_at_most": eval_steps},
                 "cores": cores}
    if env and env.get("per_domain_step_s"):
        # The run's tasks (the dry run's, else all that envrate counted), each at its domain's
        # measured mean: one vector step of them serially, and one core's env steps/s over them.
        per_domain = env["per_domain_step_s"]
        counts = {d["name"]: d["tasks"] for d in (dry or {}).get("domains", [])} or None
        if counts and all(d in per_domain for d in counts):
            vector_s = sum(n * per_domain[d] for d, n in counts.items())
        else:
            vector_s = env["vector_step_s"] * tasks / (env.get("run_tasks") or tasks)
        rate = tasks / vector_s
        # A vector step is never shorter than its slowest task's step, however many cores.
        balanced = vector_steps * max(vector_s / cores, env["max_task_step_s"])
        out["simulation_bound"] = {
            "rule": "env steps / (cores x per-core env steps/s)",
            "per_core_env_steps_per_s": rate, "vector_step_s": vector_s, "source": "envrate.json",
            "training_s": train_steps / (cores * rate),
            "training_balanced_s": balanced,
            "evaluation_s": eval_steps / (cores * rate),
            "total_s": (train_steps + eval_steps) / (cores * rate),
        }
    ups = (upd or {}).get("compiled_updates_per_s") or (upd or {}).get("eager_updates_per_s")
    grad_steps = (dry or {}).get("gradient_steps") or max(0, vector_steps - t.warmup_steps + 1)
    if ups:
        out["learner_bound"] = {"rule": "gradient steps / measured updates/s",
                                "updates_per_s": ups, "gradient_steps": grad_steps,
                                "source": "update.json", "training_s": grad_steps / ups}
    if dry:
        total = _get(dry, "wall_time_s", "total")
        out["projected"] = {"source": "dry-run.json", "device": dry.get("device"),
                            "training_s": _get(dry, "wall_time_s", "training"),
                            "evaluation_s": _get(dry, "wall_time_s", "evaluation"),
                            "total_s": total}
        bound = _get(out, "simulation_bound", "total_s")
        if total and bound:
            out["projected_over_simulation_bound"] = total / bound
        lb = _get(out, "learner_bound", "training_s")
        if total and (bound or lb):
            out["projected_over_best_bound"] = total / max(bound or 0.0, lb or 0.0)
    for c, row in loops.items():
        rate = row.get("train_transitions_per_s")
        if rate:
            out.setdefault("loops", {})[c] = {
                "train_transitions_per_s": rate, "source": f"loop-{c}.json",
                "paper_training_s": train_steps / rate,
                "note": "the schedule's training transitions at the rate measured on "
                        f"{row.get('tasks')} tasks, {row.get('vector_steps_per_epoch')} vector "
                        f"steps per epoch, {row.get('max_episode_steps')}-step episodes"}
    return out


def _hours(s) -> str:
    if not isinstance(s, int | float):
        return "n/a"
    return f"{s / 3600:.2f} h" if s >= 3600 else f"{s:.1f} s"


def markdown(r: dict) -> str:
    """``summary.md``: the steps, the figures and the comparisons of a `summary` result."""
    d = r["device"]
    gpu = d.get("gpu") or {}
    lines = ["# bench/gpu.sh summary", ""]
    lines.append(f"Generated {r['generated']}; {'quick mode; ' if r['quick'] else ''}"
                 f"CUDA {'available' if r['cuda'] else 'not available: every CUDA step skipped'}; "
                 f"{r['elapsed_s']:.0f} s"
                 + (f" in a budget of {r['budget_s']:.0f} s." if r.get("budget_s") else "."))
    lines.append("")
    lines.append(f"- GPU: {gpu.get('name', 'none')} (capability {gpu.get('capability', '-')}, "
                 f"{gpu.get('memory_gib', '-')} GiB); nvidia-smi: {r['nvidia_smi'] or 'not run'}")
    lines.append(f"- Python {d.get('python')}, torch {d.get('torch')} (CUDA {d.get('torch_cuda')}, "
                 f"cuDNN {d.get('cudnn')}), Triton {d.get('triton')}, numpy {d.get('numpy')}; "
                 f"TF32 matmul {d.get('tf32_matmul')}")
    lines.append(f"- cores: os.cpu_count() {d.get('cpu_count')}, usable {d.get('cpu_affinity')}; "
                 f"modules missing: {', '.join(d.get('missing') or []) or 'none'}")
    lines += ["", "## Steps", "",
              "| step | what | status | exit | seconds | limit | files | command |",
              "|---|---|---|---:|---:|---:|---|---|"]
    for s in r["steps"]:
        cmd = s["command"].replace("|", "\\|")
        rc = "" if s["rc"] is None else s["rc"]
        secs = "" if s["seconds"] is None else f"{s['seconds']:.1f}"
        limit = "" if s["limit_s"] is None else f"{s['limit_s']:.0f}"
        lines.append(f"| {s['name']} | {s['what']} | {s['status']} | {rc} | {secs} | {limit} | "
                     f"{', '.join(s['files'])} | `{cmd}` |")
    for name, t in r["tests"].items():
        lines += ["", f"## {name} ({t['source']})", "",
                  "| test | outcome | s | message / properties |", "|---|---|---:|---|"]
        for c in t["cases"]:
            extra = "; ".join(f"{k}={v}" for k, v in c["properties"].items())
            msg = " ".join(x for x in (c["message"], extra) if x).replace("|", "\\|")
            secs = "" if c["seconds"] is None else f"{c['seconds']:.1f}"
            lines.append(f"| {c['test']} | {c['outcome']} | {secs} | {msg} |")
    lines += ["", "## Figures", "", "Each figure with the file it was read from and the command "
              "that wrote that file."]
    groups: dict[tuple[str, str], list[dict]] = {}
    for f in r["figures"]:
        groups.setdefault((f["step"], f["source"]), []).append(f)
    for (step, source), rows in groups.items():
        cmd = rows[0]["command"]
        lines += ["", f"### {step}: {source}", "", f"`{cmd}`", "",
                  "| step | figure | value | unit | source |", "|---|---|---:|---|---|"]
        for f in rows:
            lines.append(f"| {step} | {f['name']} | {f['value']} | {f['unit']} | {source} |")
    loops = {f["step"][5:]: {} for f in r["figures"] if f["step"].startswith("loop-")}
    for f in r["figures"]:
        if f["step"].startswith("loop-") and f["name"].startswith("phase "):
            loops[f["step"][5:]][f["name"][6:]] = f["value"]
    if any(loops.values()):
        names = list(loops)
        phases = list(dict.fromkeys(k for v in loops.values() for k in v))
        lines += ["", "### The loop's phases, seconds per epoch (loop-*.json)", "",
                  "| phase | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for ph in phases:
            lines.append(f"| {ph} | " + " | ".join(str(loops[n].get(ph, "")) for n in names)
                         + " |")
    c = r["comparison"]
    sch = c["schedule"]
    lines += ["", "## The paper run: projected against its bounds", "",
              f"Schedule (salctl/presets.py, `paper`): {sch['epochs']} epochs, "
              f"{sch['vector_steps']:,} vector steps of {sch['tasks']} tasks = "
              f"{sch['train_env_steps']:,} training env steps, and at most "
              f"{sch['eval_env_steps_at_most']:,} evaluation env steps; "
              f"{c['cores']} cores.", "",
              "| what | training | evaluation | total | source |", "|---|---:|---:|---:|---|"]
    if "projected" in c:
        p = c["projected"]
        lines.append(f"| projected by `salctl train --dry-run` on {p['device']} | "
                     f"{_hours(p['training_s'])} | {_hours(p['evaluation_s'])} | "
                     f"{_hours(p['total_s'])} | {p['source']} |")
    if "simulation_bound" in c:
        b = c["simulation_bound"]
        lines.append(f"| simulation bound: {c['cores']} cores x "
                     f"{b['per_core_env_steps_per_s']:.0f} env steps/s | "
                     f"{_hours(b['training_s'])} (balanced: {_hours(b['training_balanced_s'])}) | "
                     f"{_hours(b['evaluation_s'])} | {_hours(b['total_s'])} | {b['source']} |")
    if "learner_bound" in c:
        b = c["learner_bound"]
        lines.append(f"| learner bound: {b['gradient_steps']:,} gradient steps at "
                     f"{b['updates_per_s']:.1f} updates/s | {_hours(b['training_s'])} | | | "
                     f"{b['source']} |")
    for name, b in (c.get("loops") or {}).items():
        lines.append(f"| measured loop `{name}`: {b['train_transitions_per_s']:.0f} transitions/s "
                     f"| {_hours(b['paper_training_s'])} | | | {b['source']} |")
    if "projected_over_simulation_bound" in c:
        both = "learner_bound" in c and "projected_over_best_bound" in c
        lines += ["", f"Projected total / simulation bound: "
                      f"{c['projected_over_simulation_bound']:.2f}x"
                  + (f"; / the larger of the simulation and learner bounds: "
                     f"{c['projected_over_best_bound']:.2f}x." if both else ".")]
    lines += ["", "The simulation bound is the schedule's env steps over every core simulating "
              "at the measured rate of one (envrate.json: each task alone in one process); the "
              "balanced figure also waits for the slowest task of every vector step. The dry run "
              "projects the paper preset as it is (its `inline` collector, the `parallel` "
              "evaluator).", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- main

def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("info")
    e = sub.add_parser("envrate")
    e.add_argument("--steps", type=int, default=200)
    e.add_argument("--tasks", help="comma-separated task keys (default: every task)")
    e.add_argument("--per-domain", type=int, default=0,
                   help="measure the first N tasks of each domain (others take their mean)")
    s = sub.add_parser("loop-steps")
    s.add_argument("--update", help="bench/update.py --compile --json output")
    s.add_argument("--timeout", type=float, required=True)
    s.add_argument("--epochs", type=int, default=2)
    s.add_argument("--episode-steps", type=int, default=100)
    s.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    s.add_argument("--out", help="also write the sizing and its assumptions here (JSON)")
    m = sub.add_parser("summary")
    m.add_argument("out")
    m.add_argument("--budget", type=float)
    m.add_argument("--quick", action="store_true")
    m.add_argument("--elapsed", type=float, help="the whole run's seconds so far")
    args = ap.parse_args()
    if args.cmd == "info":
        print(json.dumps(info(), indent=2))
    elif args.cmd == "envrate":
        tasks = [k.strip() for k in args.tasks.split(",") if k.strip()] if args.tasks else None
        print(json.dumps(envrate(tasks, args.steps, per_domain=args.per_domain), indent=2))
    elif args.cmd == "loop-steps":
        upd = _json(Path(args.update)) if args.update else None
        res = loop_steps(upd if isinstance(upd, dict) else None, args.timeout, args.epochs,
                         args.episode_steps, args.workers)
        if args.out:
            Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
        for c, n in res["steps"].items():
            print(f"{c} {n}")
    else:
        res = summary(Path(args.out), args.budget, args.quick, args.elapsed)
        bad = [s["name"] for s in res["steps"] if s["status"] not in ("ok",)
               and not s["status"].startswith("skipped")]
        print(f"summary: {len(res['steps'])} steps, {len(res['figures'])} figures"
              + (f"; not ok: {', '.join(bad)}" if bad else ""))


if __name__ == "__main__":
    main()
