"""The Makefile's everyday targets, read with ``make -n`` (what they would run)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def planned(*args: str) -> str:
    if shutil.which("make") is None:
        pytest.fail("make is not installed: the set-up commands need it")
    done = subprocess.run(
        ["make", "-n", "-W", "pyproject.toml", *args],
        cwd=ROOT, capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    return done.stdout


def test_make_serve_listens_where_it_is_told():
    assert ".venv/bin/corridor serve --host 127.0.0.1 --port 8000" in planned("serve")
    told = planned("serve", "HOST=0.0.0.0", "PORT=8080")
    assert ".venv/bin/corridor serve --host 0.0.0.0 --port 8080" in told
