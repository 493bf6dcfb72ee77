"""In-person robot sessions through the API: a whole session, the decision rule, idempotence,
bad input, the robot's own credential, the export (SQLite and PostgreSQL, real migrations)."""

from __future__ import annotations

import csv
import io
import json
import math

import pytest

from agents.rules import next_column
from server.services.export import ROUND_COLUMNS
from tests.server.conftest import ADMIN, create_study
from tests.server.robot_helpers import ROW_M, Lab, centre, robot_protocol


@pytest.fixture
def code(client, tmp_path):
    return create_study(client, robot_protocol(tmp_path / "protocol"))


def _csv(client, code, kind):
    r = client.get(f"/api/admin/studies/{code}/export/{kind}.csv", headers=ADMIN)
    assert r.status_code == 200, r.text
    return list(csv.DictReader(io.StringIO(r.text)))


def test_a_whole_session_two_policies_surveys_and_the_export(client, code):
    lab = Lab(client, code)
    order = [b["opponent"] for b in lab.state["blocks"]]
    assert sorted(order) == ["neg_te", "pos_te"]
    for block in (1, 2):
        for _ in range(3):
            ended = lab.run_trial()
            assert ended["status"] == "ended" and ended["judged_outcome"] in ("meet", "pass")
        state = lab.admin("GET", f"/sessions/{lab.session}")
        assert state["stage"] == "survey" and state["survey"]["block"] == block
        lab.admin("POST", f"/sessions/{lab.session}/trials", expect=409)  # survey first
        items = {i["key"]: 4 for i in state["survey"]["items"]}
        state = lab.admin(
            "POST", f"/sessions/{lab.session}/survey", {"block": block, "responses": items}
        )
    assert state["stage"] == "complete"
    rounds = _csv(client, code, "rounds")
    assert len(rounds) == 6 and list(rounds[0])[: len(ROUND_COLUMNS)] == list(ROUND_COLUMNS)
    assert [r["opponent"] for r in rounds] == [order[0]] * 3 + [order[1]] * 3
    assert {r["participant_status"] for r in rounds} == {"finished"}
    for r in rounds:
        assert r["success"] == str(int(r["own_objective"] == r["outcome"]))
        assert r["condition"] == (
            "collaboration" if r["own_objective"] == r["opponent_objective"] else "competition"
        )
    steps = _csv(client, code, "turns")
    assert len(steps) == 6 * 5
    assert [int(s["ideal_participant_y"]) for s in steps[:5]] == [10, 9, 8, 7, 6]
    surveys = _csv(client, code, "surveys")
    assert len(surveys) == 2 * len(items)


def test_the_decision_maps_metres_to_cells_and_keeps_the_human_level(client, code):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    column = trial["robot_start"]["column"]
    # the participant lags two rows behind (still on row 10): the policy is given row 10 - step
    for step in range(5):
        human = centre(1, 10)
        d = lab.decide(lab.decision_body(trial, step, centre(column, step), human))
        assert d["robot_cell"] == {"column": column, "row": step}
        assert d["human_cell"] == {"column": 1, "row": 10}
        assert d["ideal_human_row"] == 10 - step
        probabilities = d["probabilities"]
        assert math.isclose(sum(probabilities.values()), 1.0, abs_tol=1e-6)
        # TE is H(P-) - H(P+) in bits (agents/te.py): negative where the opponent's column
        # makes the policy less sure
        assert d["action"] in probabilities and abs(d["te"]) <= math.log2(3)
        nxt = next_column(column, ["left", "straight", "right"].index(d["action"]))
        assert d["waypoint_cell"] == {"column": nxt, "row": step + 1}
        assert d["waypoint"]["y"] == pytest.approx((step + 1.5) * ROW_M)
        assert d["waypoint"]["x"] == pytest.approx((nxt + 0.5) * 0.5)
        column = nxt


def test_a_retried_decision_gets_the_same_answer(client, code, rows):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    body = lab.decision_body(trial, 0, centre(trial["robot_start"]["column"], 0), centre(2, 10))
    first = lab.decide(body)
    again = lab.decide({**body, "human": centre(0, 10)})  # even with other positions
    assert again.pop("repeated") and not first.pop("repeated")
    assert again == first
    assert rows("SELECT count(*) FROM robot_steps") == [(1,)]
    # a step ahead of the next one is refused
    skip = lab.decision_body(trial, 2, centre(0, 2), centre(2, 8))
    r = client.post(f"/api/robot/sessions/{lab.session}/decisions", json=skip, headers=lab.robot)
    assert r.status_code == 409 and "step 1" in r.json()["detail"]


