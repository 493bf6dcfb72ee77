"""Fixtures shared by the server and browser tests: real artefacts, protocols and databases."""

from __future__ import annotations

import asyncio
import atexit
import json
import os
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from agents.qtable import layout, save_artefact
from bots.driver import consent, new_person  # noqa: F401 (the tests' people)

OPPONENTS = ("non_te", "pos_te", "neg_te")
ADMIN_TOKEN = "test-admin-token"

# The server's secret for every app and server the tests start, outside the checkout: by
# default a server on PostgreSQL keeps it in ./corridor.key (tests/server/test_keys.py tests
# the defaults themselves).
os.environ.setdefault(
    "CORRIDOR_SECRET_KEY_FILE",
    str(Path(tempfile.gettempdir()) / f"corridor-tests-{os.getpid()}.key"),
)
# Exports and reports run in child processes niced below the server (server.offload): beside
# the suite's other tests, which keep every core busy, a niced job waits for them, not for a
# participant (tests/e2e/test_admin_under_load.py runs them niced, as deployed).
os.environ.setdefault("CORRIDOR_JOB_NICENESS", "0")
# The artefacts the tests make are in temporary folders: the API may name files there
# (tests/server/test_bad_input.py checks the folder's protection with one of its own).
os.environ.setdefault("CORRIDOR_ARTEFACTS_DIR", tempfile.gettempdir())
# The deep-RL tests and the Highway benchmarks' smoke runs compile the same JAX programs, each
# in a process of its own: XLA's persistent cache (in .pytest_cache, kept between runs) lets
# all but the first read them back (bench_highway_parts' smoke run: 11.0 -> 5.8 s).
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax")
)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")


def make_artefacts(folder: Path, seeds: int = 2) -> dict[str, list[str]]:
    """Real artefacts of the shipped format (random Q-values), ``seeds`` per opponent type.

    The same files every time (seeded): written once per test process with ``save_artefact``
    and copied after that (deflating six dense random tables took ~0.6 s of CPU per test)."""
    folder.mkdir(parents=True, exist_ok=True)
    made = _made_artefacts(seeds)
    files: dict[str, list[str]] = {}
    for kind, paths in made.items():
        for path in paths:
            shutil.copyfile(path, folder / path.name)
            files.setdefault(kind, []).append(path.name)
    return files


@cache
def _made_artefacts(seeds: int) -> dict[str, list[Path]]:
    folder = Path(tempfile.mkdtemp(prefix="corridor-artefacts-"))
    atexit.register(shutil.rmtree, folder, True)
    files: dict[str, list[Path]] = {}
    for k, kind in enumerate(OPPONENTS):
        for seed in range(seeds):
            q = np.random.default_rng(10 * k + seed).normal(size=layout(5).q_size)
            meta = {
                "agent_type": kind,
                "phi": {"non_te": 0, "pos_te": 10, "neg_te": -10}[kind],
                "history": 5,
                "seed": seed,
                "episodes": 0,
                "role": "p2",
            }
            path = folder / f"{kind}-{seed}.npz"
            save_artefact(path, q, meta)
            files.setdefault(kind, []).append(path)
    return files


def write_protocol(folder: Path, name: str = "test", **sections) -> Path:
    """A protocol file beside the artefacts it names; ``sections`` override the defaults."""
    files = make_artefacts(folder)
    protocol = {
        "name": name,
        "opponents": {kind: {"artefacts": files[kind]} for kind in OPPONENTS},
        **sections,
    }
    path = folder / f"{name}.json"
    path.write_text(json.dumps(protocol, indent=2))
    return path


@pytest.fixture(scope="session")
def artefact_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("artefacts")
    make_artefacts(folder)
    return folder


def run_on_own_loop(coroutine):
    """``asyncio.run`` in a thread of its own: Playwright's sync API (a browser test earlier in
    the same process) leaves an event loop running in the main thread for the session."""
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, coroutine).result()


def pytest_collection_modifyitems(config, items):
    """The files holding a slow test first, the rest in collection order.

    ``make test`` hands whole files to its processes in this order (``--dist loadfile
    --no-loadscope-reorder``), two ahead per process. By default xdist hands out the files with
    the most tests first, so the single long fuzz tests came last, both to one process, and the
    other one idled some 80 s at the end.
    """
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)  # a stable sort: the order within stays


def pytest_addoption(parser):
    parser.addoption(
        "--screenshots",
        default=None,
        help="folder to which the browser test also writes its screenshots (e.g. docs/screenshots)",
    )


@pytest.fixture(scope="session")
def postgres():
    """A PostgreSQL server for the session (see tests/postgres.py)."""
    from tests.postgres import PostgresCluster, binaries

    bin_dir = binaries()
    if bin_dir is None:
        pytest.skip("PostgreSQL is not installed (`make test` installs Debian's postgresql)")
    cluster = PostgresCluster(bin_dir).start()
    yield cluster
    cluster.stop()
