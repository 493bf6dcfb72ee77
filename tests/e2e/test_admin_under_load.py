"""The experimenter's work never holds up a participant's turn: a real server (``corridor
serve``, real HTTP, its own clock) with a database of finished participants' data, a participant
playing, and meanwhile turns exports and monitor polls.

Before exports ran apart from the moves, every move sent during an export waited for it: as long
as the export took (a second or more here). Now the slowest move during the exports must stay a
small part of an export's time, and no move may be timed out.
"""

from __future__ import annotations

import csv
import io
import threading
import time

import httpx

from bots.seed import seed_finished_participants
from server.offload import NICENESS
from server.services.export import TURN_COLUMNS
from tests.conftest import consent, write_protocol
from tests.e2e.test_faults import ADMIN, Server

SEEDED = 30  # finished participants with 100-round blocks: about 45,600 turns
EXPORTS = 2
PROTOCOL = {
    "blocks": {"rounds": 1000},  # the live participant does not run out of rounds
    "practice": {"rounds": 0},
    "timing": {"turn_seconds": 5.0, "grace_seconds": 0.3, "outcome_seconds": 0.0},
}


class Mover(threading.Thread):
    """A participant who answers every turn at once, noting when each move went and came back."""

    def __init__(self, base_url: str, code: str):
        super().__init__(daemon=True)
        self.client = httpx.Client(base_url=base_url, timeout=30)
        r = self.client.post(f"/api/studies/{code}/participants", json=consent())
        self.client.headers["Authorization"] = f"Bearer {r.json()['token']}"
        self.client.post("/api/participant/demographics", json={"age": 30, "gender": "Male"})
        self.client.post("/api/participant/instructions")
        self.state = self.client.post("/api/game/start").json()
        self.moves: list[tuple[float, float]] = []
        self.refused: list[str] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            game = self.state["game"]
            assert game is not None, self.state  # still playing the first block
            if game["status"] != "turn":
                self.state = self.client.get("/api/participant").json()
                continue
            body = {"block": game["block"], "round": game["round"]["index"]}
            body.update(turn=game["turn"], action="left")
            sent = time.perf_counter()
            r = self.client.post("/api/game/moves", json=body)
            self.moves.append((sent, time.perf_counter()))
            if r.status_code != 200:
                self.refused.append(r.text)
                self.state = self.client.get("/api/participant").json()
            else:
                self.state = r.json()["state"]


def test_exports_and_the_monitor_do_not_hold_up_moves(tmp_path):
    protocol = write_protocol(tmp_path / "protocol", "admin-load", **PROTOCOL)
    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    # Exports as deployed, niced below the server (the suite runs its jobs at 0: conftest).
    server = Server(tmp_path, url, protocol, CORRIDOR_JOB_NICENESS=str(NICENESS))
    server.start()
    try:
        code = server.study()
        seeded = seed_finished_participants(url, code, SEEDED, rounds=100)
        mover = Mover(server.base_url, code)
        mover.start()
        time.sleep(1.0)
        exports = []
        with httpx.Client(base_url=server.base_url, headers=ADMIN, timeout=120) as admin:
            for _ in range(EXPORTS):
                start = time.perf_counter()
                r = admin.get(f"/api/admin/studies/{code}/export/turns.csv")
                exports.append((start, time.perf_counter(), r))
                assert admin.get(f"/api/admin/studies/{code}/monitor").status_code == 200
        mover.stop.set()
        mover.join(30)
    finally:
        server.stop()

    assert not mover.refused  # every move in time: none timed out, none refused
    for start, end, r in exports:
        assert r.status_code == 200
        rows = list(csv.reader(io.StringIO(r.text)))
        assert tuple(rows[0]) == TURN_COLUMNS and len(rows) - 1 > seeded
        took = end - start
        assert took > 0.4, f"an export of {seeded} turns took {took:.2f} s: too small a test"
        during = [back - sent for sent, back in mover.moves if start <= sent and back <= end]
        assert len(during) > 5
        # Waiting for the export would make the slowest move about as long as the export.
        assert max(during) < 0.3 * took, (max(during), took)
