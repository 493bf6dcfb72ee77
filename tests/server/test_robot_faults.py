"""Faults of an in-person session: the robot link dropping mid-trial, tracker dropouts, a
server restart mid-session. Each test fails if its protection is taken out."""

from __future__ import annotations

import csv
import io

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.conftest import ADMIN_TOKEN
from tests.server.conftest import ADMIN, create_study
from tests.server.robot_helpers import Lab, centre, robot_protocol


@pytest.fixture
def code(client, tmp_path):
    return create_study(client, robot_protocol(tmp_path / "protocol"))


def _rounds(client, code):
    r = client.get(f"/api/admin/studies/{code}/export/rounds.csv", headers=ADMIN)
    assert r.status_code == 200, r.text
    return list(csv.DictReader(io.StringIO(r.text)))


def test_a_link_drop_interrupts_the_trial_and_the_next_repeats_it(client, code, clock, rows):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    lab.walk(trial, stop=2)  # two decisions, then the robot falls silent
    clock.advance(6.0)  # past the 5 s link timeout
    body = lab.decision_body(trial, 2, centre(lab.robot_column, 2), centre(2, 8))
    r = client.post(f"/api/robot/sessions/{lab.session}/decisions", json=body, headers=lab.robot)
    assert r.status_code == 409 and "interrupted" in r.json()["detail"]
    state = lab.admin("GET", f"/sessions/{lab.session}")
    assert state["trial"] is None and state["last_trial"]["status"] == "interrupted"
    assert state["last_trial"]["interrupted_reason"] == "link_lost"
    assert state["link"]["state"] == "silent"
    repeat = lab.next_trial()
    assert repeat["repeat_of"] == trial["id"] and repeat["attempt"] == 2
    assert (repeat["index"], repeat["start_position"], repeat["objective"]) == (
        trial["index"], trial["start_position"], trial["objective"],
    )  # fmt: skip
    lab.start(repeat)
    lab.walk(repeat)
    ended = lab.end(repeat)
    assert ended["status"] == "ended"
    # the interrupted attempt's two decisions stay, marked; only the repeat counts
    [row] = _rounds(client, code)
    assert row["attempt"] == "2" and row["interrupted_attempts"] == "1"
    assert rows("SELECT count(*) FROM robot_steps") == [(7,)]
    assert rows("SELECT rounds_played FROM blocks WHERE position = 1") == [(1,)]


def test_the_tablet_sees_a_silent_link_interrupt_the_running_trial(client, code, clock):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    lab.walk(trial, stop=1)
    clock.advance(5.5)
    state = lab.admin("GET", f"/sessions/{lab.session}")
    assert state["last_trial"]["id"] == trial["id"]
    assert state["last_trial"]["status"] == "interrupted"
    lab.admin("POST", f"/trials/{trial['id']}/end", expect=409)  # nothing half-written counts


def test_an_interrupted_trial_cannot_be_ended_or_given_an_outcome(client, code):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    lab.walk(trial)
    lab.admin("POST", f"/trials/{trial['id']}/interrupt", {"reason": "participant stumbled"})
    lab.end(trial, expect=409)
    lab.admin("POST", f"/trials/{trial['id']}/outcome", {"outcome": "meet"}, expect=409)
    assert _rounds(client, code) == []


def test_a_tracker_dropout_holds_the_last_position_and_flags_it(client, code):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    column = trial["robot_start"]["column"]
    lab.track(trial, [{"t": 0.1, "robot": centre(column, 0), "human": centre(3, 10)}])
    answer = lab.track(
        trial,
        [{"t": 0.1 + 0.1 * k, "robot": centre(column, 0), "human": None} for k in range(1, 6)],
    )
    assert answer["held"] == 5 and not answer["gap_too_long"]
    assert answer["longest_gap_s"] == pytest.approx(0.5)
    body = lab.decision_body(trial, 0, centre(column, 0), None, t=0.7)
    d = lab.decide(body)
    assert d["human_held"] and d["human_cell"] == {"column": 3, "row": 10}


def test_too_long_a_tracker_gap_marks_the_trial(client, code):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    column = trial["robot_start"]["column"]
    lab.track(trial, [{"t": 1.0, "robot": centre(column, 0), "human": centre(3, 10)}])
    gap = [{"t": 1.0 + 0.1 * k, "robot": centre(column, 0), "human": None} for k in range(1, 16)]
    answer = lab.track(trial, gap)
    assert answer["gap_too_long"] and answer["longest_gap_s"] == pytest.approx(1.5)
    lab.t = 3.0
    lab.walk(trial)
    ended = lab.end(trial)
    assert ended["gap_too_long"] and ended["held_positions"] == 15
    [row] = _rounds(client, code)
    assert row["gap_too_long"] == "1" and row["held_positions"] == "15"


def test_no_decision_before_the_participant_was_ever_tracked(client, code, rows):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    body = lab.decision_body(trial, 0, centre(trial["robot_start"]["column"], 0), None)
    r = client.post(f"/api/robot/sessions/{lab.session}/decisions", json=body, headers=lab.robot)
    assert r.status_code == 422 and r.json()["detail"].startswith("human:")
    assert rows("SELECT count(*) FROM robot_steps") == [(0,)]


def test_a_restarted_server_resumes_the_session_at_its_trial(db_url, clock, tmp_path):
    settings = Settings(database_url=db_url, admin_token=ADMIN_TOKEN)
    first = create_app(settings)
    first.state.clock = clock
    with TestClient(first) as client:
        code = create_study(client, robot_protocol(tmp_path / "protocol"))
        lab = Lab(client, code)
        lab.run_trial()
        trial = lab.next_trial()
        lab.start(trial)
        lab.walk(trial, stop=3)
    first.state.engine.dispose()
    # the server stops and starts again within the link timeout: the same trial goes on
    clock.advance(2.0)
    second = create_app(settings)
    second.state.clock = clock
    with TestClient(second) as client:
        lab.client = client
        state = lab.admin("GET", f"/sessions/{lab.session}")
        assert state["trial"]["id"] == trial["id"] and state["trial"]["status"] == "running"
        assert len(state["trial"]["steps"]) == 3
        assert state["blocks"][0]["ended"] == 1
        retried = lab.decide(lab.decision_body(trial, 2, centre(lab.robot_column, 2), centre(2, 8)))
        assert retried["repeated"]  # the step decided before the stop, answered again
        column = retried["waypoint_cell"]["column"]
        for step in (3, 4):
            body = lab.decision_body(trial, step, centre(column, step), centre(2, 10 - step))
            column = lab.decide(body)["waypoint_cell"]["column"]
        lab.robot_column = column
        assert lab.end(trial)["status"] == "ended"
        assert len(_rounds(client, code)) == 2
