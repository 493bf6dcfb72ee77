"""Fixtures shared by the server and browser tests: real artefacts, protocols and databases."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.qtable import layout, save_artefact

OPPONENTS = ("non_te", "pos_te", "neg_te")
ADMIN_TOKEN = "test-admin-token"


def make_artefacts(folder: Path, seeds: int = 2) -> dict[str, list[str]]:
    """Real artefacts of the shipped format (random Q-values), ``seeds`` per opponent type."""
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, list[str]] = {}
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
            files.setdefault(kind, []).append(path.name)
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
