"""Two moves of one participant for the same turn, sent at the same moment over real HTTP to a
real server process (with two workers on PostgreSQL and on SQLite too, so they can land on
different processes; SQLite's workers take turns through a lock file).

Neither may get a 5xx and the turn is stored once: the same move twice is answered 200 twice
with the same turn; two different moves get one 200 and one 409 naming the move that counted.
Regression tests for a commit that fell between the rate-limit count (or the catch-up of a
timed out turn) and the move's resolution: it released the participant's row lock, so both
requests resolved the same turn (a unique-constraint 500, or the turn played twice). With
that commit put back, both PostgreSQL tests fail; on SQLite the process that commits takes the
database again before a waiting one, so the SQLite run guards only against 5xx and doubles.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from sqlalchemy import text

from server.db import make_engine
from tests.conftest import consent, write_protocol
from tests.e2e.test_faults import Server

PAIRS = 50  # ten practice rounds of five turns, each turn raced
PROTOCOL = {
    "practice": {"rounds": PAIRS // 5},
    "blocks": {"rounds": 1},
    # No turn may time out while the pairs are sent; no wait between rounds.
    "timing": {"turn_seconds": 60.0, "grace_seconds": 0.3, "outcome_seconds": 0.0},
}
#: After a timeout: turns 1 and 3 of a round time out, the moves for turns 2 and 4 race.
CATCH_UP_RACERS, CATCH_UP_PAIRS = 8, 6
CATCH_UP_PROTOCOL = {
    "practice": {"rounds": CATCH_UP_PAIRS // 2},
    "blocks": {"rounds": 1},
    # Long enough that the raced requests arrive within the turn on a loaded machine.
    "timing": {"turn_seconds": 2.5, "grace_seconds": 0.0, "outcome_seconds": 0.0},
}
ACTIONS = ("left", "straight", "right")


def _stored_turns(url: str, participant: str) -> list[tuple]:
    """(round, turn, action, timed out) of every turn row of the participant's practice."""
    engine = make_engine(url)
    with engine.connect() as db:
        rows = db.execute(
            text(
                'SELECT r."index", t."index", t.participant_action, t.timed_out FROM turns t'
                " JOIN rounds r ON r.id = t.round_id JOIN blocks b ON b.id = r.block_id"
                " JOIN participants p ON p.id = b.participant_id"
                " WHERE b.position = 0 AND p.public_id = :participant ORDER BY 1, 2"
            ),
            {"participant": participant},
        ).all()
    engine.dispose()
    return [tuple(r) for r in rows]


class Racer:
    """One participant whose every move is sent twice at once, on two new connections."""

    def __init__(self, base_url: str, code: str, start: bool = True):
        self.base_url, self.code = base_url, code
        r = httpx.post(f"{base_url}/api/studies/{code}/participants", json=consent())
        assert r.status_code == 201, r.text
        self.headers = {"Authorization": f"Bearer {r.json()['token']}"}
        self.participant_id = r.json()["state"]["participant_id"]
        with httpx.Client(base_url=base_url, headers=self.headers, timeout=30) as c:
            for path, body in [
                ("/api/participant/demographics", {"age": 30, "gender": "Female"}),
                ("/api/participant/instructions", None),
                *([("/api/game/start", None)] if start else []),
            ]:
                assert c.post(path, json=body).status_code == 200

    def open_turn(self, client: httpx.Client) -> dict:
        """The game, once its next turn is open (waiting out the outcome display)."""
        for _ in range(100):
            r = client.get("/api/participant")
            assert r.status_code == 200, r.text
            game = r.json()["game"]
            if game["status"] == "turn":
                return game
            assert game["status"] == "outcome", game
            time.sleep(game["opens_in"] + 0.01)
        raise AssertionError("the next round did not open")

    def race(
        self, actions: tuple[str, str], turn: tuple[int, int, int] | None = None
    ) -> tuple[tuple[int, int], list[httpx.Response]]:
        """Both moves of one turn at the same moment; (round, turn) and the two answers.

        ``turn`` (block, round, turn) is sent as given, without asking first (asking would
        resolve a timed out turn before the race); otherwise each asks for the open turn.
        """
        barrier = threading.Barrier(2)
        keys: list[tuple[int, int, int]] = [turn, turn]

        def send(i: int) -> httpx.Response:
            with httpx.Client(base_url=self.base_url, headers=self.headers, timeout=60) as c:
                if turn is None:
                    game = self.open_turn(c)
                    keys[i] = (game["block"], game["round"]["index"], game["turn"])
                else:
                    assert c.get(f"/api/studies/{self.code}").status_code == 200
                barrier.wait(30)  # both connected, and the turn known, before the race
                body = dict(zip(("block", "round", "turn"), keys[i], strict=True))
                return c.post("/api/game/moves", json={**body, "action": actions[i]})

        with ThreadPoolExecutor(2) as pool:
            answers = list(pool.map(send, range(2)))
        assert keys[0] == keys[1]
        return keys[0][1:], answers


def _serve(request, folder, backend: str, workers: int, protocol: dict) -> tuple[str, Server]:
    if backend == "postgresql":
        url = request.getfixturevalue("postgres").new_database()
    else:
        url = f"sqlite:///{folder / 'study.sqlite'}"
    server = Server(folder, url, write_protocol(folder / "protocol", "races", **protocol), workers)
    server.start()
    return url, server


