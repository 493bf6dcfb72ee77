"""Two people in one corridor against a real server process (SPEC §7): SIGKILL mid-turn with
both moves sent, one, or none, then a restart; and both moves arriving at once.

After a kill nothing is lost or doubled: an acknowledged move is stored once, as sent (a move
sent alone stays waiting for the partner's, through the restart); the turn open on both sides
reopens in full on both with one deadline; the turn resolves once for both, each side's row
mirroring the other's. Both players enrol as test data (``simulated``): they share the
loopback address, which a real pair may not."""

from __future__ import annotations

import threading

import httpx
import pytest
from sqlalchemy import text

from server.db import make_engine
from tests.conftest import consent, write_protocol
from tests.e2e.test_faults import Server

PROTOCOL = {
    "blocks": {"rounds": 2, "opponents": ["human"]},
    "practice": {"rounds": 0},
    # long turns: none may time out around a restart on a loaded machine
    "timing": {"turn_seconds": 30.0, "grace_seconds": 0.3, "outcome_seconds": 0.0},
    "human": {"max_wait_seconds": 120, "fallback": "non_te", "lobby_idle_seconds": 60},
}
MIRROR = {"left": "right", "straight": "straight", "right": "left"}


class Person:
    def __init__(self, server: Server, code: str):
        self.server = server
        body = {**consent(), "simulated": True}
        r = httpx.post(f"{server.base_url}/api/studies/{code}/participants", json=body)
        assert r.status_code == 201, r.text
        self.headers = {"Authorization": f"Bearer {r.json()['token']}"}
        self.id = r.json()["state"]["participant_id"]
        self.post("/api/participant/demographics", {"age": 30, "gender": "Female"})
        self.post("/api/participant/instructions")

    def post(self, path, body=None):
        r = httpx.post(f"{self.server.base_url}{path}", json=body, headers=self.headers, timeout=30)
        assert r.status_code == 200, r.text
        return r.json()

    def game(self):
        r = httpx.get(f"{self.server.base_url}/api/participant", headers=self.headers, timeout=30)
        assert r.status_code == 200, r.text
        return r.json()["game"]

    def move(self, action: str) -> httpx.Response:
        game = self.game()
        body = {"block": game["block"], "round": game["round"]["index"], "turn": game["turn"],
                "action": action, "client_reaction_ms": 500.0}  # fmt: skip
        return httpx.post(
            f"{self.server.base_url}/api/game/moves", json=body, headers=self.headers, timeout=30
        )


@pytest.fixture
def paired(request, tmp_path):
    """A served study of one human block and two players paired in it, turn 1 open; on
    SQLite with one worker, or as ``request.param`` says (backend, workers)."""
    backend, workers = getattr(request, "param", ("sqlite", 1))
    path = write_protocol(tmp_path, "pairs", **PROTOCOL)
    url = f"sqlite:///{tmp_path / 'pairs.sqlite'}"
    if backend == "postgresql":
        url = request.getfixturevalue("postgres").new_database()
    server = Server(tmp_path, url, path, workers)
    server.start()
    try:
        code = server.study()
        a, b = Person(server, code), Person(server, code)
        assert a.post("/api/game/start")["game"]["status"] == "lobby"
        b.post("/api/game/start")
        assert a.game()["status"] == b.game()["status"] == "turn"
        yield server, url, a, b
    finally:
        server.stop()


def turns(url: str) -> list[tuple]:
    engine = make_engine(url)
    try:
        with engine.connect() as c:
            return [tuple(r) for r in c.execute(text(
                "SELECT p.public_id, r.\"index\", t.\"index\", t.participant_action,"
                " t.opponent_action, t.resolved_at IS NOT NULL, t.timed_out, t.deadline,"
                " t.reopened_after_restart FROM turns t JOIN rounds r ON r.id = t.round_id"
                " JOIN blocks b ON b.id = r.block_id JOIN participants p ON p.id = b.participant_id"
                " ORDER BY p.public_id, r.\"index\", t.\"index\""
            ))]  # fmt: skip
    finally:
        engine.dispose()


def restart(server: Server) -> None:
    server.kill()
    server.start()


def by_turn(url: str) -> dict[tuple, tuple]:
    """(participant, round, turn) -> (action, partner's action as seen, resolved, timed out,
    deadline, reopened after a restart)."""
    return {
        (p, r, t): (
            mine,
            theirs,
            int(done),
            None if out is None else int(out),
            deadline,
            int(again),
        )
        for p, r, t, mine, theirs, done, out, deadline, again in turns(url)
    }


@pytest.mark.parametrize("sent", [2, 1, 0], ids=["both-sent", "one-sent", "none-sent"])
def test_a_kill_mid_turn_loses_and_doubles_no_move(paired, sent):
    server, url, a, b = paired
    for person, action in list(zip((a, b), ("left", "right"), strict=True))[:sent]:
        assert person.move(action).status_code == 200
    restart(server)
    rows = by_turn(url)
    if sent == 2:  # resolved before the kill, once; turn 2 was open on both sides
        assert rows[a.id, 1, 1][:4] == ("left", "left", 1, 0)
        assert rows[b.id, 1, 1][:4] == ("right", "right", 1, 0)
        open_a, open_b = rows[a.id, 1, 2], rows[b.id, 1, 2]
    else:  # turn 1 still open on both sides; a move sent alone still waits for the other
        open_a, open_b = rows[a.id, 1, 1], rows[b.id, 1, 1]
        assert open_a[0] == ("left" if sent else None) and open_b[0] is None
        assert a.game()["awaiting_partner"] is bool(sent)
        if sent == 0:
            assert a.move("left").status_code == 200
        assert b.move("right").status_code == 200
    # reopened in full after the restart, on both sides with one deadline
    assert open_a[2] == open_b[2] == 0 and open_a[5] == open_b[5] == 1
    assert open_a[4] == open_b[4]
    after = by_turn(url)
    assert len(after) == 4  # turn 1 resolved and turn 2 open, on each side: nothing doubled
    assert after[a.id, 1, 1][:4] == ("left", "left", 1, 0)
    assert after[b.id, 1, 1][:4] == ("right", "right", 1, 0)
    assert after[a.id, 1, 2][2] == after[b.id, 1, 2][2] == 0


@pytest.mark.parametrize(
    "paired", [("sqlite", 1), ("sqlite", 2), ("postgresql", 2)], indirect=True,
    ids=["sqlite-1", "sqlite-2", "postgresql-2"],
)  # fmt: skip
def test_both_moves_at_once_resolve_the_turn_once_for_both(paired):
    """On two workers each move can land on its own process; on PostgreSQL the two requests,
    each holding its own side and asking for the other's, deadlock and one runs again."""
    _, url, a, b = paired
    for turn in range(1, 6):
        barrier, answers = threading.Barrier(2), {}

        def send(person, action, barrier=barrier, answers=answers):
            game = person.game()
            barrier.wait()
            answers[person.id] = person.move(action) if game["turn"] else None

        threads = [
            threading.Thread(target=send, args=(p, x)) for p, x in ((a, "left"), (b, "left"))
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert [r.status_code for r in answers.values()] == [200, 200], turn
    first = [row for (_, r, _), row in by_turn(url).items() if r == 1]
    assert len(first) == 10  # 5 turns x 2 sides, each once
    assert {row[:4] for row in first} == {("left", "right", 1, 0)}
