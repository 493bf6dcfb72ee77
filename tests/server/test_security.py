"""Security points of the issue, one test (or more) each; each fails if its protection goes.

Tokens unguessable; one participant cannot read or act for another; the admin area needs the
admin token, compared in constant time; the opponent's objective and action probabilities never
reach the browser before the round is over; CSV exports neutralise formulas; security headers
and closed CORS; a rate limit on moves that holds across app instances.
"""

from __future__ import annotations

import base64
import csv
import io
import json
import re

import pytest
from fastapi.testclient import TestClient

import server.security
from server.app import create_app
from server.db import make_engine
from server.models import Base
from server.settings import Settings
from tests.conftest import ADMIN_TOKEN
from tests.server.conftest import ADMIN, Player, two_workers


def test_participant_tokens_carry_at_least_128_random_bits(client, study, db_url):
    tokens = [Player(client, study).token for _ in range(20)]
    assert len(set(tokens)) == len(tokens)
    for token in tokens:
        raw = base64.urlsafe_b64decode(token + "=" * (-len(token) % 4))
        assert len(raw) * 8 >= 128
    # Only a hash is stored: a copy of the database does not hand out sessions.
    engine = make_engine(db_url)
    with engine.connect() as db:
        dump = "\n".join(
            str(row) for table in Base.metadata.sorted_tables for row in db.execute(table.select())
        )
    engine.dispose()
    assert len(dump) > 1000
    assert not any(token in dump for token in tokens)


def test_a_participant_acts_and_reads_only_as_themself(client, study, rows):
    """Both in the same open turn: each token moves its own participant, and only them."""
    alice, bob = Player(client, study), Player(client, study)
    for player in (alice, bob):
        player.to_play()
        player.start()
    before = alice.refresh()
    assert before["game"]["turn"] == bob.state["game"]["turn"] == 1
    # Bob's move names the turn both have open: it can only ever touch Bob's own game.
    assert bob.move("right")["turn"]["participant_action"] == "right"
    assert alice.refresh() == before
    assert alice.move("left")["turn"]["participant_action"] == "left"
    assert bob.refresh()["game"]["last_turn"]["participant_action"] == "right"
    played = rows(
        "select p.public_id, t.participant_action from turns t join rounds r on r.id = t.round_id"
        " join blocks b on b.id = r.block_id join participants p on p.id = b.participant_id"
        " where t.resolved_at is not null order by p.public_id"
    )
    assert played == sorted([(alice.state["participant_id"], "left"),
                             (bob.state["participant_id"], "right")])  # fmt: skip
    # There is no route that takes a participant id: the token alone says who one is.
    paths = client.get("/openapi.json").json()["paths"]
    assert not [p for p in paths if not p.startswith("/api/admin") and "participant_id" in p]
    wrong = alice.token[:-1] + ("y" if alice.token.endswith("x") else "x")  # one letter off
    for headers in ({}, {"Authorization": "Bearer " + wrong}):
        r = client.get("/api/participant", headers=headers)
        assert r.status_code == 401 and "token" in r.json()["detail"]


def _admin_routes(client):
    paths = client.get("/openapi.json").json()["paths"]
    for path, methods in paths.items():
        if path.startswith("/api/admin"):
            for method in methods:
                yield method.upper(), path.replace("{code}", "x").replace("{kind}", "rounds")


@pytest.mark.settings(admin_token_failures=10_000)  # the many wrong tokens are not throttled
def test_every_admin_route_refuses_without_the_admin_token(client, study):
    participant = Player(client, study)
    routes = list(_admin_routes(client))
    assert len(routes) >= 6
    for method, path in routes:
        path = path.replace("{participant_id}", participant.state["participant_id"])
        for headers in (
            {},
            {"Authorization": "Bearer wrong"},
            {"Authorization": ADMIN_TOKEN},  # not a bearer token
            participant.headers,
        ):
            r = client.request(method, path, headers=headers)
            assert r.status_code == 401, (method, path, headers, r.text)
    assert client.get("/api/admin/studies", headers=ADMIN).status_code == 200


def test_the_admin_token_is_compared_in_constant_time(client, monkeypatch):
    calls = []
    real = server.security.hmac.compare_digest

    def spy(a, b):
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(server.security.hmac, "compare_digest", spy)
    assert client.get("/api/admin/studies", headers=ADMIN).status_code == 200
    assert client.get("/api/admin/studies", headers={"Authorization": "Bearer no"}).status_code
    assert [a for a, _ in calls] == [ADMIN_TOKEN.encode(), b"no"]


def test_a_non_ascii_admin_token_is_refused_or_accepted_never_a_500(db_url):
    """compare_digest raises on str with non-ASCII characters; header bytes are compared."""
    token = "tökén-ß-🔑-a-long-enough-one"
    app = create_app(Settings(database_url=db_url, admin_token=token))
    with TestClient(app) as client:
        for sent in ("Bearer é".encode(), "Bearer é".encode("latin-1"), b"Bearer \xff\xfe"):
            r = client.get("/api/admin/studies", headers={"Authorization": sent})
            assert r.status_code == 401, r.text
        r = client.get("/api/admin/studies", headers={"Authorization": f"Bearer {token}".encode()})
        assert r.status_code == 200, r.text
    app.state.engine.dispose()


