"""An app on a real SQLite file (migrated by Alembic), driven in-process by TestClient."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from study_protocol import load_protocol
from tests.conftest import ADMIN_TOKEN, write_protocol

SHORT = {
    "blocks": {"rounds": 4},
    "practice": {"rounds": 2},
    "timing": {"turn_seconds": 5.0, "grace_seconds": 0.3, "outcome_seconds": 1.0},
    "completion": {"code": "DONE-123"},
}


@pytest.fixture
def protocol_file(tmp_path):
    return write_protocol(tmp_path / "protocol", "short", **SHORT)


@pytest.fixture
def db_url(tmp_path):
    return f"sqlite:///{tmp_path / 'study.sqlite'}"


@pytest.fixture
def app(db_url):
    return create_app(Settings(database_url=db_url, admin_token=ADMIN_TOKEN))


@pytest.fixture
def client(app):
    with TestClient(app) as c:
        yield c


@pytest.fixture
def admin(client):
    client.headers["Authorization"] = f"Bearer {ADMIN_TOKEN}"
    return client


@pytest.fixture
def study(app, client, protocol_file):
    """A study made through the admin API from the short protocol; returns its code."""
    protocol = json.loads(protocol_file.read_text())
    # The API takes protocol content; artefact paths must then be absolute.
    loaded = load_protocol(protocol_file)
    protocol["opponents"] = {
        k: {"artefacts": [str(a.path) for a in v]} for k, v in loaded.artefacts.items()
    }
    r = client.post(
        "/api/admin/studies",
        json={"protocol": protocol},
        headers={"Authorization": f"Bearer {ADMIN_TOKEN}"},
    )
    assert r.status_code == 201, r.text
    return r.json()["code"]