def _judge(actions: tuple[str, str], answers: list[httpx.Response]) -> str:
    """The action that counted, once the pair's two answers are as they must be."""
    statuses = [r.status_code for r in answers]
    assert all(s < 500 for s in statuses), [r.text for r in answers]
    if actions[0] == actions[1]:
        assert statuses == [200, 200], [r.text for r in answers]
        a, b = (r.json()["turn"] for r in answers)
        assert a == b and a["participant_action"] == actions[0]
        return actions[0]
    assert sorted(statuses) == [200, 409], [r.text for r in answers]
    winner = answers[statuses.index(200)].json()["turn"]["participant_action"]
    assert f"already played as {winner}" in answers[statuses.index(409)].json()["detail"]
    return winner


def _pair(k: int) -> tuple[str, str]:
    """Even pairs send the same move twice, odd ones two different moves."""
    first = ACTIONS[k % 3]
    return (first, first) if k % 2 == 0 else (first, ACTIONS[(k + 1) % 3])


BACKENDS = [("sqlite", 1), ("sqlite", 2), ("postgresql", 2)]


@pytest.mark.slow
@pytest.mark.parametrize(("backend", "workers"), BACKENDS)
def test_two_moves_at_once_for_one_turn_store_it_once(request, tmp_path, backend, workers):
    url, server = _serve(request, tmp_path, backend, workers, PROTOCOL)
    try:
        racer = Racer(server.base_url, server.study())
        counted: dict[tuple[int, int], str] = {}
        for k in range(PAIRS):
            key, answers = racer.race(_pair(k))
            counted[key] = _judge(_pair(k), answers)
    finally:
        server.stop()
    assert len(counted) == PAIRS
    stored = _stored_turns(url, racer.participant_id)
    assert [row[:2] for row in stored] == sorted(counted), "a turn is missing or stored twice"
    assert {row[:2]: (row[2], bool(row[3])) for row in stored} == {
        key: (action, False) for key, action in counted.items()
    }


def _catch_up(racer: Racer, pairs: int) -> dict[tuple[int, int], str]:
    """``pairs`` times: let the open turn time out unasked, then race the moves for the next."""
    counted: dict[tuple[int, int], str] = {}
    with httpx.Client(base_url=racer.base_url, headers=racer.headers, timeout=30) as c:
        # Started here, not when enrolled: making the others first would use up its first turn.
        assert c.post("/api/game/start").status_code == 200
        for k in range(pairs):
            game = racer.open_turn(c)
            if game["turn"] == 5:  # the round's last turn: played, and the next round opens
                body = {"block": 0, "round": game["round"]["index"], "turn": 5, "action": "left"}
                assert c.post("/api/game/moves", json=body).status_code == 200
                game = racer.open_turn(c)
            assert game["turn"] in (1, 3), game
            time.sleep(game["seconds_left"] + 0.05)
            turn = (game["block"], game["round"]["index"], game["turn"] + 1)
            key, answers = racer.race(_pair(k), turn)
            counted[key] = _judge(_pair(k), answers)
    return counted


@pytest.mark.slow
def test_two_moves_at_once_after_a_timeout_store_the_turn_once(request, tmp_path):
    """Each request first resolves the timed out turn before the raced one (the catch-up).

    PostgreSQL only: on SQLite one transaction at a time holds the database, and the process
    that just committed takes it again before a waiting one (the test above covers SQLite).
    Several participants race at once, so their waits for the timeouts overlap.
    """
    url, server = _serve(request, tmp_path, "postgresql", 2, CATCH_UP_PROTOCOL)
    try:
        code = server.study()
        racers = [Racer(server.base_url, code, start=False) for _ in range(CATCH_UP_RACERS)]
        with ThreadPoolExecutor(CATCH_UP_RACERS) as pool:
            counted = list(pool.map(_catch_up, racers, [CATCH_UP_PAIRS] * CATCH_UP_RACERS))
    finally:
        server.stop()
    for racer, theirs in zip(racers, counted, strict=True):
        rows = _stored_turns(url, racer.participant_id)
        assert len({row[:2] for row in rows}) == len(rows), "a turn is stored twice"
        stored = {row[:2]: (row[2], bool(row[3])) for row in rows}
        for (round_, turn), action in theirs.items():
            assert stored[(round_, turn)] == (action, False), (round_, turn)
            assert stored[(round_, turn - 1)] == ("straight", True)  # the caught-up timeout


ENROLMENT_PAIRS = 20


@pytest.mark.slow
@pytest.mark.parametrize(("backend", "workers"), BACKENDS)
def test_two_enrolments_at_once_of_one_person_make_one_participant(
    request, tmp_path, backend, workers
):
    """The same recruitment id (or the same retried request), sent twice at the same moment:
    one participant, both answers with its token (the study's row lock orders the arrivals)."""
    url, server = _serve(request, tmp_path, backend, workers, PROTOCOL)
    try:
        code = server.study()
        for k in range(ENROLMENT_PAIRS):
            barrier = threading.Barrier(2)
            body = consent()  # the same body twice: both are one enrolment
            if k % 2:
                body["request_id"] = f"retried-{k}"

            def send(_i, body=body, barrier=barrier) -> httpx.Response:
                with httpx.Client(base_url=server.base_url, timeout=60) as c:
                    assert c.get(f"/api/studies/{code}").status_code == 200
                    barrier.wait(30)
                    return c.post(f"/api/studies/{code}/participants", json=body)

            with ThreadPoolExecutor(2) as pool:
                answers = list(pool.map(send, range(2)))
            assert sorted(r.status_code for r in answers) == [200, 201], [r.text for r in answers]
            assert answers[0].json()["token"] == answers[1].json()["token"]
    finally:
        server.stop()
    engine = make_engine(url)
    with engine.connect() as db:
        assert db.execute(text("SELECT count(*) FROM participants")).scalar() == ENROLMENT_PAIRS
    engine.dispose()
