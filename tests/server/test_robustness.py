"""Bad input gets a clear 4xx, never a 500; the OpenAPI schema describes every route."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from server import schemas
from server.models import Study
from tests.server.conftest import ADMIN, Player

JUNK = [
    None,
    "",
    "not json",
    [],
    {},
    {"block": "x", "round": None, "turn": 99, "action": "jump"},
    {"age": -5, "gender": ""},
    {"block": 1, "responses": {"enjoyment": "a lot"}},
    {"consent": "yes", "url_params": {"a": {"b": 1}}},
    {"protocol": "x"},
    {"protocol": {"name": ""}},
    {"reason": "x" * 1000},
    {"block": 10**30, "round": -1, "turn": 1, "action": "left"},
]


def routes(app):
    schema = app.openapi()
    for path, methods in schema["paths"].items():
        for method in methods:
            yield method.upper(), path


def test_every_api_route_is_described_with_a_response(app):
    found = list(routes(app))
    assert len(found) >= 17
    for method, path in found:
        assert path.startswith("/api/")
        ok = app.openapi()["paths"][path][method.lower()]["responses"]
        assert any(code.startswith("2") for code in ok), (method, path)


def test_the_game_routes_are_documented_as_they_are_served(app, client, study):
    """The game's routes read their body themselves (server/play/routes.py): their schema
    still names the body and the token, and what they answer matches it."""
    move = app.openapi()["paths"]["/api/game/moves"]["post"]
    body = move["requestBody"]["content"]["application/json"]["schema"]
    assert body["title"] == "MoveCreate"
    assert set(body["properties"]) == set(schemas.MoveCreate.model_fields)
    assert body["properties"]["action"]["enum"] == ["left", "straight", "right"]
    assert "authorization" in [p["name"].lower() for p in move["parameters"]]
    assert "MoveResult" in move["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
    player = Player(client, study)
    player.to_play()
    r = client.post("/api/game/start", headers=player.headers)
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    game = r.json()["game"]
    assert set(r.json()) == set(
        app.openapi()["components"]["schemas"]["ParticipantState"]["properties"]
    )
    json_type = {**player.headers, "Content-Type": "application/json"}
    r = client.post("/api/game/moves", content=b"{", headers=json_type)
    assert r.status_code == 422 and r.json()["detail"].startswith("body")
    move = {"block": game["block"], "round": game["round"]["index"], "turn": 1, "action": "up"}
    r = client.post("/api/game/moves", json=move, headers=player.headers)
    assert r.status_code == 422 and "body.action" in r.json()["detail"]
    r = client.post("/api/game/moves", json={**move, "action": "left"})
    assert r.status_code == 401 and "token" in r.json()["detail"]


@pytest.mark.parametrize("as_admin", [False, True])
def test_junk_never_gets_a_500(app, client, study, clock, as_admin):
    player = Player(client, study)
    player.to_play()
    player.start()
    headers = ADMIN if as_admin else player.headers
    rng = np.random.default_rng(0)
    for method, path in routes(app):
        for body in JUNK:
            url = path.replace("{code}", study if rng.random() < 0.7 else "zz").replace(
                "{participant_id}", "pnope"
            )
            url = url.replace("{kind}", str(rng.choice(["rounds", "x", "turns"])))
            content = body if isinstance(body, str) else json.dumps(body)
            r = client.request(
                method,
                url,
                content=content,
                headers={**headers, "Content-Type": "application/json"},
            )
            assert r.status_code < 500, (method, url, body, r.text)
            if r.status_code >= 400:
                assert r.json()["detail"], (method, url)
    # ...and the participant can still play on, nothing recorded lost.
    assert player.move("left")["turn"]["index"] == 1


def test_a_missing_artefact_is_a_503_and_records_nothing(client, study, clock, rows, tmp_path):
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)
    ((artefacts,),) = rows(select(Study.artefacts))
    for entries in artefacts.values():
        for entry in entries:
            (tmp_path / "moved").mkdir(exist_ok=True)
            Path(entry["path"]).rename(tmp_path / "moved" / Path(entry["path"]).name)
    player.start()
    r = player.move("left", expect=503)
    assert "artefact file" in r["detail"]
    assert rows("select count(*) from turns where resolved_at is null") == [(1,)]
