"""One person, one participation: the recruitment id and the retried request name the same
participant; a finished or withdrawn person is refused; enrolment is rate-limited per address."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from server.models import EnrolmentLimit, Participant
from tests.server.conftest import ADMIN, Player, create_study, protocol_content, two_workers


def enrol(client, code, expect, **body):
    r = client.post(f"/api/studies/{code}/participants", json={"consent": True, **body})
    assert r.status_code == expect, r.text
    return r.json()


def count(rows) -> int:
    return rows(select(func.count()).select_from(Participant))[0][0]


def test_the_same_recruitment_id_resumes_only_with_the_first_session_id(client, study, rows):
    first = {"PROLIFIC_PID": "pid-1", "SESSION_ID": "sess-1"}
    player = Player(client, study, first)
    player.to_play()
    again = enrol(client, study, 200, url_params=first)  # the platform's link opened again
    assert again["token"] == player.token
    assert again["state"]["participant_id"] == player.state["participant_id"]
    assert again["state"]["stage"] == "play"
    # Somebody who knows the id, without the session: no token, no state, and logged.
    for params in ({"PROLIFIC_PID": "pid-1"}, {"PROLIFIC_PID": "pid-1", "SESSION_ID": "guess"}):
        refused = enrol(client, study, 409, url_params=params)
        assert set(refused) == {"detail"} and player.token not in str(refused)
        assert "recruitment platform" in refused["detail"]
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    assert monitor["refusals"]["counts"]["unproven_resume"] == 2
    assert monitor["refusals"]["latest"][0]["participant_id"] == player.state["participant_id"]
    other = enrol(client, study, 201, url_params={"PROLIFIC_PID": "pid-2"})
    assert other["state"]["participant_id"] != player.state["participant_id"]
    assert count(rows) == 2


def test_a_retried_enrolment_is_the_same_one(client, study, rows):
    person = {"PROLIFIC_PID": "retrying"}
    first = enrol(client, study, 201, request_id="req-1", url_params=person)
    again = enrol(client, study, 200, request_id="req-1", url_params=person)
    assert again["token"] == first["token"]
    enrol(client, study, 201, request_id="req-2", url_params={"PROLIFIC_PID": "another"})
    enrol(client, study, 400)  # no id: the default protocol requires one
    assert count(rows) == 2


def test_a_finished_participant_is_refused(client, study, clock):
    player = Player(client, study, {"PROLIFIC_PID": "done"})
    player.to_play()
    for _ in range(4):  # practice and three blocks
        player.play_block(clock)
        if player.state["stage"] == "survey":
            player.survey()
    player.post("/api/participant/debrief")
    refused = enrol(client, study, 409, url_params={"PROLIFIC_PID": "done"})
    assert "already completed" in refused["detail"]


def test_a_withdrawn_participant_is_refused_and_the_id_is_kept_only_hashed(client, study, rows):
    player = Player(client, study, {"PROLIFIC_PID": "gone-pid"})
    r = client.delete(
        f"/api/admin/studies/{study}/participants/{player.state['participant_id']}", headers=ADMIN
    )
    assert r.status_code == 200
    refused = enrol(client, study, 409, url_params={"PROLIFIC_PID": "gone-pid"})
    assert "withdrawn" in refused["detail"]
    (kept,) = rows("select recruitment_sha256 from withdrawals")
    assert kept[0] and "gone-pid" not in kept[0]
    enrol(client, study, 201, url_params={"PROLIFIC_PID": "someone-else"})


def test_a_lab_study_without_an_id_parameter_enrols_everyone(client, tmp_path, rows):
    code = create_study(
        client, protocol_content(tmp_path / "lab", participation={"id_parameter": None})
    )
    enrol(client, code, 201, url_params={"PROLIFIC_PID": "same"})
    enrol(client, code, 201, url_params={"PROLIFIC_PID": "same"})
    assert count(rows) == 2


def test_a_study_that_requires_the_id_refuses_a_link_without_it(client, tmp_path):
    protocol = protocol_content(
        tmp_path / "req", participation={"id_parameter": "PID", "id_required": True}
    )
    code = create_study(client, protocol)
    refused = enrol(client, code, 400, url_params={"PROLIFIC_PID": "not-the-named-one"})
    assert "PID" in refused["detail"]
    enrol(client, code, 201, url_params={"PID": "x"})


@pytest.fixture
def limited(db_url, clock):
    """Two workers on one database, 3 enrolments a minute allowed."""
    with two_workers(db_url, clock, enrol_rate_limit=3, enrol_rate_window_seconds=60) as both:
        yield both


def test_enrolment_is_rate_limited_per_address_across_workers(limited, study, clock, rows):
    first, second = limited
    for i, client in enumerate((first, second, first)):
        enrol(client, study, 201, url_params={"PROLIFIC_PID": f"x{i}"})
    refused = enrol(second, study, 429, url_params={"PROLIFIC_PID": "x3"})
    assert "too many" in refused["detail"]
    clock.advance(20)
    r = first.post(f"/api/studies/{study}/participants", json={"consent": True, "request_id": "a"})
    assert r.status_code == 429  # refused ones count too
    assert r.headers["retry-after"] == "40"  # the window opened 20 s ago
    assert count(rows) == 3
    (limit,) = rows(select(EnrolmentLimit.address_sha256, EnrolmentLimit.count))
    assert limit[1] == 5 and "testclient" not in limit[0]  # the address is kept only hashed
    clock.advance(41)
    enrol(second, study, 201, url_params={"PROLIFIC_PID": "x3"})
