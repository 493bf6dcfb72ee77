"""A real restart in the middle of an in-person robot session: ``corridor serve`` in a child
process, a robot streaming over the WebSocket a few trials in, the server SIGKILLed mid-trial
with positions in flight, then started again on the same file. The session resumes at the
trial it was on: that attempt marked interrupted (the robot link was lost for longer than the
protocol's timeout), its decisions and positions kept as far as each was committed and none
half-written, and the next trial is its repeat (same start and objectives); only complete
trials count in rounds.csv, and ``corridor check``'s checks find nothing wrong."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import sqlite3
import threading
import time

import httpx
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.db import Sessions, make_engine
from server.services.integrity import check
from tests.conftest import write_protocol
from tests.e2e.test_faults import ADMIN, Server

ROW_M, COLUMN_M = 6.5 / 11, 2.5 / 5
LINK_TIMEOUT = 1.0  # seconds: a restart takes longer, so the trial it cut is interrupted


def centre(column: int, row: float) -> dict:
    return {"x": (column + 0.5) * COLUMN_M, "y": (row + 0.5) * ROW_M}


class Robot:
    """One robot's stream: a message, its answer; the robot's clock goes on across restarts."""

    def __init__(self, base: str, session: int, token: str):
        self.url = base.replace("http://", "ws://") + f"/api/robot/sessions/{session}/stream"
        self.headers = {"Authorization": f"Bearer {token}"}
        self.t = 0.0
        self.acked: list[float] = []  # the times of the positions the server answered
        self.ws = None
        self._open = contextlib.ExitStack()

    def connect(self) -> None:
        self._open.close()  # the last connection (the killed server's)
        self.ws = self._open.enter_context(
            connect(self.url, additional_headers=self.headers, open_timeout=10)
        )

    def close(self) -> None:
        self._open.close()

    def send(self, message: dict) -> dict:
        self.ws.send(json.dumps(message))
        answer = json.loads(self.ws.recv(timeout=10))
        assert answer["type"] != "error", answer
        return answer

    def track(self, trial: dict, column: int, human: int, row: float) -> None:
        self.t += 0.05
        answer = self.send({
            "type": "track", "trial": trial["id"], "frame": "corridor", "t": round(self.t, 3),
            "robot": centre(column, row), "human": centre(human, 10 - row),
        })  # fmt: skip
        self.acked.append(answer["t"])

    def decide(self, trial: dict, step: int, column: int, human: int) -> int:
        self.t += 0.05
        answer = self.send({
            "type": "decision", "trial": trial["id"], "step": step, "frame": "corridor",
            "t": round(self.t, 3), "robot": centre(column, step), "human": centre(human, 10 - step),
        })  # fmt: skip
        assert answer["type"] == "decision" and not answer["repeated"], answer
        return answer["waypoint_cell"]["column"]

    def walk(self, trial: dict, steps: int = 5) -> int:
        column, human = trial["robot_start"]["column"], trial["start_position"]
        for step in range(steps):
            column = self.decide(trial, step, column, human)
            for k in range(3):
                self.track(trial, column, human, step + 0.25 * (k + 1))
        if steps == 5:
            self.track(trial, column, human, 5)
        return column


def _runner(client: httpx.Client, method: str, path: str, body=None) -> dict:
    r = client.request(method, f"/api/admin/robot{path}", json=body)
    assert r.status_code in (200, 201), r.text
    return r.json()


def _csv(client: httpx.Client, code: str, kind: str) -> list[dict]:
    r = client.get(f"/api/admin/studies/{code}/export/{kind}.csv?include_simulated=true")
    assert r.status_code == 200, r.text
    return list(csv.DictReader(io.StringIO(r.text)))


def test_a_killed_server_resumes_the_robot_session_at_its_trial(tmp_path):
    protocol = write_protocol(
        tmp_path,
        "robot",
        kind="in_person_robot",
        blocks={"rounds": 4, "opponents": ["pos_te", "neg_te"]},
        robot={"pause_between_blocks_minutes": 0, "link_timeout_seconds": LINK_TIMEOUT},
    )
    db = tmp_path / "study.sqlite"
    server = Server(tmp_path, f"sqlite:///{db}", protocol)
    server.start()
    client = httpx.Client(base_url=server.base_url, headers=ADMIN, timeout=30)
    robot = None
    try:
        code = server.study()
        enrolled = _runner(client, "POST", f"/studies/{code}/sessions",
                           {"consent": True, "age": 30, "gender": "Female"})  # fmt: skip
        session = enrolled["session"]
        robot = Robot(server.base_url, session, enrolled["robot_token"])
        robot.connect()
        for _ in range(2):  # two trials run whole
            trial = _runner(client, "POST", f"/sessions/{session}/trials")
            _runner(client, "POST", f"/trials/{trial['id']}/start")
            robot.walk(trial)
            assert _runner(client, "POST", f"/trials/{trial['id']}/end")["status"] == "ended"
        # trial 3: three decisions, then positions stream as fast as answered when the kill comes
        robot.acked.clear()
        cut = _runner(client, "POST", f"/sessions/{session}/trials")
        _runner(client, "POST", f"/trials/{cut['id']}/start")
        column = robot.walk(cut, steps=3)
        sent: list[float] = []

        def stream() -> None:
            try:
                while True:
                    sent.append(round(robot.t + 0.05, 3))
                    robot.track(cut, column, cut["start_position"], 3.0)
            except (ConnectionClosed, OSError, TimeoutError):  # the server went away
                return

        streaming = threading.Thread(target=stream)
        streaming.start()
        time.sleep(0.4)
        server.kill()
        streaming.join(10)
        assert not streaming.is_alive() and len(sent) > 3

        # nothing half-written: each message's positions and the trial's state in one commit
        with sqlite3.connect(db) as sql:
            steps = sql.execute(
                "SELECT step FROM robot_steps WHERE trial_id = ? ORDER BY step", (cut["id"],)
            ).fetchall()
            stored = [t for (t,) in sql.execute(
                "SELECT t FROM robot_track WHERE trial_id = ? ORDER BY id", (cut["id"],)
            )]  # fmt: skip
            (last_t,) = sql.execute(
                "SELECT last_t FROM robot_trials WHERE id = ?", (cut["id"],)
            ).fetchone()
        assert [s for (s,) in steps] == [0, 1, 2]
        acked = set(robot.acked)
        assert acked <= set(stored) <= acked | set(sent)  # at most the unanswered one more
        assert stored == sorted(stored) and last_t == max(stored)

        time.sleep(LINK_TIMEOUT)  # the robot stays silent past the link timeout meanwhile
        server.start()
        state = _runner(client, "GET", f"/sessions/{session}")
        assert state["stage"] == "play" and state["trial"] is None
        last = state["last_trial"]
        assert (last["id"], last["status"], last["interrupted_reason"]) == (
            cut["id"], "interrupted", "link_lost"
        )  # fmt: skip
        assert len(last["steps"]) == 3
        assert state["blocks"][0]["ended"] == 2 and state["blocks"][0]["interrupted"] == 1
        # the next trial is the cut one's repeat: the same start and objectives
        repeat = _runner(client, "POST", f"/sessions/{session}/trials")
        assert (repeat["index"], repeat["attempt"], repeat["repeat_of"]) == (3, 2, cut["id"])
        for key in ("start_position", "objective", "robot_objective", "robot_start"):
            assert repeat[key] == cut[key], key
        robot.connect()
        _runner(client, "POST", f"/trials/{repeat['id']}/start")
        robot.walk(repeat)
        assert _runner(client, "POST", f"/trials/{repeat['id']}/end")["status"] == "ended"

        rounds = _csv(client, code, "rounds")
        assert [(r["round_index"], r["attempt"], r["interrupted_attempts"]) for r in rounds] == [
            ("1", "1", "0"), ("2", "1", "0"), ("3", "2", "1")
        ]  # fmt: skip
        with sqlite3.connect(db) as sql:
            decided = sql.execute(
                "SELECT status, count(*) FROM robot_steps JOIN robot_trials"
                " ON robot_trials.id = trial_id GROUP BY status ORDER BY status"
            ).fetchall()
        assert decided == [("ended", 3 * 5), ("interrupted", 3)]
    finally:
        client.close()
        if robot is not None:
            robot.close()
        server.stop()
    engine = make_engine(f"sqlite:///{db}")  # what ``corridor check`` runs
    try:
        with Sessions(engine)() as session:
            report = check(session)
    finally:
        engine.dispose()
    assert report.ok and report.trials == 4, report.to_text()
