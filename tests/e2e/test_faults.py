"""Nothing lost: a real server process is killed with SIGKILL while simulated participants play,
and restarted; they retry what went unanswered and finish. On SQLite with one worker and with
two, and on PostgreSQL with two (the whole process group is killed).

Two kinds of kill each run: the server's own test hook (``CORRIDOR_TEST_CRASH_AFTER_MOVES``)
kills it right after a move is committed and before it is answered, so the lost answer is
tested every time; and a kill from outside at a random moment. Turns are 5 s long, shorter than
the outage: a turn open when the server stopped must reopen in full, not time out.

Afterwards every turn whose move was acknowledged is in the database exactly once, as sent; no
turn is there twice or without having been sent, and none timed out; the moves whose answers
were lost are there; turns were reopened after the restarts; no participant's game ever went
back; everyone completes; and ``corridor check`` finds nothing wrong.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import text

import corridor
from bots.local import free_port
from server.db import make_engine
from study_protocol import SURVEY_ITEMS
from tests.conftest import consent, write_protocol

PARTICIPANTS = 4  # four play at once: a kill finds several requests in flight
#: Kills by the server's hook after a commit, then kills from outside, in each run.
HOOK_KILLS, OUTSIDE_KILLS = 2, 1
KILLS = HOOK_KILLS + OUTSIDE_KILLS
PROTOCOL = {
    "blocks": {"rounds": 3},
    "practice": {"rounds": 2},
    # 5 s turns, as in a study: shorter than a restart, so an open turn must be reopened.
    "timing": {"turn_seconds": 5.0, "grace_seconds": 0.3, "outcome_seconds": 0.1},
}
TURNS_EACH = 5 * (PROTOCOL["practice"]["rounds"] + 3 * PROTOCOL["blocks"]["rounds"])
ADMIN_TOKEN = "fault-test-admin-token"
#: Every wait in this test is bounded by this many seconds.
RUN_SECONDS = 180


class Server:
    """``corridor serve`` in a child process that can be killed and started again (same port)."""

    def __init__(
        self, folder: Path, database_url: str, protocol: Path, workers: int = 1, **environment: str
    ):
        self.folder, self.database_url, self.protocol = folder, database_url, protocol
        #: ``CORRIDOR_*`` variables of its own (beside the tests' environment).
        self.environment = environment
        #: ``CORRIDOR_TEST_CRASH_AFTER_MOVES`` of the next start (None: no hook).
        self.crash_after_moves: int | None = None
        self.port = free_port()
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.workers = workers
        self.process: subprocess.Popen | None = None
        self.starts = 0

    def start(self) -> None:
        env = {**os.environ, "CORRIDOR_ADMIN_TOKEN": ADMIN_TOKEN, **self.environment}
        env["CORRIDOR_ENROL_RATE_LIMIT"] = str(10**6)  # every participant comes from loopback
        env["CORRIDOR_MOVE_RATE_LIMIT"] = str(10**6)  # participants here move at machine speed
        env.pop("CORRIDOR_TEST_CRASH_AFTER_MOVES", None)
        if self.crash_after_moves is not None:
            env["CORRIDOR_TEST_CRASH_AFTER_MOVES"] = str(self.crash_after_moves)
        args = ["serve", "--host", "127.0.0.1", "--port", str(self.port), "--db"]
        args += [self.database_url, "--protocol", str(self.protocol)]
        args += ["--workers", str(self.workers)]
        self.starts += 1
        log = open(self.folder / f"server-{self.starts}.log", "w")  # noqa: SIM115 (child's)
        self.process = subprocess.Popen(
            [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())", *args],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its workers share its process group: killed together
        )
        stop = time.monotonic() + 60
        # One client for the polls: each module-level httpx.get builds an SSL context (~50 ms
        # of CPU), which taken 20 times a second slowed the very start it waited for.
        with httpx.Client(headers=ADMIN, timeout=1) as client:
            while time.monotonic() < stop:
                if self.process.poll() is not None:
                    # The hook may fire before the server answers this loop (retries flood in).
                    log = self.log(self.starts)
                    assert CRASH.search(log), log
                    return
                try:
                    if client.get(f"{self.base_url}/api/admin/studies"):
                        return
                except httpx.HTTPError:
                    time.sleep(0.05)
        raise AssertionError("the server did not come up")

    def kill(self) -> None:
        os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(10)

    def log(self, start: int) -> str:
        return (self.folder / f"server-{start}.log").read_text()

    def stop(self) -> None:
        if self.process and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()

    def study(self) -> str:
        return httpx.get(f"{self.base_url}/api/admin/studies", headers=ADMIN).json()[-1]["code"]


ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}


@dataclass
class Participant:
    """Plays as a browser that retries: a request that got no answer is sent again, unchanged."""

    base_url: str
    token: str
    participant_id: str
    rng: np.random.Generator
    acknowledged: dict[tuple[int, int, int], str] = field(default_factory=dict)
    retries: int = 0
    went_back: list[str] = field(default_factory=list)
    finished: bool = False

    def call(self, client: httpx.Client, method: str, path: str, body=None) -> httpx.Response:
        headers = {"Authorization": f"Bearer {self.token}"}
        stop = time.monotonic() + RUN_SECONDS
        while time.monotonic() < stop:
            try:
                r = client.request(method, path, json=body, headers=headers, timeout=10)
                # As the browser does: a proxy's 502–504 means "not there", any other answer
                # (a 500 too) is the server's, and fails the test below.
                if r.status_code not in (502, 503, 504):
                    return r
            except httpx.TransportError:
                pass
            self.retries += 1
            time.sleep(0.05)
        raise AssertionError(f"{method} {path}: no answer within {RUN_SECONDS} s")

    def play(self) -> None:
        last = (0, 0, 0)
        with httpx.Client(base_url=self.base_url) as client:
            state = self.call(client, "GET", "/api/participant").json()
            for _ in range(2000):  # far more steps than the protocol needs
                stage = state["stage"]
                if stage == "complete":
                    self.finished = True
                    return
                path, body = {
                    "demographics": (
                        "/api/participant/demographics",
                        {"age": 30, "gender": "Male"},
                    ),
                    "instructions": ("/api/participant/instructions", None),
                    "debrief": ("/api/participant/debrief", None),
                    "survey": (
                        "/api/participant/survey",
                        {"block": state["block"], "responses": dict.fromkeys(SURVEY_ITEMS, 4)},
                    ),
                }.get(stage, (None, None))
                game = state["game"]
                if path is None and game["status"] == "ready":
                    path = "/api/game/start"
                elif path is None and game["status"] == "outcome":
                    time.sleep(game["opens_in"])
                    state = self.call(client, "GET", "/api/participant").json()
                    continue
                elif path is None:
                    key = (game["block"], game["round"]["index"], game["turn"])
                    if key <= last:
                        self.went_back.append(f"{key} after {last}")
                    time.sleep(float(self.rng.uniform(0.0, 0.04)))  # thinking
                    action = str(self.rng.choice(["left", "straight", "right"]))
                    path = "/api/game/moves"
                    body = dict(zip(("block", "round", "turn"), key, strict=True))
                    body["action"] = action
                r = self.call(client, "POST", path, body)
                if r.status_code == 409:  # the first try went through before the answer was lost
                    state = self.call(client, "GET", "/api/participant").json()
                    continue
                assert r.status_code == 200, r.text
                if path == "/api/game/moves":
                    self.acknowledged[key] = action
                    last = key
                    state = r.json()["state"]
                else:
                    state = r.json()
        raise AssertionError("the participant did not finish")


def _database_turns(url: str) -> dict[str, list[tuple]]:
    """(block, round, turn, action, timed out, reopened) of every resolved turn, by
    participant."""
    engine = make_engine(url)
    with engine.connect() as db:
        rows = db.execute(
            text(
                'SELECT p.public_id, b.position, r."index", t."index", t.participant_action,'
                " t.timed_out, t.reopened_after_restart FROM turns t"
                " JOIN rounds r ON r.id = t.round_id JOIN blocks b ON b.id = r.block_id"
                " JOIN participants p ON p.id = b.participant_id WHERE t.resolved_at IS NOT NULL"
            )
        ).all()
    engine.dispose()
    turns: dict[str, list[tuple]] = {}
    for pid, block, round_, turn, action, timed_out, reopened in rows:
        row = (block, round_, turn, action, int(timed_out), int(reopened))
        turns.setdefault(pid, []).append(row)
    return turns


#: What the hook says on stderr: participant, block, round, turn, action.
CRASH = re.compile(r"^crash-after-commit (\S+) (\d+) (\d+) (\d+) (\w+)$", re.MULTILINE)


def run_with_kills(folder: Path, database_url: str, seed: int, workers: int = 1) -> dict:
    rng = np.random.default_rng(seed)
    protocol = write_protocol(folder / "protocol", "faults", **PROTOCOL)
    server = Server(folder, database_url, protocol, workers)
    total = PARTICIPANTS * TURNS_EACH

    def hook() -> int:
        """The server dies after its k-th committed move, before answering it (k drawn so
        that the kills fall mid-play however fast the machine is)."""
        return int(rng.integers(10, total // (2 * KILLS)))

    server.crash_after_moves = hook()
    server.start()
    try:
        code = server.study()
        players = []
        for i in range(PARTICIPANTS):
            r = httpx.post(f"{server.base_url}/api/studies/{code}/participants", json=consent())
            body = r.json()
            players.append(
                Participant(
                    server.base_url,
                    body["token"],
                    body["state"]["participant_id"],
                    np.random.default_rng([seed, i]),
                )
            )
        threads = [threading.Thread(target=p.play, daemon=True) for p in players]
        for t in threads:
            t.start()

        def acknowledged() -> int:
            return sum(len(p.acknowledged) for p in players)

        def wait_until(done, what: str) -> None:
            stop = time.monotonic() + RUN_SECONDS
            while not done():
                assert time.monotonic() < stop and any(t.is_alive() for t in threads), what
                time.sleep(0.01)

        kills, crashed = [], []
        for k in range(HOOK_KILLS):
            wait_until(lambda: server.process.poll() is not None, "the hook did not fire")
            crashed += [m.groups() for m in CRASH.finditer(server.log(server.starts))]
            kills.append(acknowledged())
            server.crash_after_moves = hook() if k + 1 < HOOK_KILLS else None
            server.start()
        # Then from outside, at random moments.
        first = acknowledged() + 10
        for target in sorted(rng.integers(first, total * 3 // 4, size=OUTSIDE_KILLS)):
            wait_until(lambda target=target: acknowledged() >= target, "no progress")
            time.sleep(float(rng.uniform(0.0, 0.3)))
            kills.append(acknowledged())
            server.kill()
            server.start()
        for t in threads:
            t.join(RUN_SECONDS)
    finally:
        server.stop()
    return {"players": players, "kills": kills, "starts": server.starts, "crashed": crashed}


def assert_nothing_lost(outcome: dict, turns: dict[str, list[tuple]]) -> None:
    players = outcome["players"]
    assert all(p.finished for p in players), [len(p.acknowledged) for p in players]
    assert not [p.went_back for p in players if p.went_back]
    for p in players:
        rows = turns[p.participant_id]
        keys = [row[:3] for row in rows]
        assert len(keys) == len(set(keys)), "a turn is in the database twice"
        recorded = {row[:3]: (row[3], row[4]) for row in rows}
        for key, action in p.acknowledged.items():
            assert recorded[key] == (action, 0), (p.participant_id, key)
        assert set(recorded) == set(p.acknowledged), "a turn nobody sent (or a timeout)"
        assert len(rows) == TURNS_EACH
    # The moves whose answers the hook cut off are in, as sent (the retry was acknowledged).
    assert len(outcome["crashed"]) == HOOK_KILLS
    by_id = {p.participant_id: p for p in players}
    for participant_id, block, round_, turn, action in outcome["crashed"]:
        key = (int(block), int(round_), int(turn))
        assert by_id[participant_id].acknowledged[key] == action
    # Turns open at a kill were reopened in full, not timed out.
    assert sum(row[5] for rows in turns.values() for row in rows) > 0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("backend", "workers", "seed"),
    # 3 kills in each run; two workers on SQLite take turns through a lock file
    [("sqlite", 1, 1), ("sqlite", 2, 2), ("postgresql", 2, 3)],
)
def test_sigkill_mid_block_loses_and_doubles_nothing(
    request, tmp_path, backend, workers, seed, capsys
):
    if backend == "postgresql":
        url = request.getfixturevalue("postgres").new_database()
    else:
        url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    outcome = run_with_kills(tmp_path, url, seed, workers)
    assert len(outcome["kills"]) == KILLS
    assert all(0 < k < PARTICIPANTS * TURNS_EACH for k in outcome["kills"])  # mid-play
    assert_nothing_lost(outcome, _database_turns(url))
    assert sum(p.retries for p in outcome["players"]) > 0  # requests were in fact cut off
    assert corridor.main(["check", "--db", url, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and not report["flags"]
    with capsys.disabled():
        acknowledged = sum(len(p.acknowledged) for p in outcome["players"])
        retries = sum(p.retries for p in outcome["players"])
        print(
            f"\n{url.split(':')[0]} x{workers}, seed {seed}: killed after {outcome['kills']} "
            f"acknowledged turns; {acknowledged} turns, {retries} retried requests, "
            "all in the database once"
        )
