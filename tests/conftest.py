"""Shared fixtures: a CLI runner that goes through `salctl.cli.main` (its error handling too)."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import pytest


@dataclass
class CliResult:
    code: int
    out: str
    err: str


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
