"""A participant waiting in a human block's lobby from a hidden tab (SPEC §7), against a real
server process: Chrome throttles a hidden tab's timers (to once a minute after 5 min), so a
page that polled the lobby from a timer lost its seat after ``lobby_idle_seconds``. The page
now holds a lobby request open (``GET /api/game/lobby?wait=...``) and asks again from its
answer, not from a timer: this test's waiter does only that, and keeps the seat over three
times the idle time, is paired, and hears of it at once. A waiter that stays silent (a
throttled timer) still loses the seat: the idle rule is unchanged."""

from __future__ import annotations

import threading
import time

import httpx
import pytest

from tests.conftest import consent, write_protocol
from tests.e2e.test_faults import ADMIN, Server

#: The shortest idle time a protocol may set (2 s): three of them pass while A waits.
IDLE = 2.0
PROTOCOL = {
    "blocks": {"rounds": 2, "opponents": ["human"]},
    "practice": {"rounds": 0},
    "human": {"max_wait_seconds": 120, "fallback": "non_te", "lobby_idle_seconds": IDLE},
}


class Person:
    def __init__(self, client: httpx.Client, code: str):
        self.client = client
        r = client.post(f"/api/studies/{code}/participants", json={**consent(), "simulated": True})
        assert r.status_code == 201, r.text
        self.headers = {"Authorization": f"Bearer {r.json()['token']}"}
        self.id = r.json()["state"]["participant_id"]
        self.post("/api/participant/demographics", {"age": 30, "gender": "Female"})
        self.post("/api/participant/instructions")

    def post(self, path, body=None) -> dict:
        r = self.client.post(path, json=body, headers=self.headers)
        assert r.status_code == 200, r.text
        return r.json()

    def get(self, path) -> dict:
        r = self.client.get(path, headers=self.headers)
        assert r.status_code == 200, r.text
        return r.json()


@pytest.fixture
def server(tmp_path):
    path = write_protocol(tmp_path, "lobby", **PROTOCOL)
    s = Server(tmp_path, f"sqlite:///{tmp_path / 'lobby.sqlite'}", path)
    s.start()
    yield s
    s.stop()


def test_a_held_lobby_request_keeps_the_seat_and_answers_when_paired(server):
    with httpx.Client(base_url=server.base_url, timeout=30) as client:
        code = server.study()
        silent, a, b = (Person(client, code) for _ in range(3))
        assert silent.post("/api/game/start")["game"]["status"] == "lobby"
        time.sleep(IDLE + 0.5)  # silent sends nothing (a timer throttled in a hidden tab)
        assert a.post("/api/game/start")["game"]["status"] == "lobby"  # not paired with silent

        asked, answers = [], []

        def hidden_tab():
            """Each request is sent from the answer to the one before: no timer at all."""
            while True:
                asked.append(time.monotonic())
                state = a.get("/api/game/lobby?wait=4")
                answers.append((time.monotonic(), state["game"]["status"]))
                if state["game"]["status"] != "lobby":
                    return

        waiter = threading.Thread(target=hidden_tab)
        waiter.start()
        time.sleep(3 * IDLE)
        assert a.id not in {w["participant_id"] for w in lobby(client, code)["silent"]}
        game_b = b.post("/api/game/start")["game"]
        paired_at = time.monotonic()
        assert game_b["status"] == "outcome" and game_b["partner"] == "human"  # with A
        waiter.join(10)
        assert not waiter.is_alive()
        assert answers[-1][1] == "outcome"
        # held: a request for every 4 s of waiting, not a stream of them
        assert len(asked) <= 3, asked
        # woken by B's pairing (same process), not at the held request's next look (1 s)
        assert answers[-1][0] - paired_at < 0.9, answers[-1][0] - paired_at
        # the silent one's seat lapsed, as before: their wait ended by the idle rule
        assert silent.get("/api/participant")["game"]["status"] == "ready"
        (block,) = lobby(client, code)["blocks"]
        assert block["fallbacks"]["idle"] == 1 and block["pairs_made"] == 1


def test_a_held_lobby_request_ends_at_its_wait_and_outside_the_lobby_at_once(server):
    with httpx.Client(base_url=server.base_url, timeout=30) as client:
        code = server.study()
        a = Person(client, code)
        started = time.monotonic()
        assert a.get("/api/game/lobby?wait=5")["game"]["status"] == "ready"  # not waiting
        assert time.monotonic() - started < 1.0
        a.post("/api/game/start")
        started = time.monotonic()
        state = a.get("/api/game/lobby?wait=1.5")
        assert state["game"]["status"] == "lobby" and time.monotonic() - started >= 1.5
        assert state["game"]["lobby"]["waited_seconds"] >= 1.5
        for bad in ("-1", "26", "soon"):
            r = client.get(f"/api/game/lobby?wait={bad}", headers=a.headers)
            assert r.status_code == 422 and "wait" in r.text, r.text


def lobby(client: httpx.Client, code: str) -> dict:
    r = client.get(
        f"/api/admin/studies/{code}/monitor", params={"include_simulated": True}, headers=ADMIN
    )
    assert r.status_code == 200, r.text
    found = r.json()["lobby"]
    found["silent"] = [w for b in found["blocks"] for w in b["waiting"] if w["silent"]]
    return found
