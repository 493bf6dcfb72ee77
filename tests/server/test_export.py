"""Exports: the columns analysis reads, one row per analysed round, long-form surveys."""

from __future__ import annotations

import csv
import io

from study_protocol import SURVEY_ITEMS
from tests.server.conftest import ADMIN, Player

ANALYSED = (
    "participant_id",
    "opponent",
    "condition",
    "block_order",
    "round_index",
    "own_objective",
    "success",
)


def table(client, study, kind):
    r = client.get(f"/api/admin/studies/{study}/export/{kind}.csv", headers=ADMIN)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    return list(csv.DictReader(io.StringIO(r.text)))


def test_round_survey_and_participant_exports(client, study, clock):
    player = Player(client, study, {"PROLIFIC_PID": "abc", "STUDY_ID": "st", "SESSION_ID": "se"})
    player.to_play()
    player.play_block(clock)
    for value in (1, 2, 3):
        player.play_block(clock, action="right")
        player.survey(value)

    rounds = table(client, study, "rounds")
    assert len(rounds) == 12  # practice is not analysed
    assert set(ANALYSED) <= set(rounds[0])
    assert {r["opponent"] for r in rounds} == {"non_te", "pos_te", "neg_te"}
    assert {r["block_order"] for r in rounds} == {"1", "2", "3"}
    assert {r["round_index"] for r in rounds} == {"1", "2", "3", "4"}
    assert {r["success"] for r in rounds} <= {"0", "1"}
    assert {r["condition"] for r in rounds} == {"collaboration", "competition"}
    for r in rounds:
        mine, theirs = r["own_objective"], r["opponent_objective"]
        assert r["condition"] == ("collaboration" if mine == theirs else "competition")
        assert r["success"] == str(int(r["outcome"] == mine))

    surveys = table(client, study, "surveys")
    assert [s["item"] for s in surveys[:5]] == list(SURVEY_ITEMS)
    assert {(s["block_order"], s["response"]) for s in surveys} == {
        ("1", "1"),
        ("2", "2"),
        ("3", "3"),
    }
    assert {s["opponent"] for s in surveys} == {"non_te", "pos_te", "neg_te"}

    (p,) = table(client, study, "participants")
    assert (p["prolific_pid"], p["study_id"], p["session_id"]) == ("abc", "st", "se")
    assert p["stage"] == "debrief" and len(p["artefact_pos_te"]) == 64

    turns = table(client, study, "turns")
    assert len(turns) == 14 * 5 and turns[0]["opponent"] == "random"
    assert all(float(t["opponent_te"]) == 0.0 for t in turns[:10])
    assert any(float(t["opponent_te"]) != 0.0 for t in turns[10:])


def test_unknown_export_is_a_4xx(client, study):
    r = client.get(f"/api/admin/studies/{study}/export/secrets.csv", headers=ADMIN)
    assert r.status_code == 422


def test_the_database_views_hold_the_same_rows_as_the_csv(client, study, clock, rows):
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)
    player.play_block(clock)
    player.survey(5)
    player.start()
    player.move("left")  # an unfinished round is in neither
    csv_rows = {tuple(r[c] for c in ANALYSED) for r in table(client, study, "rounds")}
    view = rows(f"select {', '.join(ANALYSED)} from round_export")
    view_rows = {tuple(str(v) for v in row) for row in view}
    surveys = rows("select item, response from survey_export")
    assert view_rows == csv_rows and len(view_rows) == 4
    assert sorted(surveys) == sorted((item, 5) for item in SURVEY_ITEMS)


def test_the_synthetic_studies_write_the_servers_round_columns():
    """analysis.synthetic keeps its own copy of rounds.csv's columns (the analysis package does
    not import the server): a column added to or renamed in the export fails here."""
    from analysis.synthetic import EXPORT_ROUND_COLUMNS
    from server.services.export import ROUND_COLUMNS

    assert EXPORT_ROUND_COLUMNS == ROUND_COLUMNS