BAD = [
    ({"human": {"x": 1.0, "y": 9.5}}, "human"),  # beyond the participant's end
    ({"robot": {"x": -1.0, "y": 0.3}}, "robot"),
    ({"human": {"x": "NaN", "y": 6.0}}, "human.x"),
    ({"robot": {"x": 0.25, "y": "Infinity"}}, "robot.y"),
    ({"unit": "mm"}, "unit"),
    ({"frame": "map"}, "frame"),
    ({"t": -1}, "t"),
    ({"step": 5}, "step"),
    ({"robot": {"x": 0.25, "y": 2.0}}, "robot.y"),  # row 3, not step 0's row
]


@pytest.mark.parametrize(("change", "field"), BAD)
def test_bad_input_is_a_422_naming_the_field_and_makes_no_decision(
    client, code, rows, change, field
):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    body = lab.decision_body(trial, 0, centre(trial["robot_start"]["column"], 0), centre(2, 10))
    body = {**body, **change}
    r = client.post(f"/api/robot/sessions/{lab.session}/decisions", json=body, headers=lab.robot)
    assert r.status_code == 422, r.text
    assert field in r.json()["detail"].split(":")[0], r.json()["detail"]
    assert rows("SELECT count(*) FROM robot_steps") == [(0,)]


def test_a_late_position_is_refused(client, code, rows):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    column = trial["robot_start"]["column"]
    lab.track(trial, [{"t": 10.0, "robot": centre(column, 0), "human": centre(2, 10)}])
    late = lab.decision_body(trial, 0, centre(column, 0), centre(2, 10), t=9.0)
    r = client.post(f"/api/robot/sessions/{lab.session}/decisions", json=late, headers=lab.robot)
    assert r.status_code == 422 and r.json()["detail"].startswith("t:")
    # out of order within the stream: refused, and none of the batch is kept
    r = client.post(
        f"/api/robot/sessions/{lab.session}/track",
        json={
            "trial": trial["id"],
            "frame": "corridor",
            "samples": [
                {"t": 10.2, "robot": centre(column, 0), "human": centre(2, 10)},
                {"t": 10.1, "robot": centre(column, 0), "human": centre(2, 10)},
            ],
        },
        headers=lab.robot,
    )
    assert r.status_code == 422 and r.json()["detail"].startswith("samples.1.t:")
    assert rows("SELECT count(*) FROM robot_track") == [(1,)]
    assert rows("SELECT count(*) FROM robot_steps") == [(0,)]


def test_the_robot_has_its_own_credential(client, code):
    lab = Lab(client, code)
    other = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    body = lab.decision_body(trial, 0, centre(trial["robot_start"]["column"], 0), centre(2, 10))
    url = f"/api/robot/sessions/{lab.session}/decisions"
    assert client.post(url, json=body).status_code == 401
    assert client.post(url, json=body, headers=ADMIN).status_code == 401
    assert client.post(url, json=body, headers=other.robot).status_code == 401
    # another session's trial, with that session's own token: not found there
    r = client.post(
        f"/api/robot/sessions/{other.session}/decisions", json=body, headers=other.robot
    )
    assert r.status_code == 404
    # the trial runner is the experimenter's
    assert (
        client.get(f"/api/admin/robot/sessions/{lab.session}", headers=lab.robot).status_code == 401
    )


def test_the_override_keeps_the_judged_outcome_and_who_changed_it(client, code):
    lab = Lab(client, code)
    ended = lab.run_trial()
    flipped = "pass" if ended["judged_outcome"] == "meet" else "meet"
    changed = lab.admin("POST", f"/trials/{ended['id']}/outcome", {"outcome": flipped, "by": "HJ"})
    assert changed["judged_outcome"] == ended["judged_outcome"]
    assert changed["final_outcome"] == flipped and changed["overridden_by"] == "HJ"
    assert changed["success"] == (changed["objective"] == flipped)
    [row] = _csv(client, code, "rounds")
    assert row["outcome"] == flipped and row["judged_outcome"] == ended["judged_outcome"]
    assert row["overridden_by"] == "HJ"


