"""The experimenter's API: token, studies from protocols, monitor, withdrawal."""

from __future__ import annotations

import re
from contextlib import contextmanager

from sqlalchemy import Engine, event

from tests.server.conftest import ADMIN, Player


@contextmanager
def statements():
    """The SQL statements every engine runs meanwhile."""
    seen: list[str] = []

    def note(_conn, _cursor, statement, *_args):
        seen.append(statement)

    event.listen(Engine, "before_cursor_execute", note)
    try:
        yield seen
    finally:
        event.remove(Engine, "before_cursor_execute", note)


def test_the_admin_area_needs_the_token(client, study):
    for headers in ({}, {"Authorization": "Bearer wrong"}):
        r = client.get("/api/admin/studies", headers=headers)
        assert r.status_code == 401 and "experimenter token" in r.json()["detail"]
        assert (
            client.get(f"/api/admin/studies/{study}/export/rounds.csv", headers=headers).status_code
            == 401
        )


def test_a_study_records_its_protocol_hash_and_gives_a_participant_link(client, study):
    (s,) = client.get("/api/admin/studies", headers=ADMIN).json()
    assert s["code"] == study and len(s["protocol_sha256"]) == 64
    assert s["participant_link"].endswith(f"/?study={study}")
    assert {k: len(v) for k, v in s["artefacts"].items()} == {"non_te": 2, "pos_te": 2, "neg_te": 2}


def test_a_bad_protocol_is_refused_with_the_reason(client):
    r = client.post(
        "/api/admin/studies",
        json={"protocol": {"name": "x", "blocks": {"rounds": 0}}},
        headers=ADMIN,
    )
    assert r.status_code == 400 and "blocks.rounds" in r.json()["detail"]
    r = client.post(
        "/api/admin/studies",
        json={
            "protocol": {
                "name": "x",
                "blocks": {"opponents": ["non_te"]},
                "opponents": {"non_te": {"artefacts": ["missing.npz"]}},
            }
        },
        headers=ADMIN,
    )
    assert r.status_code == 400 and "does not exist" in r.json()["detail"]


def test_the_monitor_shows_progress_timeouts_and_success(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)  # practice
    player.start()
    for _ in range(5):
        player.move("left")
    clock.advance(1.0 + 5.3)  # round 2 opens, its first turn times out
    m = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    (p,) = m["participants"]
    assert p["stage"] == "play" and p["current_block"] == 1
    practice, first = p["blocks"][0], p["blocks"][1]
    assert practice["rounds_played"] == 2 and practice["opponent"] == "random"
    assert first["rounds_played"] == 1 and first["success_rate"] in (0.0, 1.0)
    assert m["success_by_opponent"][first["opponent"]] == first["success_rate"]
    # The monitor resolved the expired turn (a lazy check): it is in the data now.
    assert (
        client.get(f"/api/admin/studies/{study}/export/turns.csv", headers=ADMIN).text.count("\n")
        == 1 + 10 + 5 + 1
    )


def test_the_monitors_work_does_not_grow_with_the_rounds_played(client, study, clock):
    """Block counters, not a scan of the rounds: the same statements after 1 round as after 3,
    and the rounds and turns are read only through the index of open turns."""
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)  # practice
    player.start()

    def play_round():
        for _ in range(5):
            player.move("left")
        clock.advance(player.state["game"]["opens_in"] or 0)
        player.refresh()

    def monitor():
        with statements() as seen:
            m = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
        return m["participants"][0]["blocks"][1]["rounds_played"], seen

    play_round()
    played, first = monitor()
    for _ in range(2):
        play_round()
    later_played, later = monitor()
    assert (played, later_played) == (1, 3)
    assert later == first
    scans = [s for s in later if re.search(r"\b(FROM|JOIN) (rounds|turns)\b", s)]
    assert scans and all("turns.resolved_at IS NULL" in s for s in scans), scans


def test_withdrawal_deletes_every_row_and_logs_it(client, study, clock, rows):
    keep, gone = Player(client, study), Player(client, study)
    for player in (keep, gone):
        player.to_play()
        player.play_block(clock)
    pid = gone.state["participant_id"]
    r = client.request(
        "DELETE",
        f"/api/admin/studies/{study}/participants/{pid}",
        json={"reason": "asked by email"},
        headers=ADMIN,
    )
    assert r.status_code == 200, r.text
    assert r.json()["rows_deleted"] == {
        "turns": 10,
        "rounds": 2,
        "survey_responses": 0,
        "blocks": 4,
        "participants": 1,
    }
    assert rows("select count(*) from participants") == [(1,)]
    assert rows("select count(*) from blocks") == [(4,)]
    assert rows("select count(*) from turns") == [(10,)]  # keep's practice
    log = client.get(f"/api/admin/studies/{study}/withdrawals", headers=ADMIN).json()
    assert [w["participant_public_id"] for w in log] == [pid] and log[0][
        "reason"
    ] == "asked by email"
    assert client.get("/api/participant", headers=gone.headers).status_code == 401
    assert (
        client.delete(f"/api/admin/studies/{study}/participants/{pid}", headers=ADMIN).status_code
        == 404
    )
