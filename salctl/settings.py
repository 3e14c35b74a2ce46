"""The settings salctl takes from the environment, read once, at the command line.

Every ``SALCTL_*`` variable, and ``MUJOCO_GL``, is one field of `Settings`. The command line
reads them once, in its entry (`salctl.cli`), with `Settings.from_env`, which refuses a bad
value in one line naming the variable and what it takes; the command then hands the object
(or the one value a piece needs) down explicitly: to `salctl.launch` (the run's creation and
execution), the trainer (`salctl.training.Trainer`), the database (its busy timeout), the
renderer (the OpenGL backend), the dry run's estimate (its calibration cache's directory,
`salctl.estimate`), and the worker processes a sweep starts, which receive it on
their command line (``salctl worker --settings JSON``), not from their own environment.
Nothing below the command line reads these variables.

A library caller that passes no settings gets `Settings()`, the defaults, whatever the
environment says: its environment is not read behind its back. One that wants the
environment's calls ``Settings.from_env()`` at its own entry point and passes the result.

Records. `replay_copies` changes what a run writes to its directory, so it is stored with the
run when the run is created (`recorded`: in the run's recorded versions, ``versions_json``, a
JSON field outside the run's configuration and its hash, so a run's hash, and every stored
study's match with its runs, is the same with any settings) and every later execution of the
run, a resume or a sweep's worker on another machine, writes as recorded
(`recorded_replay_copies`). The other settings change how long salctl waits and how it renders,
never a record.

Only the standard library is imported here: the command line reads the settings before
``--help`` could be slowed by anything heavy.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from salctl.errors import SalctlError

__all__ = ["MUJOCO_GL_VALUES", "VARIABLES", "Settings", "recorded_replay_copies"]

MUJOCO_GL_VALUES = ("egl", "osmesa", "glfw", "glx", "wgl", "cgl",
                    "enable", "enabled", "on", "true", "1", "disable", "disabled", "off", "false", "0")
"""What MuJoCo 3.3 takes in ``$MUJOCO_GL`` (``mujoco/gl_context.py``): a backend (those it has
on this platform), or a word for its default (GLFW) or for none."""

BUSY_TIMEOUT_MAX_S = 2_147_483.0
"""The longest busy timeout SQLite can be given (``PRAGMA busy_timeout`` takes milliseconds in
a C int)."""


def _seconds(minimum: float, strict: bool, maximum: float = math.inf) -> Callable[[str], float]:
    def parse(text: str) -> float:
        value = float(text)  # ValueError: refused by `_parse`
        if not math.isfinite(value) or value < minimum or (strict and value == minimum) \
                or value > maximum:
            raise ValueError(text)
        return value

    return parse


def _copies(text: str) -> int:
    if text not in ("1", "2"):
        raise ValueError(text)
    return int(text)


def _gl(text: str) -> str:
    value = text.lower()
    if value not in MUJOCO_GL_VALUES:
        raise ValueError(text)
    return value


def _setting(env: str, parse: Callable[[str], Any], takes: str, default: Any) -> Any:
    return field(default=default, metadata={"env": env, "parse": parse, "takes": takes})


@dataclass(frozen=True, kw_only=True)
class Settings:
    """One value per environment variable salctl reads (the field's ``env``), each with its
    default and the values it takes (``takes``); `from_env` reads and checks them all."""

    db: str = _setting("SALCTL_DB", str, "a SQLite path or an SQLAlchemy URL", "results.db")
    """The results database of every command whose ``--db`` is not given."""
    stall_s: float = _setting("SALCTL_STALL_S", _seconds(0.0, strict=True),
                              "a number of seconds above 0", 600.0)
    """Seconds a living ``decoupled`` collector worker may hand in no step before the run
    fails naming it, resumable (`salctl.decoupled.DecoupledCollector`)."""
    replay_copies: int = _setting("SALCTL_REPLAY_COPIES", _copies, "1 or 2", 1)
    """Copies of each replay chunk a new run writes (2: also under ``replay-copy/``, twice the
    replay's disk, so a damaged shared chunk is read from its copy; `salctl.checkpoints`).
    Recorded with the run at its creation and kept by every later execution (module
    docstring)."""
    db_patience_s: float = _setting("SALCTL_DB_PATIENCE_S", _seconds(0.0, strict=False),
                                    "a number of seconds, 0 or more", 600.0)
    """Seconds a run goes on retrying a write the database refused as locked by another writer
    before it fails (`salctl.launch.patiently`)."""
    busy_timeout_s: float = _setting(
        "SALCTL_BUSY_TIMEOUT_S", _seconds(0.0, strict=False, maximum=BUSY_TIMEOUT_MAX_S),
        f"a number of seconds from 0 to {BUSY_TIMEOUT_MAX_S:.0f}", 30.0)
    """Seconds an SQLite connection waits for another writer's lock before the write is
    refused as busy (`salctl.db.connection`)."""
    mujoco_gl: str | None = _setting(
        "MUJOCO_GL", _gl, "one of MuJoCo's backends egl, osmesa, glfw, glx, wgl, cgl, or disable",
        None)
    """MuJoCo's OpenGL backend; None: salctl picks a headless one that works (EGL, else
    OSMesa) before MuJoCo is imported, when it renders (`salctl.render.headless_gl`). MuJoCo
    reads ``$MUJOCO_GL`` itself when it is imported, so the renderer writes the value chosen
    back to this process's environment, where MuJoCo and the worker processes find it."""
    cache_dir: str | None = _setting("SALCTL_CACHE_DIR", str, "a directory", None)
    """The dry run's calibration cache (`salctl.calibration`: ``train --dry-run``, ``study
    plan``); None: ``~/.cache/salctl``."""

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> Settings:
        """The settings ``environ`` (default `os.environ`) gives, each variable checked: a bad
        value is one `SalctlError` line naming the variable and what it takes. A variable unset
        or empty (spaces only) takes its default."""
        environ = os.environ if environ is None else environ
        values = {}
        for f in dataclasses.fields(cls):
            text = environ.get(f.metadata["env"])
            if text is not None and text.strip():
                values[f.name] = _parse(f, text.strip(), f.metadata["env"])
        return cls(**values)

    def __post_init__(self) -> None:
        # Built directly (a library caller's Settings(stall_s=...)): checked as from_env checks.
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is not None and value != f.default:
                text = repr(value) if isinstance(value, float) else str(value)
                if _parse(f, text, f"Settings.{f.name}") != value:
                    raise SalctlError(f"Settings.{f.name} is {value!r}; it takes {f.metadata['takes']}")

    def to_env(self) -> dict[str, str]:
        """The variables whose value differs from the default, as `from_env` reads them back:
        ``Settings.from_env(s.to_env()) == s``."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value != f.default:
                out[f.metadata["env"]] = repr(value) if isinstance(value, float) else str(value)
        return out

    def to_json(self) -> str:
        """`to_env` as one JSON object: how a sweep hands its settings to its workers
        (``salctl worker --settings``)."""
        return json.dumps(self.to_env(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Settings:
        """The settings of `to_json`'s text, each value checked as `from_env` checks it; the
        environment is not read."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise SalctlError(f"--settings is not JSON ({e.msg}): {text!r}") from None
        if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
            raise SalctlError("--settings takes a JSON object of variable names to strings")
        unknown = sorted(set(data) - set(VARIABLES))
        if unknown:
            raise SalctlError(f"--settings: unknown variable {unknown[0]}; "
                              f"known: {', '.join(VARIABLES)}")
        return cls.from_env(data)

    def recorded(self) -> dict[str, str]:
        """What a new run records of these settings (module docstring), as entries of its
        recorded versions: ``{"replay_copies": "1"}``."""
        return {"replay_copies": str(self.replay_copies)}

    def for_run(self, versions: Mapping[str, Any]) -> Settings:
        """These settings with what the run of recorded ``versions`` (`ResultsDB.get_run`'s
        ``versions``) recorded at its creation put back in place of this process's: the run
        writes as it always has. A run recorded before runs recorded settings takes these."""
        copies = recorded_replay_copies(versions)
        return self if copies is None else dataclasses.replace(self, replay_copies=copies)


def recorded_replay_copies(versions: Mapping[str, Any] | None) -> int | None:
    """The replay copies a run recorded at its creation (`Settings.recorded`); None for a run
    stored before runs recorded them."""
    value = (versions or {}).get("replay_copies")
    return None if value is None else int(value)


def _parse(f: dataclasses.Field, text: str, name: str) -> Any:
    """``text`` as field ``f``'s value; a bad one is a `SalctlError` line naming ``name``."""
    try:
        return f.metadata["parse"](text)
    except ValueError:
        default = ("unset by default" if f.default is None else f"default {f.default!r}"
                   if isinstance(f.default, str) else f"default {f.default:g}")
        raise SalctlError(f"{name} is {text!r}; it takes {f.metadata['takes']} "
                          f"({default})") from None


VARIABLES: tuple[str, ...] = tuple(f.metadata["env"] for f in dataclasses.fields(Settings))
"""Every environment variable salctl reads, in `Settings` order."""