def test_the_meet_rule_from_the_track(client, tmp_path):
    code = create_study(
        client,
        robot_protocol(
            tmp_path / "p",
            robot={
                "pause_between_blocks_minutes": 0,
                "meet": {"rule": "lateral_distance", "lateral_threshold_m": 0.3},
            },
        ),
    )
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    lab.walk(trial)
    robot_x = centre(lab.robot_column, 5)["x"]
    body = {
        "frame": "corridor",
        "positions": {
            "t": lab.t + 1,
            "robot": centre(lab.robot_column, 5),
            # 0.25 m beside the robot, maybe in the next column: a meet by 0.3 m
            "human": {"x": robot_x + (0.25 if robot_x < 2 else -0.25), "y": 3.3},
        },
    }
    assert lab.admin("POST", f"/trials/{trial['id']}/end", body)["judged_outcome"] == "meet"


def test_a_trial_ends_only_at_the_finish_line(client, code):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    lab.walk(trial, stop=3)
    lab.end(trial, expect=409)


def test_the_robot_reads_its_trial_and_start(client, code):
    lab = Lab(client, code)
    r = client.get(f"/api/robot/sessions/{lab.session}", headers=lab.robot)
    assert r.status_code == 200 and r.json()["trial"] is None
    trial = lab.next_trial()
    view = client.get(f"/api/robot/sessions/{lab.session}", headers=lab.robot).json()
    assert view["trial"]["id"] == trial["id"] and view["trial"]["next_step"] == 0
    assert view["trial"]["start"]["column"] == trial["robot_start"]["column"]
    state = lab.admin("GET", f"/sessions/{lab.session}")
    assert state["link"]["state"] == "connected"


def test_a_web_study_has_no_robot_sessions(client, study):
    r = client.post(
        f"/api/admin/robot/studies/{study}/sessions",
        json={"consent": True, "age": 30, "gender": "Female"},
        headers=ADMIN,
    )
    assert r.status_code == 409 and "web study" in r.json()["detail"]
    r = client.get(f"/api/admin/studies/{study}/export/track.csv", headers=ADMIN)
    assert r.status_code == 409


def test_no_session_without_consent_or_with_a_bad_age(client, code, rows):
    url = f"/api/admin/robot/studies/{code}/sessions"
    r = client.post(url, json={"consent": False, "age": 30, "gender": "Male"}, headers=ADMIN)
    assert r.status_code == 400 and r.json()["detail"].startswith("consent")
    r = client.post(url, json={"consent": True, "age": 12, "gender": "Male"}, headers=ADMIN)
    assert r.status_code == 400 and r.json()["detail"].startswith("age")
    assert rows("SELECT count(*) FROM participants") == [(0,)]


def test_the_position_stream_over_the_websocket(client, code, rows):
    from starlette.websockets import WebSocketDisconnect

    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    column = trial["robot_start"]["column"]
    url = f"/api/robot/sessions/{lab.session}/stream"
    with client.websocket_connect(url, headers=lab.robot) as ws:
        base = {"trial": trial["id"], "frame": "corridor", "robot": centre(column, 0)}
        for k in range(3):
            ws.send_text(json.dumps({"type": "track", "t": 0.05 * (k + 1), **base,
                                     "human": centre(2, 10)}))  # fmt: skip
            ack = json.loads(ws.receive_text())
            assert ack["type"] == "ack" and ack["accepted"] == 1, ack
        # bad data is answered, named, and the stream goes on
        nan = json.dumps({"type": "track", "t": 0.2, **base, "human": {"x": float("nan"), "y": 6}})
        assert "NaN" in nan  # Python writes JSON's NaN extension, as a C++ client may
        ws.send_text(nan)
        error = json.loads(ws.receive_text())
        assert error["type"] == "error" and error["status"] == 422
        assert error["detail"].startswith("human.x")
        ws.send_text(json.dumps({"type": "track", "t": 0.1, **base, "human": centre(2, 10)}))
        error = json.loads(ws.receive_text())
        assert error["status"] == 422 and error["detail"].startswith("t:")  # out of order
        ws.send_text("not json")
        assert json.loads(ws.receive_text())["detail"].startswith("message:")
        ws.send_text(json.dumps({"type": "decision", "step": 0, "t": 0.3, **base,
                                 "human": centre(2, 10)}))  # fmt: skip
        decision = json.loads(ws.receive_text())
        assert decision["type"] == "decision" and decision["step"] == 0
        assert decision["ideal_human_row"] == 10
    assert rows("SELECT count(*) FROM robot_track") == [(3,)]
    assert rows("SELECT count(*) FROM robot_steps") == [(1,)]
    with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(url) as ws:
        ws.receive_text()
    assert refused.value.code == 4401


