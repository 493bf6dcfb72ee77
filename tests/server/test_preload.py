"""A served app loads its studies' opponents in the background, before their first moves: at
start the studies in use, and each study the experimenter creates."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient

from agents.qtable import sha256_of
from server.app import create_app
from server.opponents import OpponentPool
from server.settings import Settings
from tests.conftest import ADMIN_TOKEN
from tests.server.conftest import ADMIN, create_study, protocol_content


def served_app(url: str, start_id: str | None = "start-1"):
    """An app as ``corridor serve`` makes it (a start id); ``None``: as the tests make it."""
    return create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN, start_id=start_id))


def artefacts(client, code: str) -> set[str]:
    study = client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()
    return {entry["sha256"] for entries in study["artefacts"].values() for entry in entries}


def loaded_soon(pool, hashes: set[str], seconds: float = 20.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if all(h in pool for h in hashes):
            return True
        time.sleep(0.02)
    return False


def one_seed(protocol: dict, seed: int) -> dict:
    """The protocol with one artefact per opponent: the ``seed``-th."""
    opponents = {k: {"artefacts": v["artefacts"][seed : seed + 1]} for k, v in
                 protocol["opponents"].items()}  # fmt: skip
    return {**protocol, "opponents": opponents}


def test_a_new_studys_opponents_are_loaded_before_anyone_moves(tmp_path):
    app = served_app(f"sqlite:///{tmp_path / 'study.sqlite'}")
    with TestClient(app) as client:
        code = create_study(client, protocol_content(tmp_path / "protocol"))
        hashes = artefacts(client, code)
        assert len(hashes) == 6
        assert loaded_soon(app.state.pool, hashes)


def test_an_app_in_a_test_leaves_each_opponent_to_its_first_use(tmp_path):
    app = served_app(f"sqlite:///{tmp_path / 'study.sqlite'}", start_id=None)
    with TestClient(app) as client:
        code = create_study(client, protocol_content(tmp_path / "protocol"))
        hashes = artefacts(client, code)
        time.sleep(0.5)
        assert not any(h in app.state.pool for h in hashes)


def test_a_start_loads_the_opponents_of_the_studies_not_closed(tmp_path):
    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    protocol = protocol_content(tmp_path / "protocol")
    with TestClient(served_app(url, start_id=None)) as client:
        in_use = create_study(client, one_seed(protocol, 0))
        closed = create_study(client, one_seed(protocol, 1))
        r = client.patch(f"/api/admin/studies/{closed}", json={"status": "closed"}, headers=ADMIN)
        assert r.status_code == 200, r.text
        wanted, not_wanted = artefacts(client, in_use), artefacts(client, closed)
    assert len(wanted) == len(not_wanted) == 3 and not wanted & not_wanted

    app = served_app(url)
    with TestClient(app):
        assert loaded_soon(app.state.pool, wanted)
        time.sleep(0.2)  # the thread had nothing else to load
        assert not any(h in app.state.pool for h in not_wanted)


def test_an_artefact_that_cannot_be_loaded_leaves_the_others_to_load(artefact_dir):
    pool = OpponentPool()
    good = artefact_dir / "non_te-0.npz"
    pool.preload([("0" * 64, str(artefact_dir / "gone.npz")), (sha256_of(good), str(good))])
    assert loaded_soon(pool, {sha256_of(good)})
    assert "0" * 64 not in pool
