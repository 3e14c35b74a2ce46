"""Shared fixtures: a CLI runner that goes through `salctl.cli.main` (its error handling too),
a calibration cache of each test's own."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import pytest


@dataclass
class CliResult:
    code: int
    out: str
    err: str


@pytest.fixture(autouse=True)
def _own_cache_dir(tmp_path_factory, monkeypatch):
    """Every test has a calibration cache of its own (`salctl.calibration`): none reads or
    fills the user's ``~/.cache/salctl``, and none reuses another test's times. The command
    line finds it in ``$SALCTL_CACHE_DIR``; a library call given no directory, as its default."""
    from salctl import calibration

    own = tmp_path_factory.mktemp("salctl-cache")
    monkeypatch.setenv("SALCTL_CACHE_DIR", str(own))
    monkeypatch.setattr(calibration, "default_cache_dir", lambda: own)


@pytest.fixture
def cli(capsys, monkeypatch):
    """``cli("train", "--config", "mini")`` runs salctl in-process and returns code/out/err."""
    from salctl.cli import main

    def run(*args: str) -> CliResult:
        monkeypatch.setattr(sys, "argv", ["salctl", *args])
        code = 0
        try:
            main()
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


def _pg_bin(name: str) -> str | None:
    import glob
    import shutil

    found = shutil.which(name)
    if found:
        return found
    hits = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return hits[-1] if hits else None


@pytest.fixture(scope="session")
def postgres_url():
    """A real PostgreSQL server started for the test session, on a free loopback port.

    Uses Debian's ``postgresql`` binaries (`.ci/run` installs them). As root, the server runs as
    the ``postgres`` user, which PostgreSQL requires. Skips where no server binaries exist.
    """
    import os
    import shutil
    import socket
    import subprocess
    import tempfile
    from pathlib import Path

    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    if not initdb or not pg_ctl:
        pytest.skip("PostgreSQL server binaries not installed (apt-get install postgresql)")
    pytest.importorskip("psycopg")
    # Not under pytest's tmp dir: that is private to root, and the server runs as postgres.
    root = Path(tempfile.mkdtemp(prefix="salctl-pg-"))
    data, sock = root / "data", root / "sock"
    sock.mkdir()
    prefix: list[str] = []
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
        shutil.chown(sock, "postgres")
        prefix = ["runuser", "-u", "postgres", "--"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    run = lambda *cmd: subprocess.run([*prefix, *cmd], check=True, capture_output=True, text=True)  # noqa: E731
    run(initdb, "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8")
    run(pg_ctl, "-D", str(data), "-l", str(root / "log"), "-w", "-o",
        f"-p {port} -k {sock} -c listen_addresses=127.0.0.1 -c fsync=off", "start")
    try:
        import psycopg

        with psycopg.connect(f"host=127.0.0.1 port={port} user=postgres dbname=postgres", autocommit=True) as c:
            c.execute("CREATE DATABASE salctl_test")
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/salctl_test"
    finally:
        run(pg_ctl, "-D", str(data), "-m", "immediate", "stop")
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def fresh_postgres(postgres_url):
    """``postgres_url`` with every salctl table dropped first, so each test starts empty."""
    import sqlalchemy as sa

    engine = sa.create_engine(postgres_url)
    with engine.begin() as conn:
        conn.execute(sa.text("DROP SCHEMA public CASCADE; CREATE SCHEMA public"))
    engine.dispose()
    return postgres_url
