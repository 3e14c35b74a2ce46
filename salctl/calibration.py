"""The dry run's calibration cache: times measured once per machine and learner, reused.

`salctl.estimate` measures a few seconds of env steps and gradient steps; what those take
depends on the machine (host, CPU model, cores), the software (salctl, torch, the simulators),
the device, the learner's threads, the domains and tasks stepped (their episode length, reward
version and vector mode) and the learner (its architecture, network sizes, SAC settings with
the batch size, ratio and task-ID width). `key` is exactly those; a calibration is stored as
JSON under `cache_dir` (the directory the caller gives: the command line's
`salctl.settings.Settings.cache_dir`, ``$SALCTL_CACHE_DIR``; default ``~/.cache/salctl``), one
file per key, with when it was measured and the 1-minute load average then, so a figure reused
from the cache says how busy the machine was when it was taken.

A file that does not read back (cut short, edited, another format) counts as absent: the
caller measures again and overwrites it. A cache that cannot be written (a read-only home)
costs only the reuse.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import functools
import hashlib
import json
import os
import socket
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["FORMAT", "cache_dir", "default_cache_dir", "key", "load", "path_of", "store"]

FORMAT = 1
"""The stored files' format; a file of another is measured again."""


def default_cache_dir() -> Path:
    """The cache directory where none is given: ``~/.cache/salctl``."""
    return Path.home() / ".cache" / "salctl"


def cache_dir(given: str | Path | None = None) -> Path:
    """``given`` (``~`` expanded), else `default_cache_dir`."""
    return Path(given).expanduser() if given else default_cache_dir()


@functools.cache
def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                return line.split(":", 1)[1].strip()
    import platform

    return platform.processor() or platform.machine()


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    import salctl

    out = {"salctl": salctl.__version__}
    for pkg in ("torch", "mujoco", "metaworld", "gymnasium", "gymnasium-robotics"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def key(plan, device: str, threads: int) -> dict[str, Any]:
    """What a calibration of ``plan`` on ``device`` with ``threads`` learner threads depends
    on (see the module docstring)."""
    from salctl import threads as rule

    cfg = plan.config
    machine = {"host": socket.gethostname(), "cpu": _cpu_model(), "cores": rule.cores(),
               "cpu_count": os.cpu_count()}
    if device.startswith("cuda"):
        import torch

        machine["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return {
        "machine": machine,
        "versions": _versions(),
        "device": device,
        "threads": int(threads),
        "vector": cfg.train.vector,
        "domains": [{"name": d.name, "tasks": list(d.tasks), "obs_dim": d.obs_dim,
                     "action_dim": d.action_dim, "max_episode_steps": d.max_episode_steps,
                     "reward_version": d.reward_version} for d in plan.domains],
        "learner": {"arch": cfg.arch, "net": _plain(cfg.net), "sac": _plain(cfg.sac),
                    "ratio": cfg.ratio, "num_ids": plan.num_ids},
    }


def _plain(section) -> dict[str, Any]:
    """A config section as JSON reads it back (tuples as lists)."""
    import dataclasses

    return json.loads(json.dumps(dataclasses.asdict(section)))


def path_of(k: dict[str, Any], directory: str | Path | None = None) -> Path:
    """The file of key ``k`` in the cache at ``directory`` (`cache_dir`): its sha256, 16 hex
    digits."""
    digest = hashlib.sha256(json.dumps(k, sort_keys=True).encode()).hexdigest()[:16]
    return cache_dir(directory) / "calibration" / f"{digest}.json"


def load(k: dict[str, Any], directory: str | Path | None = None) -> dict[str, Any] | None:
    """The cached calibration of ``k`` in the cache at ``directory`` (`cache_dir`): ``times``,
    ``measured_at``, ``load_1min``, ``path``, ``source: "cache"``; None when there is none or
    its file does not read back as one of ``k``."""
    path = path_of(k, directory)
    try:
        doc = json.loads(path.read_text())
        if doc["format"] != FORMAT or doc["key"] != k:
            return None
        times = doc["times"]
        floats = [times["update_s"]] + [v for d in times["domains"].values() for v in
                                        (d["vector_step_s"], d["act_s"])]
        if {d["name"] for d in k["domains"]} - set(times["domains"]) or not all(
                isinstance(v, int | float) and v >= 0 for v in floats):
            return None
        return {"times": times, "measured_at": str(doc["measured_at"]),
                "load_1min": doc["load_1min"], "budget_s": doc.get("budget_s"),
                "path": str(path), "source": "cache"}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def store(k: dict[str, Any], times: dict[str, Any], load_1min: float | None,
          budget_s: float, directory: str | Path | None = None) -> dict[str, Any]:
    """Write ``times`` measured now as the calibration of ``k`` in the cache at ``directory``
    (`cache_dir`; atomically: a temp file, renamed) and return it as `load` would, with
    ``source: "measured"``."""
    path = path_of(k, directory)
    now = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    load = None if load_1min is None else round(float(load_1min), 2)
    doc = {"format": FORMAT, "key": k, "measured_at": now, "load_1min": load,
           "budget_s": budget_s, "times": times}
    written = None
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(doc, f, indent=1, sort_keys=True)
            os.replace(tmp, path)
            written = str(path)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return {"times": times, "measured_at": now, "load_1min": load, "budget_s": budget_s,
            "path": written, "source": "measured"}
