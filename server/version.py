"""Which Corridor made a file: the package's version and the source commit it ran from."""

from __future__ import annotations

import os
import subprocess
from functools import cache
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def package_version() -> str:
    try:
        return metadata.version("corridor")
    except metadata.PackageNotFoundError:  # a bare checkout, never installed
        return "unknown"


@cache
def source_commit() -> str | None:
    """The commit of the checkout the server runs from, ``+dirty`` with uncommitted changes
    (``CORRIDOR_COMMIT`` overrides it, for an installation without its git folder); None
    when neither tells."""
    if os.environ.get("CORRIDOR_COMMIT"):
        return os.environ["CORRIDOR_COMMIT"]

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def install_lines() -> str:
    """How to install the Corridor that is running, as Markdown lines."""
    commit = source_commit()
    if commit is None:
        return (
            f"Made by Corridor {package_version()} (its commit is unknown: set CORRIDOR_COMMIT "
            "where the server runs without its git folder)."
        )
    exact = commit.removesuffix("+dirty")
    dirty = (
        " It ran with uncommitted changes on top of that commit: the numbers may differ."
        if commit.endswith("+dirty")
        else ""
    )
    return (
        f"Made by Corridor {package_version()}, commit `{exact}`.{dirty} To install that "
        "version:\n\n"
        f'    pip install "corridor @ git+<the Corridor repository\'s URL>@{exact}"\n\n'
        f"or, in a clone of the repository, `git checkout {exact} && pip install .`"
    )