def _keys(value):
    if isinstance(value, dict):
        for k, v in value.items():
            yield k, v, value
            yield from _keys(v)
    elif isinstance(value, list):
        for v in value:
            yield from _keys(v)


SECRET_KEYS = ("opponent_p_left", "opponent_p_straight", "opponent_p_right", "opponent_te")


def test_the_opponents_objective_and_probabilities_stay_hidden_until_the_round_ends(
    client, study, clock
):
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)  # practice, against the random opponent
    player.start()  # block 1: a trained opponent
    seen = []  # (round being played, response body) for everything the browser received
    rounds_checked = 0
    while player.state["stage"] == "play" and rounds_checked < 2:
        game = player.state["game"]
        if game["status"] == "outcome":
            clock.advance(game["opens_in"])
            player.refresh()
            continue
        current = game["round"]["index"]
        seen.append((current, player.get("/api/participant")))
        seen.append((current, player.get("/api/game")))
        result = player.move("left")
        if result["round_result"] is None:
            seen.append((current, result))
        else:
            rounds_checked += 1
            assert result["round_result"]["opponent_objective"] in ("pass", "meet")
    assert rounds_checked == 2
    for current, body in seen:
        for key, _value, holder in _keys(body):
            assert key not in SECRET_KEYS and "q_value" not in key and "probab" not in key
            if key == "opponent_objective":  # only that of a round that is over
                assert holder["index"] != current, body
    # The opponent's action probabilities are logged, and none of them was ever sent.
    export = client.get(f"/api/admin/studies/{study}/export/turns.csv", headers=ADMIN).text
    probabilities = {r["opponent_p_left"] for r in csv.DictReader(io.StringIO(export))}
    assert len(probabilities) > 1
    sent = "".join(json.dumps(body) for _, body in seen)
    assert not [p for p in probabilities if p and p in sent]


def test_artefacts_and_server_files_are_not_served(client):
    for path in ("/agents/pretrained/manifest.json", "/../server/settings.py", "/corridor.py"):
        assert client.get(path).status_code == 404


FORMULAS = ('=HYPERLINK("http://x")', "+1+1", "-2+3", "@SUM(A1)", "\t=1", "|calc")


def test_csv_exports_neutralise_formulas(client, study):
    Player(
        client,
        study,
        url_params={"PROLIFIC_PID": "f-1", **{f"P{i}": f for i, f in enumerate(FORMULAS)}},
    )
    Player(client, study, url_params={"PROLIFIC_PID": FORMULAS[0]})
    text = client.get(f"/api/admin/studies/{study}/export/participants.csv", headers=ADMIN).text
    rows = list(csv.DictReader(io.StringIO(text)))
    cells = [v for row in rows for v in row.values()]
    assert not [c for c in cells if c[:1] in ("=", "+", "-", "@", "\t", "|")]
    assert rows[1]["prolific_pid"] == "'" + FORMULAS[0]


def test_security_headers_on_pages_and_api(client, study):
    for path in ("/", "/admin.html", f"/api/studies/{study}", "/api/participant"):
        headers = client.get(path).headers
        csp = headers["content-security-policy"]
        assert "script-src 'self'" in csp and "unsafe-inline" not in csp
        assert "frame-ancestors 'none'" in csp
        assert headers["x-content-type-options"] == "nosniff"
        assert headers["x-frame-options"] == "DENY"
        assert headers["referrer-policy"] == "no-referrer"
        if path.startswith("/api"):
            assert headers["cache-control"] == "no-store"
            assert re.fullmatch(r"app;dur=\d+\.\d\d", headers["server-timing"])


def test_cors_is_closed(client, study):
    evil = {"Origin": "https://evil.example"}
    r = client.get(f"/api/studies/{study}", headers=evil)
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    preflight = {
        **evil,
        "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "authorization",
    }
    r = client.options("/api/game/moves", headers=preflight)
    assert r.status_code == 403
    assert not [h for h in r.headers if h.startswith("access-control-")]


@pytest.fixture
def limited(db_url, clock):
    """Two workers on one database, 3 moves a minute allowed."""
    with two_workers(db_url, clock, move_rate_limit=3, move_rate_window_seconds=60) as both:
        yield both


def test_the_move_endpoint_is_rate_limited_across_workers(limited, study, clock, tmp_path):
    first, second = limited
    player = Player(first, study)
    player.to_play()
    player.start()
    body = {"block": 0, "round": 1, "turn": 1, "action": "left"}
    for client in (first, second, first):  # the same move again is accepted (idempotent)
        assert client.post("/api/game/moves", json=body, headers=player.headers).status_code == 200
    clock.advance(15)
    r = second.post("/api/game/moves", json=body, headers=player.headers)
    assert r.status_code == 429 and "too many moves" in r.json()["detail"]
    assert r.headers["retry-after"] == "45"  # the window opened 15 s ago
    clock.advance(46)
    r = first.post("/api/game/moves", json=body, headers=player.headers)
    assert r.status_code in (200, 409)  # the window moved on: no longer refused
