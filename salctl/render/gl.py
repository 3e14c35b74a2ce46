"""Headless OpenGL for MuJoCo's renderer: `headless_gl` picks the backend before MuJoCo is
imported (the package docstring says how)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable

from salctl.errors import SalctlError

GL_BACKENDS = ("egl", "osmesa")
"""Headless OpenGL backends of MuJoCo, in the order `headless_gl` tries them."""

_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"


def _probe(backend: str) -> str | None:
    """Why MuJoCo cannot make an OpenGL context with ``backend`` (None: it can), tried in a
    child process: MuJoCo fixes its backend when it is imported."""
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                              text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"{type(e).__name__}: {e}"
    if done.returncode == 0:
        return None
    lines = [ln for ln in done.stderr.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit status {done.returncode}"


def headless_gl(probe: Callable[[str], str | None] = _probe, backend: str | None = None) -> str:
    """The OpenGL backend MuJoCo renders with in this process.

    ``backend`` when given (the command line's `salctl.settings.Settings.mujoco_gl`), written
    to ``$MUJOCO_GL`` for MuJoCo, imported later, and the worker processes; else ``$MUJOCO_GL``
    when set (MuJoCo's own variable, which it reads whatever salctl does). Otherwise, when
    MuJoCo is not imported yet, the first backend of `GL_BACKENDS` that ``probe`` finds working
    is written to ``$MUJOCO_GL`` (so MuJoCo, imported later, uses it); none working is one
    `SalctlError` line. When MuJoCo was imported with ``$MUJOCO_GL`` unset, its backend is
    already fixed (GLFW, which needs a display): that is returned, and a renderer that fails
    says how to choose another.
    """
    given = (backend or os.environ.get("MUJOCO_GL", "")).strip().lower()
    if given:
        if backend and "mujoco" not in sys.modules:
            os.environ["MUJOCO_GL"] = given
        return given
    if "mujoco" in sys.modules:
        return "glfw"
    why = {}
    for backend in GL_BACKENDS:
        why[backend] = probe(backend)
        if why[backend] is None:
            os.environ["MUJOCO_GL"] = backend
            return backend
    tried = "; ".join(f"{b}: {w}" for b, w in why.items())
    raise SalctlError(
        f"no way to render headless ({tried}); install EGL (libegl1) or OSMesa (libosmesa6), "
        "or set MUJOCO_GL to a backend that works here"
    )


def renderer_error(e: Exception) -> SalctlError:
    backend = os.environ.get("MUJOCO_GL") or "glfw (MuJoCo's default)"
    text = str(e).strip().splitlines()
    return SalctlError(
        f"MuJoCo cannot render with MUJOCO_GL={backend} ({type(e).__name__}"
        f"{': ' + text[0] if text else ''}); set MUJOCO_GL=egl or MUJOCO_GL=osmesa before "
        "salctl starts, with EGL (libegl1) or OSMesa (libosmesa6) installed"
    )