def test_a_withdrawal_deletes_the_robot_sessions_rows(client, code, rows):
    lab = Lab(client, code)
    other = Lab(client, code)
    lab.run_trial()
    other.run_trial()
    trial = lab.next_trial()
    lab.start(trial)
    lab.walk(trial, stop=2)
    lab.track(trial, [{"t": lab.t + 0.1, "robot": centre(0, 1), "human": None}])
    pid = lab.state["participant_id"]
    r = client.request(
        "DELETE", f"/api/admin/studies/{code}/participants/{pid}", json={"reason": "asked"},
        headers=ADMIN,
    )  # fmt: skip
    assert r.status_code == 200, r.text
    deleted = r.json()["rows_deleted"]
    assert deleted["robot_sessions"] == 1 and deleted["robot_trials"] == 2
    assert deleted["robot_steps"] == 7 and deleted["robot_track"] == 1
    assert rows("SELECT count(*) FROM robot_sessions") == [(1,)]
    assert rows("SELECT count(*) FROM robot_steps") == [(5,)]
    # the robot's token of the withdrawn session opens nothing any more
    body = lab.decision_body(trial, 2, centre(0, 2), centre(2, 8))
    r = client.post(f"/api/robot/sessions/{lab.session}/decisions", json=body, headers=lab.robot)
    assert r.status_code in (401, 404)
    assert [row["participant_id"] for row in _csv(client, code, "rounds")] == [
        other.state["participant_id"]
    ]


def test_a_column_jump_is_given_to_the_policy_as_the_nearest_reachable_column(client, code, rows):
    lab = Lab(client, code)
    trial = lab.next_trial()
    lab.start(trial)
    column = trial["robot_start"]["column"]
    first = lab.decide(lab.decision_body(trial, 0, centre(column, 0), centre(0, 10)))
    column = first["waypoint_cell"]["column"]
    # the participant crossed from column 0 to 3 within one row (two columns too far)
    second = lab.decide(lab.decision_body(trial, 1, centre(column, 1), centre(3, 9)))
    assert second["human_cell"] == {"column": 1, "row": 9}
    assert rows("SELECT human_x_m FROM robot_steps WHERE step = 1") == [(centre(3, 9)["x"],)]
    # the robot two or more columns from where it was a row ago: the reachable column nearest
    # (one step towards it from its last cell)
    last = second["robot_cell"]["column"]
    far = 4 if last <= 1 else 0
    third = lab.decide(lab.decision_body(trial, 2, centre(far, 2), centre(1, 8)))
    assert third["robot_cell"]["column"] == last + (1 if far > last else -1)


def test_the_tablets_frequent_requests_run_on_compiled_statements(client, code):
    """Set-up, start, end and the state's poll hold the write lock that every robot's decision
    waits for: each is a few compiled statements on the kept connection (server.robot.tablet),
    not an ORM session's unit of work (which held it 3-9 ms)."""
    from server.play import store

    lab = Lab(client, code)
    counts = {}
    with store.watching() as seen:
        trial = lab.next_trial()
    counts["set up"] = len(seen)
    with store.watching() as seen:
        lab.start(trial)
    counts["start"] = len(seen)
    lab.walk(trial)
    with store.watching() as seen:
        ended = lab.end(trial)
    counts["end"] = len(seen)
    with store.watching() as seen:
        state = lab.admin("GET", f"/sessions/{lab.session}")
    counts["state"] = len(seen)
    assert ended["status"] == "ended" and state["last_trial"]["id"] == trial["id"]
    assert state["blocks"][0]["ended"] == 1 and len(state["last_trial"]["steps"]) == 5
    assert all(3 <= n <= 10 for n in counts.values()), counts
