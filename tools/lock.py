"""Write requirements.lock: the exact versions, in this interpreter's environment, of everything
``corridor[test,drl]`` needs (its dependencies' closure, markers evaluated here).

``make install`` and ``make drl`` install with ``-c requirements.lock``, so a fresh clone gets the
versions the suite passed with. To upgrade (docs/deployment.md, "Installed versions and
upgrading the dependencies"):
``.venv/bin/pip install --upgrade -e '.[test,drl]'``, ``make test``, then ``make lock``.

    python tools/lock.py [--out requirements.lock] [--check]
"""

from __future__ import annotations

import argparse
import platform
import sys
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
PROJECT = "corridor"
EXTRAS = ("test", "drl", "robot")  # what `make test` installs; the other extras stay unlocked


def closure(project: str = PROJECT, extras: tuple[str, ...] = EXTRAS) -> dict[str, str]:
    """{distribution name as published: installed version} of the project's dependency closure."""
    wanted: dict[str, set[str]] = {}
    found: dict[str, str] = {}
    todo = [(project, set(extras))]
    while todo:
        name, asked = todo.pop()
        key = canonicalize_name(name)
        if key in wanted and asked <= wanted[key]:
            continue
        wanted.setdefault(key, set()).update(asked)
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            sys.exit(f"lock: {name} is required but not installed in {sys.prefix}")
        if key != canonicalize_name(project):
            found[dist.metadata["Name"]] = dist.version
        for line in dist.requires or []:
            req = Requirement(line)
            if req.marker is None or any(
                req.marker.evaluate({"extra": extra}) for extra in ("", *wanted[key])
            ):
                todo.append((req.name, set(req.extras)))
    return found


def render(pins: dict[str, str]) -> str:
    header = (
        "# The versions the test suite passed with (tools/lock.py, from the closure of\n"
        f"# corridor[{','.join(EXTRAS)}] on Python {platform.python_version()}, "
        f"{platform.system()} {platform.machine()}).\n"
        "# A pip constraints file: `pip install -c requirements.lock -e '.[test]'` (Makefile).\n"
        "# Upgrading: docs/deployment.md, 'Installed versions and upgrading the dependencies'.\n"
    )
    lines = [f"{name}=={pins[name]}" for name in sorted(pins, key=canonicalize_name)]
    return header + "\n".join(lines) + "\n"


def read(path: Path = LOCK) -> dict[str, str]:
    """{canonical name: version} of a lock file."""
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = version
    return pins


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=LOCK)
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if --out differs from this environment"
    )
    args = parser.parse_args(argv)
    pins = closure()
    if args.check:
        locked = read(args.out)
        here = {canonicalize_name(k): v for k, v in pins.items()}
        diff = sorted(
            f"{name}: locked {locked.get(name, '-')}, installed {here.get(name, '-')}"
            for name in set(locked) | set(here)
            if locked.get(name) != here.get(name)
        )
        print("\n".join(diff) or f"{args.out.name} matches {sys.prefix}")
        return 1 if diff else 0
    args.out.write_text(render(pins))
    print(f"wrote {args.out} ({len(pins)} packages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
