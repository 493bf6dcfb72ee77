"""Bad input gets a clear 4xx with a message naming the problem, never a 500, and loses nothing:
malformed protocols, exports of an empty study, unknown links and tokens, oversized bodies,
wrong content types, malformed JSON."""

from __future__ import annotations

import pytest

import corridor
from server.services.export import EXPORTS
from study_protocol import OPPONENT_TYPES
from study_protocol.schema import MAX_ROUNDS
from tests.server.conftest import ADMIN, Player, protocol_content


def _detail(r, status):
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/json"
    detail = r.json()["detail"]
    assert isinstance(detail, str) and detail and "Traceback" not in detail
    return detail


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"blocks": {"rounds": 0}}, "blocks.rounds"),
        ({"timing": {"turn_seconds": "soon"}}, "timing.turn_seconds"),
        ({"no_such_section": 1}, "no_such_section"),
        ({"opponents": {"non_te": {"artefacts": ["/nowhere/x.npz"]}}}, "non_te artefact 1"),
    ],
)
def test_a_malformed_protocol_upload_is_refused_naming_the_field(client, tmp_path, change, named):
    protocol = protocol_content(tmp_path / "p")
    for key, value in change.items():
        merged = protocol.get(key)
        protocol[key] = {**merged, **value} if isinstance(merged, dict) else value
    r = client.post("/api/admin/studies", json={"protocol": protocol}, headers=ADMIN)
    assert named in _detail(r, 400)
    assert client.get("/api/admin/studies", headers=ADMIN).json() == []


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"{not json", "is not valid JSON"),
        (b"\xff\xfe\x00binary", "is not valid JSON"),
        (b"[1, 2]", "must hold a JSON object"),
        (b'{"name": "x", "blocks": {"rounds": -1}}', "blocks.rounds"),
    ],
)
def test_serve_names_a_malformed_protocol_file(tmp_path, capsys, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(SystemExit) as stop:
        corridor.main(["serve", "--protocol", str(path), "--db", f"sqlite:///{tmp_path}/x.db"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_serve_names_a_protocol_path_that_is_a_folder(tmp_path, capsys):
    with pytest.raises(SystemExit):
        corridor.main(["serve", "--protocol", str(tmp_path), "--db", f"sqlite:///{tmp_path}/x.db"])
    assert "cannot be read" in capsys.readouterr().err


@pytest.mark.parametrize("kind", EXPORTS)
def test_exports_of_an_empty_study_are_header_only(client, study, kind):
    r = client.get(f"/api/admin/studies/{study}/export/{kind}.csv", headers=ADMIN)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    header, *rows = r.text.splitlines()
    assert header.startswith("participant_id,") and rows == []


def test_an_unknown_export_or_study_is_named(client, study):
    r = client.get(f"/api/admin/studies/{study}/export/secrets.csv", headers=ADMIN)
    assert "kind" in _detail(r, 422)
    r = client.get("/api/admin/studies/nope/export/rounds.csv", headers=ADMIN)
    assert "no study with code 'nope'" in _detail(r, 404)


def test_unknown_participant_links_and_tokens(client):
    assert "no study with code 'zzz'" in _detail(client.get("/api/studies/zzz"), 404)
    r = client.post("/api/studies/zzz/participants", json={"consent": True})
    assert "zzz" in _detail(r, 404)
    r = client.get("/api/participant", headers={"Authorization": "Bearer made-up"})
    assert "unknown participant token" in _detail(r, 401)


def test_oversized_bodies_are_refused_before_they_are_read(client, study):
    player = Player(client, study)
    huge = {"consent": True, "url_params": {"x": "a" * 300_000}}
    r = client.post(f"/api/studies/{study}/participants", json=huge)
    assert "larger than" in _detail(r, 413)

    def chunks():  # no Content-Length: counted as it streams in
        yield b'{"age": 30, "gender": "'
        for _ in range(100):
            yield b"x" * 4096
        yield b'"}'

    r = client.post(
        "/api/participant/demographics",
        content=chunks(),
        headers={**player.headers, "Content-Type": "application/json"},
    )
    assert "larger than" in _detail(r, 413)
    assert player.refresh()["stage"] == "demographics"  # nothing was half-recorded


@pytest.mark.parametrize(
    "content_type", ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data"]
)
def test_bodies_must_be_json(client, study, content_type):
    player = Player(client, study)
    r = client.post(
        "/api/participant/demographics",
        content=b'{"age": 30, "gender": "Female"}',
        headers={**player.headers, "Content-Type": content_type},
    )
    assert "application/json" in _detail(r, 415)
    assert player.refresh()["stage"] == "demographics"


def test_malformed_json_and_fields_are_named(client, study):
    player = Player(client, study)
    headers = {**player.headers, "Content-Type": "application/json"}
    r = client.post("/api/participant/demographics", content=b'{"age": 30,', headers=headers)
    assert "JSON" in _detail(r, 422)
    r = client.post("/api/participant/demographics", json={"age": "old"}, headers=player.headers)
    detail = _detail(r, 422)
    assert "age" in detail and "gender" in detail
    player.to_play()
    player.start()
    r = client.post(
        "/api/game/moves",
        json={"block": 0, "round": 1, "turn": 1, "action": "jump"},
        headers=player.headers,
    )
    assert "action" in _detail(r, 422)


#: Past any protocol's numbers: (route, body, the field the 422 names).
OUT_OF_BOUNDS = [
    ("/api/game/moves", {"block": 0, "round": 2**63, "turn": 1}, "body.round"),
    ("/api/game/moves", {"block": 0, "round": MAX_ROUNDS + 1, "turn": 1}, "body.round"),
    ("/api/game/moves", {"block": 0, "round": 0, "turn": 1}, "body.round"),
    ("/api/game/moves", {"block": 2**63, "round": 1, "turn": 1}, "body.block"),
    ("/api/game/moves", {"block": -1, "round": 1, "turn": 1}, "body.block"),
    ("/api/game/moves", {"block": 0, "round": 1, "turn": 2**63}, "body.turn"),
    ("/api/participant/survey", {"block": 2**63, "responses": {}}, "body.block"),
    ("/api/participant/survey", {"block": 0, "responses": {}}, "body.block"),
]


def test_block_round_and_turn_numbers_are_bounded(client, study):
    """Each is a 422 naming the field (a round of 2**63 overflowed SQLite's integers into a
    500), nothing is recorded, and the largest valid numbers pass validation (409: no such
    turn is open)."""
    player = Player(client, study)
    player.to_play()
    game = player.start()
    for path, body, named in OUT_OF_BOUNDS:
        r = client.post(path, json={"action": "left", **body}, headers=player.headers)
        assert named in _detail(r, 422), (path, body)
    assert player.refresh()["game"] == game
    biggest = {"block": len(OPPONENT_TYPES), "round": MAX_ROUNDS, "turn": 5, "action": "left"}
    r = client.post("/api/game/moves", json=biggest, headers=player.headers)
    assert "not open" in _detail(r, 409)
