"""The participant's way through the study, and what is stored on the way."""

from __future__ import annotations

from sqlalchemy import select

from agents.rules import OBJECTIVES
from server.models import Participant
from tests.server.conftest import Player


def test_consent_to_completion(client, study, clock, rows):
    player = Player(client, study, {"PROLIFIC_PID": "pp1", "STUDY_ID": "s1", "SESSION_ID": "x9"})
    assert player.state["stage"] == "demographics"
    assert player.to_play()["stage"] == "play" and player.state["block"] == 0
    player.play_block(clock)
    assert player.state["stage"] == "play" and player.state["block"] == 1
    for block in (1, 2, 3):
        player.play_block(clock)
        assert player.state["stage"] == "survey" and player.state["block"] == block
        player.survey(4)
    assert player.state["stage"] == "debrief"
    final = player.post("/api/participant/debrief")
    assert final["stage"] == "complete"
    assert final["completion"] == {  # the default redirect, with the study's code put in
        "code": "DONE-123",
        "redirect_url": "https://app.prolific.com/submissions/complete?cc=DONE-123",
        "preview": False,
    }

    ((params, age, gender, order, completed),) = rows(
        select(
            Participant.url_params,
            Participant.age,
            Participant.gender,
            Participant.block_order,
            Participant.completed_at,
        )
    )
    assert params == {"PROLIFIC_PID": "pp1", "STUDY_ID": "s1", "SESSION_ID": "x9"}
    assert age == 30 and gender == "Female"
    assert completed is not None and sorted(order) == ["neg_te", "non_te", "pos_te"]
    assert rows("select count(*) from rounds where ended_at is not null") == [(14,)]
    assert rows("select count(*) from turns where resolved_at is not null") == [(70,)]
    assert rows("select count(*), min(response), max(response) from survey_responses") == [
        (15, 4, 4)
    ]
    # Scores are the block's running counts of successes.
    for block_id, score, successes in rows(
        "select b.id, b.participant_score,"
        " sum(case when r.participant_success then 1 else 0 end) from blocks b"
        " join rounds r on r.block_id = b.id group by b.id",
    ):
        assert score == successes, block_id


def test_each_group_of_4_rounds_holds_every_objective_pair_once(client, tmp_path, clock, rows):
    from tests.server.conftest import create_study, protocol_content

    code = create_study(
        client, protocol_content(tmp_path / "p", blocks={"rounds": 8}, practice={"rounds": 0})
    )
    player = Player(client, code)
    player.to_play()
    player.play_block(clock)
    pairs = rows(
        'select participant_objective, opponent_objective, condition from rounds order by "index"'
    )
    expected = sorted((a, b) for a in OBJECTIVES for b in OBJECTIVES)
    for g in (0, 4):
        assert sorted(p[:2] for p in pairs[g : g + 4]) == expected
    for mine, theirs, condition in pairs:
        assert condition == ("collaboration" if mine == theirs else "competition")


def test_stage_order_is_enforced(client, study):
    player = Player(client, study)
    r = player.post("/api/participant/instructions", expect=409)
    assert "demographics" in r["detail"]
    player.post("/api/participant/demographics", {"age": 30, "gender": "Female"})
    player.post("/api/participant/demographics", {"age": 30, "gender": "Female"}, expect=409)
    player.post("/api/participant/survey", {"block": 1, "responses": {}}, expect=409)
    player.post("/api/game/start", expect=409)


def test_bad_demographics_and_surveys_get_a_clear_4xx(client, study, clock):
    player = Player(client, study)
    r = player.post("/api/participant/demographics", {"age": 12, "gender": "Female"}, expect=400)
    assert "between 18 and 99" in r["detail"]
    r = player.post("/api/participant/demographics", {"age": 30, "gender": "Robot"}, expect=400)
    assert "gender must be one of" in r["detail"]
    player.post("/api/participant/demographics", {"age": "old"}, expect=422)
    player.post("/api/participant/demographics", {"age": 30, "gender": "Male"})
    player.post("/api/participant/instructions")
    player.play_block(clock)
    player.play_block(clock)
    r = player.post(
        "/api/participant/survey", {"block": 1, "responses": {"enjoyment": 3}}, expect=400
    )
    assert "answer exactly these items" in r["detail"]
    bad = {"block": 1, "responses": {"enjoyment": 9}}
    assert (
        "less than or equal to 5"
        in player.post("/api/participant/survey", bad, expect=422)["detail"]
    )
    assert (
        "block 1, not 2"
        in player.post("/api/participant/survey", {"block": 2, "responses": {}}, expect=409)[
            "detail"
        ]
    )
    assert player.state["stage"] == "survey"  # nothing recorded or lost by the bad tries


def test_unknown_tokens_and_studies(client, study):
    r = client.get("/api/participant", headers={"Authorization": "Bearer nope"})
    assert r.status_code == 401 and "unknown participant token" in r.json()["detail"]
    assert client.get("/api/participant").status_code == 401
    assert client.get("/api/studies/nope").status_code == 404
    r = client.post("/api/studies/nope/participants", json={"consent": True})
    assert r.status_code == 404
    r = client.post(f"/api/studies/{study}/participants", json={"consent": False})
    assert r.status_code == 422


def test_what_the_browser_sees_never_holds_the_opponents_objective_in_play(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    for _ in range(4):
        text = client.get("/api/participant", headers=player.headers).text
        assert "opponent_objective" not in text and "opponent_p_" not in text
        assert "opponent_te" not in text
        result = player.move("left")
        assert result["round_result"] is None
        assert "opponent_objective" not in str(result)
    result = player.move("left")  # turn 5: the round ends, its objective may be told
    assert result["round_result"]["opponent_objective"] in OBJECTIVES
    assert "opponent_p_" not in str(result) and "opponent_te" not in str(result)
