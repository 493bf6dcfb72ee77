"""An app on a real SQLite file or PostgreSQL database (migrated by Alembic), driven
in-process by TestClient.

The server's clock is a dependency; tests replace it with :class:`Clock` to move time on
without sleeping, so deadlines are tested exactly.
"""

from __future__ import annotations

import json
import sqlite3
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from server.app import create_app
from server.db import migrate
from server.services.participants import token_hash
from server.settings import Settings
from study_protocol import SURVEY_ITEMS, load_protocol
from tests.conftest import ADMIN_TOKEN, new_person, write_protocol

SHORT = {
    "blocks": {"rounds": 4},
    "practice": {"rounds": 2},
    "timing": {"turn_seconds": 5.0, "grace_seconds": 0.3, "outcome_seconds": 1.0},
    "completion": {"code": "DONE-123"},
}
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
#: One block of one round and no practice: a participant finishes in 5 moves.
ONE_ROUND = {"blocks": {"rounds": 1, "opponents": ["non_te"]}, "practice": {"rounds": 0}}


class Clock:
    def __init__(self):
        self.now = datetime(2026, 12, 1, 12, 0, tzinfo=UTC)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture(scope="session")
def migrated_sqlite(tmp_path_factory) -> Path:
    """A SQLite file Alembic migrated once for the session (per test process)."""
    path = tmp_path_factory.mktemp("template") / "study.sqlite"
    migrate(f"sqlite:///{path}")
    return path


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """Every API test runs on a SQLite file and on a PostgreSQL database of its own: a copy of
    one migrated for the session, which the app's start brings to head again (a no-op), rather
    than a full Alembic run per test."""
    if request.param == "postgresql":
        postgres = request.getfixturevalue("postgres")
        url = postgres.new_database(migrated=True)
        yield url
        postgres.drop_database(url)  # ~280 copies of 10 MB made the session's end wait 13 s
        return
    path = tmp_path / "study.sqlite"
    source = sqlite3.connect(request.getfixturevalue("migrated_sqlite"))
    target = sqlite3.connect(path)
    try:
        source.backup(target)  # the whole database, whatever its write-ahead log still holds
    finally:
        source.close()
        target.close()
    yield f"sqlite:///{path}"


@pytest.fixture
def app(db_url, clock, request):
    """The app; a test marked ``@pytest.mark.settings(name=value, ...)`` gets those settings."""
    marker = request.node.get_closest_marker("settings")
    extra = marker.kwargs if marker else {}
    app = create_app(Settings(database_url=db_url, admin_token=ADMIN_TOKEN, **extra))
    app.state.clock = clock
    return app


@pytest.fixture
def rows(app):
    """``rows(query, **params)``: what a query (SQL text or a SQLAlchemy select) reads through
    the app's own engine, as tuples; the same on SQLite and PostgreSQL."""

    def query(statement, **params) -> list[tuple]:
        if isinstance(statement, str):
            statement = text(statement)
        with app.state.engine.connect() as connection:
            return [tuple(row) for row in connection.execute(statement, params)]

    return query


@pytest.fixture
def client(app):
    with TestClient(app) as c:
        yield c


@contextmanager
def two_workers(db_url: str, clock: Clock, **settings):
    """Two app instances on one database, as two workers of ``corridor serve --workers 2``,
    with ``settings`` (a rate limit, say) and the test's clock: ``with ... as (a, b)``."""
    both = Settings(database_url=db_url, admin_token=ADMIN_TOKEN, **settings)
    apps = [create_app(both), create_app(both)]
    for app in apps:
        app.state.clock = clock
    with TestClient(apps[0]) as a, TestClient(apps[1]) as b:
        yield a, b


def protocol_content(folder, **sections) -> dict:
    """Protocol content for the admin API: artefact paths made absolute."""
    path = write_protocol(folder, "short", **{**SHORT, **sections})
    protocol = json.loads(path.read_text())
    loaded = load_protocol(path)
    protocol["opponents"] = {
        k: {"artefacts": [str(a.path) for a in v]} for k, v in loaded.artefacts.items()
    }
    return protocol


def create_study(client, protocol: dict) -> str:
    r = client.post("/api/admin/studies", json={"protocol": protocol}, headers=ADMIN)
    assert r.status_code == 201, r.text
    return r.json()["code"]


@pytest.fixture
def study(client, tmp_path):
    """Code of a study of the short protocol (4 rounds a block, 2 practice rounds)."""
    return create_study(client, protocol_content(tmp_path / "protocol"))


class Player:
    """A participant driving the API as the browser does."""

    def __init__(self, client, code, url_params=None):
        """``url_params``: the link's; by default a recruitment and session id of their own."""
        self.client = client
        if url_params is None:
            url_params = new_person()
        self.url_params = url_params
        r = client.post(
            f"/api/studies/{code}/participants",
            json={"consent": True, "url_params": url_params},
        )
        assert r.status_code == 201, r.text
        self.token = r.json()["token"]
        self.headers = {"Authorization": f"Bearer {self.token}"}
        self.state = r.json()["state"]

    @property
    def token_sha256(self):
        return token_hash(self.token)

    def post(self, path, body=None, expect=200):
        r = self.client.post(path, json=body, headers=self.headers)
        assert r.status_code == expect, r.text
        return r.json()

    def get(self, path, expect=200):
        r = self.client.get(path, headers=self.headers)
        assert r.status_code == expect, r.text
        return r.json()

    def to_play(self):
        self.state = self.post("/api/participant/demographics", {"age": 30, "gender": "Female"})
        self.state = self.post("/api/participant/instructions")
        return self.state

    def start(self):
        self.state = self.post("/api/game/start")
        return self.state["game"]

    def move(self, action="left", expect=200, **fields):
        game = self.state["game"]
        body = {
            "block": game["block"],
            "round": game["round"]["index"],
            "turn": game["turn"],
            "action": action,
            "client_reaction_ms": 420.0,
            **fields,
        }
        result = self.post("/api/game/moves", body, expect=expect)
        if expect == 200:
            self.state = result["state"]
        return result

    def refresh(self):
        self.state = self.get("/api/participant")
        return self.state

    def play_block(self, clock, action="left", **fields):
        """Moves every turn until the block ends, waiting out each round's outcome display."""
        block = self.state["block"]
        self.start()
        while self.state["stage"] == "play" and self.state["block"] == block:
            if self.state["game"]["status"] == "outcome":
                clock.advance(self.state["game"]["opens_in"])
                self.refresh()
                continue
            self.move(action, **fields)

    def finish(self, clock):
        """From wherever the player is to the end of the study."""
        if self.state["stage"] == "demographics":
            self.to_play()
        while self.state["stage"] != "complete":
            stage = self.state["stage"]
            if stage == "play":
                self.play_block(clock)
            elif stage == "survey":
                self.survey(3)
            else:
                self.state = self.post("/api/participant/debrief")

    def survey(self, value=3):
        self.state = self.post(
            "/api/participant/survey",
            {"block": self.state["block"], "responses": dict.fromkeys(SURVEY_ITEMS, value)},
        )
        return self.state
